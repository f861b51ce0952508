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

"""The batched simulator and the channel model it steps."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from uav_rl_ros import channel
from uav_rl_ros.channel import ChannelParams
from uav_rl_ros.evaluate import eval_users, rollout
from uav_rl_ros.baselines import make_baseline
from uav_rl_ros.scenarios import load_scenario, scenario_from_dict
from uav_rl_ros.sim import BatchedSim, sanitize_move


def _noisy(scn, **ch):
    return replace(scn, channel=replace(scn.channel, **ch))


# ---------------------------------------------------------------------------- channel

def test_rss_db_matches_the_formula_by_hand():
    ch = ChannelParams(altitude=12.0, path_loss_exponent=2.0, ref_gain_db=-30.0, noise_power_db=-100.0)
    q = np.array([3.0, 4.0])
    users = np.array([[0.0, 0.0], [3.0, 4.0]])
    powers = np.array([0.1, 2.0])
    rss = channel.to_dbw(channel.mean_gain(q, users, powers, ch))
    # d = 13 m for user 0 (5 m across, 12 m up), 12 m for user 1 (straight below).
    assert rss[0] == pytest.approx(-10 - 30 - 20 * math.log10(13.0), abs=1e-12)
    assert rss[1] == pytest.approx(10 * math.log10(2.0) - 30 - 20 * math.log10(12.0), abs=1e-12)


@pytest.mark.parametrize("beta", [2.0, 2.7, 3.5])
def test_rss_db_general_exponent(beta):
    ch = ChannelParams(altitude=30.0, path_loss_exponent=beta)
    rng = np.random.default_rng(0)
    q, users, powers = rng.uniform(0, 100, 2), rng.uniform(0, 100, (6, 2)), rng.uniform(0.5, 3, 6)
    d = np.sqrt(((users - q) ** 2).sum(1) + 30.0 ** 2)
    expect = 10 * np.log10(powers) - 10 * beta * np.log10(d)
    np.testing.assert_allclose(channel.to_dbw(channel.mean_gain(q, users, powers, ch)), expect, atol=1e-10)


def test_sum_rate_uses_log2_of_one_plus_snr():
    ch = ChannelParams(altitude=10.0, ref_gain_db=20.0, noise_power_db=-10.0)   # gamma0/sigma = 1000
    q = np.array([0.0, 0.0])
    users = np.array([[0.0, 0.0], [10.0, 0.0]])
    powers = np.array([1.0, 0.5])
    snr = np.array([1000 / 100.0, 0.5 * 1000 / 200.0])
    assert channel.sum_rate(q, users, powers, ch) == pytest.approx(math.log2(1 + snr[0]) + math.log2(1 + snr[1]))
    assert ch.snr_ref == pytest.approx(1000.0)


def test_batched_shapes_broadcast():
    ch = ChannelParams()
    q = np.zeros((7, 2))
    users = np.random.default_rng(0).uniform(0, 100, (7, 5, 2))
    r = channel.sum_rate(q, users, np.ones((7, 5)), ch)
    assert r.shape == (7,)
    one = [channel.sum_rate(q[i], users[i], np.ones(5), ch) for i in range(7)]
    np.testing.assert_allclose(r, one, rtol=1e-13)


def test_fading_and_shadowing_off_by_default():
    ch = ChannelParams()
    assert ch.is_deterministic and ch.fading == "none" and ch.shadowing_std_db == 0
    q, users, powers = np.array([[20.0, 30.0]]), np.array([[[50.0, 50.0], [80.0, 10.0]]]), np.ones((1, 2))
    a = channel.observe(q, users, powers, ch, np.random.default_rng(1))
    b = channel.observe(q, users, powers, ch, np.random.default_rng(2))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[0], channel.to_dbw(channel.mean_gain(q, users, powers, ch)))
    np.testing.assert_allclose(a[1], channel.sum_rate(q, users, powers, ch), rtol=1e-15)


@pytest.mark.parametrize("kw", [dict(shadowing_std_db=8.0), dict(fading="rayleigh"),
                                dict(fading="rician", rician_k_db=3.0),
                                dict(shadowing_std_db=4.0, fading="rayleigh")], ids=str)
def test_random_channel_preserves_mean_power(kw):
    ch = ChannelParams(**kw)
    g = channel.random_gain((400_000,), ch, np.random.default_rng(12345))
    # Heavy tails (8 dB shadowing) make the standard error large; test against it, not a fixed slack.
    se = g.std() / math.sqrt(g.size)
    assert abs(g.mean() - 1.0) < 5 * se
    assert g.std() > 0.3    # and it really is random
    assert np.all(g > 0)


def test_rayleigh_power_is_exponential_and_rician_less_spread():
    rng = np.random.default_rng(7)
    ray = channel.random_gain((200_000,), ChannelParams(fading="rayleigh"), rng)
    ric = channel.random_gain((200_000,), ChannelParams(fading="rician", rician_k_db=10.0), rng)
    assert ray.var() == pytest.approx(1.0, rel=0.03)           # Exp(1): variance 1
    k = 10.0
    assert ric.var() == pytest.approx((2 * k + 1) / (k + 1) ** 2, rel=0.03)


def test_observed_received_power_is_mean_preserving_and_rss_noise_zero_mean():
    ch = ChannelParams(shadowing_std_db=6.0, fading="rician", rician_k_db=6.0, rss_noise_std_db=2.0)
    n = 100_000
    q = np.zeros((n, 2))
    users = np.broadcast_to(np.array([[30.0, 40.0], [0.0, 0.0]]), (n, 2, 2))
    powers = np.ones((n, 2))
    rss, reward = channel.observe(q, users, powers, ch, np.random.default_rng(99))
    mean_w = channel.mean_gain(q[0], users[0], powers[0], ch)
    # The same draws without the RSS measurement noise (added last, so the streams line up).
    det = ChannelParams(shadowing_std_db=6.0, fading="rician", rician_k_db=6.0)
    rss_clean, reward_clean = channel.observe(q, users, powers, det, np.random.default_rng(99))
    w_clean = 10 ** (rss_clean / 10)
    se = w_clean.std(0) / math.sqrt(n)
    assert np.all(np.abs(w_clean.mean(0) - mean_w) < 5 * se)
    noise = rss - rss_clean
    assert abs(noise.mean()) < 0.03 and noise.std() == pytest.approx(2.0, rel=0.02)
    np.testing.assert_array_equal(reward, reward_clean)     # measurement noise never touches the rate


# ---------------------------------------------------------------------------- simulator

def _random_moves(rng, n, t, v):
    return rng.uniform(0, v, (t, n)), rng.uniform(0, 2 * np.pi, (t, n))


def _run(sim, z, th):
    out = [sim.reset()]
    for t in range(z.shape[0]):
        out.append(sim.step(z[t], th[t]))
    return out


@pytest.mark.parametrize("noisy", [False, True])
def test_batched_sim_is_deterministic_given_the_seed(noisy):
    scn = load_scenario("two-stage")
    if noisy:
        scn = _noisy(scn, shadowing_std_db=3.0, fading="rayleigh", rss_noise_std_db=1.0)
    z, th = _random_moves(np.random.default_rng(5), 16, scn.horizon, scn.max_step)
    a = _run(BatchedSim(scn, 16, seed=42), z, th)
    b = _run(BatchedSim(scn, 16, seed=42), z, th)
    c = _run(BatchedSim(scn, 16, seed=43), z, th)
    for oa, ob in zip(a, b):
        np.testing.assert_array_equal(oa.rss_dbw, ob.rss_dbw)
        np.testing.assert_array_equal(oa.reward, ob.reward)
        np.testing.assert_array_equal(oa.position, ob.position)
    assert not np.array_equal(a[-1].rss_dbw, c[-1].rss_dbw)   # other seed, other users


def test_rollout_is_deterministic_and_matches_the_channel():
    scn = load_scenario("heterogeneous")
    users = eval_users(scn, 8, 3)
    r1 = rollout(make_baseline("random", scn, seed=9), scn, users, seed=3)
    r2 = rollout(make_baseline("random", scn, seed=9), scn, users, seed=3)
    np.testing.assert_array_equal(r1.trajectories, r2.trajectories)
    np.testing.assert_array_equal(r1.returns, r2.returns)
    # J = sum over slots 1..T of the sum rate at q_t, recomputed from the trajectory.
    rates = channel.sum_rate(r1.trajectories[:, 1:], users.tracks[:, 1:], users.powers[:, None], scn.channel)
    np.testing.assert_allclose(r1.returns, rates.sum(1), rtol=1e-12)
    np.testing.assert_allclose(r1.rewards.sum(1), r1.returns)
    assert np.all(np.linalg.norm(np.diff(r1.trajectories, axis=1), axis=-1) <= scn.max_step * (1 + 1e-12))


def test_observation_contents_and_slot_counting():
    scn = load_scenario("heterogeneous")
    sim = BatchedSim(scn, 3, seed=0)
    obs = sim.reset()
    assert obs.slot == 0 and sim.t == 0 and np.all(obs.position == 0)
    np.testing.assert_array_equal(sim.q, np.tile(scn.start, (3, 1)))
    # R_0 at q_0 is observed (the UAV measures it before moving) but is not part of J.
    np.testing.assert_allclose(obs.reward, channel.sum_rate(sim.q, sim.user_positions(), sim.users.powers,
                                                            scn.channel))
    obs = sim.step(np.array([2.0, 1.0, 0.0]), np.array([0.0, np.pi / 2, 1.0]))
    np.testing.assert_allclose(obs.last_move, [[2, 0], [0, 1], [0, 0]], atol=1e-12)
    np.testing.assert_allclose(obs.position, obs.last_move)
    np.testing.assert_allclose(sim.q, np.array(scn.start) + obs.last_move)
    users = sim.user_positions()
    np.testing.assert_allclose(obs.reward, channel.sum_rate(sim.q, users, sim.users.powers, scn.channel))
    np.testing.assert_allclose(obs.rss_dbw, channel.to_dbw(channel.mean_gain(sim.q, users, sim.users.powers,
                                                                             scn.channel)))
    for _ in range(scn.horizon - 1):
        obs = sim.step(0.0, 0.0)
    assert sim.done and obs.slot == scn.horizon
    with pytest.raises(RuntimeError):
        sim.step(0.0, 0.0)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_moves_hover_and_never_make_nan_positions(bad):
    scn = load_scenario("spread")
    sim = BatchedSim(scn, 4, seed=1)
    sim.reset()
    z = np.array([bad, 1.0, 1.0, bad])
    th = np.array([0.0, bad, 0.3, bad])
    before = sim.q.copy()
    obs = sim.step(z, th)
    assert np.all(np.isfinite(sim.q)) and np.all(np.isfinite(obs.rss_dbw)) and np.all(np.isfinite(obs.reward))
    np.testing.assert_array_equal(sim.q[[0, 1, 3]], before[[0, 1, 3]])      # a bad command is a hover
    assert np.linalg.norm(sim.q[2] - before[2]) == pytest.approx(1.0)


def test_steps_are_clipped_to_V_and_negative_steps_to_zero():
    scn = scenario_from_dict({"start": [50, 50], "max_step": 2.5})
    sim = BatchedSim(scn, 3, seed=0)
    sim.reset()
    obs = sim.step(np.array([100.0, -5.0, 1e300]), np.array([0.7, 0.7, 2.0]))
    np.testing.assert_allclose(np.linalg.norm(obs.last_move, axis=1), [2.5, 0.0, 2.5])
    z, th = sanitize_move(np.array([3.0, -1, np.nan]), np.array([1.0, 1.0, 1.0]), 2.0)
    np.testing.assert_array_equal(z, [2.0, 0.0, 0.0])


def test_area_bounds_are_respected():
    scn = scenario_from_dict({"area": [[0, 20], [0, 10]], "start": [1, 1], "horizon": 40,
                              "users": {"region": [[15, 20], [5, 10]]}})
    sim = BatchedSim(scn, 4, seed=0)
    sim.reset()
    headings = np.array([np.pi, -np.pi / 2, np.pi / 4, -3 * np.pi / 4])   # into the walls and the far corner
    for _ in range(scn.horizon):
        sim.step(np.full(4, scn.max_step), headings)
        assert np.all(sim.q >= [0, 0]) and np.all(sim.q <= [20, 10])
    np.testing.assert_allclose(sim.q[0], [0, 1])
    np.testing.assert_allclose(sim.q[1], [1, 0])
    np.testing.assert_allclose(sim.q[2], [20, 10])
    np.testing.assert_allclose(sim.q[3], [0, 0])

    free = BatchedSim(replace(scn, bounds=False), 1, seed=0)
    free.reset()
    for _ in range(5):
        free.step(2.0, np.pi)
    assert free.q[0, 0] == pytest.approx(-9.0)


def test_sim_follows_moving_users_slot_by_slot():
    scn = load_scenario("two-stage")
    sim = BatchedSim(scn, 2, seed=4)
    sim.reset()
    seen = []
    for _ in range(scn.horizon):
        sim.step(0.0, 0.0)
        seen.append(sim.user_positions().copy())
    np.testing.assert_array_equal(seen[38], sim.users.tracks[:, 39])
    np.testing.assert_array_equal(seen[39], sim.users.tracks[:, 40])
    assert not np.array_equal(seen[38], seen[39])     # slot 40 is the first in the second region


def test_bench_naive_loop_agrees_with_the_batched_sim():
    # bench/bench_sim.py re-implements the channel as a plain per-user loop and refuses to
    # print timings unless both give the same returns: a second, independent check of the sim.
    import subprocess
    import sys
    from pathlib import Path

    bench = Path(__file__).resolve().parents[1] / "bench" / "bench_sim.py"
    proc = subprocess.run([sys.executable, str(bench), "--episodes", "16", "--naive-episodes", "16",
                           "--users", "4", "--horizon", "12", "--repeats", "1"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "returns agree" in proc.stdout
