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

"""`uav-rl demo`: the main job, end to end, in under two minutes.

For each scenario it starts recorder_node, policy_node (the shipped DPG policy: the one
trained on that scenario where the package has one, as for two-stage, else the default) and
sim_node as separate processes talking DDS (loopback only, a private domain id),
flies one lockstep episode, then reads the MCAP recording back like any analysis
would: the trajectory and J come from the bag, the SCA optimum is recomputed from the
recorded truth, and the extremum-seeking baseline is flown in-process on the same
users. It writes the bags, PNGs (trajectory vs optimal with the users; per-slot sum
rate of dpg, es, es_filtered and optimal) and summary.json under --out, and prints a table.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

import numpy as np

from .commands.common import CliError, Subcommand, out_dir, positive_float, seed_int
from .policy_registry import file_problem

DEMO_SCENARIOS = ("heterogeneous", "two-stage")


def _node(module: str, *ros_args: str) -> list[str]:
    # Through nodes.entry, as ros2 run starts a node: its signal handlers come before the imports.
    return [sys.executable, "-m", "uav_rl_ros.nodes.entry", module, "--ros-args", *ros_args]


def _stop(proc: subprocess.Popen, timeout: float = 10.0) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _exited_early(name: str, rc: int, log: Path) -> CliError:
    """Build the error for a node that exited before the episode ended: its last log line.

    A node's exit code 2 is a user error it has named (a bad checkpoint, a bad parameter),
    so the demo passes both on rather than blaming a timeout.
    """
    try:
        last = next((line.strip()
                     for line in reversed(log.read_text(errors="replace").splitlines())
                     if line.strip()), "")
    except OSError:
        last = ""
    said = f": {last}" if last else ""
    return CliError(f"{name}_node exited with code {rc} before the episode ended{said} "
                    f"(log: {log})", code=2 if rc == 2 else 1)


def output_stems(scenarios: list[str]) -> list[str]:
    """Return the file name (no suffix) of each scenario's outputs in the output folder.

    A built-in's name, a scenario file's stem: a file path as given would put the outputs
    next to the scenario file, not in --out. Repeated stems get -2, -3, ...
    """
    stems: list[str] = []
    for s in scenarios:
        base = Path(s).stem
        name, i = base, 2
        while name in stems:
            name, i = f"{base}-{i}", i + 1
        stems.append(name)
    return stems


def fly_recorded_episode(out: Path, scenario: str, seed: int, checkpoint: str, env: dict,
                         timeout: float, stem: str | None = None) -> Path:
    """Run recorder, policy and sim nodes for one episode; returns the MCAP path."""
    stem = stem or output_stems([scenario])[0]
    bag = out / f"{stem}.mcap"
    logs = {name: open(out / f"{stem}.{name}.log", "w")
            for name in ("recorder", "policy", "sim")}
    procs = {}
    try:
        procs["recorder"] = subprocess.Popen(
            _node("recorder_node", "-p", f"output:={bag}", "-p", "overwrite:=true"),
            env=env, stdout=logs["recorder"], stderr=subprocess.STDOUT)
        pol_args = ["-p", "policy:=dpg"] + (["-p", f"checkpoint:={checkpoint}"]
                                            if checkpoint else [])
        procs["policy"] = subprocess.Popen(_node("policy_node", *pol_args), env=env,
                                           stdout=logs["policy"], stderr=subprocess.STDOUT)
        # Give the recorder and the policy time to be discovered before the first slot.
        deadline = time.monotonic() + 10.0
        while not bag.exists() and time.monotonic() < deadline:
            if procs["recorder"].poll() is not None:
                break
            time.sleep(0.05)
        time.sleep(0.5)
        procs["sim"] = subprocess.Popen(
            _node("sim_node", "-p", f"scenario:={scenario}", "-p", f"seed:={seed}",
                  "-p", "episodes:=1", "-p", "slot_rate:=0.0", "-p", "exit_when_done:=true"),
            env=env, stdout=logs["sim"], stderr=subprocess.STDOUT)
        deadline = time.monotonic() + timeout
        while (rc := procs["sim"].poll()) is None:
            for name in ("policy", "recorder"):   # a helper that died cannot be waited out
                if procs[name].poll() is not None:
                    raise _exited_early(name, procs[name].returncode,
                                        out / f"{stem}.{name}.log")
            if time.monotonic() > deadline:
                raise CliError(f"demo: the {scenario} episode did not finish within {timeout:g} s "
                               f"(logs in {out})", code=1)
            time.sleep(0.05)
        for name in ("policy", "recorder"):
            if procs[name].poll() is not None:
                raise _exited_early(name, procs[name].returncode, out / f"{stem}.{name}.log")
        if rc != 0:
            raise CliError(f"demo: sim_node failed with exit code {rc} "
                           f"(see {out / f'{stem}.sim.log'})", code=1)
    finally:
        for p in procs.values():
            _stop(p)
        for f in logs.values():
            f.close()
    return bag


def analyse_bag(bag: Path, scenario: str, seed: int, out: Path, stem: str | None = None) -> dict:
    """J, trajectory and per-slot rates from the bag; optimal and es on the recorded truth.

    Scored as `uav-rl replay` scores the bag (and `uav-rl eval` the seed): the episode's own
    start, its large-scale channel rebuilt from the truth's draw record, and J the
    large-scale rate summed (the end event's return where the readings are noisy).
    """
    from .bag.tracking import read_tracking_run
    from .baselines import make_baseline
    from .commands.replay import episode_draw, episode_optimum, episode_return, truth_arrays
    from .evaluate import OptimalReplay, eval_users, rollout
    from .plots import rate_figure, trajectory_figure
    from .scenarios import UserDraw, load_scenario

    stem = stem or output_stems([scenario])[0]
    episodes = [e for e in read_tracking_run(bag) if e.complete]
    if not episodes:
        raise CliError(f"demo: {bag} holds no complete episode", code=1)
    ep = episodes[0]
    got = truth_arrays(ep)
    if got is None:
        raise CliError(f"demo: {bag} holds no usable truth record for its episode", code=1)
    scn, tracks, powers = got          # the recorded scenario, with the episode's start
    one = episode_draw(ep.truth, scn)  # its users, start and channel draw, from the seed
    if isinstance(one, str):
        # No draw record (nothing is drawn per episode on this channel): the users are the
        # recorded ones; they should be those of the seed.
        if scn.channel.needs_episode_draw:
            raise CliError(f"demo: {bag}: the episode's channel cannot be rebuilt ({one})",
                           code=1)
        given = load_scenario(scenario)
        expected = eval_users(given, 1, seed)
        # The start given, not left to the scenario: a recorded 'start: uniform' would draw
        # another one in the sim.
        one = UserDraw(tracks[None], powers[None], starts=np.asarray(scn.start, float)[None])
        same_users = bool(np.allclose(expected.tracks, one.tracks)
                          and np.allclose(expected.powers, one.powers)
                          and np.allclose(expected.start_points(given), one.starts))
    else:
        same_users = True
    users = one
    start = users.start_points(scn)[0]
    j_opt, q_opt, _, _ = episode_optimum(ep, scn, tracks, powers)
    opt = rollout(OptimalReplay(q_opt[None], scn.max_step), scn, users, seed)
    es = rollout(make_baseline("es", scn, seed), scn, users, seed)
    esf = rollout(make_baseline("es_filtered", scn, seed), scn, users, seed)
    pose = np.vstack([start, ep.pose[1:]])
    # The per-slot rate J sums: the readings where they are exact, else the flown path's
    # large-scale rate (noisy readings are not what J counts).
    dpg_rate = (ep.reward if scn.channel.is_deterministic else
                rollout(OptimalReplay(pose[None], scn.max_step), scn, users, seed).rewards[0])
    rewards = {"dpg": dpg_rate, "es": es.rewards[0], "es_filtered": esf.rewards[0],
               "optimal": opt.rewards[0]}
    j = {"dpg": float(episode_return(ep)), "es": float(es.returns[0]),
         "es_filtered": float(esf.returns[0]), "optimal": float(j_opt)}
    title = {"heterogeneous": "Fig. 4: heterogeneous users",
             "two-stage": "Fig. 5: two-stage mobile users",
             "homogeneous": "Fig. 3: homogeneous users"}.get(scenario, scenario)
    switch = scn.mobility.switch_slot if scn.mobility.model == "two_stage" else None
    traj_png = trajectory_figure(out / f"{stem}.png", f"{title}, flown over DDS (seed {seed})",
                                 {"optimal": q_opt, "dpg": pose, "es": es.trajectories[0],
                                  "es_filtered": esf.trajectories[0]}, tracks,
                                 start, scn.area, j, switch)
    rate_png = rate_figure(out / f"{stem}_rate.png", f"{title}: per-slot sum rate", rewards)
    return {"scenario": scenario, "seed": seed, "bag": str(bag), "slots": int(len(ep.slot) - 1),
            "users_match_eval_seed": same_users, "end_event_return": ep.ret,
            "policies": {name: {"return": j[name], "ratio": j[name] / j["optimal"]} for name in j},
            "figures": [str(traj_png), str(rate_png)]}


def _add(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=out_dir,
                   help="output folder (default: a new demo-<time> folder in the current "
                        "directory)")
    p.add_argument("--policy", default="dpg",
                   help="dpg (the shipped policies: per scenario where there is one, else the "
                        "default), dpg:PATH (any checkpoint) or dpg:NAME (one shipped policy "
                        "for all)")
    p.add_argument("--seed", type=seed_int, default=1,
                   help="episode seed (users drawn as by uav-rl eval --seed)")
    p.add_argument("--scenario", action="append",
                   help=f"scenario(s) to fly (default: {', '.join(DEMO_SCENARIOS)})")
    p.add_argument("--timeout", type=positive_float, default=90.0,
                   help="seconds allowed per episode")


def results_table(results: list) -> str:
    """Format the demo's table: scenario, policy, J and J / J optimal per policy flown.

    Columns are as wide as their longest entry (a scenario file's path, a dpg:FILE policy).
    """
    def label(r, pol):    # dpg as flown: dpg:two-stage is the README's other column
        return r.get("flown", pol) if pol == "dpg" else pol
    ws = max([14] + [len(str(r["scenario"])) for r in results])
    wp = max([8] + [len(label(r, p)) for r in results for p in r["policies"]])
    lines = [f"{'scenario':{ws}s} {'policy':{wp}s} {'J':>8s} {'J/J_opt':>8s}"]
    for r in results:
        for pol, v in r["policies"].items():
            lines.append(f"{str(r['scenario']):{ws}s} {label(r, pol):{wp}s} "
                         f"{v['return']:8.4f} {v['ratio']:8.4f}")
    return "\n".join(lines)


def _run(args) -> int:
    from .scenarios import load_scenario
    from .transport.testing import claim_domain_id, loopback_env

    from .learner.agent import resolve_checkpoint, scenario_policy_path, shipped_policy_names

    name, _, path = args.policy.partition(":")
    if name != "dpg":
        raise CliError(f"--policy: expected dpg, dpg:PATH or dpg:NAME, got {args.policy!r}")
    path = resolve_checkpoint(path)
    why = file_problem(path) if path else None
    if why:
        raise CliError(f"--policy: checkpoint {path!r}: {why} (shipped policies: "
                       f"{', '.join(shipped_policy_names())})")
    if path:   # a file that is no checkpoint is one line now, not three processes started
        from .learner.checkpoint import CheckpointError, checkpoint_config, read_checkpoint
        try:
            checkpoint_config(read_checkpoint(path)[1], path)
        except CheckpointError as e:
            raise CliError(f"--policy: {' '.join(str(e).split())}") from None
    scenarios = args.scenario or list(DEMO_SCENARIOS)
    for s in scenarios:
        load_scenario(s)          # a bad name is a one-line error before anything starts
    out = Path(args.out or f"demo-{datetime.now():%Y%m%d-%H%M%S}")
    out.mkdir(parents=True, exist_ok=True)
    env = loopback_env(claim_domain_id(150, 230))
    env.setdefault("UAV_RL_PROGRESS", "0")
    results = []
    t0 = time.monotonic()
    for s, stem in zip(scenarios, output_stems(scenarios)):
        own = None if path else scenario_policy_path(s)   # the policy trained on this scenario
        ckpt = os.path.abspath(path) if path else str(own or "")
        which = Path(ckpt).name if ckpt else "default.safetensors"
        print(f"flying {s} with {which} (sim_node + policy_node + recorder_node over DDS) ...",
              file=sys.stderr, flush=True)
        bag = fly_recorded_episode(out, s, args.seed, ckpt, env, args.timeout, stem)
        results.append(analyse_bag(bag, s, args.seed, out, stem))
        results[-1]["flown"] = (args.policy if path else f"dpg:{s}" if own else "dpg")
    summary = {"seed": args.seed, "policy": args.policy, "wall_s": round(time.monotonic() - t0, 1),
               "results": results}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(results_table(results))
    print(f"(one episode per scenario, seed {args.seed}; the README's table is the mean of 200)")
    print(f"\nrecordings (MCAP, ros2 bag compatible): {', '.join(r['bag'] for r in results)}")
    print(f"figures: {', '.join(f for r in results for f in r['figures'])}")
    print(f"summary: {out / 'summary.json'}  ({summary['wall_s']:.0f} s)")
    return 0


COMMAND = Subcommand(
    "demo",
    help="fly the shipped policy over DDS, record MCAP, draw the paper's figures",
    description=__doc__.split("\n\n", 1)[1].replace("\n", " "),
    example="uav-rl demo\nuav-rl demo --out demo --scenario heterogeneous --seed 3\n"
            "uav-rl demo --policy dpg:runs/default/policy.safetensors",
    add_arguments=_add,
    run=_run,
)
COMMANDS = (COMMAND,)
