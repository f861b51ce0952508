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

Seeding: the users of a run (with each episode's start and large-scale channel draw)
are drawn from `default_rng(seed)` and the per-slot channel randomness from a separate
stream, so every policy meets exactly the same users and channel for the same seed.

The yardstick is the SCA optimum of the paper's problem (1) with full knowledge of the
users and of the large-scale channel, from the episode's own start. Where the episode's
large-scale channel is more than the SCA models (correlated shadowing, LoS excess loss),
the SCA is solved on the paper's path loss p gamma0 / d^beta and its trajectory is then
flown through the episode's true large-scale channel; with static users a second candidate
flies at V to the best point of the true map (2 m grid) and hovers, and the better J of the
two is the optimal return (`optimal_episode`). It is a lower bound on the true optimum, not
the optimum: a policy that exploits the shadowing better can exceed 1. J always counts the
large-scale rate (`sim.BatchedSim.true_rate`), never the fading or noise of the readings.
Optimal trajectories are cached on disk by the hash of the truth the SCA sees.
"""
from __future__ import annotations

import hashlib
import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .baselines import Policy
from .channel import ChannelDraw, large_scale_return
from .scenarios import Scenario, UserDraw, draw_users
from .sim import BatchedSim


@dataclass
class Rollout:
    returns: np.ndarray            # (N,) J per episode (sum of the large-scale rates)
    trajectories: np.ndarray       # (N, T+1, 2)
    rewards: np.ndarray            # (N, T) the large-scale rate of each slot (what J sums)
    moves: np.ndarray              # (N, T, 2) commanded (z, theta)
    observed: np.ndarray | None = None   # (N, T) the reward the UAV read (fading, noise)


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
            "scenario": self.scenario, "policy": self.policy, "episodes": self.episodes,
            "seed": self.seed,
            "mean_return": float(self.returns.mean()),
            "mean_optimal_return": float(self.optimal_returns.mean()),
            "mean_ratio": float(r.mean()), "median_ratio": float(np.median(r)),
            "p05_ratio": float(np.percentile(r, 5)), "min_ratio": float(r.min()),
            **self.extra,
            "per_episode": [{"return": float(j), "optimal_return": float(o), "ratio": float(j / o)}
                            for j, o in zip(self.returns, self.optimal_returns)],
        }


def eval_users(scenario: Scenario, episodes: int, seed: int) -> UserDraw:
    """Draw the users of an evaluation run: the same for every policy given the seed."""
    return draw_users(scenario, episodes, np.random.default_rng(seed))


def channel_seed(seed: int) -> int:
    """Return the channel generator's seed for the users of ``seed`` (rollout's, sim_node's)."""
    return int(np.random.SeedSequence([int(seed), 1]).generate_state(1)[0])


def block_seed(seed: int, block: int) -> int:
    """Seed of the users of block ``block`` of an endless run (block 0: ``seed`` itself)."""
    if block == 0:
        return int(seed)
    return int(np.random.SeedSequence([int(seed), 3, int(block)]).generate_state(1)[0])


def rollout(policy: Policy, scenario: Scenario, users: UserDraw, seed: int = 0) -> Rollout:
    """Fly `policy` through every episode of `users` at once."""
    n = users.powers.shape[0]
    sim = BatchedSim(scenario, n, seed=channel_seed(seed), users=users)
    obs = sim.reset()
    policy.reset(n)
    traj = [sim.q.copy()]
    rewards, observed, moves = [], [], []
    while not sim.done:
        truth = sim.user_positions() if policy.needs_truth else None
        z, th = policy.act(obs, truth)
        obs = sim.step(z, th)
        traj.append(sim.q.copy())
        rewards.append(sim.true_rate)
        observed.append(obs.reward)
        moves.append(np.stack([np.broadcast_to(z, (n,)), np.broadcast_to(th, (n,))], -1))
    rewards = np.stack(rewards, 1)
    return Rollout(rewards.sum(1), np.stack(traj, 1), rewards, np.stack(moves, 1),
                   np.stack(observed, 1))


# ---------------------------------------------------------------------------- optimum

def _cache_dir() -> Path | None:
    d = os.environ.get("UAV_RL_CACHE", str(Path.home() / ".cache" / "uav_rl_ros"))
    if d in ("", "0", "off"):
        return None
    return Path(d) / "optimal"


def _truth_key(scenario: Scenario, tracks: np.ndarray, powers: np.ndarray, start) -> str:
    h = hashlib.sha256()
    ch = scenario.channel
    start = [float(start[0]), float(start[1])]
    h.update(json.dumps([start, scenario.horizon, scenario.max_step, ch.altitude,
                         ch.path_loss_exponent, ch.snr_ref, "v1"]).encode())
    h.update(np.ascontiguousarray(tracks, np.float64).tobytes())
    h.update(np.ascontiguousarray(powers, np.float64).tobytes())
    return h.hexdigest()[:32]


def optimal_episode(scenario: Scenario, tracks: np.ndarray, powers: np.ndarray,
                    use_cache: bool = True, start=None, draw: ChannelDraw | None = None):
    """Return the yardstick of one episode: (J, trajectory (T+1, 2)).

    The trajectory is the SCA optimum of the paper's path loss from `start` (default: the
    scenario's), cached on disk by the hash of that truth. J is its objective where the
    episode's large-scale channel is the paper's; otherwise (correlated shadowing, LoS
    excess loss) J is that trajectory's return on the episode's true large-scale channel,
    `draw` being this one episode's draw (N = 1), or the return of a pursuit of the best
    point of the true map (`_best_hover`: a hover with static users, each slot's best
    point with moving ones) where that is higher; the trajectory returned is the one whose
    J is returned.
    """
    from .optimal import solve_optimal

    start = scenario.start if start is None else start
    objective, traj = None, None
    cache = _cache_dir() if use_cache else None
    path = None
    if cache is not None:
        path = cache / f"{_truth_key(scenario, tracks, powers, start)}.npz"
        if path.is_file():
            objective, traj = _read_entry(path, scenario.horizon)
    if traj is None:
        static = bool(np.all(tracks == tracks[:1]))
        ch = scenario.channel
        res = solve_optimal(tracks[0] if static else tracks, powers, np.asarray(start, float),
                            scenario.horizon, scenario.max_step, ch.altitude,
                            ch.path_loss_exponent, ch.snr_ref)
        objective, traj = res.objective, res.trajectory
        if path is not None:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
                np.savez(tmp, objective=res.objective, trajectory=res.trajectory)
                os.replace(tmp, path)
            except OSError:
                pass
    if not scenario.channel.is_paper_large_scale:
        objective = large_scale_return(traj, tracks, powers, scenario.channel, draw)
        key = _channel_key(scenario, draw)
        objective, traj = _cached(path, key, scenario.horizon, lambda: max(
            [(objective, traj)] + [c for c in (
                _best_hover(scenario, tracks, powers, start, draw),
                _grid_path(scenario, tracks, powers, start, draw)) if c],
            key=lambda c: c[0]))
    return objective, traj


def _channel_key(scenario: Scenario, draw) -> str:
    # The candidates search the area (and fly within it); "v3": the grid path joined them,
    # older entries are stale.
    h = hashlib.sha256(json.dumps([scenario.to_dict()["channel"], scenario.area,
                                   scenario.bounds, "v3"], sort_keys=True).encode())
    for a in (() if draw is None else (draw.wavenumbers, draw.phases, draw.los_u)):
        if a is not None:
            h.update(np.ascontiguousarray(a, np.float64).tobytes())
    return h.hexdigest()[:16]


def _read_entry(path: Path, horizon: int):
    """(J, trajectory) of a cache entry, or (None, None) where it is damaged: recomputed then.

    Damaged means anything a killed writer, a full disk or a stray edit can leave: an
    empty or cut file (EOFError, BadZipFile), a missing array, a J that is not finite, a
    trajectory of the wrong shape.
    """
    try:
        with np.load(path) as z:
            objective, traj = float(z["objective"]), np.asarray(z["trajectory"], float)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None, None
    rows = traj.shape[0] if traj.ndim == 2 else -1
    if (not np.isfinite(objective) or traj.ndim != 2 or traj.shape[1] != 2
            or not np.all(np.isfinite(traj)) or rows != horizon + 1):
        return None, None
    return objective, traj


def _cached(path: Path | None, key: str, horizon: int, compute):
    """(J, trajectory) from the cache entry `path` + key, else computed and stored."""
    if path is None:
        return compute()
    path = path.with_name(f"{path.stem}-{key}.npz")
    if path.is_file():
        objective, traj = _read_entry(path, horizon)
        if traj is not None:
            return objective, traj
    objective, traj = compute()
    try:
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez(tmp, objective=objective, trajectory=traj)
        os.replace(tmp, path)
    except OSError:
        pass
    return objective, traj


HOVER_GRID_M = 2.0
"""Spacing of the grid on which `_best_hover` looks for the best point of the true map, metres."""
GRID_BUDGET = 2e8
"""Gains (grid points x users x shadowing sinusoids x distinct slots) a yardstick candidate
for moving users may evaluate; beyond it (users moving over a shadowed map: ~1e9, half a
minute an episode) the candidate is not tried. Static users evaluate one map: always."""


def _slot_runs(tracks) -> list[tuple[int, int]]:
    """[(first slot, how many slots)] of the runs of slots 1 .. T with the same users."""
    runs = []
    for t in range(1, len(tracks)):
        if runs and np.array_equal(tracks[t], tracks[runs[-1][0]]):
            runs[-1] = (runs[-1][0], runs[-1][1] + 1)
        else:
            runs.append((t, 1))
    return runs


def _grid_affordable(points: int, tracks, draw) -> bool:
    # Each run of slots with the same users is one evaluation of the grid.
    runs = len(_slot_runs(tracks))
    if runs <= 1:
        return True
    per = tracks.shape[-2] * (1 if draw is None or draw.phases is None else draw.phases.shape[-1])
    return points * per * runs <= GRID_BUDGET


def path_loss_only(scenario: Scenario, tracks, draw) -> bool:
    """Tell whether the episode's yardstick is the SCA's path on path loss alone.

    That is on a channel the SCA cannot model (shadowing, LoS) whose candidates with full
    knowledge are over GRID_BUDGET (users moving over a shadowed map): a ratio above 1 is
    then possible, and the reports say so.
    """
    if scenario.channel.is_paper_large_scale:
        return False
    from .channel import area_grid

    xs, ys, _ = area_grid(scenario.area, HOVER_GRID_M)
    return not _grid_affordable(len(xs) * len(ys), tracks, draw)


def _best_hover(scenario: Scenario, tracks, powers, start, draw):
    """(J, trajectory): fly at V to the best point of the true large-scale map, hover there.

    None beyond GRID_BUDGET.

    The SCA cannot see a shadowing field or the LoS loss; with static users the true
    optimum is mostly a hover over the best spot of the true map, so this feasible
    trajectory with full knowledge is a second candidate for the yardstick (the better of
    the two is kept). With moving users it pursues, slot by slot, the best spot of that
    slot's map (the SCA's path alone was beaten by plain es by 1.9x on a mobile high-rise map).
    """
    from .channel import area_grid, grid_gain_reduce, rate_terms
    from .optimal import _pursue

    ch = scenario.channel

    def best_on(runs, xs, ys):
        # The point of the grid with the highest rate summed over the slots of `runs`.
        q = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
        rate = sum(n * grid_gain_reduce(q, tracks[t], powers, ch, draw,
                                        lambda g: rate_terms(g, ch).sum(-1)) for t, n in runs)
        return q[int(np.argmax(rate))]

    xs, ys, spacing = area_grid(scenario.area, HOVER_GRID_M)
    if not _grid_affordable(len(xs) * len(ys), tracks, draw):
        return None

    def best_point(runs):
        best = best_on(runs, xs, ys)
        if spacing > HOVER_GRID_M:
            # A large area is searched on a coarser grid first, then at HOVER_GRID_M around
            # the best point of it.
            (x0, x1), (y0, y1) = scenario.area
            fx = np.arange(max(x0, best[0] - spacing), min(x1, best[0] + spacing) + 1e-9,
                           HOVER_GRID_M)
            fy = np.arange(max(y0, best[1] - spacing), min(y1, best[1] + spacing) + 1e-9,
                           HOVER_GRID_M)
            best = best_on(runs, np.append(fx, best[0]), np.append(fy, best[1]))
        return best

    def flown(targets):
        traj = _pursue(np.asarray(start, float), targets, scenario.max_step)
        return large_scale_return(traj, tracks, powers, scenario.channel, draw), traj

    # q_t is rated against the users of slot t (t = 1 .. T).
    runs = _slot_runs(tracks)
    hover = flown(np.broadcast_to(best_point(runs), (scenario.horizon, 2)))
    if len(runs) == 1:
        return hover
    # Moving users: also pursue the best point of each run of slots, and keep the better.
    targets = np.concatenate([np.broadcast_to(best_point([(t, 1)]), (n, 2)) for t, n in runs])
    return max(hover, flown(targets), key=lambda c: c[0])


DP_MAX_STATES = 50_000
"""Grid points beyond which `_grid_path` is not tried (a large area flown at a small V)."""


def _grid_path(scenario: Scenario, tracks, powers, start, draw):
    """(J, trajectory) of the best path over a grid of spacing V / sqrt 2, or None.

    A trajectory optimum the SCA cannot give where the gain is not a power of distance:
    dynamic programming over the grid points of the area, each slot a king's move (any of
    the 8 neighbours, diagonals V long, or a hover), from the grid point within V of the
    start that is best, maximising the true large-scale sum rate summed over the slots.
    None when the grid would have more than DP_MAX_STATES points or cost beyond GRID_BUDGET.
    """
    from .channel import grid_gain_reduce, rate_terms

    ch, v, horizon = scenario.channel, scenario.max_step, scenario.horizon
    h = v / np.sqrt(2.0) * (1.0 - 1e-9)        # a diagonal move stays within V
    (x0, x1), (y0, y1) = scenario.area
    if ((x1 - x0) / h + 1) * ((y1 - y0) / h + 1) > DP_MAX_STATES:    # before allocating it
        return None
    xs, ys = np.arange(x0, x1 + 1e-9, h), np.arange(y0, y1 + 1e-9, h)
    nx, ny = len(xs), len(ys)
    if nx * ny > DP_MAX_STATES or not _grid_affordable(nx * ny, tracks, draw):
        return None
    q = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)

    def rate(users):
        return grid_gain_reduce(q, users, powers, ch, draw,
                                lambda g: rate_terms(g, ch).sum(-1)).reshape(nx, ny)

    run_of = {}
    for run, n in _slot_runs(tracks):
        run_of.update({t: run for t in range(run, run + n)})
    rates = {}                                  # one grid evaluation per run of slots
    moves = [(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)]
    # value (nx, ny): the best sum of rates of slots t+1 .. T from a grid point at slot t.
    value = np.zeros((nx, ny))
    choice = np.zeros((horizon, nx, ny), np.int8)
    for t in range(horizon, 0, -1):
        run = run_of[t]
        if run not in rates:
            rates = {run: rate(tracks[run])}         # runs come in order: keep one
        gained = rates[run] + value                 # arrive at slot t
        padded = np.pad(gained, 1, constant_values=-np.inf)
        cand = np.stack([padded[1 + dx:1 + dx + nx, 1 + dy:1 + dy + ny] for dx, dy in moves])
        choice[t - 1] = np.argmax(cand, axis=0)
        value = cand.max(axis=0)
    start = np.asarray(start, float)
    near = np.linalg.norm(q - start, axis=-1) <= v
    if not near.any():
        return None
    first = np.flatnonzero(near)[int(np.argmax(gained.reshape(-1)[near]))]   # slot 1's
    i, j = divmod(int(first), ny)
    traj = [start, q[first]]
    for t in range(1, horizon):
        dx, dy = moves[choice[t, i, j]]
        i, j = i + dx, j + dy
        traj.append(q[i * ny + j])
    traj = np.array(traj)
    return large_scale_return(traj, tracks, powers, ch, draw), traj


def optimal_returns(scenario: Scenario, users: UserDraw,
                    progress=None) -> tuple[np.ndarray, np.ndarray]:
    """Return the yardstick of every episode of `users`: (J (N,), trajectories).

    Each episode's J and trajectory are `optimal_episode`'s.
    """
    js, trajs = [], []
    starts = users.start_points(scenario)
    for i in range(users.powers.shape[0]):
        draw = None if users.channel is None else users.channel.select(slice(i, i + 1))
        j, q = optimal_episode(scenario, users.tracks[i], users.powers[i], start=starts[i],
                               draw=draw)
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


def evaluate(policy: Policy | str, scenario: Scenario, episodes: int, seed: int,
             progress=None) -> EvalResult:
    """Mean/median/p05 ratio of J to the optimum over `episodes` seeded episodes."""
    return evaluate_many([policy], scenario, episodes, seed, progress)[0]


def evaluate_many(policies: list, scenario: Scenario, episodes: int, seed: int,
                  progress=None) -> list[EvalResult]:
    """`evaluate` for several policies on the same users, drawn and solved once."""
    users = eval_users(scenario, episodes, seed)
    opt_j, opt_q = optimal_returns(scenario, users, progress)
    sca_only = sum(path_loss_only(scenario, users.tracks[i], None if users.channel is None
                                  else users.channel.select(slice(i, i + 1)))
                   for i in range(episodes))
    out = []
    for policy in policies:
        if policy == "optimal":
            policy = OptimalReplay(opt_q, scenario.max_step)
        ro = rollout(policy, scenario, users, seed)
        res = EvalResult(scenario.name, policy.name, episodes, seed, ro.returns, opt_j)
        if sca_only:
            res.extra["path_loss_only_optima"] = int(sca_only)
        out.append(res)
    return out
