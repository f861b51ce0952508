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

"""The air-to-ground channel of the paper's Section II, batched with numpy.

Everything here is the hidden truth: the agent never sees positions, powers or
these parameters, only what `rss_dbw` and `sum_rate` return for its own position.

Shapes: positions are (..., 2) for the UAV and (..., K, 2) for users; results are
(..., K) per user or (...) summed. Leading dimensions broadcast, so one call steps
N episodes at once.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LN10_OVER_10 = np.log(10.0) / 10.0


@dataclass(frozen=True)
class ChannelParams:
    """Propagation parameters (paper defaults: H = 30 m, beta = 2, gamma0/sigma = 1)."""

    altitude: float = 30.0
    """UAV altitude H above the users, metres."""
    path_loss_exponent: float = 2.0
    """beta: received power falls as d^-beta."""
    ref_gain_db: float = 0.0
    """gamma0, the channel gain at the 1 m reference distance, dB."""
    noise_power_db: float = 0.0
    """sigma, the receiver noise power, dBW (gamma0/sigma = 1 by default)."""
    shadowing_std_db: float = 0.0
    """Log-normal shadowing, i.i.d. per user and slot, std in dB (0 = off, the paper)."""
    fading: str = "none"
    """Small-scale fading of the instantaneous power: 'none' (paper), 'rayleigh' or 'rician'."""
    rician_k_db: float = 10.0
    """Rician K-factor in dB, used when fading = 'rician'."""
    rss_noise_std_db: float = 0.0
    """Measurement noise added to the reported RSS only (not to the rate), std in dB."""

    @property
    def gamma0(self) -> float:
        return 10.0 ** (self.ref_gain_db / 10.0)

    @property
    def sigma(self) -> float:
        return 10.0 ** (self.noise_power_db / 10.0)

    @property
    def snr_ref(self) -> float:
        """gamma0 / sigma, linear: what the optimiser needs besides geometry."""
        return self.gamma0 / self.sigma

    @property
    def is_deterministic(self) -> bool:
        return self.shadowing_std_db == 0 and self.fading == "none" and self.rss_noise_std_db == 0


def squared_distance(q: np.ndarray, users: np.ndarray, altitude: float) -> np.ndarray:
    """d_k^2 = ||q - w_k||^2 + H^2, shape (..., K)."""
    # Per-axis differences on (..., K) arrays: several times faster than broadcasting the
    # (..., K, 2) difference and reducing the short last axis, and this is the sim's hot loop.
    users = np.asarray(users)
    q = np.asarray(q)
    dx = np.subtract(users[..., 0], q[..., 0, None], dtype=float)
    dy = np.subtract(users[..., 1], q[..., 1, None], dtype=float)
    dx *= dx
    dy *= dy
    dx += dy
    dx += altitude * altitude
    return dx


def distance(q: np.ndarray, users: np.ndarray, altitude: float) -> np.ndarray:
    """3-D UAV-to-user distance d_k, shape (..., K)."""
    return np.sqrt(squared_distance(q, users, altitude))


def mean_gain(q: np.ndarray, users: np.ndarray, powers: np.ndarray, ch: ChannelParams) -> np.ndarray:
    """Received power p_k * gamma0 / d_k^beta in W (no fading), shape (..., K)."""
    d2 = squared_distance(q, users, ch.altitude)
    if ch.path_loss_exponent == 2.0:
        gain = np.reciprocal(d2, out=d2)             # the paper's beta = 2: no pow needed
    else:
        gain = np.power(d2, -0.5 * ch.path_loss_exponent, out=d2)
    gain *= powers
    if ch.ref_gain_db != 0.0:
        gain *= ch.gamma0
    return gain


def rate_terms(received_w: np.ndarray, ch: ChannelParams) -> np.ndarray:
    """Per-user rate log2(1 + e_k / sigma), bit/s/Hz."""
    snr = received_w / ch.sigma if ch.noise_power_db != 0.0 else received_w
    # log1p: SNRs far below 1 (users 30 m and more away) keep their precision.
    out = np.log1p(snr)
    out *= 1.0 / np.log(2.0)
    return out


def sum_rate(q: np.ndarray, users: np.ndarray, powers: np.ndarray, ch: ChannelParams) -> np.ndarray:
    """R_t = sum_k log2(1 + p_k gamma0 / (sigma d_k^beta)), the deterministic slot reward."""
    return rate_terms(mean_gain(q, users, powers, ch), ch).sum(axis=-1)


def to_dbw(received_w: np.ndarray) -> np.ndarray:
    """Power in W to dBW (dB relative to 1 W), the unit of /uav/rss."""
    out = np.log10(np.maximum(received_w, 1e-300))
    out *= 10.0
    return out


def random_gain(shape: tuple, ch: ChannelParams, rng: np.random.Generator) -> np.ndarray:
    """Multiplicative shadowing x fading power factor with unit mean (ones when off)."""
    g = np.ones(shape)
    if ch.shadowing_std_db > 0:
        # Mean-corrected log-normal so shadowing does not change the average power.
        s = ch.shadowing_std_db * LN10_OVER_10
        g *= np.exp(rng.normal(0.0, s, shape) - 0.5 * s * s)
    if ch.fading == "rayleigh":
        g *= rng.exponential(1.0, shape)
    elif ch.fading == "rician":
        k = 10.0 ** (ch.rician_k_db / 10.0)
        los = np.sqrt(k / (k + 1.0))
        nlos = np.sqrt(1.0 / (2.0 * (k + 1.0)))
        h = los + nlos * (rng.standard_normal(shape) + 1j * rng.standard_normal(shape))
        g *= np.abs(h) ** 2
    return g


def observe(q: np.ndarray, users: np.ndarray, powers: np.ndarray, ch: ChannelParams,
            rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """What the UAV measures in one slot: (RSS per user in dBW, observed sum rate)."""
    received = mean_gain(q, users, powers, ch)
    if not ch.is_deterministic:
        received = received * random_gain(received.shape, ch, rng)
    reward = rate_terms(received, ch).sum(axis=-1)
    rss = to_dbw(received)
    if ch.rss_noise_std_db > 0:
        rss = rss + rng.normal(0.0, ch.rss_noise_std_db, rss.shape)
    return rss, reward
