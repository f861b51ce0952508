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

"""The `uav-rl` command line: one subcommand per job (`uav-rl --help` lists them).

Subcommands live in the `SUBCOMMANDS` registry. A module adds one by calling
`register(name, help=..., description=..., example=..., add_arguments=..., run=...)` at
import time and listing itself in `EXTENSION_MODULES`; `run(args)` returns the exit
code. User mistakes (a bad scenario, a bad count, an unknown policy, a missing file)
end as one line on stderr and exit code 2, never a traceback: raise `CliError`, or use
the argument types below, which report through argparse.

    uav-rl optimal --scenario heterogeneous --seed 3
    uav-rl eval --policy es --scenario two-stage --episodes 50 --seed 1 --json
    python -m uav_rl_ros.cli eval --policy hover --scenario my_users.yaml --episodes 5
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .scenarios import BUILTIN, Scenario, ScenarioError, load_scenario

PROG = "uav-rl"
EXTENSION_MODULES: tuple[str, ...] = ("uav_rl_ros.learner.cli", "uav_rl_ros.bag.cli", "uav_rl_ros.figures", "uav_rl_ros.demo",
                                     "uav_rl_ros.launch_local")
"""Modules imported before the parser is built, each registering its own subcommands.
A listed module that does not exist yet is skipped; any other import error is a bug and raises."""

POLICIES = ("hover", "random", "oracle", "es", "optimal", "dpg", "dpg:PATH", "dpg:NAME")


class CliError(Exception):
    """A user error: printed as one line on stderr, exit code `code` (2 unless said otherwise)."""

    def __init__(self, message: str, code: int = 2):
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class Subcommand:
    name: str
    help: str
    """One line for `uav-rl --help`."""
    description: str
    """What the subcommand does, for `uav-rl NAME --help`."""
    example: str
    """One or more example command lines, shown under 'example:' in its --help."""
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int | None]


SUBCOMMANDS: dict[str, Subcommand] = {}


def register(name: str, *, help: str, description: str, example: str,
             add_arguments: Callable[[argparse.ArgumentParser], None],
             run: Callable[[argparse.Namespace], int | None]) -> Subcommand:
    """Add a subcommand to `uav-rl` (a later registration of the same name replaces it)."""
    sub = Subcommand(name, help, description, example, add_arguments, run)
    SUBCOMMANDS[name] = sub
    return sub


# ---------------------------------------------------------------------------- argument types

class _Parser(argparse.ArgumentParser):
    """argparse, but an error is one line (the usage block would bury the bad value)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return v


def seed_int(text: str) -> int:
    """argparse type: a seed, an integer >= 0 (what numpy's generators accept)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return v


def scenario_arg(text: str) -> Scenario:
    """argparse type: a built-in scenario name or a path to a YAML/JSON scenario file."""
    try:
        return load_scenario(text)
    except ScenarioError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def policy_arg(text: str) -> str:
    """argparse type: a policy spec; checks the name and that a dpg checkpoint file exists."""
    name, _, path = text.partition(":")
    if name not in ("hover", "random", "oracle", "es", "optimal", "dpg") or (path and name != "dpg"):
        raise argparse.ArgumentTypeError(f"unknown policy {text!r} (choose from {', '.join(POLICIES)})")
    if name == "dpg" and ":" in text:
        if not path:
            raise argparse.ArgumentTypeError(f"policy {text!r}: dpg:PATH needs a checkpoint path")
        if not os.path.isfile(_checkpoint_file(path)):
            raise argparse.ArgumentTypeError(
                f"checkpoint file {path!r}: no such file (or a shipped policy: "
                f"{', '.join(_shipped_names())})")
    return text


def _checkpoint_file(path: str) -> str:
    try:
        from .learner.agent import resolve_checkpoint
    except ImportError:
        return path
    return resolve_checkpoint(path)


def _shipped_names() -> list:
    try:
        from .learner.agent import shipped_policy_names
    except ImportError:
        return []
    return shipped_policy_names()


def add_scenario_argument(p: argparse.ArgumentParser, required: bool = True) -> None:
    p.add_argument("--scenario", type=scenario_arg, required=required, metavar="S",
                   help=f"built-in name ({', '.join(BUILTIN)}) or a YAML/JSON scenario file")


def add_seed_argument(p: argparse.ArgumentParser, default: int = 0) -> None:
    p.add_argument("--seed", type=seed_int, default=default, metavar="N",
                   help=f"seed of the user draws (the same seed gives every policy the same users; "
                        f"default {default})")


def add_json_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout instead of text")


def policy_seed(seed: int) -> int:
    """The seed of a policy's own randomness, a stream apart from the user draws of `seed`."""
    return int(np.random.SeedSequence([seed, 2]).generate_state(1)[0])


def make_policy(spec: str, scenario: Scenario, seed: int = 0):
    """The policy named by `spec` (see `policy_arg`); 'optimal' is returned as the string itself."""
    from .baselines import BASELINES, make_baseline

    name, _, path = spec.partition(":")
    if name in BASELINES:
        return make_baseline(name, scenario, seed=policy_seed(seed))
    if name == "optimal":
        return "optimal"
    if name == "dpg":
        try:
            from .learner.agent import load_dpg_policy
        except ImportError as e:
            raise CliError(f"dpg policy unavailable: {e}") from None
        where = f"checkpoint file {path!r}" if path else "the shipped dpg policy"
        try:
            return load_dpg_policy(_checkpoint_file(path) or None, scenario)
        except OSError as e:
            raise CliError(f"{where}: cannot be read: {e.strerror or e}") from None
        except (ValueError, KeyError, RuntimeError) as e:
            # The loader's own errors (CheckpointError) already name the file.
            text = " ".join(str(e).split())
            raise CliError(text if (path and path in text) else f"{where}: {text}") from None
    raise CliError(f"unknown policy {spec!r} (choose from {', '.join(POLICIES)})")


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
    from .evaluate import eval_users
    from .optimal import OptimalSolveError, solve_optimal

    scn: Scenario = args.scenario
    users = eval_users(scn, 1, args.seed)
    tracks, powers = users.tracks[0], users.powers[0]
    static = bool(np.all(tracks == tracks[:1]))
    ch = scn.channel
    try:
        res = solve_optimal(tracks[0] if static else tracks, powers, scn.start, scn.horizon, scn.max_step,
                            ch.altitude, ch.path_loss_exponent, ch.snr_ref)
    except OptimalSolveError as e:
        raise _solve_error(e) from None
    hover = res.trajectory[-1]
    out = {
        "scenario": scn.name, "seed": args.seed, "objective": float(res.objective),
        "iterations": int(res.iterations), "status": str(res.status), "solve_time_s": float(res.solve_time_s),
        "hover_point": [float(hover[0]), float(hover[1])], "hover_slot": _hover_slot(res.trajectory),
        "horizon": scn.horizon, "max_step": scn.max_step,
        "trajectory": res.trajectory.tolist(), "history": [float(h) for h in res.history],
        "users": {"positions": tracks[0].tolist(), "powers": powers.tolist(), "static": static},
    }
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"optimal trajectory, scenario {scn.name}, seed {args.seed} "
          f"(K = {powers.size} users, T = {scn.horizon}, V = {scn.max_step:g} m)")
    print(f"  J           {res.objective:.6f} bit/s/Hz summed over {scn.horizon} slots")
    print(f"  iterations  {res.iterations}")
    print(f"  status      {res.status}")
    print(f"  solve time  {res.solve_time_s:.3f} s")
    print(f"  hover point ({hover[0]:.2f}, {hover[1]:.2f}) m, reached at slot {out['hover_slot']}")
    return 0


register(
    "optimal",
    help="solve one seeded episode's full-information optimal trajectory (SCA)",
    description="Draw the users of one episode from --seed and solve the paper's problem (1) with\n"
                "full knowledge of users and channel by successive convex approximation. Prints the\n"
                "optimal return J, the SCA iterations, the solver status, the solve time and the point\n"
                "the UAV ends up hovering over; --json prints one object including the trajectory.",
    example="uav-rl optimal --scenario heterogeneous --seed 3\n"
            "uav-rl optimal --scenario my_users.json --json",
    add_arguments=_optimal_arguments,
    run=_run_optimal,
)


# ---------------------------------------------------------------------------- eval

def _eval_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--policy", type=policy_arg, required=True, metavar="P",
                   help=f"one of {', '.join(POLICIES)} (dpg alone: the default policy shipped with the package; "
                        "dpg:NAME another shipped one, e.g. dpg:two-stage)")
    add_scenario_argument(p)
    p.add_argument("--episodes", type=positive_int, default=50, metavar="N",
                   help="number of seeded episodes (default 50)")
    add_seed_argument(p)
    add_json_argument(p)


def _run_eval(args: argparse.Namespace) -> int:
    from .evaluate import evaluate
    from .optimal import OptimalSolveError
    from .progress import progress

    scn: Scenario = args.scenario
    policy = make_policy(args.policy, scn, args.seed)
    try:
        with progress(args.episodes, "optimal solves", unit="ep") as bar:
            res = evaluate(policy, scn, args.episodes, args.seed, progress=bar)
    except OptimalSolveError as e:
        raise _solve_error(e) from None
    summary = res.summary()
    if args.json:
        print(json.dumps(summary))
        return 0
    print(f"policy {summary['policy']} on scenario {scn.name}: {args.episodes} episodes, seed {args.seed}")
    print(f"{'episode':>8} {'J':>10} {'J optimal':>10} {'ratio':>7}")
    for i, ep in enumerate(summary["per_episode"]):
        print(f"{i:>8} {ep['return']:>10.5f} {ep['optimal_return']:>10.5f} {ep['ratio']:>7.4f}")
    print(f"ratio J / J optimal: mean {summary['mean_ratio']:.4f}  median {summary['median_ratio']:.4f}  "
          f"p05 {summary['p05_ratio']:.4f}  min {summary['min_ratio']:.4f}")
    print(f"mean J {summary['mean_return']:.5f}  mean J optimal {summary['mean_optimal_return']:.5f}")
    return 0


register(
    "eval",
    help="fly a policy over seeded episodes and compare its return with the optimum",
    description="Fly policy P through N episodes whose users are drawn from --seed (the same users for\n"
                "every policy), solve each episode's optimum (cached on disk, see UAV_RL_CACHE), and\n"
                "report every episode's J, the optimal J and their ratio, then the mean, median and\n"
                "5th percentile of the ratio. --json prints one object (see EvalResult.summary).",
    example="uav-rl eval --policy es --scenario heterogeneous --episodes 50 --seed 1\n"
            "uav-rl eval --policy dpg:runs/policy.safetensors --scenario two-stage --episodes 10 --json",
    add_arguments=_eval_arguments,
    run=_run_eval,
)


# ---------------------------------------------------------------------------- entry point

def _load_extensions() -> None:
    for mod in EXTENSION_MODULES:
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as e:
            if e.name != mod:   # the module exists but something it needs is missing: a bug
                raise


def build_parser() -> argparse.ArgumentParser:
    _load_extensions()
    parser = _Parser(prog=PROG, description="UAV trajectory design with reinforcement learning "
                                            "(Yin et al.): simulate, solve, evaluate.",
                     epilog=f"run '{PROG} COMMAND --help' for each command's options and an example",
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    subs = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for sub in SUBCOMMANDS.values():
        p = subs.add_parser(sub.name, help=sub.help, description=sub.description,
                            epilog="example:\n" + "\n".join("  " + line for line in sub.example.splitlines()),
                            formatter_class=argparse.RawDescriptionHelpFormatter)
        sub.add_arguments(p)
        p.set_defaults(_subcommand=sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        rc = args._subcommand.run(args)
    except CliError as e:
        print(f"{PROG} {args.command}: error: {e}", file=sys.stderr)
        return e.code
    except ScenarioError as e:
        print(f"{PROG} {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG} {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:   # `uav-rl eval ... | head`: the reader left, nothing to report
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())   # no second error at exit
        return 1
    return 0 if rc is None else int(rc)


if __name__ == "__main__":
    # Run the package's copy of this module, so extensions register where main() looks.
    from uav_rl_ros.cli import main as _main
    sys.exit(_main())
