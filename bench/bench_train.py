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

"""Learning speed: our DPG/TD3 trainer against Stable-Baselines3 TD3 on the same environment.

Every learner gets the same wall-clock training budget on one CPU thread and is judged by the
same yardstick, the trainer's validation: the mean ratio J / J_optimal over the fixed 32
heterogeneous episodes drawn with VAL_SEED, flown by `evaluate.rollout`. Validation runs every
--val-every-s seconds of training and its time is not counted on any learner's clock (each
learner's clock stops while it is validated), nor is building the networks or solving the
optima of the validation set.

Rows:
- ours (forward init): `learner.train.Trainer` with --config (config/train_pooled_best.yaml, the
  earlier default: a plain MLP actor, as SB3's; the shipped default's actor is a residual on
  es_filtered and flies 0.99 before it learns anything), whose actor
  starts out climbing the fitted RSS gradient, so it may clear 0.95 before learning anything;
- ours (random init): the same with actor_init='random' (what a learner has to learn from);
- sb3 TD3 defaults: TD3('MlpPolicy', env) with every SB3 default (no action noise, 400-300 nets);
- sb3 TD3 matched: what our learner is given -- num_envs episodes at once
  (`env.UavTrackingVectorEnv` through `env.to_sb3`), its reward transform (log_diff x
  reward_scale, `dpg.learning_reward`), hidden sizes, batch, learning rates (actor and critic
  apart), gamma, tau, policy delay, target noise, learning_starts, Gaussian exploration std
  and updates per batched step;
- paper (--paper): config/train_paper.yaml for its full episode budget (or --paper-budget).

The SB3 learners train on `<train scenario>` (the config's first train_scenarios entry) with the
config's state and window; sb3 TD3 defaults on `env.UavTrackingEnv`, one episode at a time and
the raw sum rate as reward, as a user would start. Ours trains on its scenario family or list
(and sees what the gymnasium env does not offer: K drawn per batch, the mid-episode
relocations of relocate_prob). Until this bench gave SB3 the learner's reward and batching, the
matched row learnt from the raw rate, one episode at a time, which made ours look >= 10x faster.
Budgets are not stopped mid-step: ours checks its clock after each batch of episodes.

    .venv/bin/python bench/bench_train.py --budget-min 10 [--seed 0] [--only ours,sb3] [--paper]
"""
from __future__ import annotations

import json
import math
import os
import platform
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from uav_rl_ros.cli import OneLineParser
from uav_rl_ros.baselines import Policy
from uav_rl_ros.env import UavTrackingEnv, UavTrackingVectorEnv, to_sb3
from uav_rl_ros.evaluate import eval_users, optimal_returns, rollout
from uav_rl_ros.features import DifferenceWindow
from uav_rl_ros.learner.agent import DpgPolicy
from uav_rl_ros.learner.config import ConfigError, TrainConfig
from uav_rl_ros.learner.dpg import learning_reward
from uav_rl_ros.learner.networks import to_move
from uav_rl_ros.learner.train import VAL_SEED, Trainer
from uav_rl_ros.scenarios import load_scenario

REPO = Path(__file__).resolve().parents[1]
TARGET = 0.95
THREADS = 1
BENCH_SCENARIO = "heterogeneous"
LEARNERS = ("ours-forward", "ours-random", "sb3-default", "sb3-matched", "paper")
GROUPS = {"ours": ("ours-forward", "ours-random"), "sb3": ("sb3-default", "sb3-matched"),
          "all": LEARNERS[:4]}
LABELS = {"ours-forward": "ours (forward init)", "ours-random": "ours (random init)",
          "sb3-default": "sb3 TD3 defaults", "sb3-matched": "sb3 TD3 matched",
          "paper": "paper config"}


def say(*a) -> None:
    print(*a, flush=True)


class Validator:
    """The trainer's validation set, flown by any Policy.

    Its optima are solved once and cached on disk.
    """

    def __init__(self, cfg: TrainConfig):
        self.scenario = load_scenario(cfg.val_scenario)
        self.users = eval_users(self.scenario, cfg.val_episodes, VAL_SEED)
        self.optimal, _ = optimal_returns(self.scenario, self.users)

    def __call__(self, policy: Policy) -> tuple[float, float]:
        r = rollout(policy, self.scenario, self.users, VAL_SEED).returns / self.optimal
        return float(r.mean()), float(np.percentile(r, 5))


class Curve:
    """(training seconds, validation ratio) points plus the time validation took off the clock."""

    def __init__(self, label: str):
        self.label = label
        self.rows: list[dict] = []
        self.val_s = 0.0

    def add(self, wall_s, env_steps, updates, validate) -> dict:
        t = time.monotonic()
        vm, vp = validate()
        self.val_s += time.monotonic() - t
        row = {"wall_s": round(wall_s, 2), "env_steps": int(env_steps), "updates": int(updates),
               "val_mean_ratio": vm, "val_p05_ratio": vp}
        self.rows.append(row)
        say(f"  [{self.label}] {wall_s:7.1f} s  steps {env_steps:8d}  updates {updates:7d}  "
            f"val ratio {vm:.4f} (p05 {vp:.4f})")
        return row


def summarise(curve: Curve, wall_s: float, env_steps: int, updates: int, extra: dict) -> dict:
    hit = next((r for r in curve.rows
                if np.isfinite(r["val_mean_ratio"]) and r["val_mean_ratio"] >= TARGET), None)
    final = curve.rows[-1]
    return {"learner": curve.label, "time_to_target_s": None if hit is None else hit["wall_s"],
            "initial_val_mean_ratio": curve.rows[0]["val_mean_ratio"],
            "final_val_mean_ratio": final["val_mean_ratio"],
            "final_val_p05_ratio": final["val_p05_ratio"],
            "best_val_mean_ratio": max(r["val_mean_ratio"] for r in curve.rows),
            "train_wall_s": round(wall_s, 2), "validation_s_excluded": round(curve.val_s, 2),
            "env_steps": int(env_steps), "updates": int(updates),
            "env_steps_per_s": env_steps / wall_s if wall_s > 0 else float("nan"),
            "updates_per_s": updates / wall_s if wall_s > 0 else float("nan"),
            "torch_threads": torch.get_num_threads(), **extra, "curve": curve.rows}


# ---------------------------------------------------------------------------- ours

def run_ours(label: str, cfg: TrainConfig, budget_s: float, val_every_s: float,
             check: Validator | None) -> dict:
    """Trainer.run_batch / Trainer.validate under a clock that stops while validating.

    (Trainer.train() itself counts validation and checkpoint writing in its wall_s.)
    """
    torch.set_num_threads(THREADS)
    with tempfile.TemporaryDirectory() as tmp:
        tr = Trainer(cfg, tmp, log=lambda *a: None, show_progress=False)
        torch.set_num_threads(THREADS)
        curve = Curve(label)
        curve.add(0.0, 0, 0, tr.validate)
        if check is not None:
            # The yardstick the SB3 rows use must be the trainer's own:
            # same users, same optima, same rollout.
            vm, _ = check(DpgPolicy(tr.agent, check.scenario.horizon,
                                    check.scenario.max_step, VAL_SEED))
            if vm != curve.rows[0]["val_mean_ratio"]:
                raise SystemExit(f"bench validator disagrees with Trainer.validate: {vm} != "
                                 f"{curve.rows[0]['val_mean_ratio']}")
        clock, last_val, steps = 0.0, 0.0, 0
        while tr.episodes < cfg.episodes and clock < budget_s:
            steps += cfg.num_envs * tr.scenarios[tr.batches % len(tr.scenarios)].horizon
            t = time.monotonic()
            tr.run_batch()
            clock += time.monotonic() - t
            if clock - last_val >= val_every_s:
                curve.add(clock, steps, tr.agent.updates, tr.validate)
                last_val = clock
        if curve.rows[-1]["wall_s"] != round(clock, 2):
            curve.add(clock, steps, tr.agent.updates, tr.validate)
        return summarise(curve, clock, steps, tr.agent.updates,
                         {"episodes": tr.episodes, "config": cfg.to_dict()})


# ---------------------------------------------------------------------------- Stable-Baselines3

class Sb3Policy(Policy):
    """An SB3 model behind the Policy interface, seeing exactly what UavTrackingEnv shows it."""

    name = "sb3"

    def __init__(self, model, state: str, window: int, scenario):
        super().__init__(scenario.max_step)
        self.model, self.state, self.horizon = model, state, scenario.horizon
        self.area = scenario.area
        self.win = DifferenceWindow(window)

    def act(self, obs, truth=None):
        # As env._Core.observe builds it (the 'robust' state needs the rate and the start).
        if obs.slot == 0:
            self.win.reset(obs.rss_dbw, obs.reward)
        else:
            self.win.push(obs.rss_dbw, obs.last_move, obs.reward)
        s, frame = self.win.state(self.state, self.horizon, self.max_step, "db",
                                  start=obs.start, area=self.area)
        u, _ = self.model.predict(s.astype(np.float32), deterministic=True)
        # The env's action mapping: point in the unit disc, heading read in the egocentric frame.
        u = np.nan_to_num(np.asarray(u, float).reshape(-1, 2), nan=0.0, posinf=1.0, neginf=-1.0)
        z, th = to_move(np.clip(u, -1.0, 1.0), "disc", self.max_step)
        return np.asarray(z, float), np.mod(th + frame, 2 * np.pi)


class LearnerReward:
    """The batched env with the reward our learner stores (`dpg.learning_reward`)."""

    def __init__(self, env: UavTrackingVectorEnv, cfg: TrainConfig):
        self.env, self.cfg = env, cfg
        self.num_envs = env.num_envs
        self.single_observation_space = env.single_observation_space
        self.single_action_space = env.single_action_space

    def reset(self, seed=None):
        return self.env.reset(seed=seed)

    def step(self, actions):
        prev = self.env.core.last_reward.copy()      # R_t (R_0 after a reset)
        obs, reward, term, trunc, info = self.env.step(actions)
        return obs, learning_reward(self.cfg, reward, prev), term, trunc, info

    def close(self):
        self.env.close()


def sb3_matched_kwargs(cfg: TrainConfig) -> dict:
    from stable_baselines3.common.noise import NormalActionNoise

    # Ours makes updates_per_step updates per batched step of num_envs transitions; SB3's
    # train_freq counts vectorised steps (num_envs transitions each).
    return {"learning_rate": cfg.critic_lr, "buffer_size": cfg.buffer_size,
            "learning_starts": cfg.learning_starts, "batch_size": cfg.batch_size, "tau": cfg.tau,
            "gamma": cfg.gamma, "train_freq": 1,
            "gradient_steps": max(1, round(cfg.updates_per_step)),
            "policy_delay": cfg.policy_delay, "target_policy_noise": cfg.target_noise,
            "target_noise_clip": cfg.target_noise_clip,
            "action_noise": NormalActionNoise(np.zeros(2), np.full(2, cfg.exploration_noise)),
            "policy_kwargs": {"net_arch": list(cfg.hidden)}}


def run_sb3(label: str, cfg: TrainConfig, matched: bool, seed: int, budget_s: float,
            val_every_s: float, validator: Validator) -> dict:
    from stable_baselines3 import TD3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.utils import update_learning_rate

    class SplitLrTD3(TD3):
        """TD3 with the actor's learning rate apart from the critic's (SB3 uses one for both)."""

        actor_lr: float | None = None

        def _update_learning_rate(self, optimizers):
            super()._update_learning_rate(optimizers)
            if self.actor_lr is not None:
                update_learning_rate(self.actor.optimizer, self.actor_lr)

    class Budget(BaseCallback):
        def __init__(self):
            super().__init__()
            self.last_val = 0.0

        def _on_training_start(self):
            self.t0 = time.monotonic()

        def clock(self) -> float:
            return time.monotonic() - self.t0 - curve.val_s

        def _on_step(self) -> bool:
            c = self.clock()
            if c - self.last_val >= val_every_s:
                curve.add(c, self.model.num_timesteps, self.model._n_updates, validate)
                self.last_val = c
            return c < budget_s

    torch.set_num_threads(THREADS)
    scn_name = cfg.train_scenarios[0]
    if matched:
        # The learner's own inputs: its num_envs episodes at once, and its reward transform
        # (log_diff: log R_{t+1} - log R_t, times reward_scale) in place of the raw rate.
        env = LearnerReward(UavTrackingVectorEnv(cfg.num_envs, scn_name, state=cfg.state,
                                                 window=cfg.window), cfg)
        env = to_sb3(env)
        kw = sb3_matched_kwargs(cfg)
        model = SplitLrTD3("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **kw)
        model.actor_lr = cfg.actor_lr
        hp = {k: (repr(v) if k == "action_noise" else v) for k, v in kw.items()}
        hp.update(actor_lr=cfg.actor_lr, critic_lr=cfg.critic_lr, reward_scale=cfg.reward_scale)
    else:
        env = UavTrackingEnv(scn_name, state=cfg.state, window=cfg.window)
        model = TD3("MlpPolicy", env, seed=seed, device="cpu", verbose=0)
        hp = {"defaults": True, "learning_rate": model.learning_rate,
              "batch_size": model.batch_size, "gamma": model.gamma, "tau": model.tau,
              "learning_starts": model.learning_starts,
              "train_freq": f"{model.train_freq.frequency} {model.train_freq.unit.value}",
              "net_arch": model.policy.net_arch, "action_noise": None}
    torch.set_num_threads(THREADS)
    scn = load_scenario(scn_name)
    vscn = validator.scenario

    def validate():
        return validator(Sb3Policy(model, cfg.state, cfg.window, vscn))

    curve = Curve(label)
    curve.add(0.0, 0, 0, validate)
    cb = Budget()
    model.set_logger(Logger(None, []))   # SB3's default logger leaves an SB3-<time> folder in /tmp
    model.learn(total_timesteps=10**12, callback=cb)
    clock = cb.clock()
    if curve.rows[-1]["wall_s"] != round(clock, 2):
        curve.add(clock, model.num_timesteps, model._n_updates, validate)
    return summarise(curve, clock, model.num_timesteps, model._n_updates,
                     {"episodes": model.num_timesteps // scn.horizon, "train_scenario": scn_name,
                      "hyperparameters": hp})


# ---------------------------------------------------------------------------- report

def fmt(v, spec=".4f"):
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def table(rows: list[dict]) -> str:
    lines = [f"| learner | time to {TARGET} val ratio | val ratio at 0 s | final val ratio "
             "| best val ratio | env steps/s | updates/s | train s | env steps | updates |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        hit = "not reached" if r["time_to_target_s"] is None else f"{r['time_to_target_s']:.1f} s"
        lines.append(f"| {LABELS.get(r['learner'], r['learner'])} | {hit} "
                     f"| {fmt(r['initial_val_mean_ratio'])} | {fmt(r['final_val_mean_ratio'])} "
                     f"| {fmt(r['best_val_mean_ratio'])} "
                     f"| {fmt(r['env_steps_per_s'], '.0f')} | {fmt(r['updates_per_s'], '.0f')} "
                     f"| {r['train_wall_s']:.0f} | {r['env_steps']} | {r['updates']} |")
    return "\n".join(lines)


def jsonable(x):
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return jsonable(x.item())
    return x


def fail(msg: str) -> None:
    print(f"bench_train: {msg}", file=sys.stderr)
    sys.exit(2)


def main(argv=None) -> int:
    ap = OneLineParser(description=__doc__.split("\n")[0])
    ap.add_argument("--budget-min", type=float, default=10.0,
                    help="training minutes per learner (default 10)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", default="all",
                    help=f"comma list of {', '.join(LEARNERS)} or groups {', '.join(GROUPS)} "
                         "(default all but paper)")
    ap.add_argument("--paper", action="store_true", help="also train config/train_paper.yaml")
    ap.add_argument("--paper-budget", type=float, default=0.0,
                    help="minutes for --paper (default 0: its full episode budget)")
    ap.add_argument("--val-every-s", type=float, default=30.0,
                    help="seconds of training between validations")
    # Not the shipped default: its actor is a residual on es_filtered (0.99 before it learns
    # anything), which an SB3 actor is not given; train_pooled_best's is a plain MLP.
    ap.add_argument("--config", default=str(REPO / "config" / "train_pooled_best.yaml"))
    ap.add_argument("--paper-config", default=str(REPO / "config" / "train_paper.yaml"))
    ap.add_argument("--out", default="bench_train.json")
    a = ap.parse_args(argv)
    if not (math.isfinite(a.budget_min) and a.budget_min > 0):
        fail(f"--budget-min must be > 0, got {a.budget_min!r}")
    if not (math.isfinite(a.paper_budget) and a.paper_budget >= 0):
        fail(f"--paper-budget must be >= 0, got {a.paper_budget!r}")
    if not (math.isfinite(a.val_every_s) and a.val_every_s > 0):
        fail(f"--val-every-s must be > 0, got {a.val_every_s!r}")
    chosen: list[str] = []
    for name in filter(None, (s.strip() for s in a.only.split(","))):
        if name not in LEARNERS and name not in GROUPS:
            fail(f"--only: unknown learner {name!r} "
                 f"(choose from {', '.join(LEARNERS + tuple(GROUPS))})")
        chosen += [n for n in GROUPS.get(name, (name,)) if n not in chosen]
    if a.paper and "paper" not in chosen:
        chosen.append("paper")
    if not chosen:
        fail(f"--only: nothing selected, got {a.only!r}")
    try:
        base = TrainConfig.from_yaml(a.config)
        # The yardstick is heterogeneous whatever the config validates on for its model selection.
        base = replace(base, val_scenario=BENCH_SCENARIO, val_select="mean", val_family=0)
        paper = TrainConfig.from_yaml(a.paper_config) if "paper" in chosen else None
    except ConfigError as e:
        fail(str(e))

    torch.set_num_threads(THREADS)
    budget_s = a.budget_min * 60.0
    base = replace(base, seed=a.seed, time_budget_min=a.budget_min, val_every_s=a.val_every_s,
                   torch_threads=THREADS)
    paper_budget = f"{a.paper_budget:g} min" if a.paper_budget > 0 else "its full episode budget"
    say(f"bench_train: {' '.join(chosen)}; {budget_s:.0f} s of training per learner"
        f"{f' (paper: {paper_budget})' if 'paper' in chosen else ''}, "
        f"validation every {a.val_every_s:g} s (not counted), seed {a.seed}; "
        f"torch {torch.__version__}, torch threads {THREADS} for every learner "
        f"(torch.set_num_threads({THREADS})), device cpu; {os.cpu_count()} CPUs, load "
        f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    say(f"yardstick: Trainer.validate -- mean J/J_opt over {base.val_episodes} "
        f"'{base.val_scenario}' episodes (VAL_SEED {VAL_SEED}); target {TARGET}")
    t = time.monotonic()
    validator = Validator(base)
    say(f"validation optima ready in {time.monotonic() - t:.1f} s")

    rows = []
    for name in chosen:
        say(f"{LABELS[name]}:")
        if name == "ours-forward":
            rows.append(run_ours(name, base, budget_s, a.val_every_s, validator))
        elif name == "ours-random":
            rows.append(run_ours(name, replace(base, actor_init="random"), budget_s,
                                 a.val_every_s, validator))
        elif name in ("sb3-default", "sb3-matched"):
            rows.append(run_sb3(name, base, name == "sb3-matched", a.seed, budget_s,
                                a.val_every_s, validator))
        else:
            pb = a.paper_budget * 60.0 if a.paper_budget > 0 else float("inf")
            pcfg = replace(paper, seed=a.seed, time_budget_min=a.paper_budget,
                           val_every_s=a.val_every_s, torch_threads=THREADS)
            row = run_ours(name, pcfg, pb, a.val_every_s, None)
            rows.append(row)
            say(f"paper config: final validation mean ratio {fmt(row['final_val_mean_ratio'])} "
                f"after {row['episodes']} episodes, {row['train_wall_s']:.0f} s")

    say("")
    say(table(rows))
    say(f"\ntorch threads: {THREADS} for every learner. 'time to {TARGET}' is the training time "
        f"of the first validation at or above it (validations every {a.val_every_s:g} s, plus one "
        f"at 0 s).")
    report = {"budget_min": a.budget_min, "seed": a.seed, "val_every_s": a.val_every_s,
              "target": TARGET, "torch_threads": THREADS, "torch": torch.__version__,
              "python": platform.python_version(), "cpus": os.cpu_count(),
              "val_scenario": base.val_scenario, "val_episodes": base.val_episodes,
              "val_seed": VAL_SEED, "rows": rows}
    Path(a.out).write_text(json.dumps(jsonable(report), indent=1))
    say(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
