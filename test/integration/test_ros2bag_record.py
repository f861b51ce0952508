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

"""The real ``ros2 bag record -s mcap -a`` (rosbag2 with its MCAP plugin, where a
Jazzy is sourced; skipped elsewhere) records sim_node and policy_node flying; the
tracking reader (what ``uav-rl replay`` reads) finds every episode with the J sim_node
logged and the hidden truth from the recorded /sim/truth messages."""
from __future__ import annotations

import re
import shutil
import signal
import subprocess

import pytest

from helpers.nodes import NodeProc, no_cyclone_rmw, node_env

from uav_rl_ros.bag.tracking import read_tracking_run


def _mcap_plugin() -> bool:
    try:
        from ament_index_python.packages import get_package_prefix
        get_package_prefix("rosbag2_storage_mcap")
        return shutil.which("ros2") is not None
    except Exception:  # noqa: BLE001 -- no ament index, no package: no rosbag2 here
        return False


pytestmark = [pytest.mark.skipif(not _mcap_plugin(), reason="needs ros2 and rosbag2_storage_mcap "
                                 "(source a ROS 2 Jazzy with rosbag2)"),
              pytest.mark.skipif(no_cyclone_rmw() is not None, reason=str(no_cyclone_rmw()))]


@pytest.mark.parametrize("backend", ["dds", "rclpy"])
def test_uav_rl_replay_reads_a_ros2_bag_record_bag(tmp_path, backend):
    if backend == "rclpy":
        pytest.importorskip("rclpy", reason="rclpy is not importable")
    env = node_env()
    env["UAV_RL_TRANSPORT"] = backend
    env["RMW_IMPLEMENTATION"] = "rmw_cyclonedds_cpp"
    bag = tmp_path / "bag"
    record = subprocess.Popen(["ros2", "bag", "record", "-s", "mcap", "-a", "-o", str(bag)],
                              stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True, env=env)
    procs = []
    try:
        for line in record.stderr:          # rosbag2 logs to stderr
            if "Recording..." in line:
                break
        else:
            pytest.fail(f"ros2 bag record ended: rc {record.wait()}")
        sim = NodeProc("sim_node", ["--ros-args", "-p", "episodes:=2", "-p", "slot_rate:=0.0",
                                    "-p", "exit_when_done:=true"], env)
        procs.append(sim)
        policy = NodeProc("policy_node", ["--ros-args", "-p", "policy:=hover"], env)
        procs.append(policy)
        assert sim.wait(180) == 0, sim.stderr
        assert policy.stop() == 0, policy.stderr
    finally:
        for p in procs:
            p.kill()
        if record.poll() is None:
            record.send_signal(signal.SIGINT)
        record.communicate(timeout=60)
    assert record.returncode == 0
    logged = [float(j) for j in re.findall(r"episode \d+: J = ([0-9.]+)", sim.stderr)]
    episodes = read_tracking_run(bag)
    assert len(logged) == 2 and len(episodes) == 2
    # Not asserted: episode 0 complete. rosbag2 subscribes to the topics one by one as it
    # discovers them, and sim_node starts slot 0 once /uav/rss has a subscriber (rosbag2's
    # may be the first), so slot 0's /uav/reward can go out before rosbag2 listens to it.
    assert episodes[1].complete
    for episode, j in zip(episodes, logged):
        assert episode.ret == pytest.approx(j, abs=1e-6)
        assert episode.truth is not None, "no truth recorded"
        users = episode.truth["users"]     # per slot 0..T (the users move): (T+1, K, 2)
        assert users.shape == (episode.horizon + 1, episode.num_users, 2)
