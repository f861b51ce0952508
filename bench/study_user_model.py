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

"""A study, not the shipped policy: es_filtered steered by a per-user model of the RSS.

    python bench/study_user_model.py [--cases fading_M100,...] [--episodes 20] [--seed 1]
                                     [--known-exponent] [--always]

The plane fit of es_filtered measures the slope of log R over its last 4-12 slots; on
fading averaged over M = 100 pilots both readings are noisy and its heading is ~20 degrees
off the gradient in the approach (docs/research_notes.md). Each user's RSS, though, is a
known shape of the distance (eq. 1): RSS_k = A_k - c ln(H^2 + |q - w_k|^2), c = 5 beta /
ln 10. Fitted over the whole history (forgetting FORGET per slot) it localises every user
(a coarse grid for the start, the mirror image across the track as a second start, then
Levenberg-Marquardt on (A_k, w_k); the shared c in closed form unless --known-exponent),
and the gradient of the modelled sum rate (sigma from the window's own estimate) is the
heading. The UAV is given its altitude H. It flies the model only where the heard rate is
noisy (the noise the window's rate mix measures) and the model explains the RSS to its
reading noise (--always: everywhere from three points). It prints, per case, es_filtered,
this study, the paired difference with its standard error and the share of slots flown on
the model.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_robust import base, merge, suite  # noqa: E402

from uav_rl_ros.cli import OneLineParser  # noqa: E402
from uav_rl_ros.baselines import FilteredExtremumSeeking, make_baseline  # noqa: E402
from uav_rl_ros.evaluate import eval_users, optimal_returns, rollout  # noqa: E402
from uav_rl_ros.features import ES_DITHER, JUMP_DB, total_power_db  # noqa: E402
from uav_rl_ros.scenarios import scenario_from_dict  # noqa: E402
from uav_rl_ros.symmetry import map_episode  # noqa: E402

LN10 = float(np.log(10.0))
MEMORY = 60          # slots of RSS history in the fit
FORGET = 0.97        # weight of a point per slot of age
GRID = 31            # start cells per axis over the area and a margin
MARGIN_M = 30.0      # users may stand this far outside the flight area
ITERS = 4            # Levenberg-Marquardt steps per start and slot
DAMPING = 1e-3       # of the normal matrix's mean diagonal
GATE = 0.01          # heard-rate noise (std of log R per slot) above which the model may steer
RESIDUAL_RATIO = 1.5  # model residual / RSS reading noise below which it explains the RSS
C_RANGE = (5 * 1.5 / LN10, 5 * 4.0 / LN10)   # path-loss exponents 1.5 .. 4


class UserModel:
    """Batched per-user fit of RSS_k = A_k - c ln(H^2 + |q - w_k|^2) over the RSS history."""

    def __init__(self, lo, hi, altitude: float, exponent: float | None = None):
        self.lo, self.hi = np.asarray(lo, float), np.asarray(hi, float)
        self.h2 = float(altitude) ** 2
        self.known_c = None if exponent is None else 5.0 * exponent / LN10

    def reset(self, n: int) -> None:
        self.p: list[np.ndarray] = []
        self.y: list[np.ndarray] = []
        self.theta = None                   # (N, K, 3): A_k, w_k (relative to the start)
        self.c = np.full(n, 2 * 5.0 / LN10 if self.known_c is None else self.known_c)

    def push(self, position: np.ndarray, rss_dbw: np.ndarray) -> None:
        # A total-power jump no move can make: the users moved, the old RSS is another map.
        if self.y and np.any(np.abs(total_power_db(rss_dbw) - total_power_db(self.y[-1]))
                             > JUMP_DB):
            self.reset(len(position))
        self.p = (self.p + [position.copy()])[-MEMORY:]
        self.y = (self.y + [rss_dbw.astype(float)])[-MEMORY:]

    @staticmethod
    def _cc(c, nd):
        return c.reshape((-1,) + (1,) * (nd - 1))

    def _weights(self):
        w = FORGET ** np.arange(len(self.p))[::-1]
        return w / w.sum()

    def _grid_start(self, p, y, w):
        gx = np.linspace(self.lo[0], self.hi[0], GRID)
        gy = np.linspace(self.lo[1], self.hi[1], GRID)
        cells = np.stack(np.meshgrid(gx, gy, indexing="ij"), -1).reshape(-1, 2)
        ell = -self._cc(self.c, 3) * np.log(
            self.h2 + ((p[:, :, None, :] - cells[None, None]) ** 2).sum(-1))   # (N, T, G)
        lm = np.einsum("t,ntg->ng", w, ell)
        ym = np.einsum("t,ntk->nk", w, y)
        # Weighted SSE of each user against each cell, A_k solved in closed form.
        sse = (np.einsum("t,ntg->ng", w, ell * ell) - lm ** 2)[:, None] \
            - 2 * (np.einsum("t,ntk,ntg->nkg", w, y, ell) - ym[..., None] * lm[:, None])
        best = sse.argmin(-1)
        a = ym - np.take_along_axis(lm, best, axis=1)
        return np.concatenate([a[..., None], cells[best]], -1)

    def _refine(self, theta, p, y, w):
        """Levenberg-Marquardt on every (A_k, w_k); c in closed form between steps."""
        c = self.c.copy()
        for _ in range(ITERS):
            if self.known_c is None:
                lg = np.log(self.h2 + ((p[:, :, None] - theta[:, None, :, 1:]) ** 2).sum(-1))
                lc = lg - np.einsum("t,ntk->nk", w, lg)[:, None]
                yc = y - np.einsum("t,ntk->nk", w, y)[:, None]
                c = np.clip(-np.einsum("t,ntk,ntk->n", w, yc, lc)
                            / np.maximum(np.einsum("t,ntk,ntk->n", w, lc, lc), 1e-12), *C_RANGE)
                theta = theta.copy()
                theta[..., 0] = (np.einsum("t,ntk->nk", w, y)
                                 + self._cc(c, 2) * np.einsum("t,ntk->nk", w, lg))
            dq = p[:, :, None] - theta[:, None, :, 1:]
            s = self.h2 + (dq ** 2).sum(-1)
            r = y - (theta[:, None, :, 0] - self._cc(c, 3) * np.log(s))
            jac = np.concatenate([np.ones_like(s)[..., None],
                                  2 * self._cc(c, 4) * dq / s[..., None]], -1)
            jtj = np.einsum("t,ntki,ntkj->nkij", w, jac, jac)
            jtj = jtj + DAMPING * np.eye(3) * (np.trace(jtj, axis1=-2, axis2=-1) / 3)[..., None,
                                                                                      None]
            theta = theta + np.linalg.solve(jtj, np.einsum("t,ntki,ntk->nki", w, jac, r)[..., None]
                                            )[..., 0]
            theta[..., 1:] = np.clip(theta[..., 1:], self.lo, self.hi)
        return theta, c, self.residuals(theta, c, p, y, w)

    def residuals(self, theta, c, p, y, w):
        s = self.h2 + ((p[:, :, None] - theta[:, None, :, 1:]) ** 2).sum(-1)
        r = y - (theta[:, None, :, 0] - self._cc(c, 3) * np.log(s))
        return np.einsum("t,ntk->nk", w, r * r)          # (N, K) weighted mean square

    def fit(self) -> np.ndarray:
        """Refit from every start; return the (N, K) weighted mean-square residual."""
        p, y, w = np.stack(self.p, 1), np.stack(self.y, 1), self._weights()
        starts = [self._grid_start(p, y, w)] + ([self.theta] if self.theta is not None else [])
        # The mirror image of each start across the recent track: a straight path hears
        # both alike, the dither tells them apart only slowly.
        d = p[:, -1] - p[:, max(0, p.shape[1] - 8)]
        u = d / np.maximum(np.linalg.norm(d, axis=-1), 1e-9)[:, None]
        for th in list(starts):
            rel = th[..., 1:] - p[:, -1][:, None]
            along = np.einsum("nki,ni->nk", rel, u)
            mirror = p[:, -1][:, None] + 2 * along[..., None] * u[:, None] - rel
            starts.append(np.concatenate([th[..., :1], mirror], -1))
        best = None
        for th in starts:
            th, c, ms = self._refine(th, p, y, w)
            if best is None:
                best = (th, c, ms)
                continue
            if self.known_c is None:      # c is shared: choose per episode
                pick = ms.sum(-1) < best[2].sum(-1)
                best = (np.where(pick[:, None, None], th, best[0]), np.where(pick, c, best[1]),
                        np.where(pick[:, None], ms, best[2]))
            else:                         # users are independent: choose per user
                pick = ms < best[2]
                best = (np.where(pick[..., None], th, best[0]), c, np.minimum(ms, best[2]))
        self.theta, self.c, ms = best
        return ms

    def reading_noise(self) -> np.ndarray:
        """(N, K) RSS noise per user: median second difference along the path (dB)."""
        y = np.stack(self.y, 1)
        d2 = y[:, 2:] - 2 * y[:, 1:-1] + y[:, :-2]
        return np.median(np.abs(d2), axis=1) / 0.6745 / np.sqrt(6.0)

    def ascent(self, position: np.ndarray, sigma: np.ndarray) -> np.ndarray:
        """(N, 2) gradient of the modelled sum rate sum_k ln(1 + e_k / sigma) at `position`."""
        dq = position[:, None] - self.theta[..., 1:]
        s = self.h2 + (dq ** 2).sum(-1)
        c = self._cc(self.c, 2)
        e = 10.0 ** ((self.theta[..., 0] - c * np.log(s)) / 10.0)
        de = (e * LN10 / 10.0)[..., None] * (-2 * c[..., None] * dq / s[..., None])
        return (de / (sigma[:, None, None] + e[..., None])).sum(1)


class UserModelExtremumSeeking(FilteredExtremumSeeking):
    """es_filtered whose heading comes from the per-user model where the gate holds."""

    name = "es_user_model"

    def __init__(self, scn, known_exponent: bool = False, always: bool = False):
        super().__init__(scn.max_step, 0, scn.start, scn.area)
        start = np.asarray(scn.start, float)
        lo = np.array([scn.area[0][0], scn.area[1][0]]) - start - MARGIN_M
        hi = np.array([scn.area[0][1], scn.area[1][1]]) - start + MARGIN_M
        self.model = UserModel(lo, hi, scn.channel.altitude,
                               scn.channel.path_loss_exponent if known_exponent else None)
        self.always = always
        self.used: list[float] = []

    def act(self, obs, truth=None):
        z, theta = super().act(obs, truth)
        win = self.window
        if obs.slot == 0:
            self.model.reset(len(z))
        self.model.push(win.position, obs.rss_dbw)
        if len(self.model.p) < 3:
            return z, theta
        ms = self.model.fit()
        explains = (np.median(np.sqrt(ms), -1)
                    < RESIDUAL_RATIO * np.median(self.model.reading_noise(), -1))
        ns = win.noise_sums
        heard_noise = np.sqrt(ns[:, 1] / np.maximum(ns[:, 0], 1))
        use = np.ones(len(z), bool) if self.always else explains & (heard_noise > GATE)
        ss = win.sigma_sums
        sigma = np.where(ss[:, 0] > 0, np.exp(ss[:, 1] / np.maximum(ss[:, 0], 1e-300)), 1.0)
        g = self.model.ascent(win.position, sigma)
        sign = win.handedness * (1.0 if win.slot % 2 == 0 else -1.0)   # es_filtered's dither
        along = np.arctan2(g[:, 1], g[:, 0]) + sign * ES_DITHER
        self.used.append(float(use.mean()))
        return z, np.where(use, np.mod(along, 2 * np.pi), theta)


def held_out() -> list[dict]:
    het = base("heterogeneous")
    fade = {"fading": "rayleigh", "fading_samples": 100}
    return [
        {"name": "fading_M100_pathloss3", "symmetry": None, "counts": None,
         "scenario": merge(het, {"path_loss_exponent": 3.0, "channel": fade})},
        {"name": "fading_M100_altitude60", "symmetry": None, "counts": None,
         "scenario": merge(het, {"altitude": 60, "channel": fade})},
    ]


DEFAULT_CASES = ("fading_M100,fading_M10,rate_noise5pct,rss_noise1.0dB,homogeneous/identity,"
                 "heterogeneous/identity,two-stage/identity,shadow4dB_50m,"
                 "fading_M100_pathloss3,fading_M100_altitude60")


def main(argv=None) -> int:
    ap = OneLineParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", default=DEFAULT_CASES,
                    help="comma-separated case names: any of bench_robust.py's suite but "
                         "K_varies, and " + ", ".join(c["name"] for c in held_out())
                         + f" (default: {DEFAULT_CASES})")
    ap.add_argument("--episodes", type=int, default=20,
                    help="seeded episodes per case (default 20)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the episodes (default 1)")
    ap.add_argument("--known-exponent", action="store_true",
                    help="give the model the scenario's path-loss exponent")
    ap.add_argument("--always", action="store_true", help="fly the model from three points on")
    a = ap.parse_args(argv)
    why = (f"--episodes {a.episodes}: need at least 2" if a.episodes < 2 else
           f"--seed {a.seed}: must be >= 0" if a.seed < 0 else None)
    if why:
        print(f"study_user_model: {why}", file=sys.stderr)
        return 2
    wanted = [n for n in a.cases.split(",") if n.strip()]
    known = {c["name"]: c for c in suite() + held_out() if not c["counts"]}
    bad = [n for n in wanted if n not in known] or ([] if wanted else [a.cases])
    if bad:
        print(f"study_user_model: --cases: no case {bad[0]!r}; the cases: {', '.join(known)}",
              file=sys.stderr)
        return 2
    print("| case | es_filtered | user model | difference (s.e.) | slots on the model |")
    print("|---|---|---|---|---|")
    for name in wanted:
        c = known[name]
        scn = scenario_from_dict(dict(c["scenario"], name=name))
        users = eval_users(scn, a.episodes, a.seed)
        opt = optimal_returns(scn, users)[0]    # an isometry of the map leaves it unchanged
        if c["symmetry"]:
            scn, users = map_episode(c["symmetry"], scn, users)
        ref = rollout(make_baseline("es_filtered", scn, 0), scn, users, a.seed).returns / opt
        study = UserModelExtremumSeeking(scn, a.known_exponent, a.always)
        got = rollout(study, scn, users, a.seed).returns / opt
        d = got - ref
        print(f"| {name} | {ref.mean():.4f} | {got.mean():.4f} | {d.mean():+.4f} "
              f"({d.std(ddof=1) / np.sqrt(d.size):.4f}) | {np.mean(study.used):.2f} |",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
