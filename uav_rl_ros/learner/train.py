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

"""The training loop: vectorised rollouts into replay, DPG updates, validation, checkpoints.

Resumable: every validation writes `checkpoint.safetensors` atomically; re-running the
same command finds it and continues from its counters, so a kill -9 loses at most the
work since that checkpoint (the replay buffer is refilled, it is not saved).
"""
from __future__ import annotations

import csv
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from ..evaluate import eval_users, optimal_returns, rollout
from ..features import DifferenceWindow, state_dim
from ..loaders import too_big
from ..scenarios import Scenario, UserDraw, draw_users, load_scenario
from ..sim import BatchedSim
from .agent import DpgPolicy, build_state
from .buffer import ReplayBuffer
from .checkpoint import (CheckpointError, atomic_write, checkpoint_config, load_into,
                         read_checkpoint, save_checkpoint)
from .config import ConfigError, TrainConfig, usable_threads
from .dpg import DPGAgent, learning_reward
from .family import draw_family_scenario
from .networks import to_move

CHECKPOINT = "checkpoint.safetensors"
POLICY = "policy.safetensors"
# validation users; evaluation seeds are small integers, training draws its own
VAL_SEED = 900_001
CURVE_FIELDS = ["wall_s", "episodes", "updates", "train_return", "val_mean_ratio", "val_p05_ratio"]
# Fields that may differ between a checkpoint and the command that resumes it.
BUDGET_FIELDS = {"episodes", "time_budget_min", "val_every_s", "val_every_episodes",
                 "torch_threads", "checkpoint_every_s"}


def _relocate(users: UserDraw, scn: Scenario, rng: np.random.Generator) -> UserDraw:
    """Mid-episode jump of the whole cluster to a fresh draw (mobility seen in training)."""
    n = users.powers.shape[0]
    switch = int(rng.integers(scn.horizon // 4, 3 * scn.horizon // 4))
    fresh = draw_users(scn, n, rng)
    tracks = users.tracks.copy()
    tracks[:, switch:] = fresh.tracks[:, switch:]
    return replace(users, tracks=tracks)         # keeps the starts and the channel draw


def _fixed_k(scn: Scenario) -> bool:
    """Tell whether the scenario's K is fixed: its users are listed, or their powers."""
    p = scn.powers
    per_user = isinstance(p, tuple) and not (p and p[0] == "db_range")
    return scn.placement == "explicit" or per_user


class Trainer:
    def __init__(self, cfg: TrainConfig, out_dir, log=print, show_progress: bool | None = None):
        self.cfg = cfg.validate()
        self.out = Path(out_dir)
        self.log = log
        self.show_progress = show_progress
        threads = usable_threads(cfg.torch_threads)
        torch.set_num_threads(threads)
        torch.manual_seed(cfg.seed)
        self.rng = np.random.default_rng(cfg.seed)
        self.scenarios = [load_scenario(s) for s in cfg.train_scenarios]
        self.notices: list[str] = []
        """What the caller should tell the user before training (a scenario's K overridden)."""
        if threads < cfg.torch_threads:
            self.notices.append(f"torch_threads {cfg.torch_threads}: this machine lets the run "
                                f"use {threads} cores, so {threads} threads")
        k_max = self._check_num_users()
        self.state_dim = state_dim(cfg.state, cfg.window, k_max)
        self.agent = DPGAgent(cfg, self.state_dim)
        self.buffer = ReplayBuffer(cfg.buffer_size, self.state_dim, seed=cfg.seed)
        self.episodes = 0
        self.wall_s = 0.0
        self.batches = 0
        self.pending_updates = 0.0
        self.curve: list[dict] = []
        self.best_val = -np.inf
        self.best_at: dict = {}     # episodes and updates of the policy in policy.safetensors
        self.progress: dict = {}
        """The progress record of the checkpoint this run resumed from (empty if none)."""
        names = cfg.val_scenario if isinstance(cfg.val_scenario, list) else [cfg.val_scenario]
        self.val_scns = [load_scenario(n) for n in names]
        if cfg.val_family > 0:
            # A fixed sample of the training class, the same for every run of this config.
            val_rng = np.random.default_rng(VAL_SEED)
            self.val_scns += [replace(draw_family_scenario(val_rng), name=f"family-{i}")
                              for i in range(cfg.val_family)]
        self._val = None            # [(users, optimal returns, es ratio)] per validation scenario
        self.val_score = float("nan")   # what model selection compares (see val_select)
        self.start_wall_s = 0.0         # training time of earlier runs of this --out
        self.start_episodes = 0         # ... and their episodes
        self._last_progress: dict = {}  # the last validation's figures, for save_between

    def _check_num_users(self) -> int:
        """Return the largest K trained on; refuse a num_users_range a scenario cannot take."""
        cfg, r = self.cfg, self.cfg.num_users_range
        if cfg.scenario_family == "robust":
            # the family draws K itself; only the 'paper' state's size depends on K
            return r[1] if r else Scenario.num_users
        for name, scn in zip(cfg.train_scenarios, self.scenarios):
            if r is None or r[0] <= scn.num_users <= r[1]:
                continue
            if _fixed_k(scn):
                why = "explicit positions" if scn.placement == "explicit" else "one power per user"
                raise ConfigError(f"config field 'num_users_range': {r} excludes K = "
                                  f"{scn.num_users} of {name!r}, fixed by its {why}; "
                                  f"leave num_users_range out to train on each scenario's own K")
            self.notices.append(f"num_users_range {r}: {name!r} has K = {scn.num_users}, each "
                                f"batch draws K in [{r[0]}, {r[1]}] instead (leave "
                                f"num_users_range out to keep each scenario's own K)")
        if cfg.episodes % cfg.num_envs:
            # Episodes are flown num_envs at a time; the last batch is flown whole.
            n = -(-cfg.episodes // cfg.num_envs) * cfg.num_envs
            self.notices.append(f"episodes {cfg.episodes} is flown as {n}: num_envs "
                                f"{cfg.num_envs} episodes at a time")
        ks = {s.num_users for s in self.scenarios}
        if r is None and cfg.state == "paper" and len(ks) > 1:
            raise ConfigError(f"config field 'train_scenarios': the paper state has a fixed K, "
                              f"these scenarios have K = {sorted(ks)}")
        k_max = max(ks) if r is None else r[1]
        why = too_big(cfg.buffer_bytes(k_max))
        if why:
            raise ConfigError(f"config field 'buffer_size': the replay buffer {why}")
        return k_max

    # ------------------------------------------------------------------ resume

    def try_resume(self) -> bool:
        path = self.out / CHECKPOINT
        if not path.exists():
            return False
        tensors, meta = read_checkpoint(path)
        cfg, sdim, progress = checkpoint_config(meta, path)
        mine, theirs = self.cfg.to_dict(), cfg.to_dict()
        diff = [k for k in mine if k not in BUDGET_FIELDS and mine[k] != theirs.get(k)]
        if diff or sdim != self.state_dim:
            k = diff[0] if diff else "state_dim"
            raise CheckpointError(f"checkpoint {str(path)!r}: was trained with "
                                  f"{k}={theirs.get(k, sdim)!r}, this run asks for "
                                  f"{mine.get(k, self.state_dim)!r}; use another run directory "
                                  f"(--out, or trainer_node's out_dir)")
        load_into(self.agent, tensors, path, full=True)
        self.progress = self._last_progress = progress
        self.agent.updates = int(progress.get("updates", 0))
        self.episodes = int(progress.get("episodes", 0))
        self.wall_s = float(progress.get("wall_s", 0.0))
        self.batches = int(progress.get("batches", 0))
        # best_val_score: the kept policy's validation score (val_select); runs written
        # before it was named so call it best_val_mean_ratio.
        self.best_val = float(progress.get("best_val_score",
                                           progress.get("best_val_mean_ratio", -np.inf)))
        at = progress.get("best_at")
        self.best_at = at if isinstance(at, dict) else {}
        self.rng = np.random.default_rng([self.cfg.seed, self.batches])
        self.curve = self._read_curve()
        self.log(f"resumed from {path} at episode {self.episodes} ({self.agent.updates} updates)")
        return True

    def _read_curve(self) -> list[dict]:
        # curve.json keeps every field with its type (val_score, integer counts); curve.csv,
        # the summary for spreadsheets, is the fallback for runs written before it existed.
        pj = self.out / "curve.json"
        try:
            rows = json.loads(pj.read_text())["curve"]
            if isinstance(rows, list) and all(
                    isinstance(r, dict) and all(k in r for k in CURVE_FIELDS) for r in rows):
                return rows
        except (OSError, ValueError, KeyError, TypeError):
            pass
        p = self.out / "curve.csv"
        if not p.exists():
            return []
        try:
            with open(p) as f:
                return [{k: (int(float(v)) if k in ("episodes", "updates") else float(v))
                         for k, v in row.items()} for row in csv.DictReader(f)]
        except (OSError, ValueError, TypeError):
            # The curve is a record, not state: a damaged one starts again from here.
            self.log(f"{p}: unreadable learning curve; it restarts at this resume")
            return []

    # ------------------------------------------------------------------ rollouts

    def _batch_scenario(self) -> tuple[Scenario, UserDraw]:
        cfg = self.cfg
        if cfg.scenario_family == "robust":
            scn = draw_family_scenario(self.rng)      # K, layout, channel: all drawn with it
        else:
            scn = self.scenarios[self.batches % len(self.scenarios)]
            if cfg.num_users_range is not None:
                lo, hi = cfg.num_users_range
                k = int(self.rng.integers(lo, hi + 1))
                if k != scn.num_users and not _fixed_k(scn):
                    scn = replace(scn, num_users=k)
        users = draw_users(scn, cfg.num_envs, self.rng)
        if cfg.relocate_prob > 0 and self.rng.random() < cfg.relocate_prob:
            users = _relocate(users, scn, self.rng)
        return scn, users

    def _pad(self, s: np.ndarray) -> np.ndarray:
        # The paper state is L x K; pad to the network's K (only relevant when K varies).
        if s.shape[1] == self.state_dim:
            return s
        out = np.zeros((s.shape[0], self.state_dim), np.float32)
        out[:, : s.shape[1]] = s
        return out

    def noise_std(self) -> float:
        """Exploration noise, annealed linearly.

        Annealed so that late training sees (almost) the deterministic policy.
        """
        cfg = self.cfg
        if cfg.noise_decay_episodes <= 0:
            return cfg.exploration_noise
        frac = min(1.0, self.episodes / cfg.noise_decay_episodes)
        return cfg.exploration_noise + frac * (cfg.exploration_noise_final - cfg.exploration_noise)

    def run_batch(self) -> float:
        """Fly num_envs episodes with exploration, store transitions, update as we go."""
        cfg, agent = self.cfg, self.agent
        scn, users = self._batch_scenario()
        sim = BatchedSim(scn, cfg.num_envs, seed=int(self.rng.integers(2**31)), users=users)
        obs = sim.reset()
        win = DifferenceWindow(cfg.window)
        win.reset(obs.rss_dbw, obs.reward)
        start = getattr(obs, "start", None)
        start = np.asarray(scn.start, float) if start is None else start
        s, frame = build_state(win, cfg, scn.horizon, scn.max_step, start, scn.area,
                               scn.channel.altitude)
        s = self._pad(s)
        total = np.zeros(cfg.num_envs)
        lo, hi = agent.lo, agent.hi
        for t in range(scn.horizon):
            warm = cfg.random_warmup and t < cfg.window
            if warm or (len(self.buffer) < cfg.learning_starts and cfg.actor_init == "random"):
                u = self.rng.uniform(lo, hi, (cfg.num_envs, 2))
            else:
                u = agent.act(s, self.noise_std(), self.rng)
            z, th = to_move(u, cfg.action, scn.max_step)
            prev_reward = obs.reward
            obs = sim.step(z, th + frame)
            win.push(obs.rss_dbw, obs.last_move, obs.reward)
            s2, frame = build_state(win, cfg, scn.horizon, scn.max_step, start, scn.area,
                                    scn.channel.altitude)
            s2 = self._pad(s2)
            total += obs.reward
            if not warm:
                # The horizon is a true termination: time is part of the state (or, for the paper's
                # state, gamma = 1 returns-to-go end there), so no bootstrap past slot T.
                term = np.full(cfg.num_envs, float(t == scn.horizon - 1))
                self.buffer.add(s, u, learning_reward(cfg, obs.reward, prev_reward), s2, term)
            s = s2
            if len(self.buffer) >= cfg.learning_starts:
                self.pending_updates += cfg.updates_per_step
                while self.pending_updates >= 1.0:
                    agent.update(self.buffer.sample(cfg.batch_size))
                    self.pending_updates -= 1.0
        before = self.episodes // cfg.target_period
        self.episodes += cfg.num_envs
        self.batches += 1
        if cfg.target_update == "hard" and self.episodes // cfg.target_period > before:
            agent.hard_update()
        return float(total.mean())

    # ------------------------------------------------------------------ validation

    def validation_set(self) -> list:
        """[(users, optimal returns, baseline ratios)] per validation scenario, solved once."""
        if self._val is None:
            from ..baselines import make_baseline

            margin = self.cfg.val_select == "margin_es"
            self._val = []
            for scn in self.val_scns:
                users = eval_users(scn, self.cfg.val_episodes, VAL_SEED)
                opt = optimal_returns(scn, users)[0]
                base = make_baseline(self.cfg.val_baseline, scn)
                es = (rollout(base, scn, users, VAL_SEED).returns / opt if margin
                      else np.zeros(len(opt)))
                self._val.append((users, opt, es))
        return self._val

    def validate(self) -> tuple[float, float]:
        all_ratios = []
        for scn, (users, opt, es) in zip(self.val_scns, self.validation_set()):
            if self.state_dim != state_dim(self.cfg.state, self.cfg.window, scn.num_users):
                self.val_score = float("nan")
                return float("nan"), float("nan")
            # Seeded: a config with random_warmup draws its first L moves from the policy's rng.
            pol = DpgPolicy(self.agent, scn.horizon, scn.max_step, VAL_SEED, start=scn.start,
                            area=scn.area, altitude=scn.channel.altitude)
            all_ratios.append(rollout(pol, scn, users, VAL_SEED).returns / opt)
        self.val_score = self.selection_score(all_ratios)
        return (float(np.mean([r.mean() for r in all_ratios])),
                float(np.min([np.percentile(r, 5) for r in all_ratios])))

    def selection_score(self, ratios: list) -> float:
        """Return what model selection compares, from J / J optimal per validation scenario.

        'mean': the mean of the scenarios' means. 'margin_es': the worst paired margin over
        the baseline on the same episodes plus its standard error -- a margin within one
        standard error of zero is a tie, so a scenario whose readings are noise cannot
        decide the selection on its own.
        """
        if self.cfg.val_select != "margin_es":
            return float(np.mean([r.mean() for r in ratios]))
        margins = []
        for r, (_, _, base) in zip(ratios, self._val):
            d = r - base
            margins.append(d.mean() + (d.std(ddof=1) / np.sqrt(d.size) if d.size > 1 else 0.0))
        return float(np.min(margins))

    def checkpoint(self, train_return: float) -> dict:
        vm, vp = self.validate()
        row = {"wall_s": round(self.wall_s, 2), "episodes": self.episodes,
               "updates": self.agent.updates, "train_return": train_return,
               "val_mean_ratio": vm, "val_p05_ratio": vp}
        self.curve.append(row)
        progress = {"episodes": self.episodes, "updates": self.agent.updates,
                    "wall_s": self.wall_s, "batches": self.batches, "val_mean_ratio": vm,
                    "val_p05_ratio": vp}
        # Model selection on the validation set: policy.safetensors is the best seen so far,
        # the initialisation included (before the actor's first update; for actor_base 'es'
        # es_filtered itself). A learned policy replaces it only by scoring higher: a run
        # that only made it worse (0.99 before the first update, 0.20 after) keeps the start.
        best = self.best_val if np.isfinite(self.best_val) else -np.inf
        score = self.val_score
        row["val_score"] = progress["val_score"] = score
        if not np.isfinite(score) or score > best or not (self.out / POLICY).exists():
            self.best_val = score
            self.best_at = {"episodes": self.episodes, "updates": self.agent.updates}
            save_checkpoint(self.out / POLICY, self.agent, progress, full=False)
        progress["best_val_score"] = self.best_val
        progress["best_at"] = self.best_at
        self._last_progress = progress
        save_checkpoint(self.out / CHECKPOINT, self.agent, progress, full=True)
        self._write_curve()
        return row

    def validate_start(self) -> None:
        """Score the untrained start and keep it as policy.safetensors, before any update.

        A config whose first batch already updates the actor (a small learning_starts) had
        its start never scored, and kept a learned policy worse than it.
        """
        vm, _ = self.validate()
        if np.isfinite(self.val_score):
            self.best_val = self.val_score
            self.best_at = {"episodes": 0, "updates": 0}
            save_checkpoint(self.out / POLICY, self.agent,
                            {"episodes": 0, "updates": 0, "val_mean_ratio": vm,
                             "val_score": self.val_score, "best_val_score": self.val_score,
                             "best_at": self.best_at}, full=False)
            self.log(f"start (untrained): val ratio {vm:.4f}, score {self.val_score:.6g}")

    def save_between(self) -> None:
        """Write the resumable checkpoint between validations (the last validation's figures)."""
        progress = dict(self._last_progress, episodes=self.episodes,
                        updates=self.agent.updates, wall_s=self.wall_s, batches=self.batches,
                        best_val_score=self.best_val, best_at=self.best_at)
        save_checkpoint(self.out / CHECKPOINT, self.agent, progress, full=True)

    def _write_curve(self) -> None:
        lines = [",".join(CURVE_FIELDS)] + [",".join(str(r[k]) for k in CURVE_FIELDS)
                                            for r in self.curve]
        atomic_write(self.out / "curve.csv", ("\n".join(lines) + "\n").encode())
        atomic_write(self.out / "curve.json",
                     json.dumps({"config": self.cfg.to_dict(), "curve": self.curve},
                                indent=1).encode())

    # ------------------------------------------------------------------ main loop

    def train(self, resume: bool = True) -> dict:
        from ..progress import progress

        cfg = self.cfg
        self.out.mkdir(parents=True, exist_ok=True)
        if resume:
            self.try_resume()
        (self.out / "config.json").write_text(json.dumps(cfg.to_dict(), indent=1))
        budget_s = cfg.time_budget_min * 60.0 if cfg.time_budget_min > 0 else float("inf")
        start_wall = self.wall_s
        self.start_wall_s = start_wall
        self.start_episodes = self.episodes
        last_val, last_val_ep = -float("inf"), -float("inf")
        last_save = time.monotonic()
        ret = float("nan")
        bar = progress(cfg.episodes, desc="train", enabled=self.show_progress, unit="ep")
        bar(min(self.episodes, cfg.episodes))
        row = None
        if self.episodes == 0 and not np.isfinite(self.best_val):
            self.validate_start()
        while self.episodes < cfg.episodes and self.wall_s - start_wall < budget_s:
            t0 = time.monotonic()
            ret = self.run_batch()
            # The training clock counts rollouts and updates only, not validation or checkpoints.
            self.wall_s += time.monotonic() - t0
            bar(cfg.num_envs)
            due_ep = (cfg.val_every_episodes > 0
                      and self.episodes - last_val_ep >= cfg.val_every_episodes)
            due_s = cfg.val_every_s > 0 and self.wall_s - last_val >= cfg.val_every_s
            if due_ep or due_s or row is None:
                row = self.checkpoint(ret)
                last_val, last_val_ep = self.wall_s, self.episodes
                last_save = time.monotonic()
                self.log(f"episode {self.episodes:6d}  updates {self.agent.updates:7d}  "
                         f"return {ret:.4f}  val ratio {row['val_mean_ratio']:.4f} "
                         f"(p05 {row['val_p05_ratio']:.4f})  {self.wall_s:.0f} s")
            elif (cfg.checkpoint_every_s > 0
                  and time.monotonic() - last_save >= cfg.checkpoint_every_s):
                self.save_between()
                last_save = time.monotonic()
        bar.close()
        if row is None or row["episodes"] != self.episodes:
            row = self.checkpoint(ret)
        return row
