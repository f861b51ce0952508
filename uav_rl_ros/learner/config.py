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

"""Every hyperparameter of the DPG learner, in one dataclass, loadable from YAML."""
from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import yaml

from ..features import STATES, state_dim
from ..loaders import load_yaml, parse_problem, too_big
from ..scenarios import MAX_SEED, MAX_WINDOW, Scenario


MAX_WIDTH = 4096
"""Widest layer a configuration may ask for."""

MAX_THREADS = 1024
"""Most torch_threads a config may ask for; beyond the machine's cores they only slow it."""


def usable_threads(asked: int) -> int:
    """Return the torch threads for a config's torch_threads: at most this process's cores.

    More only slow it: 64 threads on 2 cores made a 9 s run take 81 s.
    """
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    return max(1, min(int(asked), cores))


class ConfigError(ValueError):
    """A training configuration that cannot be used; one line naming the field."""


@dataclass
class TrainConfig:
    """Hyperparameters of Algorithm 1 and of our improvements (see README, 'Departures')."""

    name: str = "default"
    """Label stored with checkpoints and learning curves."""
    # -- what is learned on
    train_scenarios: list = field(default_factory=lambda: ["anywhere"])
    """Scenarios (built-in names or files) episodes are drawn from, round-robin per batch."""
    num_users_range: list | None = None
    """K is drawn uniformly from [min, max] per batch of episodes (the pooled and robust states
    allow any K); left out (null), each scenario keeps its own K. A scenario whose K is fixed
    (explicit positions, one power per user) must lie inside the range."""
    scenario_family: str = "none"
    """'none' (train on train_scenarios as they are) or 'robust' (each batch's scenario is drawn
    from the class of learner/family.py -- start, layout, K, powers, altitude, path loss,
    horizon, mobility and channel all randomised -- with train_scenarios ignored)."""
    val_family: int = 0
    """Scenarios drawn from scenario_family (with a fixed seed) added to the validation set."""
    val_baseline: str = "es"
    """The baseline that val_select 'margin_es' measures margins over ('es' or 'es_filtered')."""
    relocate_prob: float = 0.0
    """Probability that a training batch's users jump to a new random cluster mid-episode."""
    val_scenario: str = "heterogeneous"
    """Scenario of the fixed validation set reported during training, or a list of them:
    then val_episodes of each, the ratio is the mean of their means and the p05 the lowest
    of their p05s (model selection then balances the scenarios)."""
    val_select: str = "mean"
    """Which validation keeps policy.safetensors: 'mean' (the highest validation ratio) or
    'margin_es' (the highest worst-scenario margin of the ratio over the val_baseline flown on
    the same validation users, paired per episode, plus its standard error: a tie within one
    standard error counts as a tie, as in bench/bench_robust.py)."""
    val_episodes: int = 32
    """Episodes in the validation set (their optimal returns are solved once)."""
    val_every_episodes: int = 1024
    """Validate and checkpoint every this many training episodes (0 = by time only). Episode-based,
    so the same seed selects the same best policy on any machine."""
    val_every_s: float = 0.0
    """Also validate after this many seconds of training since the last validation (0 = off)."""
    checkpoint_every_s: float = 15.0
    """Between validations, write the resumable checkpoint this often (wall seconds; 0 = at
    validations only), so a kill -9 loses at most this much training."""
    # -- state and action
    state: str = "pooled"
    """'paper' (per-user RSS differences over L slots only), 'pooled', or 'pooled_best' ('pooled'
    with a memory of the best total power heard and the way back to it; see features.py)."""
    window: int = 4
    """L, slots in the difference window."""
    rss_unit: str = "db"
    """'linear' (the paper's e_t) or 'db' (invariant to unknown powers and gains); 'paper' state
    only."""
    input_scale: float = 1.0
    """Multiplier on the paper state's differences, so inputs are O(1)."""
    action: str = "disc"
    """'polar_sigmoid' (the paper: sigmoid outputs scaled by V and 2 pi), 'disc' (a point in the
    unit disc -> step V*|u|, heading atan2, no 0/2pi seam) or 'disc_log' ('disc' with the step on
    a log scale, V exp(4 (|u|/0.8 - 1)): slowing down by a factor is one small change anywhere)."""
    random_warmup: bool = False
    """The paper's first L random actions of every episode (else a zero-padded window)."""
    # -- networks
    feature: str = "none"
    """Feature network before actor and critic: 'gru' (the paper's recurrent F over the window),
    'none' (the state goes straight in)."""
    feature_dim: int = 64
    """Width of the feature network's output."""
    hidden: list = field(default_factory=lambda: [128, 128])
    """Hidden layer widths of actor and critic (the paper: two layers)."""
    actor_init: str = "forward"
    """'random' (plain initialisation) or 'forward' (the initial policy flies along the
    egocentric frame's ascent direction at full step; 'pooled' state with 'disc' action)."""
    actor_base: str = "none"
    """'none' (the actor's output is the action) or 'es' (the actor scales the step and the
    dither of the filtered extremum-seeking move; 'robust' state and 'disc' action only; see
    networks.Actor)."""
    residual_scale: float = 1.0
    """actor_base 'es': log2 of the largest factor the actor may scale es's step by (1: 0.5x to
    2x)."""
    residual_dither: bool = True
    """actor_base 'es': the actor also scales es's dither (False: the step only, es's dither as
    it is)."""
    residual_penalty: float = 0.0
    """actor_base 'es': weight of |gains|^2 in the actor loss (a trust region around
    es_filtered)."""
    twin_critic: bool = True
    """TD3's clipped double-Q (two critics, the target takes the minimum)."""
    # -- optimisation
    gamma: float = 0.97
    """Discount; the paper uses 1 (its J is undiscounted)."""
    actor_lr: float = 1e-3
    critic_lr: float = 1e-3
    """Adam learning rates (the paper: 1e-6 for both)."""
    batch_size: int = 256
    """Minibatch size N in (2) and (3) (the paper: 64)."""
    buffer_size: int = 1_000_000
    """Replay buffer capacity in transitions (the paper: 15000)."""
    learning_starts: int = 5000
    """Transitions collected before the first update."""
    updates_per_step: float = 0.5
    """Gradient updates per batched environment step of all num_envs episodes."""
    num_envs: int = 32
    """Episodes stepped at once by the vectorised rollout."""
    policy_delay: int = 2
    """Actor and target updates every this many critic updates (TD3; the paper: 1)."""
    critic_warmup: int = 0
    """Critic-only updates before the actor first moves (a fresh critic's gradient is noise)."""
    target_update: str = "soft"
    """'hard' (copy every target_period) or 'soft' (Polyak with tau)."""
    target_period: int = 10
    """C: hard target copy every C episodes (the paper's Algorithm 1, step 13)."""
    tau: float = 0.005
    """Polyak coefficient for soft target updates."""
    exploration_noise: float = 0.2
    """Std of the Gaussian action noise N_t, in the normalised action space."""
    exploration_noise_final: float = 0.05
    """Noise std reached after noise_decay_episodes (linear decay)."""
    noise_decay_episodes: int = 0
    """Episodes over which exploration noise decays to its final value (0 = constant)."""
    target_noise: float = 0.2
    """TD3 target policy smoothing noise std (0 = off)."""
    target_noise_clip: float = 0.5
    disc_penalty: float = 0.0
    """'disc'/'disc_log' action: weight of (|mu| - DISC_FULL)^2 on actor outputs beyond the
    full-step radius. Every |u| >= DISC_FULL is the same full step, so out there the critic
    gives the actor no gradient to slow down with; the penalty keeps it on the edge (0 = off)."""
    reward_transform: str = "linear"
    """'linear' (R_t, the paper), 'log' (log R_t: every slot's move matters on the same scale,
    whether the UAV is 100 m away or overhead) or 'log_diff' (log R_{t+1} - log R_t)."""
    reward_scale: float = 30.0
    """Learner rewards are multiplied by this (bit/s/Hz per slot is ~1e-3..3e-2)."""
    grad_clip: float = 10.0
    """Max gradient norm (0 = off)."""
    # -- budget
    episodes: int = 20000
    """Training episodes (the paper: 10000), flown num_envs at a time: a budget that is not a
    multiple of num_envs is rounded up to one."""
    time_budget_min: float = 0.0
    """Stop after this many minutes of training (0 = no limit)."""
    seed: int = 0
    torch_threads: int = 1
    """CPU threads for torch (small networks run fastest on one)."""

    def to_dict(self) -> dict:
        return asdict(self)

    def validate(self) -> "TrainConfig":
        def bad(name, why):
            raise ConfigError(f"config field {name!r}: {why}, got {getattr(self, name)!r}")
        for name in ("gamma", "tau", "relocate_prob"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0 <= v <= 1):
                bad(name, "must be in [0, 1]")
        for name in ("actor_lr", "critic_lr", "reward_scale"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                bad(name, "must be > 0")
        for name in ("window", "batch_size", "buffer_size", "num_envs", "policy_delay",
                     "target_period", "feature_dim", "val_episodes", "torch_threads"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                bad(name, "must be an integer >= 1")
        if self.torch_threads > MAX_THREADS:
            bad("torch_threads", f"must be <= {MAX_THREADS}")
        if self.buffer_size < self.batch_size:
            bad("buffer_size", f"must be at least batch_size ({self.batch_size}): a batch would "
                               "draw the same few transitions many times over")
        for name in ("random_warmup", "residual_dither", "twin_critic"):
            if not isinstance(getattr(self, name), bool):
                bad(name, "must be true or false")
        if (isinstance(self.seed, bool) or not isinstance(self.seed, int)
                or not 0 <= self.seed <= MAX_SEED):
            bad("seed", f"must be an integer in [0, {MAX_SEED}] (as --seed)")
        if isinstance(self.episodes, bool) or not isinstance(self.episodes, int) \
                or self.episodes < 1:
            bad("episodes", "must be an integer >= 1 (as --episodes)")
        for name, allowed in (("state", STATES), ("rss_unit", ("linear", "db")),
                              ("action", ("polar_sigmoid", "disc", "disc_log")),
                              ("feature", ("gru", "none")),
                              ("target_update", ("hard", "soft")),
                              ("actor_init", ("random", "forward")),
                              ("val_select", ("mean", "margin_es")),
                              ("actor_base", ("none", "es")),
                              ("scenario_family", ("none", "robust")),
                              ("val_baseline", ("es", "es_filtered")),
                              ("reward_transform", ("linear", "log", "log_diff"))):
            if getattr(self, name) not in allowed:
                bad(name, f"must be one of {allowed}")
        if not self.train_scenarios:
            bad("train_scenarios", "must list at least one scenario")
        v = self.val_scenario
        names = v if isinstance(v, list) else [v]
        if not names or not all(isinstance(n, str) and n for n in names):
            bad("val_scenario", "must be a scenario name or a non-empty list of them")
        if (not isinstance(self.hidden, list) or not self.hidden or len(self.hidden) > 16
                or not all(isinstance(h, int) and not isinstance(h, bool) and 0 < h <= MAX_WIDTH
                           for h in self.hidden)):
            bad("hidden", f"must be a list of at most 16 integers in [1, {MAX_WIDTH}]")
        # Sizes are bounded so that a hostile checkpoint cannot make us allocate gigabytes.
        if self.feature_dim > MAX_WIDTH:
            bad("feature_dim", f"must be <= {MAX_WIDTH}")
        if self.window > MAX_WINDOW:
            bad("window", f"must be <= {MAX_WINDOW}")
        r = self.num_users_range
        if r is not None and not (isinstance(r, list) and len(r) == 2
                                  and all(isinstance(x, int) and not isinstance(x, bool)
                                          and x >= 1 for x in r) and r[0] <= r[1]):
            bad("num_users_range", "must be [min, max] with 1 <= min <= max, or left out")
        if self.actor_base == "es" and (self.state != "robust" or self.action != "disc"):
            bad("actor_base", f"'es' needs state 'robust' and action 'disc', not state "
                              f"{self.state!r} and action {self.action!r}")
        if not (isinstance(self.val_family, int) and 0 <= self.val_family <= 64):
            bad("val_family", "must be an integer in [0, 64]")
        if self.state == "paper" and r is not None and r[0] != r[1]:
            bad("num_users_range", "the paper state has a fixed K")
        for name in ("exploration_noise", "target_noise", "target_noise_clip", "grad_clip",
                     "time_budget_min", "learning_starts", "updates_per_step", "val_every_s",
                     "val_every_episodes", "input_scale", "exploration_noise_final",
                     "noise_decay_episodes", "critic_warmup", "disc_penalty", "residual_scale",
                     "residual_penalty", "checkpoint_every_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                bad(name, "must be a finite number >= 0")
        # (without a range the scenarios' own K decide; Trainer checks again once they load)
        why = too_big(self.buffer_bytes(Scenario.num_users if r is None else r[1]))
        if why:
            bad("buffer_size", f"the replay buffer {why}")
        return self

    def buffer_bytes(self, k_max: int) -> int:
        """Memory of the replay buffer in bytes, at the largest K trained on.

        learner/buffer.py holds a float32 state, next state, action, reward and terminal
        per transition.
        """
        dim = state_dim(self.state, self.window, k_max)
        return 4 * self.buffer_size * (2 * dim + 2 + 1 + 1)

    @classmethod
    def from_dict(cls, data: dict) -> "TrainConfig":
        known = {f.name for f in fields(cls)}
        for k in data:
            if k not in known:
                raise ConfigError(f"config field {k!r}: unknown key")
        cfg = cls(**data)
        for f in fields(cls):
            v = getattr(cfg, f.name)
            if f.type == "float" and isinstance(v, int) and not isinstance(v, bool):
                setattr(cfg, f.name, float(v))
        return cfg.validate()

    @classmethod
    def from_yaml(cls, path: str | Path) -> "TrainConfig":
        p = Path(path)
        if not p.is_file():
            raise ConfigError(f"config file {str(p)!r}: not found")
        try:
            # loaders.load_yaml reads 1e-3 as a number (YAML 1.2), as the scenario loader does.
            data = load_yaml(p.read_text())
        except (yaml.YAMLError, UnicodeDecodeError, RecursionError) as e:
            raise ConfigError(f"config file {str(p)!r}: cannot be parsed: "
                              f"{parse_problem(e)}") from None
        if data is None:
            # An empty file is a mistake, not a wish for every built-in default (those are
            # not the shipped recipe); `{}` says so explicitly.
            raise ConfigError(f"config file {str(p)!r}: is empty (start from "
                              "config/train_default.yaml; {} takes every built-in default)")
        if not isinstance(data, dict):
            raise ConfigError(f"config file {str(p)!r}: top level must be a mapping")
        return cls.from_dict(data)
