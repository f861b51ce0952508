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

"""The agent's view: the L-step difference window and the state vectors built from it.

Everything here is computed from what the UAV measures (per-user RSS in dBW) and
what it commanded (its own moves) -- never from positions of users or the channel's
parameters. The same code runs batched in training and evaluation and with N = 1 in
policy_node, so a policy sees identical inputs everywhere.

Three states:
- 'paper' (Section III-A): S_t = {De_t, ..., De_{t-L+1}}, the per-user temporal RSS
  differences of the last L slots, shape (L, K). `rss_unit` picks linear power (the
  paper's e_t) or dB.
- 'pooled': for each of the last L slots, the change of the total
  received power in dB and the spread of the per-user changes, with the UAV's own
  moves; plus a least-squares estimate of the direction of steepest ascent of the
  total received power, the time left and the UAV's own position. It is invariant to
  user order and to unknown powers and gains, and has the same size for any K.
- 'pooled_best': 'pooled' plus a memory of the best total power heard
  since the users last moved and where it was heard (the gap to it in dB and the way
  back to it in the egocentric frame). The window alone forgets a peak L slots after
  passing it, so a policy could not tell "hovering at the peak" from "hovering anywhere";
  with the memory it can come back to the peak and stay there.
- 'robust' (our default): built from the sum rate R_t and the UAV's own moves. R_t is
  read twice: as heard, and as the Shannon rate of the per-user RSS over a noise floor
  estimated from both (`_rss_rate_mix`); the second is mixed in only where the heard rate
  is the noisier, so a noisy RSS cannot mislead it and a noisy rate is filtered
  by a clean RSS. A weighted least-squares fit
  of log R over the last FIT_MEMORY positions gives the ascent direction, its
  t-statistic and the fit's residual (the noise level the policy is in); everything is
  in the frame of that direction, nothing in world coordinates, so the state is the
  same under any rotation of the map. Its last two entries are the filtered
  extremum-seeking move (`es_proposal`) in action units: the actor adds a learned
  correction to it (`networks.Actor`, actor_base 'es').
"""
from __future__ import annotations

import numpy as np

JUMP_DB = 3.0           # a total-power change larger than any 2 m move can cause: the users moved
DB_SCALE = 4.0          # total-power changes are ~0.01-0.3 dB per 2 m move
POS_SCALE = 100.0       # metres, the paper's area side
BEST_GAP_DB = 3.0       # 'pooled_best': gaps to the best total power are clipped here
BEST_STEPS = 5.0        # 'pooled_best': the way back to the best point is clipped to this many V
FIT_MEMORY = 12         # 'robust' / es_filtered: slots of (position, log R) in the rate fit
FIT_FORGET = 0.85       # weight of a point per slot of age: recent slots count most
FIT_SHORT = 4           # points of the fit on clean readings (plain es's memory)
PRED_DECAY = 0.8        # running mean of each fit's squared one-slot-ahead prediction error
JUMP_LOG = float(np.log(2.0))   # log R changed by more than any V-metre move can: the users moved
# A change of log R by more than this and by SHIFT_NOISE_K times the reading noise is a
# level change (a link turned LoS/NLoS), not a slope: see _push_rate.
SHIFT_FLOOR = 0.1
SHIFT_NOISE_K = 12.0
# ... and above SHIFT_STEEP_K x the median |change| of the last SHIFT_STEEP_N slots that were
# not level changes: near a user at a low altitude every move changes log R by more than
# SHIFT_FLOOR, and a level change is what stands out from its neighbours (5 m: 0.78 -> 0.88).
SHIFT_STEEP_K = 1.5
SHIFT_STEEP_N = 8
# ... and, below the users-moved jump, some user's RSS must have jumped by more than EDGE_DB:
# a link turning LoS/NLoS moves its RSS by 19-32 dB (Al-Hourani's eta_NLoS - eta_LoS), a
# move on a smooth map by at most 10 alpha log10(1 + V / H) (2.9 dB at 5 m, alpha 2). Flat
# in 6-15 dB; 5 m altitude 0.875 -> 0.888, high-rise mean-excess clusters 0.61 -> 0.70.
EDGE_DB = 10.0
# Newton-like step V-capped: z = gain * |grad log R| (settles near the peak), m^2 on the
# paper's 100 m area at 30 m; |grad log R| scales as 1 / length, so the gain goes with the
# area's side times the altitude (gain_scale): a map scaled by s in every length flies the
# same, scaled, and one whose altitude is small for its area (a 20 m courtyard under a 30 m
# UAV, a 1 km area at 10 m) gets the gain of its own shape, not the area's alone.
ES_GAIN = 400.0
REFERENCE_SIDE_M = 100.0
REFERENCE_ALTITUDE_M = 30.0
# rad, alternating either side of the ascent direction (keeps the fit 2-D; plain es's 0.2
# costs 2 % of every step's progress: 0.981 -> 0.991 on homogeneous)
ES_DITHER = 0.1
# t-statistic of the fitted gradient at which es_filtered takes half its step
ES_T_HALF = 0.5
# The rate from the RSS (_rss_rate_mix): points before a noise judgement; how many times
# noisier (in variance) the heard rate must be before the RSS's rate is mixed in (with no
# such bar a clean rate took in a little of a noisy RSS, and the fit then judged itself
# noisier than it was: RSS noise 0.5 dB 0.9939 -> 0.9928); Newton steps for sigma.
MIX_MIN_POINTS = 3
MIX_RATIO = 1.0
RSS_RATE = True
"""Default of DifferenceWindow(rss_rate=...): bench/bench_heldout.py sets it False for the
fit on the heard rate alone (the ablation), everything else leaves it."""
SIGMA_NEWTON_STEPS = 40


def total_power_db(rss_dbw: np.ndarray) -> np.ndarray:
    """10 log10(sum_k e_k) from per-user dBW, computed stably (log-sum-exp)."""
    m = rss_dbw.max(axis=-1, keepdims=True)
    return (m + 10.0 * np.log10(np.sum(10.0 ** ((rss_dbw - m) / 10.0), axis=-1,
                                       keepdims=True)))[..., 0]


def _median_seen(x: np.ndarray) -> np.ndarray:
    """Row medians over the finite entries of (N, M) `x`; 0 where a row has none."""
    c = np.isfinite(x).sum(axis=1)
    v = np.sort(np.where(np.isfinite(x), x, np.inf), axis=1)
    top = x.shape[1] - 1
    lo = np.take_along_axis(v, np.clip((c - 1) // 2, 0, top)[:, None], axis=1)[:, 0]
    hi = np.take_along_axis(v, np.clip(c // 2, 0, top)[:, None], axis=1)[:, 0]
    return np.where(c > 0, 0.5 * (lo + hi), 0.0)


_RATE_FIELDS = ("rate_pos", "log_rate", "rate_count", "d_log_rate", "best_log_rate",
                "best_rate_pos", "pred_err", "obs_log_rate", "rss_w", "shift", "noise_sums",
                "sigma_sums", "rss_mix", "smooth_step")
"""The rate memory of DifferenceWindow (what `_push_rate` changes)."""


def _log_sigma_evidence(e: np.ndarray, reward: np.ndarray,
                        guess: np.ndarray | None = None) -> np.ndarray:
    """(N, 2): each slot's evidence on u = ln sigma, as (weight, weight x u).

    u solves sum_k log2(1 + e_k exp(-u)) = R. The left side falls from +inf to 0 as u grows
    and is convex, so Newton converges from anywhere: one step from any start lands left of
    the root, and from the left it never overshoots. It starts at `guess` (N,) (NaN: none),
    else at the low-SNR root ln(sum_k e_k / (R ln 2)) (log1p(x) <= x: at or right of the
    root, and exact far from the users). The weight is the inverse variance of that u for
    a relative error on R, (dR/du / R)^2; zero where it did not converge.
    """
    e = np.where(np.isfinite(e), np.maximum(e, 0.0), 0.0)
    r = np.asarray(reward, float)
    total = e.sum(axis=-1)
    ok = np.isfinite(r) & (r > 0) & (total > 0) & np.isfinite(total)
    r = np.where(ok, r, 1.0)
    u = np.log(np.where(ok, total, 1.0) / (r * np.log(2.0)))
    if guess is not None:
        u = np.where(np.isfinite(guess), guess, u)
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(SIGMA_NEWTON_STEPS):
            s = e * np.exp(-u)[:, None]
            f = np.log1p(s).sum(axis=-1) / np.log(2.0) - r
            if np.all(np.abs(f) <= 1e-13 * r):
                break
            df = -(s / (1.0 + s)).sum(axis=-1) / np.log(2.0)
            # From the right of the root (a guess above it) the tangent can point far left
            # where f' is tiny: at most 30 nepers per step, so exp(-u) stays finite.
            u = u - np.minimum(f / np.where(df < 0, df, -1.0), 30.0)
        s = e * np.exp(-u)[:, None]
        f = np.log1p(s).sum(axis=-1) / np.log(2.0) - r
    slope = (s / (1.0 + s)).sum(axis=-1) / np.log(2.0)
    ok &= np.isfinite(u) & (np.abs(f) <= 1e-9 * r)
    wgt = np.where(ok, (slope / r) ** 2, 0.0)
    return np.stack([wgt, wgt * np.nan_to_num(u)], -1)


def _log_rss_rate(e: np.ndarray, log_sigma: np.ndarray) -> np.ndarray:
    """Return log sum_k log2(1 + e_k / sigma) for RSS e (..., K) in W (-inf where it is 0)."""
    with np.errstate(divide="ignore"):
        return np.log(np.log1p(e * np.exp(-log_sigma)[..., None]).sum(axis=-1) / np.log(2.0))


class DifferenceWindow:
    """Batched ring of the last L RSS differences and moves (zero-padded at the start)."""

    def __init__(self, window: int, num_envs: int = 1, num_users: int | None = None,
                 jump_db: float = JUMP_DB, rss_rate: bool | None = None):
        self.window = window
        self.rss_rate = RSS_RATE if rss_rate is None else rss_rate
        """Mix a rate computed from the RSS into the rate fit (`_rss_rate_mix`); False: the
        heard rate only."""
        self.jump_db = jump_db
        self.num_envs = num_envs
        self.num_users = num_users
        self.slot = 0

    def reset(self, rss_dbw: np.ndarray, reward: np.ndarray | None = None) -> None:
        """Start of an episode: slot 0, measured at q_0 before any move (R_0 for the rate fit)."""
        n, k = rss_dbw.shape
        self.num_envs, self.num_users = n, k
        L = self.window
        self.rss = rss_dbw.astype(float).copy()
        self.total = total_power_db(rss_dbw)
        self.d_rss_db = np.zeros((n, L, k))        # newest first
        self.d_rss_lin = np.zeros((n, L, k))
        self.d_total = np.zeros((n, L))
        self.moves = np.zeros((n, L, 2))           # (dx, dy) flown, metres, aligned with d_*
        # Dead-reckoned positions and total powers for the least-squares gradient (L+1 points).
        self.pos_hist = np.zeros((n, L + 1, 2))
        self.tot_hist = np.repeat(self.total[:, None], L + 1, axis=1)
        self.count = np.ones(n, int)               # valid points in the history, per episode
        self.position = np.zeros((n, 2))
        self.best_total = self.total.copy()        # the peak heard since the users last moved
        self.best_pos = np.zeros((n, 2))
        self.slot = 0
        self._reset_rate(n, reward)

    def _reset_rate(self, n: int, reward) -> None:
        # The rate fit's ring, newest first: dead-reckoned positions and log R.
        self.rate_pos = np.zeros((n, FIT_MEMORY, 2))
        self.log_rate = np.zeros((n, FIT_MEMORY))
        self.rate_count = np.zeros(n, int)
        self.d_log_rate = np.zeros((n, self.window))
        self.smooth_step = np.full((n, SHIFT_STEEP_N), np.nan)   # |change|, non-jump slots
        self.best_log_rate = np.full(n, -np.inf)
        self.best_rate_pos = np.zeros((n, 2))
        self.pred_err = np.zeros((n, 2))            # running squared errors: short fit, long fit
        self.handedness = np.ones(n)
        # The same ring, raw: log R as heard, the per-user RSS (W) of each slot and the level
        # shifts added for jumps; log_rate is rebuilt from them each slot (see _rss_rate_mix).
        k = self.num_users
        self.obs_log_rate = np.zeros((n, FIT_MEMORY))
        self.rss_w = np.zeros((n, FIT_MEMORY, k))
        self.shift = np.zeros((n, FIT_MEMORY))
        self.noise_sums = np.zeros((n, 3))          # slots judged, sum of noise^2: heard, from RSS
        self.sigma_sums = np.zeros((n, 2))          # sum of weights, sum of weight x log sigma
        self.rss_mix = np.zeros(n)
        if reward is not None:
            # Which side the dither starts on, per episode: a coin flipped by the first reading
            # (its sixth decimal), so no side of the map is preferred on average -- the mirror
            # image of an episode flies like it, not like the same episode -- and a node and a
            # batched rollout that read the same R_0 make the same choice.
            r = np.asarray(reward, float).reshape(n)
            frac = np.mod(np.nan_to_num(r) * 1e6, 1.0)
            self.handedness = np.where(frac < 0.5, 1.0, -1.0)
            self._push_rate(r)

    def _push_rate(self, reward: np.ndarray) -> None:
        heard = np.isfinite(reward) & (reward > 0)
        if not heard.all():
            # A rate not heard (NaN) or unusable (0) leaves that episode's rate memory as it was.
            keep = {k: getattr(self, k).copy() for k in _RATE_FIELDS}
            self._push_rate(np.where(heard, reward, 1.0))
            for k, old in keep.items():
                new = getattr(self, k)
                mask = heard.reshape((-1,) + (1,) * (new.ndim - 1))
                setattr(self, k, np.where(mask, new, old))
            return
        heard_lr = np.log(np.maximum(reward, 1e-300))
        # This slot's RSS in W. Clipped only where 10^(x/10) would leave the doubles: a
        # link budget the scenario loader accepts reaches -1300 dBW, and a clip at -300 dBW
        # made every RSS of a -340 dBW link equal, a flat map the mix then followed.
        e = 10.0 ** (np.clip(self.rss, -3000.0, 3000.0) / 10.0)
        lr = self._rss_rate_mix(reward, heard_lr, e) if self.rss_rate else heard_lr
        had = self.rate_count > 0
        step = np.where(had, lr - self.log_rate[:, 0], 0.0)
        # A change larger than a V-metre move makes on a smooth map and far above the reading
        # noise: a link turned LoS/NLoS, or the users moved. Fitting through it would tilt
        # the slope towards the edge for FIT_MEMORY slots. Reading noise almost never trips it
        # (SHIFT_NOISE_K times a median-based sigma: averaged fading has heavy tails), so the
        # long fit still averages it. Realised LoS urban 0.937 -> 0.958, dense urban
        # 0.903 -> 0.960 (es_filtered, 100 episodes); fading within 0.005.
        jumped = had & (np.abs(step) > SHIFT_FLOOR)
        if jumped.any():       # (most slots: no change that large, no noise estimate needed)
            floor = np.maximum(SHIFT_FLOOR, SHIFT_STEEP_K * _median_seen(self.smooth_step))
            limit = np.where(self.rate_count >= 5,    # rate_noise needs five points
                             np.maximum(floor, SHIFT_NOISE_K * self.rate_noise()),
                             JUMP_LOG)
            jumped &= np.abs(step) > np.minimum(limit, JUMP_LOG)
        if jumped.any():
            # An edge (a link turning LoS/NLoS) is one user's RSS jumping by tens of dB; on a
            # smooth map no user's RSS changes by more than 10 alpha log10(1 + V / H), ~3 dB
            # at 5 m altitude. Without such a jump a large change is the slope itself (the
            # UAV passed a peak on a steep map): shifting it out kept the fit climbing past
            # the peak, out to the area's edge (5 m altitude: -0.34 on one episode).
            with np.errstate(divide="ignore", invalid="ignore"):
                d_db = np.abs(10.0 * np.log10(e / self.rss_w[:, 0]))
            edge = ~np.isfinite(d_db).all(axis=1) | (d_db.max(axis=1, initial=0.0) > EDGE_DB)
            jumped &= edge | (np.abs(step) > JUMP_LOG)
        # A users-moved jump says nothing about either fit; a smaller level change still counts
        # against both, which favours the short fit on maps with edges (high-rise 0.83 -> 0.85).
        small = had & (np.abs(step) <= JUMP_LOG)
        if small.any():
            before = self.pred_err.copy()
            self._predict_errors(lr)
            self.pred_err = np.where(small[:, None], self.pred_err, before)
        if jumped.any():
            # A level change: move the older points by the jump less what the fitted slope
            # predicts for this move, so the series stays continuous and keeps its slope.
            g = self.rate_fit()[0]
            expected = np.einsum("ni,ni->n", g, self.position - self.rate_pos[:, 0])
            delta = np.where(jumped, step - expected, 0.0)[:, None]
            self.log_rate += delta
            self.shift += delta
        self.d_log_rate = np.roll(self.d_log_rate, 1, axis=1)
        self.d_log_rate[:, 0] = np.clip(step, -JUMP_LOG, JUMP_LOG)
        smooth = (had & ~jumped)[:, None]
        self.smooth_step = np.where(smooth, np.concatenate(
            [np.abs(step)[:, None], self.smooth_step[:, :-1]], axis=1), self.smooth_step)
        self.rate_pos = np.roll(self.rate_pos, 1, axis=1)
        self.log_rate = np.roll(self.log_rate, 1, axis=1)
        self.rate_pos[:, 0] = self.position
        self.log_rate[:, 0] = lr
        self.obs_log_rate = np.roll(self.obs_log_rate, 1, axis=1)
        self.rss_w = np.roll(self.rss_w, 1, axis=1)
        self.shift = np.roll(self.shift, 1, axis=1)
        self.obs_log_rate[:, 0] = heard_lr
        self.rss_w[:, 0] = e
        self.shift[:, 0] = 0.0
        self.rate_count = np.minimum(self.rate_count + 1, FIT_MEMORY)
        better = jumped | (lr > self.best_log_rate)
        self.best_log_rate = np.where(better, lr, self.best_log_rate)
        self.best_rate_pos = np.where(better[:, None], self.position, self.best_rate_pos)

    def _rss_rate_mix(self, reward: np.ndarray, heard_lr: np.ndarray,
                      e: np.ndarray) -> np.ndarray:
        """Return this slot's log R for the fit, and rebuild the ring (log_rate) with it.

        The sum rate is the Shannon rate of the per-user RSS over the receiver's noise floor,
        R = sum_k log2(1 + e_k / sigma) (the paper's eq. 2); only sigma is unknown, and each
        slot's (e, R) pins it down. So a second reading of log R comes from the RSS: where
        the RSS is cleaner than the heard rate (noise on the reported rate, a rate averaged
        over few pilots), mixing the two filters what neither can alone. The mix weight is
        the inverse-variance one, from each series' own noise estimate averaged over the
        episode, and zero until three points are in, where the heard rate is the cleaner of
        the two (MIX_RATIO) and where the two agree to rounding. It assumes what eq. 2 says:
        the RSS and the rate come from one channel; an RSS from another channel that the
        heard rate's noise hides would be followed (test/test_robust.py shows one).
        """
        before = self.sigma_sums[:, 1] / np.where(self.sigma_sums[:, 0] > 0,
                                                  self.sigma_sums[:, 0], np.nan)
        self.sigma_sums += _log_sigma_evidence(e, reward, before)
        have = self.sigma_sums[:, 0] > 0
        log_sigma = self.sigma_sums[:, 1] / np.maximum(self.sigma_sums[:, 0], 1e-300)
        ring_hat = _log_rss_rate(self.rss_w, log_sigma[:, None])            # (N, M)
        now_hat = _log_rss_rate(e[:, None], log_sigma[:, None])[:, 0]        # (N,)
        cnt = np.minimum(self.rate_count + 1, FIT_MEMORY)
        pos = np.concatenate([self.position[:, None], self.rate_pos[:, :-1]], axis=1)
        obs = np.concatenate([heard_lr[:, None], self.obs_log_rate[:, :-1]], axis=1)
        hat = np.concatenate([now_hat[:, None], ring_hat[:, :-1]], axis=1)
        inside = np.arange(FIT_MEMORY)[None, :] < cnt[:, None]
        ok = have & (np.isfinite(hat) | ~inside).all(axis=1)
        hat = np.where(ok[:, None] & np.isfinite(hat), hat, obs)
        ring_hat = np.where(ok[:, None] & np.isfinite(ring_hat), ring_hat, self.obs_log_rate)
        # Readings that agree to rounding (a channel without reading noise) leave nothing to
        # filter: the heard rate is kept bit for bit, and no noise is judged.
        differ = np.where(inside, np.abs(obs - hat), 0.0).max(axis=1) > 1e-9
        judged = ok & differ & (cnt >= MIX_MIN_POINTS)
        if judged.any():
            n_obs = self._mix_noise(pos, obs, cnt)
            n_hat = self._mix_noise(pos, hat, cnt)
            self.noise_sums += np.where(judged[:, None],
                                        np.stack([np.ones_like(n_obs), n_obs ** 2,
                                                  n_hat ** 2], -1), 0.0)
        slots = self.noise_sums[:, 0]
        v_obs = self.noise_sums[:, 1] / np.maximum(slots, 1)
        v_hat = self.noise_sums[:, 2] / np.maximum(slots, 1)
        mix = np.where(judged & (v_obs > MIX_RATIO * v_hat),
                       v_obs / np.maximum(v_obs + v_hat, 1e-300), 0.0)
        # Rebuilt only where a mix is or was in it: elsewhere log_rate is the heard ring with
        # its shifts, as it was accumulated (bit for bit what the fit had without the mix).
        rebuild = ((mix > 0) | (self.rss_mix > 0))[:, None]
        self.rss_mix = mix
        m = mix[:, None]
        mixed = np.where(m > 0, self.obs_log_rate + m * (ring_hat - self.obs_log_rate),
                         self.obs_log_rate) + self.shift
        self.log_rate = np.where(rebuild, mixed, self.log_rate)
        return np.where(mix > 0, heard_lr + mix * (now_hat - heard_lr), heard_lr)

    def _mix_noise(self, p: np.ndarray, y: np.ndarray, n: np.ndarray) -> np.ndarray:
        """Return the (N,) noise of a ring for the mix.

        `_series_noise` from five points; with three or four, the raw second differences
        along the path (a plane fits them exactly), which also hold the map's curvature --
        early, only the two readings' ratio matters.
        """
        raw = y[:, :-2] - 2.0 * y[:, 1:-1] + y[:, 2:]
        ok = np.arange(FIT_MEMORY - 2)[None, :] < (n - 2)[:, None]
        early = np.sqrt((np.where(ok, raw, 0.0) ** 2).sum(axis=1)
                        / np.maximum(ok.sum(axis=1), 1) / 6.0)
        return np.where(n >= 5, self._series_noise(p, y, n), early)

    def add_rate(self, reward: np.ndarray) -> None:
        """Add the observed sum rate of the current slot, when it arrives after that slot's RSS.

        reset(rss) or push(rss, move) without a reward, then add_rate(R): the same window
        as reset(rss, R) or push(rss, move, R) (trainer_node hears the two on two topics).
        """
        reward = np.asarray(reward, float).reshape(self.num_envs)
        if self.slot == 0:
            self._reset_rate(self.num_envs, reward)
        else:
            self._push_rate(reward)

    def push(self, rss_dbw: np.ndarray, move_xy: np.ndarray,
             reward: np.ndarray | None = None) -> None:
        """Slot t: the RSS (and observed sum rate) after the UAV's move `move_xy` (metres)."""
        total = total_power_db(rss_dbw)
        self.d_rss_db = np.roll(self.d_rss_db, 1, axis=1)
        self.d_rss_lin = np.roll(self.d_rss_lin, 1, axis=1)
        self.d_total = np.roll(self.d_total, 1, axis=1)
        self.moves = np.roll(self.moves, 1, axis=1)
        self.d_rss_db[:, 0] = rss_dbw - self.rss
        self.d_rss_lin[:, 0] = 10.0 ** (rss_dbw / 10.0) - 10.0 ** (self.rss / 10.0)
        self.d_total[:, 0] = total - self.total
        self.moves[:, 0] = move_xy
        self.position = self.position + move_xy
        self.pos_hist = np.roll(self.pos_hist, 1, axis=1)
        self.tot_hist = np.roll(self.tot_hist, 1, axis=1)
        self.pos_hist[:, 0] = self.position
        self.tot_hist[:, 0] = total
        # A change no V-metre move can cause means the users moved: fit only what came after.
        jumped = np.abs(total - self.total) > self.jump_db
        self.count = np.where(jumped, 1, np.minimum(self.count + 1, self.window + 1))
        better = jumped | (total > self.best_total)
        self.best_total = np.where(better, total, self.best_total)
        self.best_pos = np.where(better[:, None], self.position, self.best_pos)
        self.rss, self.total = rss_dbw.astype(float).copy(), total
        self.slot += 1
        if reward is not None:
            self._push_rate(np.asarray(reward, float).reshape(self.num_envs))

    # ------------------------------------------------------------------ states

    def paper_state(self, rss_unit: str = "linear", scale: float = 1.0) -> np.ndarray:
        """(N, L*K): the paper's S_t, newest slot first."""
        d = self.d_rss_lin if rss_unit == "linear" else self.d_rss_db
        return (d * scale).reshape(self.num_envs, -1)

    def ls_gradient(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Least-squares fit of the total power over the last L+1 positions.

        Returns (gradient dB/m (N, 2), collinearity in [0, 1] (N,), valid (N,) bool): with
        fewer than 3 points, or points on a line, the fit only knows the along-track part.
        """
        w = (np.arange(self.window + 1)[None, :] < self.count[:, None]).astype(float)   # (N, L+1)
        cnt = w.sum(axis=1, keepdims=True)
        p, y = self.pos_hist, self.tot_hist
        pc = (p - (w[..., None] * p).sum(1, keepdims=True) / cnt[..., None]) * w[..., None]
        yc = (y - (w * y).sum(1, keepdims=True) / cnt) * w
        scatter = np.einsum("nmi,nmj->nij", pc, pc)
        # Ridge relative to the scatter's size, so the 2x2 system stays regular at any scale.
        ridge = (1e-3 + 1e-9 * np.trace(scatter, axis1=1, axis2=2))[:, None, None] * np.eye(2)
        g = np.linalg.solve(scatter + ridge, np.einsum("nmi,nm->ni", pc, yc)[..., None])[..., 0]
        ev = np.linalg.eigvalsh(scatter)
        collinear = 1.0 - ev[:, 0] / np.maximum(ev[:, 1], 1e-9)
        valid = (self.count >= 3) & (ev[:, 1] > 1e-6)
        g = np.where(valid[:, None], g, 0.0)
        return g, np.where(valid, collinear, 1.0), valid

    def frame_angle(self, g: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """Return the egocentric frame.

        It is the fitted ascent direction, else the last move, else +x.
        """
        last = self.moves[:, 0]
        ang = np.where(np.linalg.norm(last, axis=-1) > 1e-9, np.arctan2(last[:, 1], last[:, 0]),
                       0.0)
        return np.where(valid & (np.linalg.norm(g, axis=-1) > 1e-9), np.arctan2(g[:, 1], g[:, 0]),
                        ang)

    def pooled_state(self, horizon: int, max_step: float,
                     best: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Return the K-invariant, egocentric state and its frame angle.

        Shapes: ((N, 4L + 8) state, or 4L + 11 with `best`, (N,) frame angle). Vectors
        (moves, position) are rotated into the frame of the fitted ascent direction, and the
        policy's action is read in that frame too (see `networks.to_move`), so "keep climbing"
        is the same output wherever the users are.
        """
        n = self.num_envs
        g, collinear, valid = self.ls_gradient()
        phi = self.frame_angle(g, valid)
        c, s = np.cos(phi)[:, None], np.sin(phi)[:, None]

        def rot(v):  # world -> frame, v (N, ..., 2)
            x, y = v[..., 0], v[..., 1]
            cc = c.reshape((n,) + (1,) * (x.ndim - 1))
            ss = s.reshape((n,) + (1,) * (x.ndim - 1))
            return np.stack([cc * x + ss * y, -ss * x + cc * y], -1)

        gnorm = np.linalg.norm(g, axis=-1)
        parts = [
            self.d_total * DB_SCALE,
            self.d_rss_db.std(axis=-1) * DB_SCALE,
            (rot(self.moves) / max_step).reshape(n, -1),
            (np.log10(np.maximum(gnorm, 1e-4)) + 2.0)[:, None],
            collinear[:, None],
            valid[:, None].astype(float),
            np.full((n, 1), 1.0 - self.slot / horizon),
            rot(self.position) / POS_SCALE,
            c, s,
        ]
        if best:
            gap = np.clip(self.total - self.best_total, -BEST_GAP_DB, 0.0)
            back = np.clip(rot(self.best_pos - self.position) / max_step, -BEST_STEPS, BEST_STEPS)
            parts += [(gap * DB_SCALE)[:, None], back]
        return np.concatenate(parts, axis=1), phi

    def _wls(self, w: np.ndarray, n: np.ndarray, p: np.ndarray | None = None,
             y: np.ndarray | None = None):
        """Weighted least squares of log R ~ c + g . q over the rate ring with weights w (N, M).

        `p`, `y`: another ring of positions and values of the same shape, instead.
        """
        wsum = np.maximum(w.sum(axis=1, keepdims=True), 1e-12)
        p = self.rate_pos if p is None else p
        y = np.where(w > 0, self.log_rate if y is None else y, 0.0)
        pc = p - (w[..., None] * p).sum(axis=1, keepdims=True) / wsum[..., None]
        yc = y - (w * y).sum(axis=1, keepdims=True) / wsum
        a = np.einsum("nm,nmi,nmj->nij", w, pc, pc)
        ridge = (1e-6 + 1e-9 * np.trace(a, axis1=1, axis2=2))[:, None, None] * np.eye(2)
        a_inv = np.linalg.inv(a + ridge)
        g = np.einsum("nij,nj->ni", a_inv, np.einsum("nm,nmi,nm->ni", w, pc, yc))
        res = (yc - np.einsum("nmi,ni->nm", pc, g)) * (w > 0)
        return g, a, a_inv, res, wsum[:, 0]

    def _fit_weights(self, long: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Weights (N, M) and point counts (N,) of the short or long fit, per episode.

        The short fit where `long` is False. Short: the last FIT_SHORT points, as plain es (a
        longer memory only lags on a clean or changing map). Long: every point, the older
        down-weighted by FIT_FORGET, to average out reading noise.
        """
        age = np.arange(FIT_MEMORY)
        inside = age[None, :] < self.rate_count[:, None]
        w = np.where(long[:, None], FIT_FORGET ** age[None, :],
                     (age < FIT_SHORT)[None, :] * 1.0) * inside
        return w, np.minimum(self.rate_count, np.where(long, FIT_MEMORY, FIT_SHORT))

    def long_fit_better(self) -> np.ndarray:
        """(N,) True where the long fit has predicted the next reading better than the short one.

        Each slot both fits predict log R where the UAV arrives, before they see it; the one with
        the smaller running squared error is used. White reading noise favours the long fit,
        a map that is rugged (shadowing, LoS edges) or moving (mobile users) the short one --
        a choice the readings make, not a threshold.
        """
        return self.pred_err[:, 1] < self.pred_err[:, 0]

    def _predict_errors(self, lr: np.ndarray) -> None:
        """Update the running prediction errors of both fits with the new reading log R = lr."""
        errs = []
        for long in (False, True):
            w, n = self._fit_weights(np.full(self.num_envs, long))
            g, _, _, _, wsum = self._wls(w, n)
            y = np.where(w > 0, self.log_rate, 0.0)
            pm = (w[..., None] * self.rate_pos).sum(axis=1) / wsum[:, None]
            ym = (w * y).sum(axis=1) / wsum
            pred = ym + np.einsum("ni,ni->n", g, self.position - pm)
            errs.append(np.where(n >= 3, (lr - pred) ** 2, np.nan))
        e = np.stack(errs, -1)
        ok = np.isfinite(e).all(axis=1)
        ema = PRED_DECAY * self.pred_err + (1 - PRED_DECAY) * np.nan_to_num(e)
        self.pred_err = np.where(ok[:, None], ema, self.pred_err)

    def rate_fit(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Weighted least-squares fit log R ~ c + g . q over the rate ring.

        Returns (g per metre (N, 2), t-statistic of |g| (N,), residual std of log R (N,),
        collinearity in [0, 1] (N,), valid (N,)). The t-statistic is how many standard errors
        the fitted slope is from zero along its own direction: large on a clean channel, near 1
        where the readings are mostly noise, so a step can be scaled by the evidence.
        """
        w, n = self._fit_weights(self.long_fit_better())
        g, a, a_inv, res, wsum = self._wls(w, n)
        dof = np.maximum(n - 3, 1)
        var = (w * res * res).sum(axis=1) / wsum * n / dof
        # Sandwich covariance of g for weights that are not precisions:
        # A^-1 (sum w^2 pc pc^T) A^-1 var.
        p = self.rate_pos
        pc = p - ((w[..., None] * p).sum(axis=1, keepdims=True)
                  / np.maximum(wsum, 1e-12)[:, None, None])
        b = np.einsum("nm,nmi,nmj->nij", w * w, pc, pc)
        cov = np.einsum("nij,njk,nkl->nil", a_inv, b, a_inv) * var[:, None, None]
        gn = np.linalg.norm(g, axis=-1)
        u = g / np.maximum(gn, 1e-300)[:, None]
        se = np.sqrt(np.maximum(np.einsum("ni,nij,nj->n", u, cov, u), 0.0))
        # Three points fit exactly (no residual to judge noise by): trust them, as plain es does.
        t = np.where((n > 3) & (se > 0), gn / np.maximum(se, 1e-300), np.inf)
        ev = np.linalg.eigvalsh(a)
        collinear = 1.0 - ev[:, 0] / np.maximum(ev[:, 1], 1e-9)
        valid = (n >= 3) & (ev[:, 1] > 1e-6) & (gn > 1e-12)
        return (np.where(valid[:, None], g, 0.0), np.where(valid, t, 0.0), np.sqrt(var),
                np.where(valid, collinear, 1.0), valid)

    def rate_noise(self) -> np.ndarray:
        """(N,) robust estimate of the per-slot noise std of log R in the rate ring.

        The plane fitted through every point is taken out first (the dither makes the path
        zig-zag, so a slope alone has second differences along it); what is left are the
        map's curvature (V^2 times it, small) and the noise. Their second differences'
        median absolute value estimates the noise; one outlier (a jump) cannot inflate it.
        Zero before five points.
        """
        return self._series_noise(self.rate_pos, self.log_rate, self.rate_count)

    def _series_noise(self, p: np.ndarray, y: np.ndarray, n: np.ndarray) -> np.ndarray:
        """`rate_noise` of a ring of positions `p` (N, M, 2) and values `y` (N, M), n points."""
        inside = (np.arange(FIT_MEMORY)[None, :] < n[:, None]) * 1.0
        _, _, _, e, _ = self._wls(inside, n, p, y)
        d2 = e[:, :-2] - 2.0 * e[:, 1:-1] + e[:, 2:]                    # (N, FIT_MEMORY - 2)
        ok = np.arange(FIT_MEMORY - 2)[None, :] < (n - 2)[:, None]
        enough = (ok.sum(axis=1) >= 3)
        a = np.where(ok, np.abs(d2), np.nan)
        a[~enough] = 0.0                    # nanmedian of an all-NaN row warns
        return np.where(enough, np.nanmedian(a, axis=1) / 0.6745 / np.sqrt(6.0), 0.0)

    def es_proposal(self, probe_angle: np.ndarray, max_step: float, fit=None,
                    scale: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return the filtered extremum-seeking move.

        The move is (step z (N,), frame angle (N,), heading in the frame (N,)). Along the
        fitted ascent direction of log R (else `probe_angle`, before three points or after the
        users moved), an alternating dither either side of it, and a Newton-like step ES_GAIN
        |g| capped at V and shrunk by t^2 / (t^2 + ES_T_HALF^2), so a slope the readings do not
        support moves the UAV little. `scale`: the area's `length_scale` (the gain is in
        units of the paper's area).
        """
        g, t, _, _, valid = self.rate_fit() if fit is None else fit
        gn = np.linalg.norm(g, axis=-1) * scale
        frame = np.where(valid, np.arctan2(g[:, 1], g[:, 0]), probe_angle)
        tf = np.where(np.isinf(t), 1e6, t)
        shrink = tf * tf / (tf * tf + ES_T_HALF ** 2)
        z = np.where(valid, np.minimum(max_step, ES_GAIN * scale * gn * shrink), max_step)
        sign = self.handedness * (1.0 if self.slot % 2 == 0 else -1.0)
        return z, frame, sign * ES_DITHER

    def robust_state(self, horizon: int, max_step: float, probe_angle: np.ndarray,
                     scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """Return the rate-based egocentric state (see module doc) and its frame angle.

        Shapes: ((N, 3L + 15) state, (N,) frame angle). `scale`: the area's `length_scale`,
        so the slope feature reads the same on a map scaled in every length.
        """
        n = self.num_envs
        fit = self.rate_fit()
        g, t, sd, collinear, valid = fit
        z, phi, rel = self.es_proposal(probe_angle, max_step, fit, scale)
        c, s = np.cos(phi), np.sin(phi)

        def rot(v):  # world -> frame, v (N, ..., 2)
            shape = (n,) + (1,) * (v.ndim - 2)
            cc, ss = c.reshape(shape), s.reshape(shape)
            return np.stack([cc * v[..., 0] + ss * v[..., 1],
                             -ss * v[..., 0] + cc * v[..., 1]], -1)

        has = self.rate_count > 0
        gap = np.where(has, np.clip(self.log_rate[:, 0] - self.best_log_rate, -1.0, 0.0), 0.0)
        back = np.clip(rot(self.best_rate_pos - self.position) / max_step, -BEST_STEPS, BEST_STEPS)
        r = DISC_FULL_UNITS * z / max_step
        parts = [
            self.d_log_rate * 10.0,
            (rot(self.moves) / max_step).reshape(n, -1),
            (np.log10(np.maximum(np.linalg.norm(g, axis=-1) * scale, 1e-5)) + 2.0)[:, None],
            (np.log10(np.clip(t, 0.1, 1e3)) - 1.0)[:, None],
            (np.log10(np.maximum(sd, 1e-4)) + 2.0)[:, None],
            (np.log10(np.maximum(self.rate_noise(), 1e-4)) + 2.0)[:, None],
            self.long_fit_better()[:, None].astype(float),
            collinear[:, None],
            valid[:, None].astype(float),
            (self.rate_count / FIT_MEMORY)[:, None],
            np.full((n, 1), 1.0 - self.slot / horizon),
            np.full((n, 1), (horizon - self.slot) / 100.0),
            (gap * 5.0)[:, None],
            back,
            # Last: the es move in action units ('disc': |u| = DISC_FULL_UNITS is a full step).
            (r * np.cos(rel))[:, None], (r * np.sin(rel))[:, None],
        ]
        return np.concatenate(parts, axis=1), phi

    def state(self, kind: str, horizon: int, max_step: float, rss_unit: str = "linear",
              scale: float = 1.0, start=None, area=None,
              altitude: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Any of STATES with its frame angle (zero for 'paper', which has no egocentric frame).

        `start` ((2,) or (N, 2)) and `area`: the UAV's start and flight area; 'robust' heads
        for the area's centre (`probe_angle`, as es_filtered does) before its fit has three
        points; +x when not given. `altitude`: the UAV's, metres, for 'robust''s step gain
        (`gain_scale`; None: the area's alone).
        """
        if kind == "paper":
            return self.paper_state(rss_unit, scale), np.zeros(self.num_envs)
        if kind == "robust":
            probe = (np.zeros(self.num_envs) if start is None
                     else probe_angle(start, self.position, area))
            return self.robust_state(horizon, max_step, probe, gain_scale(area, altitude))
        return self.pooled_state(horizon, max_step, best=kind == "pooled_best")


DISC_FULL_UNITS = 0.8
"""|u| of a full step in the 'disc' action (networks.DISC_FULL; here: features is torch-free)."""
STATES = ("paper", "pooled", "pooled_best", "robust")
RATE_STATES = ("robust",)
"""States built from the observed sum rate: whoever flies them needs /uav/reward."""


def state_dim(kind: str, window: int, num_users: int) -> int:
    if kind == "paper":
        return window * num_users
    if kind == "robust":
        return 3 * window + 15
    return 4 * window + 8 + (3 if kind == "pooled_best" else 0)


def length_scale(area) -> float:
    """Return the area's larger side in units of the paper's (REFERENCE_SIDE_M); 1 without one."""
    if area is None:
        return 1.0
    side = max(float(area[0][1]) - float(area[0][0]), float(area[1][1]) - float(area[1][0]))
    return side / REFERENCE_SIDE_M if side > 0 else 1.0


def gain_scale(area, altitude: float | None = None) -> float:
    """Return the length es_filtered's gain and the 'robust' slope go with, in paper units.

    That is sqrt(area side / REFERENCE_SIDE_M x altitude / REFERENCE_ALTITUDE_M).

    Without the altitude (None, or not a positive number) it is the area's `length_scale`,
    as if the map had the paper's shape (30 m over 100 m): that is also exactly its value at
    that shape, so those maps fly bit for bit as with the area alone.
    """
    side = length_scale(area)
    if altitude is None or not np.isfinite(altitude) or altitude <= 0:
        return side
    return float(np.sqrt(side * float(altitude) / REFERENCE_ALTITUDE_M))


def probe_angle(start: np.ndarray, position: np.ndarray, area) -> np.ndarray:
    """(N,) heading from the UAV (start + dead-reckoned position) to the area's centre."""
    centre = np.array([np.mean(area[0]), np.mean(area[1])])
    d = centre - (np.asarray(start, float) + position)
    return np.arctan2(d[..., 1], d[..., 0])
