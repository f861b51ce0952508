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

"""A study: how well any estimator can know the heading from what the UAV has heard.

    python bench/study_heading_bound.py [--case fading_M100] [--episodes 20] [--seed 1]

On fading averaged over M pilots each user's RSS is the mean of M exponential powers, so
its natural log has the variance trigamma(M) (~1/M) about the large-scale value, and the
readings of different users and slots are independent. Given the users' path-loss shape
(eq. 1, exponent and altitude known), RSS_k = a_k - (beta/2) ln(H^2 + |q - w_k|^2) with
(a_k, w_k) unknown, the Fisher information of the readings heard along a path bounds the
variance of any unbiased estimate of (a_k, w_k), and through the delta method the error of
the heading of the sum rate's gradient at the UAV: the Cramer-Rao bound. It is computed
along the paths es_filtered and the per-user model study (bench/study_user_model.py, the
exponent given) actually flew, and printed beside the heading errors they made: the
median over episodes of the bound's standard error, in degrees, and of each policy's
|error| (their flown move against the true gradient, dither included).

What it shows (docs/research_notes.md): where the bound's s.e. is above the spread of the
prior (heading to the area's centre, 22 degrees off on the fading case), no estimator can
steer better than the prior; the slot where it falls below ~10 degrees is the earliest a
true-gradient heading could be flown, and es_filtered flown with the true heading from
that slot on is the case's ceiling for a passive approach.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.special import polygamma

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_robust import suite  # noqa: E402
from study_user_model import UserModelExtremumSeeking  # noqa: E402

from uav_rl_ros.cli import OneLineParser  # noqa: E402
from uav_rl_ros.baselines import make_baseline  # noqa: E402
from uav_rl_ros.evaluate import eval_users, optimal_returns, rollout  # noqa: E402
from uav_rl_ros.scenarios import scenario_from_dict  # noqa: E402

SLOTS = (3, 5, 8, 10, 12, 15, 20, 25, 30, 40)


def true_gradient(q, users, powers, beta, h2, snr):
    """(2,) gradient of sum_k ln(1 + snr p_k s_k^(-beta/2)) at q, s_k = h^2 + |q - w_k|^2."""
    d = q - users
    s = h2 + (d ** 2).sum(-1)
    e = snr * powers * s ** (-beta / 2)
    de = (e * -beta / s)[:, None] * d           # d e_k / d q
    return (de / (1.0 + e)[:, None]).sum(0)


def heading_bound(path, users, powers, beta, h2, snr, var_ln, var_rate=None):
    """Cramer-Rao s.e. (radians) of the gradient's heading at path[-1] from RSS at path.

    `var_rate`: the variance of ln R as heard, where the heard sum rate is a second reading
    with noise of its own (independent of the RSS's); None: the RSS alone.
    """
    if len(path) < 3:       # three unknowns per user: fewer readings cannot pin them
        return np.inf
    q = path[-1]
    # Per user: Fisher information of (a_k, wx_k, wy_k) from ln RSS at every point heard.
    d = path[:, None, :] - users[None]                          # (T, K, 2)
    s = h2 + (d ** 2).sum(-1)
    jac = np.concatenate([np.ones(s.shape + (1,)), beta * d / s[..., None]], -1)   # (T, K, 3)
    fim = np.einsum("tki,tkj->kij", jac, jac) / var_ln
    if var_rate is not None:
        # The heard rate couples the users: one information matrix over all 3K unknowns.
        k = len(users)
        e = snr * powers[None] * s ** (-beta / 2)                  # (T, K)
        rate = np.log1p(e).sum(-1)                                 # ln 2 cancels in ln R
        jr = (e / (1.0 + e) / rate[:, None])[..., None] * jac      # d ln R / d theta_k
        jr = jr.reshape(len(path), 3 * k)
        full = np.einsum("ti,tj->ij", jr, jr) / var_rate
        for i in range(k):
            full[3 * i:3 * i + 3, 3 * i:3 * i + 3] += fim[i]
        fim = full

    # The heading's sensitivity to each user's parameters, by central differences.
    def heading(u, p):
        g = true_gradient(q, u, p, beta, h2, snr)
        return np.arctan2(g[1], g[0])
    var, grads = 0.0, []
    for k in range(len(users)):
        grad = np.zeros(3)
        for i in range(3):
            eps = 1e-4 if i == 0 else 1e-3
            up, um = users.copy(), users.copy()
            pp, pm = powers.copy(), powers.copy()
            if i == 0:       # a_k is ln of the user's power
                pp[k] *= np.exp(eps)
                pm[k] *= np.exp(-eps)
            else:
                up[k, i - 1] += eps
                um[k, i - 1] -= eps
            hp, hm = heading(up, pp), heading(um, pm)
            grad[i] = np.angle(np.exp(1j * (hp - hm))) / (2 * eps)
        grads.append(grad)
        if var_rate is None:
            try:
                var += grad @ np.linalg.solve(fim[k], grad)
            except np.linalg.LinAlgError:
                return np.inf
    if var_rate is not None:
        g = np.concatenate(grads)
        try:
            var = g @ np.linalg.solve(fim, g)
        except np.linalg.LinAlgError:
            return np.inf
    return float(np.sqrt(max(var, 0.0))) if np.isfinite(var) else np.inf


def _deg(rad: float) -> str:
    # An s.e. beyond half a turn says only that nothing is known yet.
    return f"{np.degrees(rad):.0f}" if np.degrees(rad) <= 180 else "> 180"


def main(argv=None) -> int:
    ap = OneLineParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", default="fading_M100",
                    help="a fading or both-noisy case of bench_robust.py's suite (default "
                         "fading_M100)")
    ap.add_argument("--episodes", type=int, default=20, help="seeded episodes (default 20)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the episodes (default 1)")
    a = ap.parse_args(argv)
    cases = {c["name"]: c for c in suite() if not c["counts"] and not c["symmetry"]}

    def noisy(c):
        ch = c["scenario"].get("channel", {})
        both = ch.get("rss_noise_std_db", 0) > 0 and ch.get("rate_noise_std_rel", 0) > 0
        smooth = (not ch.get("shadowing_std_db") and "shadowing" not in ch and "los" not in ch
                  and ch.get("fading", "none") in ("none", "rayleigh"))    # eq. 1's shape
        return smooth and (ch.get("fading") == "rayleigh" or both)
    known = [n for n, c in cases.items() if noisy(c)]
    why = (f"--episodes {a.episodes}: need at least 1" if a.episodes < 1 else
           f"--seed {a.seed}: must be >= 0" if a.seed < 0 else
           f"--case {a.case!r}: not a fading or both-noisy case of the suite "
           f"({', '.join(known)})" if a.case not in known else None)
    if why:
        print(f"study_heading_bound: {why}", file=sys.stderr)
        return 2
    scn = scenario_from_dict(dict(cases[a.case]["scenario"], name=a.case))
    ch = scn.channel
    if scn.mobility.model != "static":
        print(f"study_heading_bound: --case {a.case!r}: needs static users", file=sys.stderr)
        return 2
    users = eval_users(scn, a.episodes, a.seed)
    opt = optimal_returns(scn, users)[0]
    # ln RSS scatters by trigamma(M) under fading, by (sigma_dB ln 10 / 10)^2 with noise in
    # dB; the heard rate is a reading of its own only where its noise is its own (under
    # fading it comes from the same pilots as the RSS: left out, the RSS alone).
    var_ln = ((float(polygamma(1, ch.fading_samples)) if ch.fading == "rayleigh" else 0.0)
              + (ch.rss_noise_std_db * np.log(10.0) / 10.0) ** 2)
    var_rate = (ch.rate_noise_std_rel ** 2 if ch.fading != "rayleigh"
                and ch.rate_noise_std_rel > 0 else None)
    h2, beta, snr = ch.altitude ** 2, ch.path_loss_exponent, ch.snr_ref
    flown = {"es_filtered": make_baseline("es_filtered", scn, 0),
             "user model": UserModelExtremumSeeking(scn, known_exponent=True, always=True)}
    print(f"{a.case}: {a.episodes} episodes, seed {a.seed}; std of ln RSS per reading "
          f"{np.sqrt(var_ln):.4f}" + (f" (M = {ch.fading_samples})" if ch.fading == "rayleigh"
                                      else "") + ("" if var_rate is None else
                                                  f", of ln R as heard {np.sqrt(var_rate):.4f}"))
    print("| policy | J / optimum | slot: " + " | ".join(str(t) for t in SLOTS) + " |")
    print("|---|---|---" + "|---" * (len(SLOTS) - 1) + "|")
    for name, pol in flown.items():
        r = rollout(pol, scn, users, a.seed)
        bound = np.full((a.episodes, len(SLOTS)), np.inf)
        err = np.zeros((a.episodes, len(SLOTS)))
        for n in range(a.episodes):
            w, p = users.tracks[n, 0], users.powers[n]
            path = r.trajectories[n]
            for j, t in enumerate(SLOTS):
                # the readings heard up to slot t, the heading of the move made from q_t
                bound[n, j] = heading_bound(path[:t + 1], w, p, beta, h2, snr, var_ln,
                                            var_rate)
                g = true_gradient(path[t], w, p, beta, h2, snr)
                mv = path[t + 1] - path[t]
                err[n, j] = abs(np.angle(np.exp(1j * (np.arctan2(mv[1], mv[0])
                                                      - np.arctan2(g[1], g[0])))))
        j_ratio = (r.returns / opt).mean()
        print(f"| {name}: bound s.e. | {j_ratio:.4f} | "
              + " | ".join(_deg(np.median(b)) for b in bound.T) + " |")
        print(f"| {name}: its error | | "
              + " | ".join(_deg(np.median(e)) for e in err.T) + " |",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
