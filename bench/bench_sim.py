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

"""Throughput of the batched simulator against naive loops.

The naive loops: per episode (the same simulator stepping one episode at a time) and per
episode and user in pure Python.

Both fly the same pre-drawn random moves over the same users and compute the same
channel (move clipped to V and to the area, RSS in dBW and log2 sum rate per user and
slot); their returns are compared before any number is printed. Throughput is counted
in user-slot updates per second (N episodes x K users x T slots per pass), median over
repeats. Run:  .venv/bin/python bench/bench_sim.py [--episodes 1024 --users 15 --horizon 75]
"""
from __future__ import annotations

import argparse
import math
import statistics
import time
from dataclasses import replace

import numpy as np

from uav_rl_ros.cli import OneLineParser
from uav_rl_ros.scenarios import draw_users, load_scenario
from uav_rl_ros.sim import BatchedSim


def batched_pass(scn, users, z, th) -> np.ndarray:
    sim = BatchedSim(scn, users.powers.shape[0], seed=0, users=users)
    sim.reset()
    total = np.zeros(users.powers.shape[0])
    for t in range(scn.horizon):
        total += sim.step(z[t], th[t]).reward
    return total


def naive_pass(scn, tracks, powers, z, th, episodes) -> list[float]:
    """Run the same simulation written the obvious way.

    One episode, one slot, one user at a time.
    """
    ch = scn.channel
    gamma0, sigma, beta, h2 = ch.gamma0, ch.sigma, ch.path_loss_exponent, ch.altitude ** 2
    (x_lo, x_hi), (y_lo, y_hi) = scn.area
    v = scn.max_step
    totals = []
    for n in range(episodes):
        x, y = scn.start
        total = 0.0
        for t in range(scn.horizon):
            step, heading = z[t][n], th[t][n]
            if not (math.isfinite(step) and math.isfinite(heading)):
                step, heading = 0.0, 0.0
            step = min(max(step, 0.0), v)
            x = min(max(x + step * math.cos(heading), x_lo), x_hi)
            y = min(max(y + step * math.sin(heading), y_lo), y_hi)
            users_t = tracks[n][t + 1]
            for k, (wx, wy) in enumerate(users_t):
                d2 = (x - wx) ** 2 + (y - wy) ** 2 + h2
                received = powers[n][k] * gamma0 * d2 ** (-0.5 * beta)
                rss_dbw = 10.0 * math.log10(max(received, 1e-300))   # measured, as the sim does
                total += math.log2(1.0 + received / sigma)
            del rss_dbw
        totals.append(total)
    return totals


def per_episode_pass(scn, users, z, th, episodes) -> np.ndarray:
    """Drive the same simulator one episode at a time (numpy over users, Python over episodes)."""
    from uav_rl_ros.scenarios import UserDraw
    totals = np.zeros(episodes)
    for n in range(episodes):
        one = UserDraw(users.tracks[n:n + 1], users.powers[n:n + 1])
        sim = BatchedSim(scn, 1, seed=0, users=one)
        sim.reset()
        for t in range(scn.horizon):
            totals[n] += sim.step(z[t, n:n + 1], th[t, n:n + 1]).reward[0]
    return totals


def timed(fn, repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def main(argv=None) -> int:
    ap = OneLineParser(description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="spread")
    ap.add_argument("--episodes", type=int, default=1024, help="N for the batched simulator")
    ap.add_argument("--naive-episodes", type=int, default=128,
                    help="episodes for the naive loop "
                         "(its rate does not depend on N; fewer keeps it short)")
    ap.add_argument("--users", type=int, default=15)
    ap.add_argument("--horizon", type=int, default=75)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args(argv)

    base = load_scenario(a.scenario)
    scn = replace(base, num_users=a.users, horizon=a.horizon)
    rng = np.random.default_rng(0)
    users = draw_users(scn, a.episodes, rng)
    z = rng.uniform(0, scn.max_step, (scn.horizon, a.episodes))      # the random policy's moves
    th = rng.uniform(0, 2 * np.pi, (scn.horizon, a.episodes))

    nn = min(a.naive_episodes, a.episodes)
    tracks_l, powers_l = users.tracks[:nn].tolist(), users.powers[:nn].tolist()
    z_l, th_l = z.tolist(), th.tolist()

    t_batch, j_batch = timed(lambda: batched_pass(scn, users, z, th), a.repeats)
    t_naive, j_naive = timed(lambda: naive_pass(scn, tracks_l, powers_l, z_l, th_l, nn),
                             max(1, a.repeats // 2))
    t_epi, j_epi = timed(lambda: per_episode_pass(scn, users, z, th, nn), max(1, a.repeats // 2))
    err = max(np.max(np.abs(np.array(j_naive) - j_batch[:nn]) / np.abs(j_batch[:nn])),
              np.max(np.abs(j_epi - j_batch[:nn]) / np.abs(j_batch[:nn])))
    if err > 1e-9:
        raise SystemExit(f"batched and naive returns disagree (max relative error {err:.3g})")

    rate_batch = a.episodes * a.users * scn.horizon / t_batch
    rate_naive = nn * a.users * scn.horizon / t_naive
    print(f"scenario {scn.name}: K = {a.users}, T = {scn.horizon}; returns agree to {err:.1e}")
    print(f"batched  N = {a.episodes:5d}: {t_batch * 1e3:9.1f} ms per pass, "
          f"{rate_batch:12.4g} user-slot updates/s")
    print(f"naive    N = {nn:5d}: {t_naive * 1e3:9.1f} ms per pass, "
          f"{rate_naive:12.4g} user-slot updates/s")
    rate_epi = nn * a.users * scn.horizon / t_epi
    print(f"per-episode loop N = {nn:5d}: {t_epi * 1e3:9.1f} ms per pass, "
          f"{rate_epi:12.4g} user-slot updates/s")
    print(f"speed-up vs the per-episode loop {rate_batch / rate_epi:.0f}x (target >= 100x)")
    print(f"speed-up vs the pure-Python per-user loop {rate_batch / rate_naive:.0f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
