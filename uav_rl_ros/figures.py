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

"""`uav-rl figures`: the paper's Figs. 3-5 and the learning curve, regenerated in-process."""
from __future__ import annotations

import argparse
import json
from datetime import datetime
from pathlib import Path


from .commands.common import CliError, Subcommand, out_dir, scenario_arg, seed_int
from .policy_registry import PolicySpecError, check_dpg_spec, make_policy
from .evaluate import eval_users, optimal_returns, rollout
from .scenarios import Scenario, load_scenario

FIGURES = (("fig3_homogeneous", "homogeneous", "Fig. 3: homogeneous users"),
           ("fig4_heterogeneous", "heterogeneous", "Fig. 4: heterogeneous users"),
           ("fig5_two_stage", "two-stage", "Fig. 5: two-stage mobile users"))


def scenario_figures(out: Path, scenario_name: str, stem: str, title: str, seed: int,
                     policies=("dpg", "es", "es_filtered"), policy_specs: dict | None = None,
                     fmt: str = "png") -> dict:
    """One episode of `scenario_name`: trajectory and per-slot rate figures; J per policy.

    `fmt`: the figures' file format, png, pdf or svg.
    """
    from .plots import rate_figure, trajectory_figure

    scn = scenario_name if isinstance(scenario_name, Scenario) else load_scenario(scenario_name)
    users = eval_users(scn, 1, seed)
    opt_j, opt_q = optimal_returns(scn, users)
    trajs, rates, returns = {"optimal": opt_q[0]}, {}, {"optimal": float(opt_j[0])}
    from .evaluate import OptimalReplay
    ro = rollout(OptimalReplay(opt_q, scn.max_step), scn, users, seed)
    rates["optimal"] = ro.rewards[0]
    other = []     # policies flown under another spec than their label (dpg:two-stage)
    for name in policies:
        spec = (policy_specs or {}).get(name, name)
        if spec != name:
            other.append(f"{name} = {spec}")
        ro = rollout(make_policy(spec, scn, seed), scn, users, seed)
        trajs[name], rates[name], returns[name] = (ro.trajectories[0], ro.rewards[0],
                                                   float(ro.returns[0]))
    switch = scn.mobility.switch_slot if scn.mobility.model == "two_stage" else None
    start = scn.start if users.starts is None else users.starts[0]     # start: uniform draws it
    label = f"{title} (seed {seed}{''.join('; ' + o for o in other)})"
    trajectory_figure(out / f"{stem}.{fmt}", label, trajs, users.tracks[0], start, scn.area,
                      returns, switch)
    rate_figure(out / f"{stem}_rate.{fmt}", f"{title}: per-slot sum rate", rates)
    return returns


def _add(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=out_dir,
                   help="output folder (default: a new figures-<time> folder here)")
    p.add_argument("--seed", type=seed_int, default=1,
                   help="episode seed (the same users for every policy; default 1)")
    p.add_argument("--policy", default="dpg", type=_dpg_spec,
                   help="learned policy: dpg (the shipped ones: per scenario where there is one, "
                        "else the default), dpg:PATH or dpg:NAME")
    p.add_argument("--scenario", type=_scenario_given, action="append", default=[], metavar="S",
                   help="your own scenario (a YAML/JSON file or a built-in name; repeatable): "
                        "its trajectory, rate and RSS-map figures instead of Figs. 3-5")
    p.add_argument("--format", choices=FORMATS, default="png",
                   help="file format of the figures: png (120 dpi), or pdf / svg (vector, for a "
                        "paper); default png")
    p.add_argument("--run", action="append", default=[], metavar="DIR",
                   help="training run folder(s) (uav-rl train --out DIR: curve.json, curve.csv) "
                        "for the learning-curve figure (repeatable)")


def _scenario_given(text: str) -> tuple[str, Scenario]:
    """Argparse type: (the argument as given, its scenario): files may share a `name`."""
    return text, scenario_arg(text)


def _dpg_spec(text: str) -> str:
    """Argparse type: dpg, dpg:PATH or dpg:NAME (the figures draw a learned policy beside es)."""
    try:
        return check_dpg_spec(text, "the figures draw a learned policy beside es (uav-rl eval "
                                    f"--policy {text} scores any policy)")
    except PolicySpecError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


FORMATS = ("png", "pdf", "svg")


def _stem(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name) or "scenario"


CURVE_KEYS = ("episodes", "wall_s", "val_mean_ratio")
"""What the learning-curve figure reads from every row of a run's curve.json."""


def _number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _read_run(run: str, path: Path) -> tuple[dict, list]:
    """Return (config, curve rows) of a training run's curve.json; CliError if unusable."""
    try:
        data = json.loads(path.read_text())
        cfg, rows = data.get("config", {}), data["curve"]
        if not isinstance(cfg, dict):
            raise ValueError("'config' must be a mapping")
        # val_score is optional (older runs lack it: then no margin figure), but numeric
        if not isinstance(rows, list) or not all(
                isinstance(r, dict) and all(_number(r.get(k)) for k in CURVE_KEYS)
                and _number(r.get("val_score", 0.0)) for r in rows):
            raise ValueError(f"'curve' must be a list of rows with numeric "
                             f"{', '.join(CURVE_KEYS)} (and val_score)")
        cfg = dict(cfg, name=str(cfg.get("name", Path(run).name)))
    except (OSError, ValueError, KeyError, AttributeError, RecursionError) as e:
        raise CliError(f"--run {run!r}: unreadable curve.json ({e})") from None
    return cfg, rows


def _run(args) -> int:
    from .plots import learning_curve_figure, margin_curve_figure

    fmt = args.format
    runs = []
    for run in args.run:        # read and checked before any work, so a typo costs nothing
        p = Path(run) / "curve.json"
        if not p.is_file():
            raise CliError(f"--run {run!r}: no curve.json there (a training run folder has "
                           "curve.json and curve.csv; train one with uav-rl train --out DIR)")
        runs.append((run, _read_run(run, p)))
    out = Path(args.out or f"figures-{datetime.now():%Y%m%d-%H%M%S}")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CliError(f"--out {str(out)!r}: cannot create the folder: "
                       f"{e.strerror or e}") from None
    summary, flown = {}, {}     # flown: scenario -> the dpg spec flown, where not plain dpg
    try:
        from .learner.agent import scenario_policy_path
    except ImportError:
        def scenario_policy_path(_name):
            return None
    from .channel_map import rss_map_figure
    if args.scenario:
        given, stems = [own.name for _, own in args.scenario], set()
        for i, (text, own) in enumerate(args.scenario, 1):
            # Files that share a `name` (a copy with one field changed) are each named by the
            # argument too, as runs of one config are below, so that none overwrites another.
            label = own.name if given.count(own.name) == 1 else f"{own.name} [{text}]"
            stem = _stem(own.name if label == own.name else f"{own.name}_{Path(text).stem}")
            if stem in stems or label in summary:          # the same argument twice
                label, stem = f"{label} ({i})", f"{stem}_{i}"
            stems.add(stem)
            summary[label] = scenario_figures(out, own, stem, label, args.seed,
                                              policy_specs={"dpg": args.policy}, fmt=fmt)
            if args.policy != "dpg":
                flown[label] = args.policy
            # Its own large-scale channel beside the paper's path loss.
            rss_map_figure(out / f"{stem}_rss_map.{fmt}", own, args.seed, channel_params={})
    else:
        for stem, scn, title in FIGURES:
            # dpg alone: the policy trained on this scenario where one is shipped (uav-rl demo).
            spec = (f"dpg:{scn}" if args.policy == "dpg" and scenario_policy_path(scn)
                    else args.policy)
            summary[scn] = scenario_figures(out, scn, stem, title, args.seed,
                                            policy_specs={"dpg": spec}, fmt=fmt)
            if spec != "dpg":
                flown[scn] = spec
        # A non-default channel, as the UAV meets it: the RSS map of one episode.
        rss_map_figure(out / f"rss_map_correlated_shadowing.{fmt}", "heterogeneous", args.seed)
    curves, margins = {}, {}
    names = [cfg["name"] for _, (cfg, _) in runs]
    for run, (cfg, rows) in runs:
        # Runs of one config (seeds, ablations) share its name: each is then named by its
        # folder, as given, so that none overwrites another in the figures.
        name = cfg["name"] if names.count(cfg["name"]) == 1 else f'{cfg["name"]} [{run}]'

        val = cfg.get("val_scenario", "?")
        val = "+".join(map(str, val)) if isinstance(val, list) else val
        family = cfg.get("val_family", 0)
        if isinstance(family, int) and family > 0:
            val += f"+{family} drawn"     # scenarios drawn from the training class
        curves[f'{name} ({val})'] = rows
        if cfg.get("val_select") == "margin_es" and all("val_score" in r for r in rows):
            margins[name] = rows
    if curves:
        learning_curve_figure(out / f"learning_curve.{fmt}", curves)
    for label, rows in margins.items():     # runs selected by their margin over a baseline
        margin_curve_figure(out / f"margin_{_stem(label)}.{fmt}", rows, label)
    (out / "figures.json").write_text(json.dumps(summary, indent=1))
    for scn, js in summary.items():
        opt = js["optimal"]
        label = {"dpg": flown[scn]} if scn in flown else {}
        # Significant digits, not places: a far map's J of 3e-5 is not 0.0000.
        print(f"{scn:14s} " + "  ".join(f"{label.get(k, k)} J={v:.5g} ({v / opt:.3f})"
                                        for k, v in js.items()))
    print(f"figures in {out}/")
    return 0


COMMAND = Subcommand(
    "figures",
    help="regenerate the paper's Figs. 3-5 and the learning curve (PNG, PDF or SVG)",
    description=(
        "Fly the learned policy, the extremum-seeking baselines (es and es_filtered) and the "
        "SCA optimum on one "
        "seeded episode of the homogeneous (Fig. 3), heterogeneous (Fig. 4) and two-stage "
        "mobile (Fig. 5) scenarios and draw the trajectories with the users and the start "
        "point, plus per-slot sum rates, and an RSS map of correlated shadowing; with\n"
        "--scenario FILE, the same for your own scenario (its RSS map on its own channel)\n"
        "instead; with --run, also the learning curve of training runs."),
    example="uav-rl figures --out figs --run runs/default --run runs/paper\n"
            "uav-rl figures --out figs --scenario my_users.yaml",
    add_arguments=_add,
    run=_run,
)
COMMANDS = (COMMAND,)
