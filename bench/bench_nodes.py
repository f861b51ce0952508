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

"""Closed-loop speed of the node suite over DDS: sim_node -> policy_node -> sim_node.

sim_node and policy_node (dpg) run as separate processes in lockstep with slot_rate 0
on Cyclone DDS over loopback. This process joins the domain as a plain cyclonedds
participant and reads /uav/rss and /uav/cmd_move; the writers' source timestamps (one
clock, one machine) give

- the slot period: time between consecutive /uav/rss publications (one full loop:
  sim publishes, policy decodes, infers and answers, sim flies the move and publishes);
  slots/s is its inverse over the run, p50/p99 its percentiles;
- the policy's answer time: /uav/rss publication to the /uav/cmd_move answering it.

It also times PolicyCore.on_rss in this process (inference per message: window, state,
actor, checks) over the same kind of samples. The first episode is warm-up and not
counted; every later slot is, episode boundaries included (those slots also carry the
end/start events, the truth and the markers). Each figure is the median over --repeats
runs. Targets (issue 4): >= 500 slots/s, p99 slot <= 5 ms, inference p99 <= 1 ms at
K = 15; >= 100 slots/s at K = 500.

    .venv/bin/python bench/bench_nodes.py [--users 15 500] [--episodes 12] [--repeats 3]
"""
from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "test"))

from helpers.nodes import NodeProc, Wire, make_checkpoint, node_env, take  # noqa: E402
from uav_rl_ros.cli import OneLineParser  # noqa: E402
from uav_rl_ros.nodes.common import rss_data  # noqa: E402
from uav_rl_ros.nodes.policy_core import PolicyCore, PolicyFactory  # noqa: E402
from uav_rl_ros.nodes.sim_core import SimCore  # noqa: E402
from uav_rl_ros.scenarios import load_scenario  # noqa: E402
from uav_rl_ros.transport.testing import LOOPBACK_CYCLONEDDS_URI  # noqa: E402


def scenario_file(k: int, folder: Path) -> Path:
    path = folder / f"users_{k}.yaml"
    path.write_text(f"name: users_{k}\nusers: {{count: {k}, region: [[60, 90], [30, 60]]}}\n")
    return path


def pct(values, q):
    return float(np.percentile(np.asarray(values), q))


def closed_loop(k: int, episodes: int, ckpt: Path, folder: Path) -> dict:
    env = node_env()
    os.environ["CYCLONEDDS_URI"] = LOOPBACK_CYCLONEDDS_URI
    wire = Wire(int(env["ROS_DOMAIN_ID"]))
    rss = wire.reader("rt/uav/rss", "F64Array", depth=100000)
    cmd = wire.reader("rt/uav/cmd_move", "Twist", depth=100000)
    policy = NodeProc("policy_node", ["--ros-args", "-p", f"checkpoint:={ckpt}"], env)
    sim = None
    try:
        policy.wait_line("answering")
        sim = NodeProc("sim_node", ["--ros-args", "-p", f"scenario:={scenario_file(k, folder)}",
                                    "-p", f"episodes:={episodes}", "-p", "slot_rate:=0.0",
                                    "-p", "exit_when_done:=true"], env)
        got_rss, got_cmd = [], []
        deadline = time.monotonic() + 600
        while sim.proc.poll() is None and time.monotonic() < deadline:
            got_rss += take(rss, 5000)
            got_cmd += take(cmd, 5000)
            time.sleep(0.05)
        time.sleep(0.3)
        got_rss += take(rss, 100000)
        got_cmd += take(cmd, 100000)
        if sim.wait() != 0:
            raise SystemExit(f"sim_node failed:\n{sim.stderr}")
    finally:
        policy.kill()
        if sim is not None:
            sim.kill()
        wire.close()
    horizon = load_scenario("heterogeneous").horizon
    # rss stamps in slot order; each cmd answers the rss before it (lockstep).
    rows = [(int(s.data[0]), int(s.data[1]), s.sample_info.source_timestamp) for s in got_rss]
    cmds = [s.sample_info.source_timestamp for s in got_cmd]
    counted = [t for ep, slot, t in rows if ep >= 1]
    period_ms = np.diff(np.array(counted, dtype=np.int64)) / 1e6
    answer_ms = []
    j = 0
    for ep, slot, t in rows:
        while j < len(cmds) and cmds[j] < t:
            j += 1
        if ep >= 1 and slot < horizon and j < len(cmds):
            answer_ms.append((cmds[j] - t) / 1e6)
    return {"slots_per_s": 1e3 / float(np.mean(period_ms)), "p50_ms": pct(period_ms, 50),
            "p99_ms": pct(period_ms, 99), "answer_p50_ms": pct(answer_ms, 50),
            "answer_p99_ms": pct(answer_ms, 99), "slots": len(period_ms) + 1}


def inference(k: int, ckpt: Path, slots: int = 1500) -> dict:
    """PolicyCore.on_rss per message, in this process, on a hovering UAV's real samples."""
    scn = load_scenario("heterogeneous")
    scn = scn.__class__(**{**scn.__dict__, "num_users": k})
    sim = SimCore(scn, 0, 0)
    samples = []
    events = sim.begin_episode()
    while len(samples) < slots:
        for e in events:
            if e.kind == "slot":
                samples.append(rss_data(e.payload.episode, e.payload.slot, e.payload.rss_dbw))
        events = sim.step(0.5, 1.0)
    core = PolicyCore(PolicyFactory("dpg", str(ckpt)))
    times = []
    for data in samples:
        t0 = time.perf_counter_ns()
        core.on_rss(data)
        times.append((time.perf_counter_ns() - t0) / 1e6)
    times = times[scn.horizon:]
    return {"inference_p50_ms": pct(times, 50), "inference_p99_ms": pct(times, 99)}


def main():
    ap = OneLineParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--users", type=int, nargs="+", default=[15, 500])
    ap.add_argument("--episodes", type=int, default=12, help="per run, the first is warm-up")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--checkpoint", default=None,
                    help="dpg policy file (default: the shipped one, else a fresh network)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        from uav_rl_ros.learner.agent import shipped_policy_path

        ckpt = Path(args.checkpoint) if args.checkpoint else shipped_policy_path()
        if not ckpt.is_file():
            ckpt = make_checkpoint(folder / "bench.safetensors")
        print(f"policy {ckpt}; lockstep, slot_rate 0, {args.episodes} episodes x 75 slots per "
              f"run, median of {args.repeats} runs")
        for k in args.users:
            runs = [{**closed_loop(k, args.episodes, ckpt, folder), **inference(k, ckpt)}
                    for _ in range(args.repeats)]
            med = {key: statistics.median(r[key] for r in runs) for key in runs[0]}
            print(f"K = {k:4d}: {med['slots_per_s']:7.0f} slots/s  slot p50 {med['p50_ms']:.3f} "
                  f"ms  p99 {med['p99_ms']:.3f} ms | policy answer p50 "
                  f"{med['answer_p50_ms']:.3f} ms p99 {med['answer_p99_ms']:.3f} ms | "
                  f"inference p50 {med['inference_p50_ms']:.3f} ms p99 "
                  f"{med['inference_p99_ms']:.3f} ms  ({med['slots']:.0f} slots/run)")


if __name__ == "__main__":
    main()
