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

"""The README's results table: every policy on every scenario, one run, seeded.

    python bench/bench_results.py --episodes 200 --seed 1 [--policy dpg:PATH] [--out results.json]

For each built-in scenario it draws the users of `uav-rl eval --episodes N --seed S`,
solves the SCA optimum of each episode once, and flies hover, random, oracle, es, es_filtered
and the learned policy on exactly those users -- and, where the package ships a policy trained on
that scenario alone (`dpg:two-stage`), that one too ("dpg/scenario"); it prints mean /
p05 ratios (J / J optimal) as a markdown table and writes everything to JSON. Same
numbers as `uav-rl eval --json`.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from uav_rl_ros.cli import OneLineParser
from uav_rl_ros.policy_registry import PolicySpecError, check_policy_spec, make_policy
from uav_rl_ros.evaluate import eval_users, optimal_returns, rollout
from uav_rl_ros.learner.agent import shipped_policy_names
from uav_rl_ros.scenarios import BUILTIN, ScenarioError, load_scenario

POLICIES = ("dpg", "dpg/scenario", "es", "es_filtered", "oracle", "random", "hover")


def main(argv=None) -> int:
    ap = OneLineParser(description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--policy", default="dpg",
                    help="the learned policy: dpg (shipped) or dpg:PATH")
    ap.add_argument("--scenarios", nargs="*", default=list(BUILTIN))
    ap.add_argument("--out", default="results.json")
    a = ap.parse_args(argv)
    if a.episodes < 1 or a.seed < 0:
        print(f"bench_results: --episodes must be >= 1 and --seed >= 0, got {a.episodes}, "
              f"{a.seed}", file=sys.stderr)
        return 2
    try:
        check_policy_spec(a.policy)
        scenarios = {name: load_scenario(name) for name in a.scenarios}
    except (ScenarioError, PolicySpecError) as e:
        print(f"bench_results: {e}", file=sys.stderr)
        return 2
    report = {"episodes": a.episodes, "seed": a.seed, "policy": a.policy, "scenarios": {}}
    for name, scn in scenarios.items():
        users = eval_users(scn, a.episodes, a.seed)
        t0 = time.perf_counter()
        opt, _ = optimal_returns(scn, users)
        solve_s = time.perf_counter() - t0
        row = {"optimal_mean_return": float(opt.mean()),
               "solve_s_per_episode": solve_s / a.episodes}
        for pol in POLICIES:
            spec = {"dpg": a.policy, "dpg/scenario": f"dpg:{name}"}.get(pol, pol)
            if pol == "dpg/scenario" and name not in shipped_policy_names():
                continue
            r = rollout(make_policy(spec, scn, a.seed), scn, users, a.seed).returns / opt
            row[pol] = {"mean_ratio": float(r.mean()), "median_ratio": float(np.median(r)),
                        "p05_ratio": float(np.percentile(r, 5)), "min_ratio": float(r.min())}
        report["scenarios"][name] = row
        print(f"{name}: " + "  ".join(f"{p} {row[p]['mean_ratio']:.4f}"
                                      for p in POLICIES if p in row),
              flush=True)
    print(f"\nJ / J optimal, mean (p05), {a.episodes} episodes, seed {a.seed}:\n")
    print("| scenario | " + " | ".join(POLICIES) + " |")
    print("|---" * (len(POLICIES) + 1) + "|")
    for name, row in report["scenarios"].items():
        print(f"| {name} | " + " | ".join(f"{row[p]['mean_ratio']:.3f} ({row[p]['p05_ratio']:.3f})"
                                          if p in row else "-" for p in POLICIES) + " |")
    with open(a.out, "w") as f:
        json.dump(report, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
