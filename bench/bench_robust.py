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

"""The robustness suite: the shipped default off its training map, beside every baseline.

    python bench/bench_robust.py [--episodes 100] [--seed 1] [--policy dpg] [--only NAME ...]
                                 [--out docs/robust.json]

Each case is a scenario (a built-in one with fields changed, or one of the 8 symmetries
of the square applied to a paper scenario's start and users). For each, the users of
`--episodes` seeded episodes are drawn once, their SCA optima solved once, and dpg, es,
es_filtered, oracle, hover and random fly exactly those episodes. It prints one markdown
row per case (mean and p05 of J / J optimal, and the paired dpg - es_filtered mean with
its standard error) and writes everything to JSON.

The suite is a sample of the class the default is trained on (learner/family.py), not
the list it was tuned on: every case says why it is in it.
"""
from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from uav_rl_ros.cli import OneLineParser
from uav_rl_ros.baselines import make_baseline
from uav_rl_ros.commands.common import unwritable
from uav_rl_ros.evaluate import eval_users, optimal_returns, rollout
from uav_rl_ros.learner.agent import load_agent, resolve_checkpoint, shipped_policy_path
from uav_rl_ros.learner.checkpoint import CheckpointError
from uav_rl_ros.policy_registry import PolicySpecError, check_dpg_spec, make_policy
from uav_rl_ros.scenarios import ScenarioError, config_dir, scenario_from_dict
from uav_rl_ros.symmetry import SYMMETRIES, map_episode

POLICIES = ("dpg", "es", "es_filtered", "oracle", "hover", "random")
DOCS_JSON = "docs/robust.json"


def base(name: str) -> dict:
    return yaml.safe_load((config_dir() / f"scenario_{name}.yaml").read_text())


def merge(d: dict, over: dict) -> dict:
    out = copy.deepcopy(d)
    if "shadowing" in over.get("channel", {}):
        out.get("channel", {}).pop("shadowing_std_db", None)   # the i.i.d. option; one of the two
    for k, v in over.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def scaled(d: dict, s: float) -> dict:
    """Scenario dict `d` with every length times s and every SNR kept (symmetry.scale_episode)."""
    def box(b):
        return [[v * s for v in axis] for axis in b]
    return merge(d, {"area": box(d["area"]), "start": [v * s for v in d["start"]],
                     "altitude": d["altitude"] * s, "max_step": d["max_step"] * s,
                     "ref_gain_db": d["ref_gain_db"]
                     + 10 * d["path_loss_exponent"] * float(np.log10(s)),
                     "users": {"region": box(d["users"]["region"])}})


def case(name, why, scenario, symmetry=None, counts=None):
    return {"name": name, "why": why, "scenario": scenario, "symmetry": symmetry, "counts": counts}


def suite() -> list[dict]:
    het, anyw = base("heterogeneous"), base("anywhere")
    cases = []
    for paper in ("homogeneous", "heterogeneous", "two-stage"):
        for sym in SYMMETRIES:
            cases.append(case(f"{paper}/{sym}",
                              "the physics is the same under every symmetry of the map; "
                              "a policy that learned 'fly north-east' is not", base(paper), sym))
    cases += [
        case("start_anywhere", "any start with users anywhere: no preferred heading to learn",
             merge(anyw, {"start": "uniform"})),
        *[case(f"K{k}", "the state must not depend on how many users share the channel",
               merge(anyw, {"users": {"count": k}})) for k in (1, 5, 15, 50, 100)],
        case("K_varies", "K changes between episodes (blocks of K = 1, 5, 15, 50, 100)", anyw,
             counts=[1, 5, 15, 50, 100]),
        *[case(f"spread{s}dB", "unknown, unequal powers pull the optimum off the centroid",
               merge(anyw, {"users": {"powers": {"low_db": -s, "high_db": 0.0}}}))
          for s in (0, 10, 20)],
        *[case(f"clusters{c}", "several groups: the optimum lies between them, not on one",
               merge(anyw, {"users": {"clusters": c, "cluster": 15}})) for c in (2, 3)],
        *[case(f"waypoint{v}", "users that keep moving: the peak drifts during the episode",
               merge(anyw, {"mobility": {"model": "random_waypoint", "speed": v, "pause": 5}}))
          for v in (0.5, 1.0)],
        *[case(f"rss_noise{s}dB",
               "RSS readings with receiver error: the policy must filter, not amplify",
               merge(het, {"channel": {"rss_noise_std_db": s}})) for s in (0.5, 1.0, 3.0)],
        *[case(f"rate_noise{int(r * 100)}pct",
               "noise on the reported sum rate, the reading the policy climbs (a clean RSS "
               "can filter it)",
               merge(het, {"channel": {"rate_noise_std_rel": r}})) for r in (0.02, 0.05)],
        *[case(f"both_noisy{s:g}dB_{int(r * 100)}pct",
               "both readings noisy, as a real receiver's are: neither can filter the other, "
               "so the fit climbs a noisy rate (the approach's heading is what it costs)",
               merge(het, {"channel": {"rss_noise_std_db": s, "rate_noise_std_rel": r}}))
          for s, r in ((0.5, 0.02), (1.0, 0.05))],
        *[case(f"shadow{s}dB_{d}m",
               "spatially correlated shadowing: a rugged map with local peaks",
               merge(het, {"channel": {"shadowing": {"model": "correlated", "std_db": s,
                                                     "decorrelation_m": d}}}))
          for s in (4, 8) for d in (20, 50)],
        *[case(f"los_{env}",
               "elevation-dependent LoS probability: the gain is no longer a power of distance",
               merge(het, {"channel": {"los": {"model": "realised", "environment": env}}}))
          for env in ("suburban", "urban", "dense_urban", "high_rise")],
        *[case(f"fading_M{m}",
               "Rayleigh fading averaged over M pilots: reading noise as a receiver has it",
               merge(het, {"channel": {"fading": "rayleigh", "fading_samples": m}}))
          for m in (10, 100)],
        *[case(f"altitude{h}", "a flatter map: smaller gradients, slower to find the peak",
               merge(het, {"altitude": h})) for h in (50, 100)],
        *[case(f"pathloss{b}", "a steeper path loss: a different shape of the map",
               merge(het, {"path_loss_exponent": b})) for b in (2.5, 3.0)],
        *[case(f"horizon{t}", "a shorter or longer mission than the paper's 75 slots",
               merge(het, {"horizon": t})) for t in (50, 150)],
        *[case(f"scale{s:g}", "the same map in other units (x10: a 1 km area at 300 m, 20 m "
               "per slot): a step tuned in metres would not fly it", scaled(het, s))
          for s in (0.25, 10.0)],
    ]
    return cases


def make(policy: str, scn, spec: str):
    if policy == "dpg":
        return make_policy(spec, scn, 0)
    return make_baseline(policy, scn, seed=0)


def run_case(c: dict, episodes: int, seed: int, spec: str, opt_cache: dict) -> dict:
    data = dict(c["scenario"], name=c["name"])
    counts = c["counts"] or [None]
    per = {p: [] for p in POLICIES}
    opts = []
    blocks = np.array_split(np.arange(episodes), len(counts))
    for k, idx in zip(counts, blocks):
        scn = scenario_from_dict(merge(data, {"users": {"count": k}}) if k else data)
        users = eval_users(scn, len(idx), seed + (k or 0))
        key = (json.dumps(c["scenario"], sort_keys=True), k)
        if key not in opt_cache:
            opt_cache[key] = optimal_returns(scn, users)[0]
        opt = opt_cache[key]     # an isometry of the map leaves every optimum unchanged
        if c["symmetry"]:
            scn, users = map_episode(c["symmetry"], scn, users)
        for p in POLICIES:
            per[p].append(rollout(make(p, scn, spec), scn, users, seed).returns / opt)
        opts.append(opt)
    ratios = {p: np.concatenate(v) for p, v in per.items()}
    d = ratios["dpg"] - ratios["es_filtered"]
    row = {"case": c["name"], "why": c["why"], "episodes": int(d.size),
           "optimal_mean_return": float(np.concatenate(opts).mean()),
           "dpg_minus_es_filtered": float(d.mean()),
           "dpg_minus_es_filtered_se": float(d.std(ddof=1) / np.sqrt(d.size)),
           "dpg_minus_es": float((ratios["dpg"] - ratios["es"]).mean())}
    for p, r in ratios.items():
        row[p] = {"mean": float(r.mean()), "p05": float(np.percentile(r, 5))}
    return row


GROUPS = (("homogeneous/", "homogeneous, {n} symmetries"),
          ("heterogeneous/", "heterogeneous, {n} symmetries"),
          ("two-stage/", "two-stage, {n} symmetries"), ("start_", "random start, users anywhere"),
          ("K", "K = 1 ... 100, and varying"), ("spread", "power spread 0 / 10 / 20 dB"),
          ("clusters", "2 and 3 clusters"), ("waypoint", "random waypoint 0.5 / 1 m per slot"),
          ("rss_noise", "RSS noise 0.5 / 1 / 3 dB"),
          ("rate_noise", "sum-rate noise 2 / 5 %"),
          ("both_noisy", "both noisy: RSS 0.5 dB + rate 2 %, 1 dB + 5 %"),
          ("shadow", "correlated shadowing 4 / 8 dB, 20 / 50 m"),
          ("los_", "LoS/NLoS: suburban ... high-rise"),
          ("fading", "Rayleigh averaged over M = 10 / 100"),
          ("altitude", "altitude 50 / 100 m"), ("pathloss", "path-loss exponent 2.5 / 3"),
          ("horizon", "horizon 50 / 150"), ("scale", "the map in other units, x0.25 / x10"))


def compact_table(rows: list[dict]) -> str:
    """One line per group of cases: the range of each policy's mean ratio and the verdicts."""
    lines = ["| cases | n | dpg | es | es_filtered | oracle | dpg vs es_filtered |",
             "|---|---|---|---|---|---|---|"]
    for prefix, label in GROUPS:
        grp = [r for r in rows if r["case"].startswith(prefix)]
        if not grp:
            continue

        def rng(p):
            lo, hi = (f"{f([r[p]['mean'] for r in grp]):.3f}" for f in (min, max))
            return lo if lo == hi else f"{lo}-{hi}"
        verdicts = [verdict(r) for r in grp]
        counts = ", ".join(f"{verdicts.count(v)} {v}" for v in ("above", "tie", "BELOW")
                           if verdicts.count(v))
        # the count flown: --only may pick fewer than the 8 symmetries
        shown = label.format(n=len(grp))
        if len(grp) == 1:
            shown = shown.replace(" symmetries", " symmetry")
        lines.append(f"| {shown} | {len(grp)} | {rng('dpg')} | {rng('es')} | "
                     f"{rng('es_filtered')} | {rng('oracle')} | {counts} |")
    return "\n".join(lines)


def markdown(rows: list[dict], skipped: list[dict], a) -> str:
    """docs/robustness.md: the compact table, then every case with its figures and reason."""
    out = ["# The robustness suite\n",
           f"`python bench/bench_robust.py --episodes {a.episodes} --seed {a.seed} "
           f"--policy {a.policy} --markdown docs/robustness.md` (this file and "
           f"`docs/robust.json`). J / J optimal, mean (p05) over {a.episodes} seeded episodes "
           "per case, every policy on the same episodes; `dpg - es_filtered` is paired per "
           "episode, with its standard error; 'tie' is within one standard error. The "
           "yardstick on channels the SCA cannot model (shadowing, LoS) is explained in "
           "channels.md; a ratio above 1 is possible there.\n",
           compact_table(rows), "",
           "| case | dpg | es | es_filtered | oracle | hover | random "
           "| dpg - es_filtered (s.e.) | | why it is in the suite |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        cells = " | ".join(f"{r[p]['mean']:.3f} ({r[p]['p05']:.3f})" for p in POLICIES)
        out.append(f"| {r['case']} | {cells} | {r['dpg_minus_es_filtered']:+.4f} "
                   f"({r['dpg_minus_es_filtered_se']:.4f}) | {verdict(r)} | {r['why']} |")
    for sk in skipped:
        out.append(f"| {sk['case']} | skipped: {sk['why']} |")
    return "\n".join(out) + "\n"


def verdict(row: dict) -> str:
    d, se = row["dpg_minus_es_filtered"], row["dpg_minus_es_filtered_se"]
    return "above" if d > se else ("tie" if d >= -se else "BELOW")


def main(argv=None) -> int:
    ap = OneLineParser(description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--policy", default="dpg",
                    help="the learned policy: dpg (shipped default), dpg:PATH or dpg:NAME")
    ap.add_argument("--only", nargs="*", help="case names, or prefixes ending in '/' or '*'")
    ap.add_argument("--out", help=f"JSON results (default: {DOCS_JSON} for the documented run, "
                                  "--episodes 100 --seed 1 --policy dpg over every case; "
                                  "nothing for any other run)")
    ap.add_argument("--markdown",
                    help="also write the per-case table, with why each case is in, here")
    a = ap.parse_args(argv)
    if a.episodes < 2 or a.seed < 0:
        print(f"bench_robust: --episodes must be >= 2 and --seed >= 0, got {a.episodes}, {a.seed}",
              file=sys.stderr)
        return 2
    try:
        spec = check_dpg_spec(a.policy, "the suite compares a learned policy with the "
                                        "baselines")
        # Read it now, so a damaged file is one line before any case runs (a checkpoint for
        # one K is skipped case by case instead).
        load_agent(resolve_checkpoint(spec.partition(":")[2]) or shipped_policy_path())
    except (PolicySpecError, CheckpointError) as e:
        print(f"bench_robust: {e}", file=sys.stderr)
        return 2
    cases = suite()
    if a.only is not None:
        def wanted(c, o):
            return c["name"] == o or (o.endswith(("/", "*"))
                                      and c["name"].startswith(o.rstrip("*")))
        unknown = [o for o in a.only if not any(wanted(c, o) for c in cases)]
        if unknown or not a.only:
            print(f"bench_robust: --only {' '.join(unknown) or '(nothing)'}: no such case "
                  f"(names: {', '.join(c['name'] for c in cases)})", file=sys.stderr)
            return 2
        cases = [c for c in cases if any(wanted(c, o) for o in a.only)]
    for c in cases:
        if len(c["counts"] or ()) > a.episodes:
            print(f"bench_robust: --episodes {a.episodes}: case {c['name']} flies one block of "
                  f"episodes per K ({len(c['counts'])} of them); give at least that many",
                  file=sys.stderr)
            return 2
    for flag, path in (("--out", a.out), ("--markdown", a.markdown)):
        # Checked now: a suite of many minutes must not end in a path it cannot write.
        why = path and ("is a directory" if Path(path).is_dir() else unwritable(path))
        if why:
            print(f"bench_robust: {flag} {path!r}: {why}", file=sys.stderr)
            return 2
    rows, skipped, cache = [], [], {}
    print(f"{len(cases)} cases, {a.episodes} episodes each, seed {a.seed}, policy {a.policy}")
    print("| case | dpg | es | es_filtered | oracle | hover | random "
          "| dpg - es_filtered (s.e.) | |")
    print("|---|---|---|---|---|---|---|---|---|")
    t0 = time.perf_counter()
    for c in cases:
        try:
            row = run_case(c, a.episodes, a.seed, a.policy, cache)
        except (ScenarioError, PolicySpecError) as e:
            skipped.append({"case": c["name"], "why": str(e)})
            print(f"| {c['name']} | skipped: {e} |", flush=True)
            continue
        rows.append(row)
        cells = " | ".join(f"{row[p]['mean']:.3f} ({row[p]['p05']:.3f})" for p in POLICIES)
        print(f"| {c['name']} | {cells} | {row['dpg_minus_es_filtered']:+.4f} "
              f"({row['dpg_minus_es_filtered_se']:.4f}) | {verdict(row)} |", flush=True)
    below = [r["case"] for r in rows if verdict(r) == "BELOW"]
    summary = {"cases": len(rows), "skipped": len(skipped), "below_es_filtered": below,
               "wall_s": round(time.perf_counter() - t0, 1)}
    print(f"\n{len(rows)} cases run, {len(skipped)} skipped; "
          f"dpg below es_filtered (beyond one s.e.) on: {', '.join(below) or 'none'}")
    print("\n" + compact_table(rows))
    documented = a.only is None and (a.episodes, a.seed, a.policy) == (100, 1, "dpg")
    if a.out or documented:
        out = Path(a.out or DOCS_JSON)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps({"episodes": a.episodes, "seed": a.seed, "policy": a.policy,
                                   "summary": summary, "rows": rows, "skipped": skipped},
                                  indent=1))
        print(f"wrote {out}")
    else:
        # A partial or other run must not replace the documented results.
        print(f"not written to {DOCS_JSON} (not the documented run); --out FILE keeps it")
    if a.markdown:
        Path(a.markdown).write_text(markdown(rows, skipped, a))
        print(f"wrote {a.markdown}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
