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

"""Cases outside the robustness suite, with and without the RSS's reading of the rate.

    python bench/bench_heldout.py [--episodes 50] [--seed 7] [--only NAME ...]

The rate fit of es_filtered and of the shipped default reads the sum rate twice: as heard,
and as the Shannon rate of the per-user RSS (features.DifferenceWindow._rss_rate_mix). Each
case here is a scenario none of the suite's cases is (reported-rate noise combined with
other channels, mobility, K, a noise power), flown by es_filtered and the shipped dpg with
the mix (after) and with the heard rate alone (before, features.RSS_RATE = False), over the
same seeded episodes. It prints J / J optimal, mean, and the paired dpg - es_filtered
margin with its standard error. docs/research_notes.md quotes its 50-episode, seed-7 run.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from bench_robust import base, make, merge
from uav_rl_ros.cli import OneLineParser
from uav_rl_ros import features
from uav_rl_ros.evaluate import eval_users, optimal_returns, rollout
from uav_rl_ros.scenarios import scenario_from_dict


def cases() -> dict:
    het, anyw, two = base("heterogeneous"), base("anywhere"), base("two-stage")

    def rate(r, over=None, on=het):
        over = dict(over or {})
        over["channel"] = dict(over.get("channel", {}), rate_noise_std_rel=r)
        return merge(on, over)

    return {
        "rate10pct": rate(0.10),
        "rate5+rss1dB": rate(0.05, {"channel": {"rss_noise_std_db": 1.0}}),
        "rate5+rss0.2dB": rate(0.05, {"channel": {"rss_noise_std_db": 0.2}}),
        "rate3_anyw_K50": rate(0.03, {"users": {"count": 50}}, anyw),
        "rate5_startuniform": rate(0.05, {"start": "uniform"}, anyw),
        "rate5_waypoint1": rate(0.05, {"mobility": {"model": "random_waypoint", "speed": 1.0,
                                                    "pause": 5}}, anyw),
        "rate5_twostage": rate(0.05, on=two),
        "rate5_losurban": rate(0.05, {"channel": {"los": {"model": "realised",
                                                          "environment": "urban"}}}),
        "rate5_shadow4_50": rate(0.05, {"channel": {"shadowing": {
            "model": "correlated", "std_db": 4, "decorrelation_m": 50}}}),
        "rate5_fadingM100": rate(0.05, {"channel": {"fading": "rayleigh",
                                                    "fading_samples": 100}}),
        "rician_M20": merge(het, {"channel": {"fading": "rician", "rician_k_db": 5.0,
                                              "fading_samples": 20}}),
        "rss2dB_homogeneous": merge(base("homogeneous"), {"channel": {"rss_noise_std_db": 2.0}}),
        "noise10dB_rate5": rate(0.05, {"noise_power_db": 10.0}),
        "pathloss3_alt60_rate2": rate(0.02, {"path_loss_exponent": 3.0, "altitude": 60}),
    }


def main(argv=None) -> int:
    ap = OneLineParser(description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--only", nargs="*", help="case names")
    a = ap.parse_args(argv)
    if a.episodes < 2 or a.seed < 0:
        print(f"bench_heldout: --episodes must be >= 2 and --seed >= 0, got {a.episodes}, "
              f"{a.seed}", file=sys.stderr)
        return 2
    every = cases()
    names = list(every) if a.only is None else a.only
    unknown = [n for n in names if n not in every]
    if unknown or not names:
        print(f"bench_heldout: --only {' '.join(unknown) or '(nothing)'}: no such case "
              f"(names: {', '.join(every)})", file=sys.stderr)
        return 2
    print(f"{len(names)} cases, {a.episodes} episodes each, seed {a.seed}: J / J optimal, mean")
    print("| case | es_filtered before | dpg before | es_filtered after | dpg after "
          "| dpg - es_filtered after (s.e.) |")
    print("|---|---|---|---|---|---|")
    for name in names:
        scn = scenario_from_dict(dict(every[name], name=name))
        users = eval_users(scn, a.episodes, a.seed)
        opt = optimal_returns(scn, users)[0]
        got = {}
        for mix in (False, True):
            features.RSS_RATE = mix
            try:
                for p in ("es_filtered", "dpg"):
                    got[p, mix] = rollout(make(p, scn, "dpg"), scn, users, a.seed).returns / opt
            finally:
                features.RSS_RATE = True
        d = got["dpg", True] - got["es_filtered", True]
        means = " | ".join(f"{got[p, mix].mean():.4f}" for mix in (False, True)
                           for p in ("es_filtered", "dpg"))
        print(f"| {name} | {means} | {d.mean():+.5f} ({d.std(ddof=1) / np.sqrt(d.size):.5f}) |",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
