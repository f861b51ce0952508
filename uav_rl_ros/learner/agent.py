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

"""The learned policy as a `Policy`: window -> state -> mu(F(S)) -> polar move."""
from __future__ import annotations

import copy
from importlib import resources
from pathlib import Path

import numpy as np
import torch

from ..baselines import Policy
from ..features import DifferenceWindow, state_dim
from .checkpoint import CheckpointError, checkpoint_config, load_into, read_checkpoint
from .config import TrainConfig, usable_threads
from .dpg import DPGAgent
from .networks import to_move


def build_state(window: DifferenceWindow, cfg: TrainConfig, horizon: int, max_step: float,
                start=None, area=None, altitude=None):
    """(state (N, D), frame angle (N,)): actions are read relative to the frame angle.

    `start` and `area`: where the UAV began and flies ('robust' heads for the area's centre
    until its fit has three points; `features.probe_angle`); `altitude`: the UAV's, for the
    'robust' step gain (`features.gain_scale`; None: the area's alone).
    """
    return window.state(cfg.state, horizon, max_step, cfg.rss_unit, cfg.input_scale, start, area,
                        altitude)


class Float64Actor:
    """A trained agent's feature network and actor, in float64 on copies: states -> u.

    float32 rounding differs with the batch size and the closed loop amplifies it, so a
    batched eval and a one-episode node (or a gym env) would drift apart.
    """

    def __init__(self, agent: DPGAgent):
        self._feature = copy.deepcopy(agent.feature).double().eval()
        self._actor = copy.deepcopy(agent.actor).double().eval()

    def __call__(self, states: np.ndarray) -> np.ndarray:
        """(N, state_dim) -> (N, action_dim) actions, unclipped."""
        with torch.no_grad():
            return self._actor(self._feature(torch.as_tensor(states, dtype=torch.float64))).numpy()


class DpgPolicy(Policy):
    """Batched inference with a trained actor; the same code serves eval and policy_node."""

    name = "dpg"

    def __init__(self, agent: DPGAgent, horizon: int, max_step: float, seed: int | None = None,
                 noise_std: float = 0.0, label: str = "dpg", start=(10.0, 10.0),
                 area=((0.0, 100.0), (0.0, 100.0)), altitude=None):
        super().__init__(max_step, seed)
        self.start = np.asarray(start, float)
        self.area = area
        self.altitude = altitude
        self.agent, self.cfg = agent, agent.cfg
        self._net = Float64Actor(agent)
        self.horizon = horizon
        self.noise_std = noise_std
        self.window = DifferenceWindow(self.cfg.window)
        self.name = label

    def act(self, obs, truth=None):
        if obs.slot == 0:
            self.window.reset(obs.rss_dbw, obs.reward)
        else:
            self.window.push(obs.rss_dbw, obs.last_move, obs.reward)
        n = obs.rss_dbw.shape[0]
        if self.cfg.random_warmup and obs.slot < self.cfg.window:
            # Footnote 2: the first L moves are random, so the window is full of real differences.
            return self.rng.uniform(0, self.max_step, n), self.rng.uniform(0, 2 * np.pi, n)
        start = getattr(obs, "start", None)
        s, frame = build_state(self.window, self.cfg, self.horizon, self.max_step,
                               self.start if start is None else start, self.area,
                               self.altitude)
        u = self._net(s)
        if self.noise_std > 0:
            u = u + self.rng.normal(0.0, self.noise_std, u.shape)
        u = np.clip(u, self.agent.lo, self.agent.hi)
        z, th = to_move(u, self.cfg.action, self.max_step)
        return np.asarray(z, float), np.mod(np.asarray(th, float) + frame, 2 * np.pi)


def shipped_policy_path(name: str = "default") -> Path:
    """Return the file of a policy shipped in the package: 'default', or one per scenario."""
    return Path(str(resources.files("uav_rl_ros") / "policies" / f"{name}.safetensors"))


def shipped_policy_names() -> list[str]:
    folder = shipped_policy_path().parent
    return sorted(p.name[:-len(".safetensors")] for p in folder.glob("*.safetensors"))


def scenario_policy_path(scenario: str) -> Path | None:
    """Return the shipped policy trained on this scenario alone ('two-stage'), or None."""
    path = shipped_policy_path(scenario)
    return path if scenario != "default" and path.is_file() else None


def resolve_checkpoint(text: str) -> str:
    """Resolve a checkpoint argument: a file path, or the name of a shipped policy ('two-stage').

    A file of that name wins; the name is tried only when no such file exists.
    """
    if not text or Path(text).is_file() or "/" in text or text.endswith(".safetensors"):
        return text
    shipped = shipped_policy_path(text)
    return str(shipped) if shipped.is_file() else text


def load_agent(path) -> tuple[DPGAgent, dict]:
    """Load a policy-only agent (actor and feature network) from any of our checkpoints."""
    tensors, meta = read_checkpoint(path)
    cfg, sdim, progress = checkpoint_config(meta, path)
    agent = DPGAgent(cfg, sdim)
    load_into(agent, tensors, path, full=False)
    agent.eval()
    return agent, progress


def load_dpg_policy(path: str | None, scenario, seed: int | None = None,
                    noise_std: float = 0.0) -> DpgPolicy:
    """`path` None means the shipped default policy; it flies at the scenario's altitude."""
    p = Path(path) if path else shipped_policy_path()
    agent, _ = load_agent(p)
    cfg = agent.cfg
    need = state_dim(cfg.state, cfg.window, scenario.num_users)
    if need != agent.state_dim:
        raise CheckpointError(f"checkpoint {str(p)!r}: trained for state size {agent.state_dim}, "
                              f"scenario {scenario.name!r} gives {need} "
                              f"(K = {scenario.num_users})")
    torch.set_num_threads(usable_threads(cfg.torch_threads))
    return DpgPolicy(agent, scenario.horizon, scenario.max_step, seed, noise_std,
                     start=scenario.start, area=scenario.area, altitude=scenario.channel.altitude)
