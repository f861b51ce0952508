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

"""Feature (F), policy (mu) and value (Q) networks of Algorithm 1.

Actions live in a normalised space inside the learner, u in [-1, 1]^2 ('disc', 'disc_log')
or [0, 1]^2 ('polar_sigmoid'); `to_move` is the one explicit step to physical units.
"""
from __future__ import annotations

import math

import torch
from torch import nn

from ..features import DISC_FULL_UNITS


def mlp(sizes: list[int], out_act: nn.Module | None = None) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    if out_act is not None:
        layers.append(out_act)
    return nn.Sequential(*layers)


class FeatureNet(nn.Module):
    """The paper's recurrent feature network over the L-step window, or the identity."""

    def __init__(self, kind: str, state_dim: int, window: int, out_dim: int):
        super().__init__()
        self.kind, self.window = kind, window
        if kind == "gru":
            self.step_dim = state_dim // window
            self.rnn = nn.GRU(self.step_dim, out_dim, batch_first=True)
            self.out_dim = out_dim
        else:
            self.out_dim = state_dim

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        if self.kind != "gru":
            return s
        # The window is stored newest first; the GRU reads it oldest first.
        seq = s.view(s.shape[0], self.window, self.step_dim).flip(1)
        _, h = self.rnn(seq)
        return h[-1]


class Actor(nn.Module):
    """mu: the action from the features; with `residual_scale` > 0, a learned correction of es.

    Residual form (actor_base 'es'): the state's last two entries are the filtered
    extremum-seeking move u_es in 'disc' units (a step r_es = |u_es| and a dither angle
    a_es off the ascent direction). The network's two outputs g in (-1, 1) scale them: the
    step by 2^(residual_scale g_0) (capped at a full step), the dither by 1 + g_1 (none to
    twice; with `residual_dither` False the dither stays es's). The last layer starts at
    zero, so the untrained policy flies exactly es_filtered, and DPG can only make it bolder
    or more careful (and, with the dither gain, straighter or wider) -- never a move es would
    not consider, which keeps a correction learned on one map from doing harm on another.
    """

    def __init__(self, in_dim: int, hidden: list[int], action: str, residual_scale: float = 0.0,
                 residual_dither: bool = True):
        super().__init__()
        self.action = action
        self.residual_scale = float(residual_scale)
        self.residual_dither = bool(residual_dither)
        self.net = mlp([in_dim, *hidden, 2],
                       nn.Sigmoid() if action == "polar_sigmoid" else nn.Tanh())
        if self.residual_scale > 0:
            with torch.no_grad():
                self.net[-2].weight.zero_()
                self.net[-2].bias.zero_()

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        if self.residual_scale <= 0:
            return self.net(f)
        return self.from_gains(f, self.net(f))

    def from_gains(self, f: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """Return the 'disc' action of gains g (..., 2) applied to the es move carried in f."""
        ux, uy = f[..., -2], f[..., -1]
        r = torch.sqrt(ux * ux + uy * uy) * torch.exp2(self.residual_scale * g[..., 0])
        r = torch.clamp(r, max=DISC_FULL)
        a = torch.atan2(uy, ux)
        if self.residual_dither:
            a = a * (1.0 + g[..., 1])
        return torch.stack([r * torch.cos(a), r * torch.sin(a)], -1)


class Critic(nn.Module):
    def __init__(self, in_dim: int, hidden: list[int]):
        super().__init__()
        self.net = mlp([in_dim + 2, *hidden, 1])

    def forward(self, f: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([f, u], dim=-1)).squeeze(-1)


DISC_FULL = DISC_FULL_UNITS
"""'disc' action: |u| >= DISC_FULL is a full step V, so full speed is reachable without
saturating tanh (a saturated tanh has no gradient left to learn to slow down with)."""
DISC_LOG_K = 4.0
"""'disc_log' action: the step is V exp(K (r - 1)), r = min(|u| / DISC_FULL, 1), so the same
change of |u| scales the step by the same factor at any speed: halving a 2 m step near the
users is as easy to find as halving a 20 cm one (the smallest step, at u = 0, is V e^-K)."""
DISC_ACTIONS = ("disc", "disc_log")


def to_move(u, action: str, max_step: float):
    """Normalised action -> (step z in [0, V] metres, heading theta radians); numpy or torch."""
    if action == "polar_sigmoid":
        return u[..., 0] * max_step, u[..., 1] * 2 * math.pi
    lib = torch if isinstance(u, torch.Tensor) else __import__("numpy")
    r = lib.sqrt(u[..., 0] ** 2 + u[..., 1] ** 2) / DISC_FULL
    r = lib.clip(r, 0.0, 1.0) if lib is not torch else r.clamp(0.0, 1.0)
    step = max_step * (lib.exp(DISC_LOG_K * (r - 1.0)) if action == "disc_log" else r)
    return step, lib.arctan2(u[..., 1], u[..., 0])


def action_bounds(action: str) -> tuple[float, float]:
    return (0.0, 1.0) if action == "polar_sigmoid" else (-1.0, 1.0)
