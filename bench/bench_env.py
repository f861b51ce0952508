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

"""Steps per second of the gymnasium vector env: batched simulator vs SyncVectorEnv.

For N = 1, 16, 256 parallel episodes (``--num-envs``) it times ``--steps`` vector steps
with random actions of

- ``vector_entry_point``: ``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``,
  the N episodes in one numpy step of the batched simulator (UavTrackingVectorEnv);
- ``sync``: ``gymnasium.make_vec(..., vectorization_mode="sync")``, N single envs stepped
  in a Python loop (SyncVectorEnv over UavTrackingEnv);

both with the same autoreset mode (NEXT_STEP), state and scenario, and prints the median
over ``--repeats`` runs of env steps per second (N x vector steps / s) and the speed-up.

Usage: python bench/bench_env.py [--num-envs 1 16 256] [--steps 200] [--repeats 5]
       [--scenario heterogeneous] [--state pooled] [--json]
"""

import json
from pathlib import Path
import statistics
import sys
import time

import numpy as np

# Run as a script from anywhere: make the repository's package importable.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import gymnasium as gym  # noqa: E402

from uav_rl_ros.cli import OneLineParser  # noqa: E402
from uav_rl_ros.env import ENV_ID  # noqa: E402  (registers the id)


def steps_per_second(mode: str, n: int, steps: int, scenario: str, state: str, seed: int) -> float:
    env = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode=mode, scenario=scenario, state=state)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, (steps, n, 2)).astype(np.float32)
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for a in actions:
        env.step(a)
    wall = time.perf_counter() - t0
    env.close()
    return n * steps / wall


def main(argv=None) -> int:
    p = OneLineParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--num-envs", type=int, nargs="+", default=[1, 16, 256])
    p.add_argument("--steps", type=int, default=200, help="vector steps per run (default 200)")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--scenario", default="heterogeneous")
    p.add_argument("--state", default="pooled")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    from uav_rl_ros.features import STATES
    from uav_rl_ros.scenarios import ScenarioError, load_scenario
    try:
        load_scenario(args.scenario)
        why = None
    except ScenarioError as exc:
        why = f"--scenario {args.scenario!r}: {exc}"
    small = [n for n in args.num_envs if n < 1]
    why = why or (f"--num-envs {small[0]}: need at least 1" if small else
                  f"--steps {args.steps}: need at least 1" if args.steps < 1 else
                  f"--repeats {args.repeats}: need at least 1" if args.repeats < 1 else
                  f"--state {args.state!r}: one of {', '.join(STATES)}"
                  if args.state not in STATES else None)
    if why:
        print(f"bench_env: {why}", file=sys.stderr)
        return 2
    rows = []
    for n in args.num_envs:
        row = {"num_envs": n}
        for mode in ("vector_entry_point", "sync"):
            runs = [steps_per_second(mode, n, args.steps, args.scenario, args.state, seed)
                    for seed in range(args.repeats)]
            row[mode] = statistics.median(runs)
        row["speedup"] = row["vector_entry_point"] / row["sync"]
        rows.append(row)
    if args.json:
        print(json.dumps({"scenario": args.scenario, "state": args.state, "steps": args.steps,
                          "repeats": args.repeats, "rows": rows}))
        return 0
    print(f"env steps/s (median of {args.repeats} x {args.steps} vector steps), "
          f"scenario {args.scenario}, state {args.state}")
    print(f"{'N':>5} {'vector_entry_point':>19} {'sync':>10} {'speed-up':>9}")
    for r in rows:
        print(f"{r['num_envs']:>5} {r['vector_entry_point']:>19,.0f} {r['sync']:>10,.0f} "
              f"{r['speedup']:>8.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
