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

"""The batched simulator: N episodes of one scenario stepped at once.

Slot convention (used everywhere, incl. the optimiser and the topics): q_0 is the start,
measured before any move (slot 0); move t takes q_{t-1} to q_t and the UAV then observes
the RSS e_t and the sum rate R_t at q_t, t = 1..T. The return is J = sum_{t=1}^T R_t.

Which R_t J sums: the sum rate of the episode's large-scale channel at q_t
(`BatchedSim.true_rate`: path loss, LoS excess loss, correlated shadowing), the quantity
the SCA optimum is scored on. What the UAV reads (`Observation.reward`, `rss_dbw`) adds
small-scale fading, i.i.d. per-slot shadowing and measurement noise; on the paper's
channel, which has none of these, the two are the same numbers.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from . import channel
from .scenarios import Scenario, UserDraw, draw_starts, draw_users


@dataclass
class Observation:
    """What the UAV knows after slot t: only its own measurements and commands."""

    slot: int
    """t, moves made so far in this episode."""
    rss_dbw: np.ndarray
    """(N, K) received signal strength per user's channel, dBW."""
    reward: np.ndarray
    """(N,) observed sum rate R_t (R_0 at the start point is measured but not counted in J)."""
    last_move: np.ndarray
    """(N, 2) the last commanded move (dx, dy) after clipping z to [0, V], metres: what the UAV
    knows it asked for. (At an area edge the flown move can be shorter.)"""
    position: np.ndarray
    """(N, 2) sum of commanded moves since q_0: the UAV's own dead-reckoning, not the users'."""
    start: np.ndarray | None = None
    """(N, 2) q_0 of each episode, metres: the UAV knows where it took off (None: not known,
    a policy then assumes the scenario's start)."""


def polar_to_xy(step: np.ndarray, heading: np.ndarray) -> np.ndarray:
    return np.stack([step * np.cos(heading), step * np.sin(heading)], axis=-1)


def sanitize_move(step: np.ndarray, heading: np.ndarray,
                  max_step: float) -> tuple[np.ndarray, np.ndarray]:
    """Clip z to [0, V] and wrap theta to [0, 2 pi); a non-finite z or theta is a hover.

    The wrapped theta is both flown and reported (sim_node's /uav/rss), so a reader that
    dead-reckons from the report lands where the UAV did: 1e308 rad was echoed unwrapped.
    """
    step = np.asarray(step, float)
    heading = np.asarray(heading, float)
    bad = ~(np.isfinite(step) & np.isfinite(heading))
    step = np.where(bad, 0.0, np.clip(step, 0.0, max_step))
    with np.errstate(invalid="ignore"):
        wrapped = np.mod(heading, 2 * np.pi)
    # the mod of a tiny negative angle rounds up to 2 pi itself
    heading = np.where(bad | (wrapped >= 2 * np.pi), 0.0, wrapped)
    return step, heading


class BatchedSim:
    """N parallel episodes with their own `numpy.random.Generator`."""

    def __init__(self, scenario: Scenario, num_envs: int = 1, seed: int | None = None,
                 users: UserDraw | None = None):
        self.scenario = scenario
        self.num_envs = num_envs
        self.rng = np.random.default_rng(seed)
        self._given_users = users
        self.users: UserDraw | None = None
        self.q = np.zeros((num_envs, 2))
        self.t = 0
        self.true_rate = np.zeros(num_envs)
        """(N,) large-scale sum rate of the last slot: what J sums (see the module docstring)."""

    @property
    def horizon(self) -> int:
        return self.scenario.horizon

    def user_positions(self) -> np.ndarray:
        """(N, K, 2) users at the current slot (the truth, for viewers and oracles)."""
        return self.users.tracks[:, min(self.t, self.users.tracks.shape[1] - 1)]

    def reset(self, users: UserDraw | None = None) -> Observation:
        """Start N new episodes; users are drawn from this sim's generator unless given."""
        if users is not None:
            self.users = users
        elif self._given_users is not None:
            self.users, self._given_users = self._given_users, None
        else:
            self.users = draw_users(self.scenario, self.num_envs, self.rng)
        self.num_envs = self.users.powers.shape[0]
        scn = self.scenario
        # Hand-made draws without the random start or channel draw the scenario asks for:
        # draw those here, from this sim's generator.
        if self.users.starts is None and scn.random_start:
            self.users = replace(self.users, starts=draw_starts(scn, self.num_envs, self.rng))
        if self.users.channel is None and scn.channel.needs_episode_draw:
            self.users = replace(self.users, channel=channel.draw_episode_channel(
                scn.channel, self.num_envs, self.users.powers.shape[1], self.rng))
        self.q = self.users.start_points(scn)
        self.start = self.q.copy()
        self.t = 0
        self.dead_reckoning = np.zeros((self.num_envs, 2))
        # R_0 at q_0 is observed but not part of J, which sums slots 1..T.
        rss, reward = self._measure()
        return Observation(0, rss, reward, np.zeros((self.num_envs, 2)),
                           np.zeros((self.num_envs, 2)), self.start.copy())

    def _measure(self):
        m = channel.measure(self.q, self.user_positions(), self.users.powers,
                            self.scenario.channel, self.rng, self.users.channel)
        self.true_rate = m.true_rate
        return m.rss_dbw, m.reward

    def step(self, step: np.ndarray, heading: np.ndarray) -> Observation:
        """Apply one polar move per episode (z metres, theta radians) and observe slot t+1."""
        if self.t >= self.horizon:
            raise RuntimeError("episode is over; call reset()")
        scn = self.scenario
        z, th = sanitize_move(np.broadcast_to(step, (self.num_envs,)),
                              np.broadcast_to(heading, (self.num_envs,)), scn.max_step)
        move = polar_to_xy(z, th)
        q = self.q + move
        if scn.bounds:
            lo = np.array([scn.area[0][0], scn.area[1][0]])
            hi = np.array([scn.area[0][1], scn.area[1][1]])
            q = np.clip(q, lo, hi)
        self.q = q
        self.t += 1
        rss, reward = self._measure()
        self.dead_reckoning = self.dead_reckoning + move
        return Observation(self.t, rss, reward, move, self.dead_reckoning.copy(),
                           self.start.copy())

    @property
    def done(self) -> bool:
        return self.t >= self.horizon
