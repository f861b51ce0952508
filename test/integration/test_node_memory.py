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

"""Memory a long run must not pile up, in real node processes on loopback DDS.

The two causes of sim_node's growth in the 10-minute soak (docs/soak_10min.json):

- SimCore draws its users a block of 100 episodes at a time. glibc's dynamic mmap
  threshold put the blocks drawn after the second on the main heap, which then grew by
  a few blocks' size for good (the +1.6 MB step of the soak). Seen from outside: the
  size of the process's ``[heap]`` mapping across five blocks.
- /rosout is transient local with depth 1000. Without rcl's 10 s lifespan the DDS
  backend kept the last 1000 lines for late joiners, a line per episode at 50 Hz for
  half an hour. Seen from a late-joining reader.
"""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import time

from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication
from cyclonedds.qos import Policy

from helpers.nodes import REPO, NodeProc, Wire, node_env, take, wait_for
from uav_rl_ros.nodes.sim_core import BLOCK
from uav_rl_ros.transport import dds_backend
from uav_rl_ros.transport.testing import LOOPBACK_CYCLONEDDS_URI
from uav_rl_ros.wire import msgs

HORIZON, USERS = 5, 400
# SimCore's users of one block: tracks (BLOCK, T + 1, K, 2) float64, 3.8 MB here.
BLOCK_BYTES = BLOCK * (HORIZON + 1) * USERS * 2 * 8


def heap_bytes(pid: int) -> int:
    """Size of the ``[heap]`` (brk) mapping of process ``pid``: glibc's main arena."""
    with open(f"/proc/{pid}/maps") as f:
        for line in f:
            if line.rstrip().endswith("[heap]"):
                lo, hi = (int(x, 16) for x in line.split()[0].split("-"))
                return hi - lo
    return 0


def test_sim_node_heap_stays_flat_across_blocks_of_users(tmp_path, monkeypatch):
    """Blocks 1..4 of an endless realtime run leave sim_node's heap where block 1 had it
    (it grew by about two blocks' arrays before the mmap threshold was pinned)."""
    scenario = tmp_path / "blocks.yaml"
    scenario.write_text(f"name: blocks\nhorizon: {HORIZON}\n"
                        f"users: {{count: {USERS}, region: [[60, 90], [30, 60]]}}\n")
    env = node_env()
    monkeypatch.setenv("CYCLONEDDS_URI", LOOPBACK_CYCLONEDDS_URI)
    wire = Wire(int(env["ROS_DOMAIN_ID"]))
    episodes = wire.reader("rt/uav/episode", "String", latched=True)
    # As fast as it runs; warnings only, so /rosout holds nothing that grows the heap.
    sim = NodeProc("sim_node", ["--ros-args", "-p", f"scenario:={scenario}", "-p",
                                "clock:=realtime", "-p", "slot_rate:=2000.0",
                                "--log-level", "warn"], env)
    latest = [-1]

    def reached(n):
        def check():
            for s in take(episodes):
                latest[0] = max(latest[0], json.loads(s.data)["episode"])
            assert sim.proc.poll() is None, f"sim_node exited:\n{sim.stderr}"
            return latest[0] >= n
        return check

    try:
        wait_for(reached(BLOCK + BLOCK // 2), 60, lambda: f"episode 150 (at {latest[0]})")
        before = heap_bytes(sim.proc.pid)
        wait_for(reached(4 * BLOCK + BLOCK // 2), 60, lambda: f"episode 450 (at {latest[0]})")
        after = heap_bytes(sim.proc.pid)
    finally:
        sim.kill()
        wire.close()
    grown = after - before
    assert grown < BLOCK_BYTES / 2, (
        f"sim_node's heap grew {grown / 2**20:.2f} MB over blocks 1..4 "
        f"({before / 2**20:.2f} -> {after / 2**20:.2f} MB; one block of users is "
        f"{BLOCK_BYTES / 2**20:.2f} MB)")


LIFESPAN_S = 2.0
TALKER = textwrap.dedent(f'''
    import sys, time
    from uav_rl_ros import transport as tp
    from uav_rl_ros.transport import dds_backend

    # rcl's 10 s, shortened so that the test waits 2 s for the early lines to expire.
    dds_backend.ROSOUT_LIFESPAN_NS = int({LIFESPAN_S} * 1e9)

    def build(args):
        node = tp.create_node('talker', args)
        node.logger.info('early line')
        time.sleep({LIFESPAN_S} + 0.5)
        lines = [0]

        def late():
            lines[0] += 1
            node.logger.info(f'late line {{lines[0]}}')
            if lines[0] == 1:
                print('LATE', flush=True)

        node.create_timer(0.2, late)
        return node

    sys.exit(tp.run_node(build, sys.argv))
''')


def test_rosout_history_expires_after_its_lifespan(tmp_path, monkeypatch):
    """A late joiner of /rosout gets the lines of the last lifespan, not the node's whole
    history; the lifespan is on the wire (rcl's 10 s by default)."""
    assert dds_backend.ROSOUT_LIFESPAN_NS == 10 * 10**9      # rcl_qos_profile_rosout_default
    env = node_env()
    monkeypatch.setenv("CYCLONEDDS_URI", LOOPBACK_CYCLONEDDS_URI)
    script = tmp_path / "talker.py"
    script.write_text(TALKER)
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, env=env, cwd=REPO)
    wire = Wire(int(env["ROS_DOMAIN_ID"]))
    try:
        assert proc.stdout.readline().strip() == "LATE"
        pubs = BuiltinDataReader(wire.dp, BuiltinTopicDcpsPublication)
        rosout = wait_for(lambda: [p for p in pubs.take(N=100) if p.topic_name == "rt/rosout"],
                          15, "the talker's /rosout writer")[0]
        wire.t = {**wire.t, "Log": msgs.Log}
        reader = wire.reader("rt/rosout", "Log", latched=True)
        got = []
        wait_for(lambda: got.extend(s.msg for s in take(reader)) or
                 any(m.startswith("late line") for m in got), 15, lambda: f"late lines: {got}")
        time.sleep(0.3)
        got += [s.msg for s in take(reader)]
    finally:
        proc.kill()
        proc.wait()
        wire.close()
    early = [m for m in got if not m.startswith("late line")]
    assert not early, f"a late joiner got lines older than the lifespan: {early}"
    assert rosout.qos[Policy.Lifespan] == Policy.Lifespan(int(LIFESPAN_S * 1e9))
