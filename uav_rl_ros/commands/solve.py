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

"""`uav-rl optimal` and `uav-rl eval`: the full-information optimum, a policy scored against it."""
from __future__ import annotations

import argparse
import json

import numpy as np

from ..policy_registry import make_policy
from ..scenarios import Scenario
from .common import (CliError, POLICIES, Subcommand, add_json_argument, add_scenario_argument,
                     add_seed_argument, policy_arg, positive_int)


def _solve_error(e: Exception) -> CliError:
    return CliError(f"optimal solve failed: {' '.join(str(e).split())}", code=1)


# ---------------------------------------------------------------------------- optimal

def _optimal_arguments(p: argparse.ArgumentParser) -> None:
    add_scenario_argument(p)
    add_seed_argument(p)
    add_json_argument(p)


def _hover_slot(traj: np.ndarray, tol_m: float = 1e-3) -> int:
    """First slot from which the UAV stays within tol_m of its final position."""
    far = np.flatnonzero(np.linalg.norm(traj - traj[-1], axis=1) > tol_m)
    return int(far[-1] + 1) if far.size else 0


def _run_optimal(args: argparse.Namespace) -> int:
    from ..evaluate import eval_users, optimal_episode, path_loss_only
    from ..optimal import SCA_TOL, OptimalSolveError, solve_optimal

    scn: Scenario = args.scenario
    users = eval_users(scn, 1, args.seed)
    tracks, powers = users.tracks[0], users.powers[0]
    static = bool(np.all(tracks == tracks[:1]))
    ch = scn.channel
    start = users.start_points(scn)[0]    # the episode's own start (start: uniform draws one)
    try:
        res = solve_optimal(tracks[0] if static else tracks, powers, start, scn.horizon,
                            scn.max_step, ch.altitude, ch.path_loss_exponent, ch.snr_ref)
    except OptimalSolveError as e:
        raise _solve_error(e) from None
    objective, traj, source = float(res.objective), res.trajectory, "sca"
    sca_only = False
    if not ch.is_paper_large_scale:
        # The SCA sees path loss only; the yardstick is scored on the episode's true channel,
        # and there it may be the best hover point of the true map instead: print the
        # trajectory that earns the J printed.
        draw = users.channel.select(slice(0, 1)) if users.channel is not None else None
        objective, traj = optimal_episode(scn, tracks, powers, start=start, draw=draw)
        objective, traj = float(objective), np.asarray(traj, float)
        if not np.allclose(traj, res.trajectory):
            source = "best_hover"
        sca_only = path_loss_only(scn, tracks, draw)
    hover = traj[-1]
    out = {
        "scenario": scn.name, "seed": args.seed, "objective": objective,
        "start": [float(v) for v in start],
        "trajectory_source": source,
        # The candidates with full knowledge of the map were beyond evaluate.GRID_BUDGET: J is
        # the path-loss SCA's trajectory on the true channel, which a policy may beat.
        "path_loss_only": sca_only,
        "iterations": int(res.iterations), "status": str(res.status),
        "solve_time_s": float(res.solve_time_s),
        "hover_point": [float(hover[0]), float(hover[1])],
        "hover_slot": _hover_slot(traj),
        "horizon": scn.horizon, "max_step": scn.max_step,
        "trajectory": traj.tolist(),
        # The SCA's own objective per iteration, on the path-loss channel it optimises.
        "history": [float(h) for h in res.history],
        "users": {"positions": tracks[0].tolist(), "powers": powers.tolist(), "static": static},
    }
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"optimal trajectory, scenario {scn.name}, seed {args.seed} "
          f"(K = {powers.size} users, T = {scn.horizon}, V = {scn.max_step:g} m)")
    # Six significant digits, not places: a far map's J of 6e-17 is not 0.000000.
    print(f"  J           {objective:.6g} bit/s/Hz summed over {scn.horizon} slots"
          + ("" if ch.is_paper_large_scale
             else " (on the episode's true channel; see docs/channels.md)"))
    if sca_only:
        print("  note        the trajectory is the SCA's on path loss only: with users moving "
              "over this map, the candidates with full knowledge of it are beyond "
              "evaluate.GRID_BUDGET, so a policy may score above this J; docs/channels.md")
    if source == "best_hover":
        print("  trajectory  the best hover point of the true map, flown straight to (it beats "
              "the path-loss SCA's trajectory on this channel)")
    where = ("hover point", f"({hover[0]:.2f}, {hover[1]:.2f}) m, reached at slot "
                            f"{out['hover_slot']}")
    if out["hover_slot"] >= len(traj) - 1 and len(traj) > 1:
        # Still flying when the horizon ends (users too far to reach in T slots).
        where = ("end point", f"({hover[0]:.2f}, {hover[1]:.2f}) m, still flying at slot "
                              f"{scn.horizon}: no hover point within the horizon")
    converged = f"converged (relative gain below {SCA_TOL:g})"
    if source == "sca":
        rows = (("iterations", f"{res.iterations}, {converged}"), ("status", res.status),
                ("solve time", f"{res.solve_time_s:.3f} s"), where)
    else:
        # The SCA's figures are of the trajectory the hover point beat, not of the one printed.
        rows = (where, ("beaten SCA", f"the path-loss SCA's: {res.iterations} iterations, "
                                      f"{converged}, {res.status}, {res.solve_time_s:.3f} s"))
    for label, value in rows:
        print(f"  {label:<11} {value}")
    return 0


OPTIMAL = Subcommand(
    "optimal",
    help="solve one seeded episode's full-information optimal trajectory (SCA)",
    description=(
        "Draw the users of one episode from --seed and solve the paper's problem (1) with\n"
        "full knowledge of users and channel by successive convex approximation. Prints the\n"
        "optimal return J, the SCA iterations, the solver status, the solve time and the point\n"
        "the UAV ends up hovering over; --json prints one object including the trajectory."),
    example="uav-rl optimal --scenario heterogeneous --seed 3\n"
            "uav-rl optimal --scenario my_users.json --json",
    add_arguments=_optimal_arguments,
    run=_run_optimal,
)


# ---------------------------------------------------------------------------- eval

def _eval_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--policy", type=policy_arg, required=True, metavar="P", action="append",
                   help=f"one of {', '.join(POLICIES)} (dpg alone: the default policy shipped "
                        "with the package; dpg:NAME another shipped one, e.g. dpg:two-stage); "
                        "given again, each policy flies the same episodes and the others are "
                        "compared with the first, paired per episode")
    add_scenario_argument(p)
    p.add_argument("--episodes", type=positive_int, default=50, metavar="N",
                   help="number of seeded episodes (default 50)")
    add_seed_argument(p)
    add_json_argument(p)


def _run_eval(args: argparse.Namespace) -> int:
    from ..evaluate import evaluate_many
    from ..optimal import OptimalSolveError
    from ..progress import progress

    scn: Scenario = args.scenario
    specs = args.policy
    twice = sorted({p for p in specs if specs.count(p) > 1})
    if twice:
        raise CliError(f"--policy {twice[0]} given twice: each policy is flown once")
    policies = [make_policy(spec, scn, args.seed) for spec in specs]
    try:
        with progress(args.episodes, "optimal solves", unit="ep") as bar:
            results = evaluate_many(policies, scn, args.episodes, args.seed, progress=bar)
    except OptimalSolveError as e:
        raise _solve_error(e) from None
    if len(results) == 1:
        _print_one(args, results[0].summary())
    else:
        _print_many(args, specs, results)
    return 0


def _paired(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Mean of a - b over the same episodes and its standard error (0 for one episode)."""
    d = a - b
    se = float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else 0.0
    return float(d.mean()), se


def _print_one(args: argparse.Namespace, summary: dict) -> None:
    if args.json:
        print(json.dumps(summary))
        return
    # The spec as given (dpg:FILE names the file flown; its policy name is just 'dpg').
    print(f"policy {args.policy[0]} on scenario {args.scenario.name}: {args.episodes} episodes, "
          f"seed {args.seed}")
    print(f"{'episode':>8} {'J':>10} {'J optimal':>10} {'ratio':>7}")
    for i, ep in enumerate(summary["per_episode"]):
        print(f"{i:>8} {ep['return']:>10.6g} {ep['optimal_return']:>10.6g} {ep['ratio']:>7.4f}")
    print(f"ratio J / J optimal: mean {summary['mean_ratio']:.4f}  "
          f"median {summary['median_ratio']:.4f}  "
          f"p05 {summary['p05_ratio']:.4f}  min {summary['min_ratio']:.4f}")
    print(f"mean J {summary['mean_return']:.6g}  "
          f"mean J optimal {summary['mean_optimal_return']:.6g}")
    _path_loss_note(summary)


def _print_many(args: argparse.Namespace, specs: list[str], results: list) -> None:
    summaries = [r.summary() for r in results]
    for spec, s in zip(specs, summaries):
        s["policy"] = spec          # the spec as given: two dpg files are told apart
    first = specs[0]
    paired = [dict(zip(("policy", "vs", "mean_diff", "se"),
                       (spec, first, *_paired(r.ratios, results[0].ratios))))
              for spec, r in zip(specs[1:], results[1:])]
    if args.json:
        print(json.dumps({"scenario": args.scenario.name, "episodes": args.episodes,
                          "seed": args.seed, "policies": summaries, "paired": paired}))
        return
    w = max(10, *(len(p) for p in specs))
    print(f"policies {', '.join(specs)} on scenario {args.scenario.name}: {args.episodes} "
          f"episodes (the same for each), seed {args.seed}")
    print(f"{'episode':>8} {'J optimal':>10} " + " ".join(f"{p:>{w}}" for p in specs)
          + "   (J / J optimal)")
    for i in range(args.episodes):
        print(f"{i:>8} {results[0].optimal_returns[i]:>10.6g} "
              + " ".join(f"{r.ratios[i]:>{w}.4f}" for r in results))
    for key in ("mean_ratio", "median_ratio", "p05_ratio", "min_ratio"):
        print(f"{key.split('_')[0]:>8} {'':>10} "
              + " ".join(f"{s[key]:>{w}.4f}" for s in summaries))
    for row in paired:
        print(f"{row['policy']} - {first}: {row['mean_diff']:+.4f} (s.e. {row['se']:.4f}, "
              f"paired over the {args.episodes} episodes)")
    _path_loss_note(summaries[0])


def _path_loss_note(summary: dict) -> None:
    n = summary.get("path_loss_only_optima")
    if n:
        print(f"note: J optimal of {n} episode(s) is the SCA optimum on path loss only (users "
              "moving over a shadowed map: the candidates with full knowledge are beyond "
              "evaluate.GRID_BUDGET), so a ratio above 1 is possible; docs/channels.md")


EVAL = Subcommand(
    "eval",
    help="fly a policy over seeded episodes and compare its return with the optimum",
    description=(
        "Fly policy P through N episodes whose users are drawn from --seed (the same users for\n"
        "every policy), solve each episode's optimum (cached on disk, see UAV_RL_CACHE), and\n"
        "report every episode's J, the optimal J and their ratio, then the mean, median and\n"
        "5th percentile of the ratio. --json prints one object (see EvalResult.summary).\n"
        "The N episodes are drawn together: a run is reproduced by the same --seed and\n"
        "--episodes. Episode i's first user positions (uniform in a region or the area) do\n"
        "not depend on N; what is drawn after them does (powers from a dB range, the second\n"
        "region of two-stage, other mobility, a cluster placement, a uniform start, shadowing\n"
        "and LoS draws), so a run of 50 episodes is then not the first 50 of a run of 200\n"
        "(and `uav-rl optimal --seed S` is `uav-rl eval --episodes 1 --seed S`)."),
    example=(
        "uav-rl eval --policy es --scenario heterogeneous --episodes 50 --seed 1\n"
        "uav-rl eval --policy dpg:runs/policy.safetensors --scenario two-stage --episodes 10 "
        "--json\n"
        "uav-rl eval --policy es_filtered --policy dpg --scenario my_users.yaml --episodes 50"),
    add_arguments=_eval_arguments,
    run=_run_eval,
)

COMMANDS = (OPTIMAL, EVAL)
