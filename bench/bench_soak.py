"""Soak run of the node suite in realtime mode: memory, slot timing and answers over minutes.

sim_node (clock realtime, endless episodes) and policy_node (the shipped dpg policy, or a
fresh one when none is installed) run as separate processes on Cyclone DDS over loopback,
on their own ROS domain. This process reads /uav/rss and /uav/cmd_move as a plain
cyclonedds participant (the writers' source timestamps: one clock, one machine) and
samples each node's resident memory every ``--sample-s`` seconds (psutil when installed,
else VmRSS of /proc/<pid>/status).

Reported per load:

- memory: RSS of each node at the end of warm-up and at the end, the maximum, and the
  growth rate over the run (least-squares slope, MB per minute);
- slots: sim_node's ticks (each publishes one slot; the tick that ends an episode also
  publishes the next one's slot 0, not counted) against expected (rate x time between
  the first and last tick, + 1); missed = the difference (the timer skips missed periods,
  it never bursts); tick interval p50/p99/max and ticks later than 1.5 periods;
- answers: slots answered before the next tick (the move is flown at that tick), the
  answer latency p50/p99 (rss publication to cmd_move publication).

The loads of issue 7 are the defaults: 50 Hz with K = 15 users and 10 Hz with K = 500
(a generated scenario, users in [60, 90] x [30, 60]). Each runs ``--minutes`` minutes.

    .venv/bin/python bench/bench_soak.py                    # 2 x 10 minutes
    .venv/bin/python bench/bench_soak.py --minutes 0.5      # a quick check
    .venv/bin/python bench/bench_soak.py --loads 50:15 --minutes 30 --json soak.json
    .venv/bin/python bench/bench_soak.py --transport rclpy  # nodes on rclpy (Jazzy sourced)
"""
from __future__ import annotations

import json
import os
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "test"))

from helpers.nodes import NodeProc, Wire, make_checkpoint, node_env  # noqa: E402
from uav_rl_ros.cli import OneLineParser  # noqa: E402
from uav_rl_ros.transport.testing import LOOPBACK_CYCLONEDDS_URI  # noqa: E402

HORIZON = 75


def rss_mb(pid: int) -> float | None:
    """Resident memory of ``pid`` in MB (None once the process is gone)."""
    try:
        import psutil
    except ImportError:
        psutil = None
    if psutil is not None:
        try:
            return psutil.Process(pid).memory_info().rss / 2**20
        except psutil.Error:
            return None
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def scenario_file(k: int, folder: Path) -> Path:
    path = folder / f"soak_{k}.yaml"
    path.write_text(f"name: soak_{k}\nhorizon: {HORIZON}\n"
                    f"users: {{count: {k}, region: [[60, 90], [30, 60]]}}\n")
    return path


def policy_args(folder: Path) -> list:
    from uav_rl_ros.learner.agent import shipped_policy_path

    if shipped_policy_path().is_file():
        return []
    return ["-p", f"checkpoint:={make_checkpoint(folder / 'policy.safetensors')}"]


def pct(values, q) -> float:
    return float(np.percentile(np.asarray(values, float), q)) if len(values) else float("nan")


def slope_mb_per_min(samples) -> float:
    """Least-squares slope of (t_s, mb) samples, MB per minute."""
    pts = [(t, m) for t, m in samples if m is not None]
    if len(pts) < 3:
        return float("nan")
    t, m = np.array(pts).T
    return float(np.polyfit(t / 60.0, m, 1)[0])


def soak(rate: float, k: int, seconds: float, sample_s: float, folder: Path,
         transport: str = "dds") -> dict:
    env = node_env()
    env["UAV_RL_TRANSPORT"] = transport
    if transport == "rclpy":
        env["RMW_IMPLEMENTATION"] = "rmw_cyclonedds_cpp"   # the wire this process reads
    os.environ["CYCLONEDDS_URI"] = LOOPBACK_CYCLONEDDS_URI
    wire = Wire(int(env["ROS_DOMAIN_ID"]))
    rss_reader = wire.reader("rt/uav/rss", "F64Array", depth=100000)
    cmd_reader = wire.reader("rt/uav/cmd_move", "Twist", depth=100000)
    policy = NodeProc("policy_node", ["--ros-args", *policy_args(folder)], env)
    sim = None
    rss_rows, cmd_ts = [], []      # (episode, slot, source ns), source ns
    memory = {"sim_node": [], "policy_node": []}
    try:
        policy.wait_line("answering", timeout=120)
        sim = NodeProc("sim_node", ["--ros-args", "-p", f"scenario:={scenario_file(k, folder)}",
                                    "-p", "clock:=realtime", "-p", f"slot_rate:={rate}"], env)
        t0 = time.monotonic()
        warmup = min(10.0, 0.2 * seconds)
        next_sample = t0 + warmup
        while time.monotonic() - t0 < seconds:
            for s in rss_reader.take(N=5000):
                if type(s).__name__ != "InvalidSample":
                    rss_rows.append((int(s.data[0]), int(s.data[1]),
                                     s.sample_info.source_timestamp))
            for s in cmd_reader.take(N=5000):
                if type(s).__name__ != "InvalidSample":
                    cmd_ts.append(s.sample_info.source_timestamp)
            now = time.monotonic()
            if now >= next_sample:
                for name, proc in (("sim_node", sim), ("policy_node", policy)):
                    memory[name].append((now - t0, rss_mb(proc.proc.pid)))
                next_sample = now + sample_s
            if sim.proc.poll() is not None or policy.proc.poll() is not None:
                raise SystemExit(f"a node died:\n{sim.stderr}\n{policy.stderr}")
            time.sleep(0.05)
        for name, proc in (("sim_node", sim), ("policy_node", policy)):
            memory[name].append((time.monotonic() - t0, rss_mb(proc.proc.pid)))
    finally:
        for p in (sim, policy):
            if p is not None:
                try:
                    p.stop(signal.SIGINT, 20)
                except AssertionError:
                    p.kill()
        wire.close()
    return {"transport": transport, **summarise(rate, k, rss_rows, cmd_ts, memory, seconds)}


def summarise(rate, k, rss_rows, cmd_ts, memory, seconds) -> dict:
    period_ns = 1e9 / rate
    ts = np.array([r[2] for r in rss_rows], float)
    # One tick, one slot -- except at an episode's end, where the tick that publishes slot
    # T also starts the next episode (its slot 0): those slot-0 messages are not ticks.
    tick = np.array([i == 0 or s > 0 for i, (_, s, _) in enumerate(rss_rows)], bool)
    tick_ts = ts[tick]
    gaps = np.diff(tick_ts)
    span_s = (tick_ts[-1] - tick_ts[0]) / 1e9 if len(tick_ts) > 1 else 0.0
    expected = int(round(span_s * rate)) + 1
    cmd = np.sort(np.array(cmd_ts, float))
    # A slot is answered in time when a move is published after its rss and before the next.
    nxt = np.append(ts[1:], np.inf)
    first = np.searchsorted(cmd, ts, side="right")
    answered = (first < len(cmd)) & (cmd[np.minimum(first, len(cmd) - 1)] < nxt)
    to_answer = np.array([s < HORIZON for _, s, _ in rss_rows])   # slot T is never answered
    latency_ms = (cmd[first[answered & to_answer]] - ts[answered & to_answer]) / 1e6
    out = {
        "rate_hz": rate, "users": k, "seconds": seconds, "span_s": round(span_s, 2),
        "rss_published": int(len(ts)), "ticks": int(tick.sum()), "ticks_expected": expected,
        "missed_ticks": max(0, expected - int(tick.sum())),
        "episodes_completed": int(sum(1 for _, s, _ in rss_rows if s == HORIZON)),
        "tick_ms_p50": round(pct(gaps / 1e6, 50), 2), "tick_ms_p99": round(pct(gaps / 1e6, 99), 2),
        "tick_ms_max": round(float(gaps.max() / 1e6), 2) if len(gaps) else None,
        "late_ticks": int((gaps > 1.5 * period_ns).sum()),
        "answered_in_time": int((answered & to_answer).sum()),
        "to_answer": int(to_answer.sum()),
        "answer_ms_p50": round(pct(latency_ms, 50), 2),
        "answer_ms_p99": round(pct(latency_ms, 99), 2),
        "memory_mb": {},
    }
    for name, samples in memory.items():
        values = [m for _, m in samples if m is not None]
        out["memory_mb"][name] = {
            "start": round(values[0], 1) if values else None,
            "end": round(values[-1], 1) if values else None,
            "max": round(max(values), 1) if values else None,
            "growth_per_min": round(slope_mb_per_min(samples), 3),
            # A leak keeps its slope; allocator warm-up flattens out: the second half says which.
            "growth_per_min_2nd_half": round(slope_mb_per_min(samples[len(samples) // 2:]), 3),
            "samples": len(values),
            "series": [[round(t, 1), None if m is None else round(m, 2)] for t, m in samples],
        }
    return out


def print_result(r: dict):
    print(f"\n== realtime {r['rate_hz']:g} Hz, K = {r['users']} users, {r['span_s']:.1f} s, "
          f"{r.get('transport', 'dds')} transport ==")
    print(f"slots   {r['ticks']} ticks of {r['ticks_expected']} expected, missed "
          f"{r['missed_ticks']} ({r['rss_published']} /uav/rss with the episodes' slot 0); "
          f"{r['episodes_completed']} episodes of T = {HORIZON}")
    print(f"ticks   p50 {r['tick_ms_p50']} ms, p99 {r['tick_ms_p99']} ms, max {r['tick_ms_max']} "
          f"ms; {r['late_ticks']} later than 1.5 periods")
    share = r["answered_in_time"] / max(1, r["to_answer"])
    print(f"answers {r['answered_in_time']} of {r['to_answer']} slots before the next tick "
          f"({100 * share:.2f} %); latency p50 {r['answer_ms_p50']} ms, "
          f"p99 {r['answer_ms_p99']} ms")
    for name, m in r["memory_mb"].items():
        print(f"memory  {name:12s} start {m['start']} MB, end {m['end']} MB, max {m['max']} MB, "
              f"trend {m['growth_per_min']:+.3f} MB/min, "
              f"second half {m['growth_per_min_2nd_half']:+.3f} MB/min ({m['samples']} samples)")


def main(argv=None) -> int:
    ap = OneLineParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="length of each load (default 10)")
    ap.add_argument("--loads", nargs="+", default=["50:15", "10:500"],
                    help="RATE_HZ:USERS pairs (default 50:15 10:500)")
    ap.add_argument("--sample-s", type=float, default=10.0,
                    help="memory sampling period in seconds (default 10)")
    ap.add_argument("--json", help="also write the results to this file")
    ap.add_argument("--transport", choices=("dds", "rclpy"), default="dds",
                    help="the nodes' backend (rclpy needs a sourced Jazzy; default dds)")
    args = ap.parse_args(argv)
    if args.minutes <= 0:
        ap.error(f"--minutes {args.minutes}: must be > 0")
    loads = []
    for item in args.loads:
        try:
            rate, k = item.split(":")
            loads.append((float(rate), int(k)))
        except ValueError:
            ap.error(f"--loads {item!r}: expected RATE_HZ:USERS, e.g. 50:15")
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for rate, k in loads:
            r = soak(rate, k, args.minutes * 60.0, min(args.sample_s, args.minutes * 6.0),
                     Path(tmp), args.transport)
            print_result(r)
            results.append(r)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
