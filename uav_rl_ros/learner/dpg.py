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

"""Deterministic policy gradient (Algorithm 1), with TD3's fixes as options.

One update reads like the paper: sample a minibatch, the target y under no_grad,
the critic loss (2), then (every `policy_delay` updates) the policy gradient (3)
and the target-network update. The feature network F is shared by actor and critic
and, as in the paper, is trained by both losses.
"""
from __future__ import annotations

import copy
import math

import numpy as np
import torch
from torch import nn

from .buffer import Batch
from .config import TrainConfig
from .networks import DISC_ACTIONS, DISC_FULL, Actor, Critic, FeatureNet, action_bounds


def learning_reward(cfg: TrainConfig, reward: np.ndarray, prev_reward: np.ndarray) -> np.ndarray:
    """Return the reward the learner stores for R_{t+1} (the slot's sum rate).

    It is computed per `reward_transform`: 'linear' is the paper's R_t; 'log' and 'log_diff'
    (the potential-based shaping log R_{t+1} - log R_t) put moves far from and close to the
    users on one scale.
    """
    r = np.asarray(reward, float)
    if cfg.reward_transform == "log":
        r = np.log(np.maximum(r, 1e-12))
    elif cfg.reward_transform == "log_diff":
        r = (np.log(np.maximum(r, 1e-12))
             - np.log(np.maximum(np.asarray(prev_reward, float), 1e-12)))
    return r * cfg.reward_scale


class DPGAgent(nn.Module):
    def __init__(self, cfg: TrainConfig, state_dim: int):
        super().__init__()
        self.cfg = cfg
        self.state_dim = state_dim
        self.feature = FeatureNet(cfg.feature, state_dim, cfg.window, cfg.feature_dim)
        f = self.feature.out_dim
        self.actor = Actor(f, cfg.hidden, cfg.action,
                           cfg.residual_scale if cfg.actor_base == "es" else 0.0,
                           cfg.residual_dither)
        self.critics = nn.ModuleList([Critic(f, cfg.hidden)
                                      for _ in range(2 if cfg.twin_critic else 1)])
        self.feature_targ = copy.deepcopy(self.feature)
        self.actor_targ = copy.deepcopy(self.actor)
        self.critics_targ = copy.deepcopy(self.critics)
        for m in (self.feature_targ, self.actor_targ, self.critics_targ):
            m.requires_grad_(False)
        shared = list(self.feature.parameters())
        self.actor_opt = torch.optim.Adam(list(self.actor.parameters()) + shared, lr=cfg.actor_lr)
        self.critic_opt = torch.optim.Adam(list(self.critics.parameters()) + shared,
                                           lr=cfg.critic_lr)
        self.lo, self.hi = action_bounds(cfg.action)
        self.updates = 0
        if cfg.actor_init == "forward" and cfg.action in DISC_ACTIONS and cfg.actor_base == "none":
            # Start as "keep climbing": with the egocentric state, u = (+1, 0) flies along the
            # fitted ascent direction at full step; learning then refines probing and stopping.
            with torch.no_grad():
                last = self.actor.net[-2]
                last.weight.mul_(0.1)
                last.bias.copy_(torch.tensor([math.atanh(0.85), 0.0]))   # |u| = 0.85: full step
            self.actor_targ.load_state_dict(self.actor.state_dict())

    # ------------------------------------------------------------------ acting

    @torch.no_grad()
    def act(self, state: np.ndarray, noise_std: float = 0.0,
            rng: np.random.Generator | None = None) -> np.ndarray:
        """mu(F(S_t)) + N_t in the normalised action space, clipped to its box."""
        u = self.actor(self.feature(torch.as_tensor(state, dtype=torch.float32))).numpy()
        if noise_std > 0:
            u = u + (rng or np.random.default_rng()).normal(0.0, noise_std, u.shape)
        return np.clip(u, self.lo, self.hi)

    # ------------------------------------------------------------------ learning

    def update(self, batch: Batch) -> dict:
        cfg = self.cfg
        s, a, r, s2, term = batch
        with torch.no_grad():
            f2 = self.feature_targ(s2)
            a2 = self.actor_targ(f2)
            if cfg.target_noise > 0:
                eps = (torch.randn_like(a2) * cfg.target_noise).clamp(-cfg.target_noise_clip,
                                                                      cfg.target_noise_clip)
                a2 = (a2 + eps).clamp(self.lo, self.hi)
            q2 = torch.stack([q(f2, a2) for q in self.critics_targ]).min(0).values
            y = r + cfg.gamma * (1.0 - term) * q2
        f = self.feature(s)
        # Loss (2): 1/(2N) sum (y - Q)^2, per critic.
        critic_loss = sum(0.5 * ((y - q(f, a)) ** 2).mean() for q in self.critics)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        if cfg.grad_clip > 0:
            nn.utils.clip_grad_norm_(list(self.critics.parameters())
                                     + list(self.feature.parameters()), cfg.grad_clip)
        self.critic_opt.step()
        self.updates += 1
        info = {"critic_loss": critic_loss.item()}
        if self.updates % cfg.policy_delay == 0 and self.updates > cfg.critic_warmup:
            # Gradient (3): ascend Q(F(S), mu(F(S))) in the policy's parameters.
            f = self.feature(s)
            mu = self.actor(f)
            actor_loss = -self.critics[0](f, mu).mean()
            if cfg.residual_penalty > 0 and self.actor.residual_scale > 0:
                # A trust region around es_filtered: change its gains only where the critic
                # says it pays.
                actor_loss = (actor_loss
                              + cfg.residual_penalty * self.actor.net(f).square().sum(-1).mean())
            if cfg.disc_penalty > 0 and cfg.action in DISC_ACTIONS:
                actor_loss = actor_loss + cfg.disc_penalty * torch.relu(
                    mu.norm(dim=-1) - DISC_FULL).square().mean()
            self.actor_opt.zero_grad(set_to_none=True)
            actor_loss.backward()
            if cfg.grad_clip > 0:
                nn.utils.clip_grad_norm_(list(self.actor.parameters())
                                         + list(self.feature.parameters()), cfg.grad_clip)
            self.actor_opt.step()
            info["actor_loss"] = actor_loss.item()
            if cfg.target_update == "soft":
                self.soft_update(cfg.tau)
        return info

    @torch.no_grad()
    def soft_update(self, tau: float) -> None:
        for net, targ in ((self.feature, self.feature_targ), (self.actor, self.actor_targ),
                          (self.critics, self.critics_targ)):
            for p, pt in zip(net.parameters(), targ.parameters()):
                pt.mul_(1.0 - tau).add_(p, alpha=tau)

    @torch.no_grad()
    def hard_update(self) -> None:
        """theta_Q' = theta_Q and theta_mu' = theta_mu (Algorithm 1, step 14)."""
        self.soft_update(1.0)
