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

"""recorder_node over real DDS: sim_node + policy_node + recorder_node as processes on loopback.

The files it writes are read back by rosbags (Jazzy typestore), by the `mcap` reader with
mcap_ros2's decoder and by `uav-rl replay`; a `kill -9` leaves a file that is read up to
about the last second.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from helpers.nodes import LoggedNodes

from uav_rl_ros.bag import open_bag

HORIZON, USERS = 20, 6


@pytest.fixture
def nodes(tmp_path):
    n = LoggedNodes(tmp_path)
    yield n
    n.close()


@pytest.fixture
def scenario_file(tmp_path) -> Path:
    """The heterogeneous users, with a short horizon so a run takes seconds."""
    from uav_rl_ros.scenarios import config_dir

    data = yaml.safe_load((config_dir() / "scenario_heterogeneous.yaml").read_text())
    data.update(name="short", horizon=HORIZON)
    data["users"]["count"] = USERS
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _sim_returns(log: str) -> dict:
    return {int(m.group(1)): float(m.group(2))
            for m in re.finditer(r"episode (\d+): J = ([0-9.eE+-]+) bit/s/Hz", log)}


def _fly(nodes, scenario_file, recorder_args, *, ns=None, episodes=2, stop=signal.SIGINT):
    """Recorder first, then sim_node (it starts once /uav/rss has a reader), then the policy."""
    remap = ["-r", f"__ns:={ns}"] if ns else []
    rec = nodes.start("recorder_node", *recorder_args, *remap)
    nodes.wait_for(rec, "recording")
    sim = nodes.start("sim_node", "-p", f"scenario:={scenario_file}", "-p", f"episodes:={episodes}",
                      "-p", "slot_rate:=0.0", "-p", "exit_when_done:=true", *remap)
    pol = nodes.start("policy_node", "-p", "policy:=es", *remap)
    assert sim.wait(90) == 0, sim.log.read_text()
    assert nodes.stop(rec, stop) == 0, rec.log.read_text()
    nodes.stop(pol)
    assert "Traceback" not in rec.log.read_text()
    return _sim_returns(sim.log.read_text())


def _replay_json(path, cwd):
    r = subprocess.run([sys.executable, "-m", "uav_rl_ros.cli", "replay", str(path), "--json"],
                       capture_output=True, text=True, timeout=240, cwd=cwd,
                       env={**os.environ, "UAV_RL_PROGRESS": "0"})
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_recorded_run_reads_back_in_rosbags_mcap_and_replay(nodes, scenario_file, tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    bag = tmp_path / "run.mcap"
    sim_j = _fly(nodes, scenario_file, ["-p", f"output:={bag}"])
    assert sorted(sim_j) == [0, 1]

    store = get_typestore(Stores.ROS2_JAZZY)
    counts = {}
    with Reader(bag) as reader:
        for conn, _, raw in reader.messages():
            msg = store.deserialize_cdr(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == "/uav/rss":
                assert msg.layout.data_offset == 4 and len(msg.data) == 4 + USERS
        types = {c.topic: c.msgtype for c in reader.connections}
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    assert types == {"/uav/cmd_move": "geometry_msgs/msg/Twist", "/uav/rss": "std_msgs/msg/Float64MultiArray",
                     "/uav/reward": "std_msgs/msg/Float64", "/uav/pose": "geometry_msgs/msg/PointStamped",
                     "/uav/path": "nav_msgs/msg/Path", "/users/markers": "visualization_msgs/msg/MarkerArray",
                     "/uav/episode": "std_msgs/msg/String"}
    assert counts["/uav/rss"] == counts["/uav/pose"] == 2 * (HORIZON + 1)
    assert counts["/uav/reward"] == 2 * (HORIZON + 1) and counts["/uav/episode"] == 4   # R_0 too
    assert counts["/uav/cmd_move"] >= 2 * HORIZON
    (episode_qos,), (rss_qos,) = qos["/uav/episode"], qos["/uav/rss"]
    assert episode_qos.durability.name == "TRANSIENT_LOCAL" and episode_qos.depth == 1
    assert rss_qos.reliability.name == "RELIABLE" and rss_qos.durability.name == "VOLATILE"

    with open(bag, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        decoded = sum(1 for _ in reader.iter_decoded_messages())
        summary = reader.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert all({"offered_qos_profiles", "topic_type_hash"} <= set(c.metadata) for c in summary.channels.values())
        names = [m.name for m in reader.iter_metadata()]
    assert decoded == sum(counts.values())
    assert names[:2] == ["uav_rl_ros.episode.0", "uav_rl_ros.episode.1"] and names[-1] == "rosbag2"

    out = _replay_json(bag, tmp_path)
    assert not out["truncated"] and out["complete_episodes"] == 2
    for row in out["per_episode"]:
        assert row["return"] == pytest.approx(row["end_return"], rel=1e-12, abs=1e-12)
        assert row["return"] == pytest.approx(sim_j[row["episode"]], abs=1e-6)
        assert row["ratio"] is not None and 0.5 < row["ratio"] <= 1 + 1e-6


def test_bag_directory_in_a_namespace(nodes, scenario_file, tmp_path):
    from rosbags.rosbag2 import Reader

    bag = tmp_path / "flight"
    sim_j = _fly(nodes, scenario_file, ["-p", f"output:={bag}", "-p", "bag_dir:=true",
                                        "-p", "record_path:=false"], ns="/uav2", episodes=1,
                 stop=signal.SIGTERM)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["relative_file_paths"] == ["flight_0.mcap"]
    with Reader(bag) as reader:
        topics = {c.topic for c in reader.connections}
        assert sum(1 for _ in reader.messages()) == reader.message_count > 0
    assert "/uav2/uav/rss" in topics and "/uav2/sim/truth" not in topics
    assert not any(t.endswith("/uav/path") for t in topics)
    out = _replay_json(bag, tmp_path)
    (row,) = out["per_episode"]
    assert row["complete"] and row["return"] == pytest.approx(sim_j[0], abs=1e-6)
    assert row["ratio"] <= 1 + 1e-6


def test_kill_9_keeps_all_but_the_last_second(nodes, scenario_file, tmp_path):
    bag = tmp_path / "killed.mcap"
    rec = nodes.start("recorder_node", "-p", f"output:={bag}")
    nodes.wait_for(rec, "recording")
    # 40 slots/s: an episode of 20 slots every ~0.5 s, run until stopped.
    sim = nodes.start("sim_node", "-p", f"scenario:={scenario_file}", "-p", "slot_rate:=40.0")
    pol = nodes.start("policy_node", "-p", "policy:=es")
    nodes.wait_for(sim, "bit/s/Hz", timeout=90, count=4)
    time.sleep(1.0)
    killed_ns = time.time_ns()
    rec.send_signal(signal.SIGKILL)
    rec.wait(10)
    nodes.stop(sim)
    nodes.stop(pol)
    sim_j = _sim_returns(sim.log.read_text())

    with open_bag(bag) as b:
        assert b.truncated
        # flush_interval_s = 0.5: what is lost is the last half second or so.
        assert killed_ns - b.end_time_ns < 2.5e9
    out = _replay_json(bag, tmp_path)
    assert out["truncated"]
    complete = [r for r in out["per_episode"] if r["complete"]]
    assert len(complete) >= 4
    for row in complete:
        assert row["return"] == pytest.approx(sim_j[row["episode"]], abs=1e-6)
        assert row["ratio"] <= 1 + 1e-6
    text = subprocess.run([sys.executable, "-m", "uav_rl_ros.cli", "replay", str(bag)], capture_output=True,
                          text=True, timeout=240, env={**os.environ, "UAV_RL_PROGRESS": "0"})
    assert text.returncode == 0 and "truncated" in text.stdout


@pytest.mark.parametrize("args, needle", [
    (["-p", "output:=run.txt"], "must end in .mcap"),
    (["-p", "compression:=gzip"], "gzip"),
    (["-p", "output:=exists.mcap"], "exists already"),
    (["-p", "flush_interval_s:=0.0"], "flush_interval_s"),
])
def test_bad_parameters_are_one_line_exit_2(nodes, tmp_path, args, needle):
    (tmp_path / "exists.mcap").write_bytes(b"keep me")
    p = nodes.start("recorder_node", *args)
    assert p.wait(60) == 2
    out = p.log.read_text()
    errors = [line for line in out.splitlines() if "error" in line]
    assert len(errors) == 1 and needle in errors[0] and "Traceback" not in out, out
    assert (tmp_path / "exists.mcap").read_bytes() == b"keep me"
