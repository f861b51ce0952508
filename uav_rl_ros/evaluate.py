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

"""Evaluation: fly a policy over seeded episodes and compare J with the SCA optimum.

Seeding: the users of a run are drawn from `default_rng(seed)` and the channel
randomness from a separate stream, so every policy meets exactly the same users
for the same seed. Optimal returns are cached on disk by the hash of the truth.
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .baselines import Policy
from .scenarios import Scenario, UserDraw, draw_users
from .sim import BatchedSim


@dataclass
class Rollout:
    returns: np.ndarray            # (N,) J per episode
    trajectories: np.ndarray       # (N, T+1, 2)
    rewards: np.ndarray            # (N, T)
    moves: np.ndarray              # (N, T, 2) commanded (z, theta)


@dataclass
class EvalResult:
    scenario: str
    policy: str
    episodes: int
    seed: int
    returns: np.ndarray
    optimal_returns: np.ndarray
    extra: dict = field(default_factory=dict)

    @property
    def ratios(self) -> np.ndarray:
        return self.returns / self.optimal_returns

    def summary(self) -> dict:
        r = self.ratios
        return {
            "scenario": self.scenario, "policy": self.policy, "episodes": self.episodes, "seed": self.seed,
            "mean_return": float(self.returns.mean()), "mean_optimal_return": float(self.optimal_returns.mean()),
            "mean_ratio": float(r.mean()), "median_ratio": float(np.median(r)),
            "p05_ratio": float(np.percentile(r, 5)), "min_ratio": float(r.min()),
            **self.extra,
            "per_episode": [{"return": float(j), "optimal_return": float(o), "ratio": float(j / o)}
                            for j, o in zip(self.returns, self.optimal_returns)],
        }


def eval_users(scenario: Scenario, episodes: int, seed: int) -> UserDraw:
    """The users of an evaluation run: the same for every policy given the seed."""
    return draw_users(scenario, episodes, np.random.default_rng(seed))


def rollout(policy: Policy, scenario: Scenario, users: UserDraw, seed: int = 0) -> Rollout:
    """Fly `policy` through every episode of `users` at once."""
    n = users.powers.shape[0]
    sim = BatchedSim(scenario, n, seed=np.random.SeedSequence([seed, 1]).generate_state(1)[0], users=users)
    obs = sim.reset()
    policy.reset(n)
    traj = [sim.q.copy()]
    rewards, moves = [], []
    while not sim.done:
        truth = sim.user_positions() if policy.needs_truth else None
        z, th = policy.act(obs, truth)
        obs = sim.step(z, th)
        traj.append(sim.q.copy())
        rewards.append(obs.reward)
        moves.append(np.stack([np.broadcast_to(z, (n,)), np.broadcast_to(th, (n,))], -1))
    rewards = np.stack(rewards, 1)
    return Rollout(rewards.sum(1), np.stack(traj, 1), rewards, np.stack(moves, 1))


# ---------------------------------------------------------------------------- optimum

def _cache_dir() -> Path | None:
    d = os.environ.get("UAV_RL_CACHE", str(Path.home() / ".cache" / "uav_rl_ros"))
    if d in ("", "0", "off"):
        return None
    return Path(d) / "optimal"


def _truth_key(scenario: Scenario, tracks: np.ndarray, powers: np.ndarray) -> str:
    h = hashlib.sha256()
    ch = scenario.channel
    h.update(json.dumps([scenario.start, scenario.horizon, scenario.max_step, ch.altitude,
                         ch.path_loss_exponent, ch.snr_ref, "v1"]).encode())
    h.update(np.ascontiguousarray(tracks, np.float64).tobytes())
    h.update(np.ascontiguousarray(powers, np.float64).tobytes())
    return h.hexdigest()[:32]


def optimal_episode(scenario: Scenario, tracks: np.ndarray, powers: np.ndarray, use_cache: bool = True):
    """SCA optimum of one episode: (J, trajectory (T+1, 2)); cached on disk by truth hash."""
    from .optimal import solve_optimal

    cache = _cache_dir() if use_cache else None
    path = None
    if cache is not None:
        path = cache / f"{_truth_key(scenario, tracks, powers)}.npz"
        if path.is_file():
            try:
                with np.load(path) as z:
                    return float(z["objective"]), z["trajectory"]
            except (OSError, ValueError, KeyError):
                pass  # a damaged cache entry is recomputed
    static = bool(np.all(tracks == tracks[:1]))
    ch = scenario.channel
    res = solve_optimal(tracks[0] if static else tracks, powers, scenario.start, scenario.horizon,
                        scenario.max_step, ch.altitude, ch.path_loss_exponent, ch.snr_ref)
    if path is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
            np.savez(tmp, objective=res.objective, trajectory=res.trajectory)
            os.replace(tmp, path)
        except OSError:
            pass
    return res.objective, res.trajectory


def optimal_returns(scenario: Scenario, users: UserDraw, progress=None) -> tuple[np.ndarray, np.ndarray]:
    js, trajs = [], []
    for i in range(users.powers.shape[0]):
        j, q = optimal_episode(scenario, users.tracks[i], users.powers[i])
        js.append(j)
        trajs.append(q)
        if progress is not None:
            progress(1)
    return np.array(js), np.stack(trajs)


class OptimalReplay(Policy):
    """Flies precomputed SCA trajectories (what `--policy optimal` evaluates)."""

    name = "optimal"

    def __init__(self, trajectories: np.ndarray, max_step: float):
        super().__init__(max_step)
        self.trajectories = trajectories

    def act(self, obs, truth=None):
        t = obs.slot
        d = self.trajectories[:, t + 1] - self.trajectories[:, t]
        return np.linalg.norm(d, axis=-1), np.arctan2(d[:, 1], d[:, 0])


def evaluate(policy: Policy | str, scenario: Scenario, episodes: int, seed: int, progress=None) -> EvalResult:
    """Mean/median/p05 ratio of J to the optimum over `episodes` seeded episodes."""
    users = eval_users(scenario, episodes, seed)
    opt_j, opt_q = optimal_returns(scenario, users, progress)
    if policy == "optimal":
        policy = OptimalReplay(opt_q, scenario.max_step)
    ro = rollout(policy, scenario, users, seed)
    return EvalResult(scenario.name, policy.name, episodes, seed, ro.returns, opt_j)
