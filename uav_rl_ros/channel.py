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

Beyond the paper (all off by default; the default channel is the paper's, bit for bit):

- Shadowing, 'iid' (a fresh log-normal draw per user and slot) or 'correlated': one
  Gaussian field per episode and user over the UAV's position with the exponential
  autocorrelation of Gudmundson (1991), rho(d) = exp(-d / D), D = `decorrelation_m`, so
  rho(D) = 1/e (the convention of 3GPP TR 38.901 Sec. 7.4.4 / 7.6.3.1; Gudmundson writes
  rho = eps_D^(d/D) with eps_D the correlation at D).  See `draw_shadowing_fields`.
- Probabilistic LoS by elevation angle (Al-Hourani, Kandeepan, Lardner, "Optimal LAP
  altitude for maximum coverage", IEEE WCL 3(6), 2014): P_LoS(theta) =
  1 / (1 + a exp(-b (theta - a))), theta the elevation in degrees, and an excess loss of
  eta_LoS or eta_NLoS dB on top of the path loss; 'mean_excess' applies the expected
  excess P eta_LoS + (1 - P) eta_NLoS dB (the paper's mean path loss), 'realised' a LoS
  state per user drawn once per episode (u ~ U(0, 1), LoS iff u < P_LoS(theta)), so it
  changes with the elevation and is consistent along the path.
- Small-scale fading ('rayleigh' / 'rician') averaged over `fading_samples` = M pilot
  samples per slot: the RSS of a slot is 10 log10 of the mean received power of the M
  samples and its rate the mean of the M instantaneous rates, so the reading noise falls
  as 1/sqrt(M) as in a receiver that averages its pilots.
- Measurement noise: `rss_noise_std_db` on the reported RSS (dB, Gaussian) and
  `rate_noise_std_rel` on the reported sum rate, R (1 + x N(0, 1)) clipped at 0.

The large-scale channel of an episode is path loss x LoS excess loss x correlated
shadowing: `large_scale_gain`. Its rate, `SlotMeasurement.true_rate`, is what J counts
(small-scale fading, i.i.d. per-slot shadowing and the measurement noises only disturb
what the UAV reads, `rss_dbw` and `reward`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

LN10_OVER_10 = np.log(10.0) / 10.0

SHADOWING_MODELS = ("iid", "correlated")
LOS_MODELS = ("none", "mean_excess", "realised")
LOS_ENVIRONMENTS = {
    # Al-Hourani et al. 2014, Table I (a, b) and the excess losses (eta_LoS, eta_NLoS) in dB
    # at 2 GHz they use: (a, b, eta_LoS, eta_NLoS).
    "suburban": (4.88, 0.43, 0.1, 21.0),
    "urban": (9.61, 0.16, 1.0, 20.0),
    "dense_urban": (12.08, 0.11, 1.6, 23.0),
    "high_rise": (27.23, 0.08, 2.3, 34.0),
}
"""Parameters (a, b, eta_LoS dB, eta_NLoS dB) of Al-Hourani et al.'s air-to-ground model."""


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
    shadowing_model: str = "iid"
    """'iid' (a fresh draw per user and slot) or 'correlated' (one field per episode and user
    over the UAV's position, Gudmundson's exponential correlation); std `shadowing_std_db`."""
    decorrelation_m: float = 20.0
    """D of the correlated shadowing: rho(d) = exp(-d / D), so rho(D) = 1/e, metres."""
    los_model: str = "none"
    """'none' (the paper: no excess loss), 'mean_excess' (the expected excess loss of
    Al-Hourani et al. at the elevation) or 'realised' (a LoS state per user and episode)."""
    los_environment: str = "urban"
    """Al-Hourani et al.'s environment: 'suburban', 'urban', 'dense_urban' or 'high_rise'."""
    fading_samples: int = 1
    """M: pilot samples of the small-scale fading averaged per slot (RSS and rate)."""
    rate_noise_std_rel: float = 0.0
    """Relative noise on the reported sum rate: R (1 + x N(0, 1)), clipped at 0 (0 = off)."""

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
    def iid_shadowing_std_db(self) -> float:
        """Std of the per-slot i.i.d. shadowing, dB (0 when shadowing is off or correlated)."""
        return self.shadowing_std_db if self.shadowing_model == "iid" else 0.0

    @property
    def correlated_shadowing(self) -> bool:
        return self.shadowing_model == "correlated" and self.shadowing_std_db > 0

    @property
    def is_deterministic(self) -> bool:
        """Tell whether a slot's reading draws nothing at random (only the episode's does)."""
        return (self.iid_shadowing_std_db == 0 and self.fading == "none"
                and self.rss_noise_std_db == 0 and self.rate_noise_std_rel == 0)

    @property
    def needs_episode_draw(self) -> bool:
        """Tell whether each episode draws its own large-scale channel (`draw_episode_channel`)."""
        return self.correlated_shadowing or self.los_model == "realised"

    @property
    def is_paper_large_scale(self) -> bool:
        """Tell whether the large-scale channel is the paper's p gamma0 / d^beta (SCA's model)."""
        return not self.correlated_shadowing and self.los_model == "none"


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


def mean_gain(q: np.ndarray, users: np.ndarray, powers: np.ndarray,
              ch: ChannelParams) -> np.ndarray:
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


def sum_rate(q: np.ndarray, users: np.ndarray, powers: np.ndarray,
             ch: ChannelParams) -> np.ndarray:
    """R_t = sum_k log2(1 + p_k gamma0 / (sigma d_k^beta)), the deterministic slot reward."""
    return rate_terms(mean_gain(q, users, powers, ch), ch).sum(axis=-1)


def to_dbw(received_w: np.ndarray) -> np.ndarray:
    """Power in W to dBW (dB relative to 1 W), the unit of /uav/rss."""
    out = np.log10(np.maximum(received_w, 1e-300))
    out *= 10.0
    return out


def random_gain(shape: tuple, ch: ChannelParams, rng: np.random.Generator,
                samples: int = 0) -> np.ndarray:
    """Multiplicative i.i.d. shadowing x fading power factor with unit mean (ones when off).

    samples = 0: one factor per entry of `shape`. samples = M >= 1: (M,) + shape, M fading
    samples per entry under one shadowing draw (shadowing is constant within a slot).
    """
    g = np.ones(shape)
    if ch.iid_shadowing_std_db > 0:
        # Mean-corrected log-normal so shadowing does not change the average power.
        s = ch.iid_shadowing_std_db * LN10_OVER_10
        g *= np.exp(rng.normal(0.0, s, shape) - 0.5 * s * s)
    fshape = shape if samples == 0 else (samples,) + tuple(shape)
    if ch.fading == "rayleigh":
        g = g * rng.exponential(1.0, fshape)
    elif ch.fading == "rician":
        k = 10.0 ** (ch.rician_k_db / 10.0)
        los = np.sqrt(k / (k + 1.0))
        nlos = np.sqrt(1.0 / (2.0 * (k + 1.0)))
        h = los + nlos * (rng.standard_normal(fshape) + 1j * rng.standard_normal(fshape))
        g = g * np.abs(h) ** 2
    elif samples:
        g = g[None]
    return g


# ---------------------------------------------------------------------------- LoS / NLoS

def elevation_deg(q: np.ndarray, users: np.ndarray, altitude: float) -> np.ndarray:
    """Elevation angle of the UAV seen from each user, degrees, shape (..., K)."""
    d2 = squared_distance(q, users, 0.0)
    return np.degrees(np.arctan2(altitude, np.sqrt(d2)))


def los_probability(elevation: np.ndarray, environment: str) -> np.ndarray:
    """Al-Hourani et al. (2014): P_LoS = 1 / (1 + a exp(-b (theta - a))), theta in degrees."""
    a, b, _, _ = LOS_ENVIRONMENTS[environment]
    return 1.0 / (1.0 + a * np.exp(-b * (np.asarray(elevation, float) - a)))


def excess_loss_db(q, users, ch: ChannelParams, los_u: np.ndarray | None = None) -> np.ndarray:
    """Excess path loss over free space, dB, shape (..., K).

    'mean_excess': P eta_LoS + (1 - P) eta_NLoS (the expected excess loss, Al-Hourani's
    eq. (5)); 'realised': eta_LoS where los_u < P_LoS(theta), else eta_NLoS.
    """
    _, _, eta_los, eta_nlos = LOS_ENVIRONMENTS[ch.los_environment]
    p = los_probability(elevation_deg(q, users, ch.altitude), ch.los_environment)
    if ch.los_model == "mean_excess":
        return eta_nlos + (eta_los - eta_nlos) * p
    if ch.los_model == "realised":
        if los_u is None:
            raise ValueError(
                "los model 'realised' needs the episode's draw (draw_episode_channel)")
        return np.where(los_u < p, eta_los, eta_nlos)
    return np.zeros(np.shape(p))


# ---------------------------------------------------------------------------- correlated shadowing

SHADOWING_SINUSOIDS = 256
"""Sinusoids per correlated-shadowing field (see `draw_shadowing_fields`)."""


def draw_shadowing_fields(decorrelation_m: float, count: int, rng: np.random.Generator,
                          sinusoids: int = SHADOWING_SINUSOIDS) -> tuple[np.ndarray, np.ndarray]:
    """`count` independent unit-variance fields with correlation exp(-|q1 - q2| / D).

    Each field is a sum of M sinusoids, X(q) = sqrt(2 / M) sum_m cos(k_m . q + phi_m), with
    phi_m ~ U(0, 2 pi) and k_m drawn from the field's spectral density: the 2-D Fourier
    transform of exp(-r / D) is proportional to (1 + D^2 |k|^2)^(-3/2), a bivariate Student t
    with one degree of freedom and scale 1/D, so k = z / (D |g|), z ~ N(0, I_2), g ~ N(0, 1).
    Then E[X(q1) X(q2)] = E[cos(k . (q1 - q2))] = exp(-|q1 - q2| / D) exactly, at every lag
    and everywhere in the plane (the characteristic function of that t law), and X(q) is
    Gaussian to within the central limit of M = 256 terms. (The sum-of-sinusoids method of
    channel simulation; Rahimi & Recht's random Fourier features.) Why not a grid with
    bilinear interpolation: exp(-d/D) is rough at the origin, and a grid coarse enough to
    fit in memory (h = D/10) smooths it: measured 0.947 instead of exp(-0.1) = 0.905 at 2 m.
    Memory is 24 M bytes per field, whatever the area.

    Returns (k (count, M, 2) rad/m, phi (count, M) rad).
    """
    z = rng.standard_normal((count, sinusoids, 2))
    g = np.abs(rng.standard_normal((count, sinusoids, 1)))
    k = z / (decorrelation_m * np.maximum(g, 1e-300))
    phi = rng.uniform(0.0, 2.0 * np.pi, (count, sinusoids))
    return k, phi


def shadowing_std_normal(q: np.ndarray, wavenumbers: np.ndarray, phases: np.ndarray,
                         rows: np.ndarray | None = None) -> np.ndarray:
    """Return the unit-variance field value of every user at the UAV position q, (..., K).

    wavenumbers (N, K, M, 2) and phases (N, K, M) from `draw_shadowing_fields`; q (..., 2);
    rows (...) the episode of each q (default: q is (N, 2) and row i is episode i).
    """
    q = np.asarray(q, float)
    lead = q.shape[:-1]
    if rows is None:
        rows = np.arange(phases.shape[0]).reshape(lead) if lead else np.array(0)
    rows = np.asarray(rows)
    if rows.size and np.all(rows == rows.flat[0]):
        rows = rows.flat[0]    # one episode (a map, a trajectory): broadcast, do not gather
    kx, ky = wavenumbers[rows, ..., 0], wavenumbers[rows, ..., 1]     # (..., K, M)
    arg = kx * q[..., 0, None, None]
    arg += ky * q[..., 1, None, None]
    arg += phases[rows]
    np.cos(arg, out=arg)
    return arg.sum(axis=-1) * math.sqrt(2.0 / phases.shape[-1])


# ---------------------------------------------------------------------------- episode draws

@dataclass
class ChannelDraw:
    """The large-scale channel drawn once per episode (N episodes, K users)."""

    wavenumbers: np.ndarray | None = None
    """(N, K, M, 2) wavenumbers of the correlated-shadowing fields, rad/m."""
    phases: np.ndarray | None = None
    """(N, K, M) phases of the correlated-shadowing fields, rad."""
    los_u: np.ndarray | None = None
    """(N, K) uniforms of the realised LoS state: LoS iff u < P_LoS(theta)."""

    def select(self, idx) -> "ChannelDraw":
        """Select the draw of some episodes (a slice, an index array or a list)."""
        return ChannelDraw(*(None if a is None else a[idx]
                             for a in (self.wavenumbers, self.phases, self.los_u)))


def episode_draw_bytes(ch: ChannelParams, num_users: int) -> int:
    """Memory of one episode's `ChannelDraw`, bytes."""
    return (num_users * SHADOWING_SINUSOIDS * 24 if ch.correlated_shadowing else 0) + \
        (8 * num_users if ch.los_model == "realised" else 0)


def draw_episode_channel(ch: ChannelParams, n: int, k: int,
                         rng: np.random.Generator) -> ChannelDraw | None:
    """Draw the large-scale channel of N episodes (None when the channel has nothing to draw).

    Draws nothing from `rng` unless correlated shadowing or the realised LoS is on, so
    the paper's channel leaves every other stream as it was.
    """
    if not ch.needs_episode_draw:
        return None
    draw = ChannelDraw()
    if ch.correlated_shadowing:
        wn, ph = draw_shadowing_fields(ch.decorrelation_m, n * k, rng)
        draw.wavenumbers = wn.reshape((n, k) + wn.shape[1:])
        draw.phases = ph.reshape((n, k) + ph.shape[1:])
    if ch.los_model == "realised":
        draw.los_u = rng.random((n, k))
    return draw


def large_scale_gain(q: np.ndarray, users: np.ndarray, powers: np.ndarray, ch: ChannelParams,
                     draw: ChannelDraw | None = None,
                     rows: np.ndarray | None = None) -> np.ndarray:
    """Received power in W without small-scale fading or per-slot noise, shape (..., K).

    Path loss (`mean_gain`) x the LoS excess loss x the correlated shadowing of the
    episode. rows: which episode of `draw` each leading index of q is (default: q is
    (N, 2) and row i is episode i).
    """
    gain = mean_gain(q, users, powers, ch)
    if ch.is_paper_large_scale:
        return gain
    db = np.zeros(gain.shape)
    if ch.los_model != "none":
        los_u = None
        if ch.los_model == "realised":
            los_u = _rows_of(draw.los_u, rows, np.shape(q)[:-1])
        db -= excess_loss_db(q, users, ch, los_u)
    if ch.correlated_shadowing:
        if draw is None or draw.phases is None:
            raise ValueError(
                "correlated shadowing needs the episode's draw (draw_episode_channel)")
        s = ch.shadowing_std_db * LN10_OVER_10
        x = shadowing_std_normal(q, draw.wavenumbers, draw.phases, rows)
        # Mean-corrected like the i.i.d. option: E[gain] over episodes is the path loss.
        return gain * np.exp(db * LN10_OVER_10 + s * x - 0.5 * s * s)
    return gain * np.exp(db * LN10_OVER_10)


GRID_MAX_POINTS = 250_000
"""Most points of a grid over the area (best hover point, RSS maps): a km-sized area at 2 m
would be millions of points, each costing K users x the shadowing field's sinusoids."""
GRID_CHUNK = 4_000_000
"""Points x users x sinusoids evaluated at once on a grid (~32 MB per float64 temporary)."""


def area_grid(area, spacing: float) -> tuple[np.ndarray, np.ndarray, float]:
    """(xs, ys, spacing) of a grid over `area`, at `spacing` or coarser (GRID_MAX_POINTS)."""
    (x0, x1), (y0, y1) = area
    spacing = max(spacing, math.sqrt((x1 - x0 + spacing) * (y1 - y0 + spacing)
                                     / GRID_MAX_POINTS))
    return (np.arange(x0, x1 + 1e-9, spacing), np.arange(y0, y1 + 1e-9, spacing), spacing)


def grid_gain_reduce(q: np.ndarray, users: np.ndarray, powers: np.ndarray, ch: ChannelParams,
                     draw: "ChannelDraw | None", reduce) -> np.ndarray:
    """reduce(large_scale_gain) at every point of q (P, 2) for one episode's users (K, 2).

    Evaluated in chunks of GRID_CHUNK / (K x sinusoids) points, so memory stays bounded
    whatever the grid; `reduce` maps a (p, K) gain to (p,) (a sum rate, a total power).
    """
    k = users.shape[-2]
    per_point = k * (1 if draw is None or draw.phases is None else draw.phases.shape[-1])
    chunk = max(1, GRID_CHUNK // max(per_point, 1))
    out = []
    for i in range(0, len(q), chunk):
        part = q[i:i + chunk]
        w = np.broadcast_to(users, (len(part),) + users.shape)
        out.append(reduce(large_scale_gain(part, w, powers, ch, draw, np.zeros(len(part), int))))
    return np.concatenate(out) if out else np.zeros(0)


def _rows_of(per_episode: np.ndarray, rows, lead: tuple) -> np.ndarray:
    if rows is None:
        return per_episode.reshape(lead + per_episode.shape[-1:]) if lead else per_episode[0]
    return per_episode[rows]


def large_scale_return(traj: np.ndarray, tracks: np.ndarray, powers: np.ndarray, ch: ChannelParams,
                       draw: ChannelDraw | None = None) -> float:
    """J = sum_{t=1}^T of the large-scale sum rate of one episode flown along traj (T+1, 2).

    tracks (T+1, K, 2) the users per slot; draw: that one episode's draw (N = 1).
    """
    traj = np.asarray(traj, float)
    rows = np.zeros(len(traj) - 1, int)
    gain = large_scale_gain(traj[1:], tracks[1:], powers, ch, draw, rows)
    return float(rate_terms(gain, ch).sum())


# ---------------------------------------------------------------------------- one slot

@dataclass
class SlotMeasurement:
    """One slot of N episodes: what the UAV reads and the rate J counts."""

    rss_dbw: np.ndarray
    """(N, K) reported RSS per user, dBW (fading averaged over M samples, then RSS noise)."""
    reward: np.ndarray
    """(N,) reported sum rate (mean of the M samples' rates, then the rate noise)."""
    true_rate: np.ndarray
    """(N,) sum rate of the large-scale channel: what J sums and the optimum is scored on."""


def measure(q: np.ndarray, users: np.ndarray, powers: np.ndarray, ch: ChannelParams,
            rng: np.random.Generator, draw: ChannelDraw | None = None) -> SlotMeasurement:
    """Return what the UAV measures in one slot, and the slot's large-scale rate."""
    received = large_scale_gain(q, users, powers, ch, draw)
    true_rate = rate_terms(received, ch).sum(axis=-1)
    reward = true_rate
    if not ch.is_deterministic:
        m = ch.fading_samples
        if m <= 1:
            received = received * random_gain(received.shape, ch, rng)
            reward = rate_terms(received, ch).sum(axis=-1)
        else:
            inst = received * random_gain(received.shape, ch, rng, samples=m)   # (M, ..., K)
            reward = rate_terms(inst, ch).sum(axis=-1).mean(axis=0)
            received = inst.mean(axis=0)
    rss = to_dbw(received)
    if ch.rss_noise_std_db > 0:
        rss = rss + rng.normal(0.0, ch.rss_noise_std_db, rss.shape)
    if ch.rate_noise_std_rel > 0:
        reward = np.maximum(
            reward * (1.0 + ch.rate_noise_std_rel * rng.standard_normal(reward.shape)), 0.0)
    return SlotMeasurement(rss, reward, true_rate)


def observe(q: np.ndarray, users: np.ndarray, powers: np.ndarray, ch: ChannelParams,
            rng: np.random.Generator,
            draw: ChannelDraw | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Return what the UAV measures in one slot: (RSS per user in dBW, observed sum rate)."""
    m = measure(q, users, powers, ch, rng, draw)
    return m.rss_dbw, m.reward
