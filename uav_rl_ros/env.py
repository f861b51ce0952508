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

"""Gymnasium environments over the batched simulator.

The observation is the agent's view only -- the state vector of `features.py` built
from RSS differences and the UAV's own moves -- never user positions. The action is
a point u in [-1, 1]^2: step V * min(|u| / 0.8, 1), heading atan2(u_y, u_x) (no 0/2pi seam),
measured in the state's egocentric frame (features.py) for the pooled states.
The reward is the slot's sum rate R_t. The horizon T ends an episode with
`terminated=True`, because time is part of the observation: J is a finite-horizon
return, so nothing should be bootstrapped past slot T.

    import gymnasium as gym, uav_rl_ros.env
    env = gym.make("uav_rl_ros/Tracking-v0", scenario="heterogeneous")
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from .features import STATES, DifferenceWindow, state_dim
from .learner.networks import to_move
from .scenarios import Scenario, draw_users, load_scenario
from .sim import BatchedSim


def _obs_space(state: str, window: int, k: int) -> spaces.Box:
    return spaces.Box(-np.inf, np.inf, (state_dim(state, window, k),), np.float32)


class _Core:
    """Shared by both envs: sim + difference window + state builder."""

    def __init__(self, scenario, num_envs, state, window, rss_unit):
        if state not in STATES:
            raise ValueError(f"state {state!r}: must be one of {', '.join(STATES)}")
        self.scenario: Scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        self.num_envs, self.state, self.rss_unit = num_envs, state, rss_unit
        self.window = window or self.scenario.window
        self.sim = BatchedSim(self.scenario, num_envs)
        self.win = DifferenceWindow(self.window)

    def reset(self, rng: np.random.Generator) -> np.ndarray:
        self.sim.rng = rng
        obs = self.sim.reset(draw_users(self.scenario, self.num_envs, rng))
        self.win.reset(obs.rss_dbw)
        return self.observe()

    def observe(self) -> np.ndarray:
        s, self.frame = self.win.state(self.state, self.scenario.horizon, self.scenario.max_step, self.rss_unit)
        return s.astype(np.float32)

    def step(self, u: np.ndarray):
        u = np.nan_to_num(np.asarray(u, float).reshape(self.num_envs, 2), nan=0.0, posinf=1.0, neginf=-1.0)
        z, th = to_move(np.clip(u, -1.0, 1.0), "disc", self.scenario.max_step)
        obs = self.sim.step(z, th + self.frame)
        self.win.push(obs.rss_dbw, obs.last_move)
        return self.observe(), obs.reward.astype(np.float64), self.sim.done


class UavTrackingEnv(gym.Env):
    """One episode at a time (what Stable-Baselines3 and most libraries expect)."""

    metadata = {"render_modes": []}

    def __init__(self, scenario="heterogeneous", state: str = "pooled", window: int | None = None,
                 rss_unit: str = "db"):
        self.core = _Core(scenario, 1, state, window, rss_unit)
        self.observation_space = _obs_space(state, self.core.window, self.core.scenario.num_users)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.core.reset(self.np_random)[0], {}

    def step(self, action):
        obs, reward, done = self.core.step(action)
        info = {"position": self.core.sim.q[0].copy()} if done else {}
        return obs[0], float(reward[0]), bool(done), False, info


class UavTrackingVectorEnv(VectorEnv):
    """N episodes stepped at once by the batched simulator (same-step autoreset)."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int = 8, scenario="heterogeneous", state: str = "pooled",
                 window: int | None = None, rss_unit: str = "db"):
        self.core = _Core(scenario, num_envs, state, window, rss_unit)
        self.num_envs = num_envs
        self.single_observation_space = _obs_space(state, self.core.window, self.core.scenario.num_users)
        self.single_action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self._rng = np.random.default_rng()

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        return self.core.reset(self._rng), {}

    def step(self, actions):
        obs, reward, done = self.core.step(actions)
        n = self.num_envs
        term = np.full(n, done)
        infos = {}
        if done:
            infos = {"final_obs": obs, "_final_obs": term.copy()}
            obs = self.core.reset(self._rng)
        return obs, reward, term, np.zeros(n, bool), infos


gym.register("uav_rl_ros/Tracking-v0", entry_point="uav_rl_ros.env:UavTrackingEnv")
