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

"""Fly the user files that broke the earlier default, and the ones found since.

Issue 11's table and the maps found after it, flown by today's policies.

    python bench/bench_breakers.py [--policy dpg:PATH] [--only "found since"]

50 seeded episodes each (seed 1): J / J optimal of dpg, es, es_filtered and the oracle,
printed as a markdown table (docs/research_notes.md keeps the earlier default's row).
"""
import argparse
import sys

from dataclasses import replace
from uav_rl_ros.cli import OneLineParser
from uav_rl_ros.scenarios import load_scenario
from uav_rl_ros.evaluate import eval_users, optimal_returns, rollout
from uav_rl_ros.baselines import make_baseline
from uav_rl_ros.learner.agent import load_agent, load_dpg_policy, resolve_checkpoint
from uav_rl_ros.learner.checkpoint import CheckpointError
from uav_rl_ros.policy_registry import PolicySpecError, check_dpg_spec

ap = OneLineParser(description=__doc__,
                   formatter_class=argparse.RawDescriptionHelpFormatter)
ap.add_argument("--policy", default="dpg",
                help="the learned policy: dpg (shipped default), dpg:PATH or dpg:NAME")
ap.add_argument("--only", default="", help="fly only the cases whose name contains this")
args = ap.parse_args()
try:
    # Checked and read before any case flies, as bench_robust does.
    spec = resolve_checkpoint(check_dpg_spec(
        args.policy, "the table compares a learned policy with the baselines").partition(":")[2])
    if spec:
        load_agent(spec)
except (PolicySpecError, CheckpointError) as e:
    print(f"bench_breakers: {e}", file=sys.stderr)
    sys.exit(2)
spec = spec or None
h = load_scenario("heterogeneous")
ch = h.channel
cases = {
    "heterogeneous as shipped": h,
    "mirrored: start (90,90), users [10,30]x[50,70]":
        replace(h, start=(90.0, 90.0), region=((10.0, 30.0), (50.0, 70.0))),
    "rotated by 90 degrees": replace(h, start=(90.0, 10.0), region=((50.0, 70.0), (70.0, 90.0))),
    "start (90,90), 15 users in [0,20]^2":
        replace(h, start=(90.0, 90.0), region=((0.0, 20.0), (0.0, 20.0))),
    "1 dB RSS noise": replace(h, channel=replace(ch, rss_noise_std_db=1.0)),
    "3 dB RSS noise": replace(h, channel=replace(ch, rss_noise_std_db=3.0)),
    "4 dB i.i.d. per-slot shadowing": replace(h, channel=replace(ch, shadowing_std_db=4.0)),
    "Rayleigh fading, one sample per slot": replace(h, channel=replace(ch, fading="rayleigh")),
    # Found since, off the suite (its altitudes are 50 and 100 m): a map steep enough that
    # one move changes log R by more than es_filtered's level-change detector allows.
    "found since: altitude 5 m": replace(h, channel=replace(ch, altitude=5.0)),
    "found since: altitude 10 m": replace(h, channel=replace(ch, altitude=10.0)),
    # Per-slot i.i.d. shadowing moves the RSS and the rate together: no reading to filter by.
    "found since: 1 dB i.i.d. per-slot shadowing": replace(h, channel=replace(
        ch, shadowing_std_db=1.0)),
    "found since: 2 dB i.i.d. per-slot shadowing": replace(h, channel=replace(
        ch, shadowing_std_db=2.0)),
    # Both readings noisy at once, far from the users (each noise alone flies at 0.99).
    "found since: corridor 300 x 50 m, users 110-130 m ahead, 2 dB RSS + 3 % rate noise":
        replace(h, area=((0.0, 300.0), (0.0, 50.0)), start=(10.0, 25.0),
                region=((120.0, 140.0), (15.0, 35.0)),
                channel=replace(ch, rss_noise_std_db=2.0, rate_noise_std_rel=0.03)),
    # A steep smooth map of two groups: es_filtered took the slope near a group for LoS
    # level changes (0.638; mended by the RSS edge test), and its long fit still lags there.
    "found since: 8 users in two 10 m clusters, high-rise mean-excess LoS":
        replace(h, placement="cluster", clusters=2, cluster_size=10.0, num_users=8,
                channel=replace(ch, los_model="mean_excess", los_environment="high_rise")),
    # A step large for the area: the long fit's 12 slots span 180 m of a 100 m map.
    "found since: 15 m per slot": replace(h, max_step=15.0),
    # The step gain is a prior from the declared area (features.length_scale): a 20 m
    # courtyard under a 30 m UAV gets 1/25 of the paper's and crawls; a 1 km area at 10 m
    # altitude gets 100 times it and never slows (docs/research_notes.md).
    "found since: a 20 x 20 m courtyard, 8 users 15-20 m from the start, 40 slots":
        replace(h, area=((0.0, 20.0), (0.0, 20.0)), start=(0.0, 0.0), horizon=40, num_users=8,
                region=((15.0, 20.0), (15.0, 20.0))),
    "found since: a 1 km area at 10 m altitude, 4 m per slot":
        replace(h, area=((0.0, 1000.0), (0.0, 1000.0)), max_step=4.0,
                channel=replace(ch, altitude=10.0)),
    # Ten users in one corner, two in the far one, starting between them.
    "found since: 10 + 2 users in two far groups":
        replace(h, start=(50.0, 10.0), placement="explicit", num_users=12,
                positions=((15.0, 85.0), (16.0, 86.0), (14.0, 84.0), (15.0, 83.0), (17.0, 85.0),
                           (16.0, 84.0), (14.0, 86.0), (15.0, 86.0), (17.0, 83.0), (16.0, 83.0),
                           (88.0, 15.0), (86.0, 13.0))),
    "found since: users drifting anywhere (Gauss-Markov, 1 m per slot)":
        replace(h, placement="uniform",
                mobility=replace(h.mobility, model="gauss_markov", speed=1.0, alpha=0.9)),
}
chosen = {name: scn for name, scn in cases.items() if args.only in name}
if not chosen:
    print(f"bench_breakers: --only {args.only!r} matches no case (the cases: "
          f"{'; '.join(cases)})", file=sys.stderr)
    sys.exit(2)
print("| case (50 episodes, seed 1) | dpg (new default) | es | es_filtered | oracle |")
print("|---|---|---|---|---|")
for name, scn in chosen.items():
    users = eval_users(scn, 50, 1)
    opt = optimal_returns(scn, users)[0]
    r = {p: (rollout(load_dpg_policy(spec, scn, seed=0) if p == "dpg" else make_baseline(p, scn),
                     scn, users, 1).returns / opt).mean()
         for p in ("dpg", "es", "es_filtered", "oracle")}
    print(f"| {name} | {r['dpg']:.3f} | {r['es']:.3f} | {r['es_filtered']:.3f} | "
          f"{r['oracle']:.3f} |", flush=True)
