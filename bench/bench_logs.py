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

"""Training from logs at scale: a 10,000-episode tracking run into the trainer's replay buffer.

Writes a log of ``--episodes`` episodes (default 10,000 x T = 75 slots = 750k slots, K = 15)
with ``simulate_to_bag``: the batched simulator flying the extremum-seeking baseline
through the heterogeneous scenario, recorded the way recorder_node records sim_node
(per slot /uav/reward, /uav/pose, /uav/rss, /uav/cmd_move; episode events; the
per-episode truth as metadata). Then prints, as medians of ``--repeats`` runs:

- write: messages per second while writing the log (one run; simulation included);
- fill: seconds for ``fill_buffer_from_logs`` to load the whole log into a fresh
  Trainer's replay buffer (target <= 60 s), split into reading (``read_tracking_run``)
  and rebuilding the transitions;
- read: /uav/rss messages per second read and decoded in bulk
  (``Bag.read_topics`` + ``decode_float64_multiarray_rows``) and one by one in file
  order, all topics (``Bag.messages``, what replay_node does).

    python bench/bench_logs.py [--episodes 10000] [--repeats 3] [--keep DIR] [--no-truth]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from uav_rl_ros.cli import OneLineParser  # noqa: E402
from uav_rl_ros.bag import open_bag, read_tracking_run  # noqa: E402
from uav_rl_ros.bag.cdr import decode_float64_multiarray_rows  # noqa: E402
from uav_rl_ros.baselines import make_baseline  # noqa: E402
from uav_rl_ros.learner.config import TrainConfig  # noqa: E402
from uav_rl_ros.learner.logs import fill_buffer_from_logs, simulate_to_bag  # noqa: E402
from uav_rl_ros.learner.train import Trainer  # noqa: E402
from uav_rl_ros.scenarios import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def write_log(path: Path, episodes: int, truth: bool) -> tuple[float, int]:
    scn = load_scenario("heterogeneous")
    start = time.perf_counter()
    simulate_to_bag(path, scn, episodes, make_baseline("es", scn), seed=0, truth=truth)
    wall = time.perf_counter() - start
    with open_bag(path) as bag:
        return wall, bag.message_count


def fill_once(logs: Path, out: Path, slots: int) -> tuple[float, int]:
    cfg = TrainConfig.from_yaml(ROOT / "config" / "train_default.yaml")
    trainer = Trainer(cfg, out, log=lambda m: None, show_progress=False)
    if trainer.buffer.capacity < slots:
        raise SystemExit(f"buffer_size {trainer.buffer.capacity} < {slots} slots")
    start = time.perf_counter()
    n = fill_buffer_from_logs(trainer, logs)
    return time.perf_counter() - start, n


def read_once(path: Path) -> float:
    start = time.perf_counter()
    read_tracking_run(path)
    return time.perf_counter() - start


def rss_bulk(path: Path) -> tuple[float, int]:
    start = time.perf_counter()
    with open_bag(path) as bag:
        td = bag.read_topics(["/uav/rss"])["/uav/rss"]
        rows = decode_float64_multiarray_rows(td.payloads)
    return time.perf_counter() - start, len(rows)


def messages_each(path: Path) -> tuple[float, int]:
    start = time.perf_counter()
    n = 0
    with open_bag(path) as bag:
        for _ in bag.messages():
            n += 1
    return time.perf_counter() - start, n


def main() -> int:
    ap = OneLineParser(description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=10_000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--keep", type=Path, help="write the log into this directory and keep it")
    ap.add_argument("--no-truth", action="store_true",
                    help="leave out the per-episode truth metadata")
    a = ap.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        logs = a.keep or Path(tmp) / "logs"
        logs.mkdir(parents=True, exist_ok=True)
        path = logs / f"es_{a.episodes}.mcap"
        if path.exists():
            path.unlink()
        wall, count = write_log(path, a.episodes, not a.no_truth)
        slots = a.episodes * 75
        size = path.stat().st_size / 2**20
        print(f"log: {a.episodes} episodes, {slots} slots, {count} messages, {size:.0f} MiB "
              f"({'with' if not a.no_truth else 'without'} truth); written in {wall:.1f} s = "
              f"{count / wall:,.0f} messages/s (simulation included)")

        fills, reads = [], []
        for r in range(a.repeats):
            t_fill, n = fill_once(logs, Path(tmp) / f"run{r}", slots)
            assert n == slots, (n, slots)
            fills.append(t_fill)
            reads.append(read_once(path))
        t_fill, t_read = statistics.median(fills), statistics.median(reads)
        print(f"fill_buffer_from_logs: {t_fill:.1f} s for {slots} transitions "
              f"({slots / t_fill:,.0f}/s; target <= 60 s); of which read_tracking_run "
              f"~{t_read:.1f} s, rebuilding ~{t_fill - t_read:.1f} s  "
              f"[median of {a.repeats}: {', '.join(f'{x:.1f}' for x in fills)}]")

        bulk = [rss_bulk(path) for _ in range(a.repeats)]
        each = [messages_each(path) for _ in range(a.repeats)]
        tb = statistics.median(t for t, _ in bulk)
        te = statistics.median(t for t, _ in each)
        print(f"read /uav/rss in bulk + decode: {bulk[0][1] / tb:,.0f} messages/s "
              f"({bulk[0][1]} in {tb:.2f} s)")
        print(f"read all topics one by one (replay_node's path): "
              f"{each[0][1] / te:,.0f} messages/s ({each[0][1]} in {te:.2f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
