# Copyright 2026 uav_rl_ros maintainers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""replay_node over real DDS: a recorded bag played into recorder_node comes out the same."""
from __future__ import annotations

import signal
import time
from dataclasses import replace
from pathlib import Path

import pytest

from helpers.nodes import LoggedNodes

from uav_rl_ros.bag import open_bag
from uav_rl_ros.baselines import make_baseline
from uav_rl_ros.learner.logs import simulate_to_bag
from uav_rl_ros.nodes.replay_node import FAST_DEPTH, contract_qos, publisher_qos
from uav_rl_ros.scenarios import load_scenario

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "rosbag2_mcap"


@pytest.fixture
def nodes(tmp_path):
    n = LoggedNodes(tmp_path)
    yield n
    n.close()


@pytest.fixture(scope="module")
def source_bag(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("replay_src") / "src.mcap"
    scn = replace(load_scenario("heterogeneous"), horizon=10, num_users=4)
    simulate_to_bag(path, scn, 2, make_baseline("es", scn), seed=1, slot_period_s=0.02)
    return path


def _payloads(path, prefix=""):
    with open_bag(path) as bag:
        out = {}
        for topic, _, data in bag.messages():
            out.setdefault(topic[len(prefix):], []).append(bytes(data))
        types = {name[len(prefix):]: t.type for name, t in bag.topics.items()}
    return out, types


def _same_cdr(sent: bytes, got: bytes) -> bool:
    # DDS pads a sample to a multiple of 4 bytes; the padding carries nothing.
    return got[:len(sent)] == sent and len(got) - len(sent) < 4 and not any(got[len(sent):])


@pytest.mark.parametrize("rate", ["0.0", "1.0"])
def test_replayed_topics_arrive_unchanged_and_remapped(nodes, source_bag, tmp_path, rate):
    out = tmp_path / "again.mcap"
    rec = nodes.start("recorder_node", "-p", f"output:={out}", "-r", "__ns:=/re", name="rec")
    nodes.wait_for(rec, "recording")
    play = nodes.start("replay_node", "-p", f"bag:={source_bag}", "-p", f"rate:={rate}", "-p", "delay:=0.0",
                       "-p", "wait_subscribers:=1", "-r", "__ns:=/re", name="play")
    assert play.wait(120) == 0, play.log.read_text()
    assert "published" in play.log.read_text()
    rec.send_signal(signal.SIGINT)
    assert rec.wait(30) == 0, rec.log.read_text()

    sent, sent_types = _payloads(source_bag)
    got, got_types = _payloads(out, prefix="/re")
    assert set(got) == set(sent)   # the recorder's other topics stay empty
    assert {t: got_types[t] for t in sent_types} == sent_types
    for topic, msgs in sent.items():
        assert len(got[topic]) == len(msgs), topic
        assert all(_same_cdr(a, b) for a, b in zip(msgs, got[topic])), topic


def test_rate_paces_the_messages(nodes, source_bag, tmp_path):
    with open_bag(source_bag) as bag:
        span_s = (bag.end_time_ns - bag.start_time_ns) / 1e9
    start = time.monotonic()
    play = nodes.start("replay_node", "-p", f"bag:={source_bag}", "-p", "rate:=2.0", "-p", "delay:=0.0",
                       name="play")
    assert play.wait(120) == 0, play.log.read_text()
    # A lower bound only: pacing sleeps until each message is due.
    assert time.monotonic() - start >= span_s / 2.0


def test_loop_plays_again_until_interrupted(nodes, source_bag, tmp_path):
    out = tmp_path / "loop.mcap"
    rec = nodes.start("recorder_node", "-p", f"output:={out}", "-p", "drop_repeats:=false", name="rec")
    nodes.wait_for(rec, "recording")
    play = nodes.start("replay_node", "-p", f"bag:={source_bag}", "-p", "rate:=0.0", "-p", "loop:=true",
                       "-p", "delay:=0.2", "-p", "wait_subscribers:=1", "-p", "topics:=['/uav/episode']",
                       name="play")
    deadline = time.monotonic() + 60
    events = 0
    while events < 8 and time.monotonic() < deadline:   # 4 events per pass: two passes at least
        time.sleep(0.5)
        try:
            with open_bag(out) as bag:   # still being written: read up to the last chunk
                events = bag.topics["/uav/episode"].count
        except Exception:  # noqa: BLE001 -- nothing flushed yet
            pass
    assert events >= 8
    assert play.poll() is None   # looping, not done
    play.send_signal(signal.SIGINT)
    assert play.wait(30) == 0
    rec.send_signal(signal.SIGINT)
    assert rec.wait(30) == 0


def test_foreign_bag_publishes_what_the_transport_knows(nodes, tmp_path):
    talker = SHARED / "talker.mcap"
    if not talker.exists():
        pytest.skip(f"real ROS 2 bags not present at {SHARED}")
    play = nodes.start("replay_node", "-p", f"bag:={talker}", "-p", "rate:=0.0", "-p", "delay:=0.0", name="talker")
    assert play.wait(60) == 0, play.log.read_text()
    log = play.log.read_text()
    # /chatter and /rosout (rcl_interfaces/msg/Log is a type every node publishes now)
    assert "cannot publish" not in log and "published 20 messages" in log
    nav = SHARED / "nav2_turtlebot.mcap"
    play = nodes.start("replay_node", "-p", f"bag:={nav}", name="nav")
    assert play.wait(60) == 2
    assert "no topic this transport can publish" in play.log.read_text()


@pytest.mark.parametrize("args, needle", [
    ([], "parameter 'bag' is required"),
    (["-p", "bag:=missing.mcap"], "no such file"),
    (["-p", "bag:=SRC", "-p", "rate:=-1.0"], "parameter 'rate'"),
    (["-p", "bag:=SRC", "-p", "topics:=['/nope']"], "'/nope' is not in"),
])
def test_bad_parameters_are_one_line_exit_2(nodes, source_bag, args, needle):
    args = [a.replace("SRC", str(source_bag)) for a in args]
    p = nodes.start("replay_node", *args, name="bad")
    assert p.wait(60) == 2
    out = p.log.read_text()
    errors = [line for line in out.splitlines() if "error" in line]
    assert len(errors) == 1 and needle in errors[0] and "Traceback" not in out, out


def test_publisher_qos_follows_the_recording():
    latched = [{"reliability": "reliable", "durability": "transient_local", "depth": 1}]
    sensor = [{"reliability": "best_effort", "durability": "volatile", "depth": 5}]
    q = publisher_qos(latched, fast=True)
    assert (q.reliable, q.transient_local, q.depth) == (True, True, 1)
    q = publisher_qos(sensor, fast=False)
    assert (q.reliable, q.transient_local, q.depth) == (False, False, 5)
    assert publisher_qos(sensor, fast=True).depth == FAST_DEPTH
    q = publisher_qos([], fast=False)
    assert (q.reliable, q.transient_local, q.depth) == (True, False, 10)


def test_a_bag_without_recorded_qos_gets_the_contracts_qos_for_contract_topics():
    """rosbags writes no offered_qos_profiles: latched contract topics must stay latched."""
    path = contract_qos("/uav2/uav/path", "nav_msgs/msg/Path")
    assert publisher_qos(path, fast=False).transient_local
    assert publisher_qos(contract_qos("/uav/episode", "std_msgs/msg/String"), fast=False).depth == 1
    assert publisher_qos(contract_qos("/sim/truth", "std_msgs/msg/String"), fast=False).transient_local
    rss = publisher_qos(contract_qos("/uav/rss", "std_msgs/msg/Float64MultiArray"), fast=False)
    assert rss.reliable and not rss.transient_local and rss.depth == 10
    # Outside the contract (another name, or the right name with another type): rosbag2's default.
    assert contract_qos("/chatter", "std_msgs/msg/String") == []
    assert contract_qos("/uav/path", "std_msgs/msg/String") == []
    assert not publisher_qos([], fast=False).transient_local


def test_a_truncated_bag_is_announced_by_the_nodes_logger(nodes, source_bag, tmp_path):
    """The reader's notice about a cut file came out as a bare stderr line (no [WARN]
    [replay_node] prefix, not on /rosout)."""
    cut = tmp_path / "cut.mcap"
    data = source_bag.read_bytes()
    cut.write_bytes(data[:len(data) * 2 // 3])
    play = nodes.start("replay_node", "-p", f"bag:={cut}", "-p", "rate:=0.0", "-p", "delay:=0.0",
                       name="cut")
    assert play.wait(120) == 0, play.log.read_text()
    lines = [x for x in play.log.read_text().splitlines() if "truncated at byte" in x]
    assert len(lines) == 1 and "[WARN]" in lines[0] and "[replay_node]" in lines[0], lines
