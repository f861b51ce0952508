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

"""`uav-rl replay` through the real command line: tracking runs, foreign bags, bad files."""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from uav_rl_ros.bag import BagWriter, cdr
from uav_rl_ros.commands.replay import truth_scenario
from uav_rl_ros.baselines import make_baseline
from uav_rl_ros.evaluate import eval_users, optimal_episode
from uav_rl_ros.learner.logs import simulate_to_bag
from uav_rl_ros.scenarios import config_dir, load_scenario

SHARED = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "rosbag2_mcap"


def _scenario(horizon=30, k=6):
    return replace(load_scenario("heterogeneous"), horizon=horizon, num_users=k)


@pytest.fixture(scope="module")
def run_bag(tmp_path_factory):
    """Three episodes of extremum seeking, written as recorder_node would record them."""
    path = tmp_path_factory.mktemp("replay") / "run.mcap"
    scn = _scenario()
    got = simulate_to_bag(path, scn, 3, make_baseline("es", scn), seed=5, chunk_size=8192)
    return path, scn, got


def _one_line_error(r, *needles):
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def test_replay_reports_return_optimum_and_ratio_per_episode(run_cli, run_bag):
    path, scn, got = run_bag
    r = run_cli("replay", path, "--json")
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""   # no progress bar on a pipe
    out = json.loads(r.stdout)
    assert out["tracking_run"] and not out["truncated"]
    assert out["episodes"] == out["complete_episodes"] == 3
    users = eval_users(scn, 3, 5)
    for i, row in enumerate(out["per_episode"]):
        assert row["episode"] == i and row["complete"] and row["slots"] == scn.horizon
        assert row["return"] == pytest.approx(got["returns"][i], rel=1e-12)
        assert row["end_return"] == pytest.approx(got["returns"][i], rel=1e-12)
        j_opt, _ = optimal_episode(scn, users.tracks[i], users.powers[i])
        assert row["optimal_return"] == pytest.approx(j_opt, rel=1e-9)
        assert row["ratio"] == pytest.approx(got["returns"][i] / j_opt, rel=1e-9)
        assert 0.5 < row["ratio"] <= 1 + 1e-6
    assert out["mean_ratio"] == pytest.approx(np.mean([x["ratio"] for x in out["per_episode"]]))

    text = run_cli("replay", path)
    assert text.returncode == 0, text.stderr
    lines = text.stdout.splitlines()
    assert lines[0].startswith(f"tracking run {path}: 3 episodes (3 complete)")
    assert f"K = {scn.num_users}" in lines[0] and f"T = {scn.horizon}" in lines[0]
    row0 = next(line.split() for line in lines if line.split()[:1] == ["0"])
    assert row0[1] == str(scn.horizon) and float(row0[2]) == pytest.approx(got["returns"][0], abs=1e-5)
    assert f"{out['mean_ratio']:.4f}" in lines[-1]


def test_replay_plot_draws_recorded_against_optimal(run_cli, run_bag, tmp_path):
    path, _, _ = run_bag
    png = tmp_path / "fig" / "run.png"
    r = run_cli("replay", path, "--plot", png, "--episode", "1")
    assert r.returncode == 0, r.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"plot: {png}" in r.stdout
    r = run_cli("replay", path, "--plot", tmp_path / "x.png", "--episode", "7")
    _one_line_error(r, "--episode 7", "0..2")


def test_truncated_run_shows_its_complete_episodes(run_cli, run_bag, tmp_path):
    path, scn, got = run_bag
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:int(len(data) * 0.8)])
    r = run_cli("replay", cut, "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["truncated"] and out["tracking_run"]
    rows = out["per_episode"]
    assert 1 <= out["complete_episodes"] < len(rows) <= 3
    assert [x["complete"] for x in rows] == [True] * (len(rows) - 1) + [False]
    for i, row in enumerate(rows[:-1]):
        assert row["return"] == pytest.approx(got["returns"][i], rel=1e-12)
        assert row["ratio"] <= 1 + 1e-6
    assert rows[-1]["ratio"] is None and rows[-1]["slots"] < scn.horizon
    assert r.stderr == ""   # reported once, on stdout, not also as a logged warning
    text = run_cli("replay", cut)
    assert text.returncode == 0 and "truncated" in text.stdout and "partial" in text.stdout


def test_run_without_truth_reports_j_only(run_cli, tmp_path):
    path = tmp_path / "notruth.mcap"
    scn = _scenario(horizon=8, k=3)
    got = simulate_to_bag(path, scn, 2, make_baseline("hover", scn), truth=False, record_pose=False)
    r = run_cli("replay", path, "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["mean_ratio"] is None
    assert [x["optimal_return"] for x in out["per_episode"]] == [None, None]
    assert [x["return"] for x in out["per_episode"]] == pytest.approx(got["returns"].tolist())
    text = run_cli("replay", path)
    assert "no truth recorded" in text.stdout
    _one_line_error(run_cli("replay", path, "--plot", tmp_path / "p.png"), "no recorded truth")


def test_namespaces(run_cli, tmp_path):
    path = tmp_path / "two.mcap"
    with BagWriter(path) as w:
        for ns in ("/a", "/b"):
            w.add_topic(f"{ns}/uav/rss", "std_msgs/msg/Float64MultiArray")
        for s in range(3):
            w.write("/a/uav/rss", cdr.encode_rss(0, s, np.zeros(2)), 10 * s + 1)
            w.write("/b/uav/rss", cdr.encode_rss(4, s, np.zeros(2)), 10 * s + 2)
    _one_line_error(run_cli("replay", path), "several tracking runs")
    r = run_cli("replay", path, "--namespace", "b", "--json")
    assert r.returncode == 0, r.stderr
    (row,) = json.loads(r.stdout)["per_episode"]
    assert row["episode"] == 4 and not row["complete"] and row["slots"] == 2


def test_bag_written_by_rosbags_is_a_foreign_bag(run_cli, tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    bag = tmp_path / "chatter"
    String = store.types["std_msgs/msg/String"]
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        for i in range(4):
            w.write(conn, 1000 + i, store.serialize_cdr(String(data=f"hi {i}"), "std_msgs/msg/String"))
    r = run_cli("replay", bag)
    assert r.returncode == 2
    assert "/chatter" in r.stdout and "std_msgs/msg/String" in r.stdout and "4 messages" in r.stdout
    _one_line_error(r, "not a tracking run", str(bag))
    r = run_cli("replay", bag, "--json")
    out = json.loads(r.stdout)
    assert r.returncode == 2 and out["tracking_run"] is False
    assert out["topics"] == [{"name": "/chatter", "type": "std_msgs/msg/String", "count": 4}]


def test_uav_topics_of_the_wrong_type_are_not_a_tracking_run(run_cli, tmp_path):
    path = tmp_path / "wrongtype.mcap"
    with BagWriter(path) as w:
        w.add_topic("/uav/rss", "std_msgs/msg/Float64")
        w.write("/uav/rss", cdr.encode_float64(1.0), 1)
    r = run_cli("replay", path)
    assert r.returncode == 2 and "/uav/rss" in r.stdout
    _one_line_error(r, "not a tracking run", "std_msgs/msg/Float64")


@pytest.mark.parametrize("name", ["talker.mcap", "nav2_turtlebot.mcap", "only_topics.mcap", "cdr_test_0.mcap"])
def test_real_ros2_bags_get_a_topic_summary(run_cli, name):
    path = SHARED / name
    if not path.exists():
        pytest.skip(f"real ROS 2 bags not present at {SHARED}")
    r = run_cli("replay", path)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert "topic(s)" in r.stdout.splitlines()[0]
    _one_line_error(r, "not a tracking run", name)
    if name == "nav2_turtlebot.mcap":
        assert "/odom" in r.stdout and "nav_msgs/msg/Odometry" in r.stdout and "2639 messages" in r.stdout


def _mcap(path, profile="ros2", schema_encoding="ros2msg"):
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile=profile, library="test")
        sid = w.register_schema(name="std_msgs/msg/String", encoding=schema_encoding, data=b"string data\n")
        cid = w.register_channel(topic="/uav/rss", message_encoding="cdr", schema_id=sid)
        w.add_message(cid, log_time=1, data=cdr.encode_string("x"), publish_time=1)
        w.finish()


def _bad_file(kind, tmp_path, run_bag):
    path = tmp_path / f"{kind}.mcap"
    if kind == "zero-length":
        path.write_bytes(b"")
    elif kind == "not-mcap":
        path.write_text("episode,slot,rss\n0,0,-80\n")
    elif kind == "sqlite":
        path = tmp_path / "old_bag.db3"
        path.write_bytes(b"SQLite format 3\x00" + bytes(100))
    elif kind == "truncated-header":
        path.write_bytes(run_bag[0].read_bytes()[:30])
    elif kind == "truncated-before-messages":
        data = run_bag[0].read_bytes()
        path.write_bytes(data[:200])
    elif kind == "wrong-profile":
        _mcap(path, profile="ros1")
    elif kind == "unknown-schema":
        _mcap(path, schema_encoding="protobuf")
    elif kind == "missing":
        path = tmp_path / "nothing_here.mcap"
    return path


@pytest.mark.parametrize("kind, needle", [
    ("zero-length", "zero-length"),
    ("not-mcap", "not an MCAP file"),
    ("sqlite", "SQLite"),
    ("truncated-header", "truncated"),
    ("truncated-before-messages", "truncated before any readable message"),
    ("wrong-profile", "profile 'ros1'"),
    ("unknown-schema", "unknown schema encoding 'protobuf'"),
    ("missing", "no such file"),
])
def test_bad_input_is_one_line_and_exit_2(run_cli, tmp_path, run_bag, kind, needle):
    path = _bad_file(kind, tmp_path, run_bag)
    r = run_cli("replay", path)
    line = _one_line_error(r, needle, path.name)
    assert line.startswith("uav-rl replay: error: ")
    assert r.stdout == ""


def test_truth_scenario_reads_file_and_dataclass_forms():
    scn = load_scenario("two-stage")
    file_form = yaml.safe_load((config_dir() / "scenario_two-stage.yaml").read_text())
    for data in (file_form, scn.to_dict()):
        got = truth_scenario({"scenario": data, "start": [3.0, 4.0]})
        assert got.start == (3.0, 4.0)
        assert (got.horizon, got.max_step, got.area, got.num_users) == (scn.horizon, scn.max_step, scn.area,
                                                                        scn.num_users)
        assert got.channel == scn.channel and got.mobility == scn.mobility
    assert truth_scenario({"scenario": "not a dict"}) is None
    assert truth_scenario({}) is None


def test_a_folder_of_separate_recordings_is_read_as_one_bag_with_a_note(run_cli, run_bag, tmp_path):
    import shutil

    path, scn, _ = run_bag
    folder = tmp_path / "two_runs"
    folder.mkdir()
    shutil.copy(path, folder / "a.mcap")
    shutil.copy(path, folder / "b.mcap")
    out = json.loads(run_cli("replay", str(folder), "--no-optimal", "--json").stdout)
    assert any("2 .mcap files" in n and "give one file" in n for n in out["notes"])
    # one recording in a folder (its own metadata lists it): no such note
    single = tmp_path / "one_run"
    single.mkdir()
    shutil.copy(path, single / "run.mcap")
    out = json.loads(run_cli("replay", str(single), "--no-optimal", "--json").stdout)
    assert not any(".mcap files" in n for n in out["notes"])
    # rosbag2's own split naming, without metadata.yaml (ros2 bag record killed): no note
    split = tmp_path / "killed"
    split.mkdir()
    for i in range(2):
        shutil.copy(path, split / f"killed_{i}.mcap")
    out = json.loads(run_cli("replay", str(split), "--no-optimal", "--json").stdout)
    assert not any(".mcap files" in n for n in out["notes"])
    # ... also when replayed from inside it as '.'
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "uav_rl_ros.cli", "replay", ".", "--no-optimal", "--json"],
                       capture_output=True, text=True, cwd=split, timeout=240)
    assert r.returncode == 0, r.stderr
    assert not any(".mcap files" in n for n in json.loads(r.stdout)["notes"])
