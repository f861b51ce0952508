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

"""Non-learning policies: hover, random, oracle (knows the users) and extremum seeking.

A policy is batched: `reset(num_envs)` at the start of N episodes, then `act(obs)`
once per slot returns (step z in metres, heading theta in radians), each of shape (N,).
Only `oracle` (needs_truth) is handed the hidden user positions; the others see what
the UAV itself measures.
"""
from __future__ import annotations

import numpy as np

from .features import DifferenceWindow, gain_scale, length_scale, probe_angle
from .sim import Observation


class Policy:
    """The interface shared by baselines, the learned policy and policy_node."""

    name = "policy"
    needs_truth = False

    def __init__(self, max_step: float = 2.0, seed: int | None = None):
        self.max_step = max_step
        self.rng = np.random.default_rng(seed)
        self.num_envs = 1

    def reset(self, num_envs: int) -> None:
        self.num_envs = num_envs

    def act(self, obs: Observation,
            truth: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError


class Hover(Policy):
    """Stay at the start point: the floor every policy must clear."""

    name = "hover"

    def act(self, obs, truth=None):
        n = obs.rss_dbw.shape[0]
        return np.zeros(n), np.zeros(n)


class RandomMoves(Policy):
    """Uniform step in [0, V] and heading in [0, 2 pi): the paper's warm-up actions."""

    name = "random"

    def act(self, obs, truth=None):
        n = obs.rss_dbw.shape[0]
        return self.rng.uniform(0, self.max_step, n), self.rng.uniform(0, 2 * np.pi, n)


def _start(policy: Policy, obs: Observation) -> np.ndarray:
    """q_0 of each episode: the observation's (the UAV knows its take-off), else the scenario's."""
    start = getattr(obs, "start", None)
    return policy.start if start is None else start


class Oracle(Policy):
    """Knows the users: flies straight at V to their centroid, then hovers above it."""

    name = "oracle"
    needs_truth = True

    def __init__(self, max_step=2.0, seed=None, start=(10.0, 10.0)):
        super().__init__(max_step, seed)
        self.start = np.asarray(start, float)

    def act(self, obs, truth=None):
        q = _start(self, obs) + obs.position
        delta = truth.mean(axis=1) - q
        dist = np.linalg.norm(delta, axis=-1)
        return np.minimum(dist, self.max_step), np.arctan2(delta[:, 1], delta[:, 0])


class ExtremumSeeking(Policy):
    """Model-free extremum seeking on the observed sum rate.

    It knows only its own dead-reckoned positions and the rewards it observed. Each
    slot it fits log R ~ c + g . q by least squares over the last `memory` slots (log,
    because R falls as a power of distance, which makes the fit well-conditioned far and
    near), heads along the estimated gradient g with an alternating dither that keeps
    the fit excited across the direction of travel, and takes a Newton-like step
    `gain * |g|` capped at V, so it slows down and settles near the peak instead of
    orbiting it. Before it has three points it probes towards the area's centre.
    """

    name = "es"

    def __init__(self, max_step=2.0, seed=None, start=(10.0, 10.0), area=((0, 100), (0, 100)),
                 memory=4, dither_rad=0.2, gain=400.0):
        super().__init__(max_step, seed)
        self.start = np.asarray(start, float)
        self.centre = np.array([np.mean(area[0]), np.mean(area[1])])
        # gain is m^2 on the paper's 100 m area (see features.ES_GAIN)
        self.memory, self.dither = memory, dither_rad
        self.gain = gain * length_scale(area) ** 2

    def reset(self, num_envs):
        super().reset(num_envs)
        self.pos: list[np.ndarray] = []
        self.logr: list[np.ndarray] = []

    def act(self, obs, truth=None):
        n = obs.rss_dbw.shape[0]
        if obs.slot == 0:
            self.reset(n)
        else:
            self.pos.append(obs.position.copy())
            self.logr.append(np.log(np.maximum(obs.reward, 1e-300)))
            self.pos, self.logr = self.pos[-self.memory:], self.logr[-self.memory:]
        sign = 1.0 if obs.slot % 2 == 0 else -1.0
        if len(self.pos) < 3:
            toward = self.centre - (_start(self, obs) + obs.position)
            heading = np.arctan2(toward[:, 1], toward[:, 0]) + sign * self.dither
            return np.full(n, self.max_step), heading
        p = np.stack(self.pos, axis=1)                  # (N, M, 2)
        y = np.stack(self.logr, axis=1)                 # (N, M)
        pc = p - p.mean(axis=1, keepdims=True)
        yc = y - y.mean(axis=1, keepdims=True)
        # Batched 2x2 normal equations with a tiny ridge for collinear histories.
        a = np.einsum("nmi,nmj->nij", pc, pc)
        a = a + (1e-6 + 1e-9 * np.trace(a, axis1=1, axis2=2))[:, None, None] * np.eye(2)
        b = np.einsum("nmi,nm->ni", pc, yc)
        g = np.linalg.solve(a, b[..., None])[..., 0]
        norm = np.linalg.norm(g, axis=-1)
        heading = np.arctan2(g[:, 1], g[:, 0]) + sign * self.dither
        step = np.minimum(self.max_step, self.gain * norm)
        return step, heading


class FilteredExtremumSeeking(Policy):
    """es with the filtering a careful engineer would give it, for noisy readings.

    The same idea as `es` (climb the fitted gradient of log R with a dither), but the fit
    is a weighted least-squares over the last FIT_MEMORY slots instead of 4, the step is
    shrunk where the fitted slope is within noise of zero (its t-statistic), and the
    history is dropped when log R jumps by more than a V-metre move can cause (the users
    moved). On a clean channel it flies like `es`; with noisy rates it averages. The fit
    and the move are `features.DifferenceWindow.es_proposal`, which the learned 'robust'
    policy starts from, so the two are compared on exactly the same filtering.
    """

    name = "es_filtered"

    def __init__(self, max_step=2.0, seed=None, start=(10.0, 10.0), area=((0, 100), (0, 100)),
                 altitude=None):
        super().__init__(max_step, seed)
        self.start = np.asarray(start, float)
        self.area = area
        self.scale = gain_scale(area, altitude)   # the UAV knows its altitude (None: not told)
        self.window = DifferenceWindow(1)

    def act(self, obs, truth=None):
        if obs.slot == 0:
            self.window.reset(obs.rss_dbw, obs.reward)
        else:
            self.window.push(obs.rss_dbw, obs.last_move, obs.reward)
        start = getattr(obs, "start", None)
        probe = probe_angle(self.start if start is None else start, self.window.position,
                            self.area)
        z, frame, rel = self.window.es_proposal(probe, self.max_step,
                                                scale=self.scale)
        return z, np.mod(frame + rel, 2 * np.pi)


BASELINES = {"hover": Hover, "random": RandomMoves, "oracle": Oracle, "es": ExtremumSeeking,
             "es_filtered": FilteredExtremumSeeking}


SCENARIO = object()
"""make_baseline's default altitude: the scenario's own."""


def make_baseline(name: str, scenario, seed: int | None = None, altitude=SCENARIO) -> Policy:
    cls = BASELINES[name]
    kw = {"max_step": scenario.max_step, "seed": seed}
    if cls in (Oracle, ExtremumSeeking, FilteredExtremumSeeking):
        kw["start"] = scenario.start
    if cls in (ExtremumSeeking, FilteredExtremumSeeking):
        kw["area"] = scenario.area
    if cls is FilteredExtremumSeeking:
        # The UAV knows its own altitude; a node not told it passes None (the area's gain).
        kw["altitude"] = scenario.channel.altitude if altitude is SCENARIO else altitude
    return cls(**kw)
