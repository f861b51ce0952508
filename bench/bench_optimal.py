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

"""Timing of the SCA optimiser (uav_rl_ros.optimal) on the paper's setup and on a large one.

Paper setup (Section IV): start (10, 10), K = 15 users uniform in [80, 100]^2, T = 75, V = 2 m,
H = 30 m, beta = 2, gamma0/sigma = 1, p_k = 1. Large: T = 300, K = 100, either in the paper's
[80, 100]^2 or spread over [0, 300]^2 with random powers (the harder case: more iterations).
"wide b=3": T = 75, K = 15 spread over [0, 120]^2, beta = 3, gamma0/sigma = 1e4, random powers.
Each solver is timed on the same draws after one warm-up call that builds and caches the cvxpy
problem for that T (the first-call time is printed separately).

    python bench/bench_optimal.py [--draws 20] [--large-draws 3] [--solvers CLARABEL,SCS]
"""
from __future__ import annotations

import sys
import time

import numpy as np

from uav_rl_ros.cli import OneLineParser
from uav_rl_ros.optimal import OptimalSolveError, solve_optimal


def draw_maker(k: int, side: tuple, horizon: int, random_powers: bool, **channel):
    """Make a draw: rng -> solve_optimal keywords, K users uniform in side^2, start (10, 10)."""
    def make(rng):
        users = rng.uniform(*side, (k, 2))      # before the powers: the draws stay the same
        powers = rng.uniform(0.5, 2.0, k) if random_powers else np.ones(k)
        return dict(users=users, powers=powers, start=(10.0, 10.0), horizon=horizon,
                    max_step=2.0, altitude=30.0, **channel)
    return make


paper_draw = draw_maker(15, (80, 100), 75, False)
wide_draw = draw_maker(15, (0, 120), 75, True, path_loss_exponent=3.0, snr_ref=1e4)
large_paper_draw = draw_maker(100, (80, 100), 300, False)
large_spread_draw = draw_maker(100, (0, 300), 300, True)


def run(name, make, draws, solver, seed):
    rng = np.random.default_rng(seed)
    problems = [make(rng) for _ in range(draws)]
    t0 = time.perf_counter()
    solve_optimal(**problems[0], solver=solver)      # builds the cached cvxpy problem for this T
    first = time.perf_counter() - t0
    times, iters, objectives, failures = [], [], [], 0
    for p in problems:
        try:
            r = solve_optimal(**p, solver=solver)
        except OptimalSolveError as exc:
            failures += 1
            print(f"  {solver}: {exc}")
            continue
        times.append(r.solve_time_s)
        iters.append(r.iterations)
        objectives.append(r.objective)
    t = np.array(times)
    print(f"{name:<19} {solver:<9} draws={draws:<3} first call {first:6.3f} s   "
          f"median {np.median(t):6.3f} s   p90 {np.percentile(t, 90):6.3f} s   "
          f"iterations median {np.median(iters):.0f} max {max(iters)}   "
          f"mean J {np.mean(objectives):.6f}   failures {failures}")


def main():
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=20)
    ap.add_argument("--large-draws", type=int, default=3)
    ap.add_argument("--solvers", default="CLARABEL,SCS")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    import cvxpy as cp
    solvers = args.solvers.split(",")
    unknown = [s for s in solvers if s not in cp.installed_solvers()]
    why = (f"--draws {args.draws}: need at least 1" if args.draws < 1 else
           f"--large-draws {args.large_draws}: need at least 1" if args.large_draws < 1 else
           f"--seed {args.seed}: must be >= 0" if args.seed < 0 else
           f"--solvers: {unknown[0]!r} is not installed ({', '.join(cp.installed_solvers())})"
           if unknown else None)
    if why:
        print(f"bench_optimal: {why}", file=sys.stderr)
        return 2
    for solver in solvers:
        run("T=75 K=15 paper", paper_draw, args.draws, solver, args.seed)
        run("T=75 K=15 wide b=3", wide_draw, args.draws, solver, args.seed)
        run("T=300 K=100 paper", large_paper_draw, args.large_draws, solver, args.seed)
        run("T=300 K=100 wide", large_spread_draw, args.large_draws, solver, args.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
