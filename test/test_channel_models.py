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

"""The channel options beyond the paper, each against its formula; the random start; the
yardstick on channels the SCA cannot model; validation and the memory checks on load."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from uav_rl_ros import channel
from uav_rl_ros.baselines import Hover, Oracle, make_baseline
from uav_rl_ros.channel import ChannelParams
from uav_rl_ros.evaluate import _truth_key, eval_users, optimal_episode, optimal_returns, rollout
from uav_rl_ros.scenarios import ScenarioError, draw_users, load_scenario, scenario_from_dict
from uav_rl_ros.sim import BatchedSim

CORRELATED = {"shadowing": {"model": "correlated", "std_db": 8, "decorrelation_m": 20}}
ALL_OPTIONS = {"start": "uniform", "horizon": 12, "users": {"count": 4, "region": [[60, 90], [30, 60]]},
               "channel": {**CORRELATED, "los": {"model": "realised", "environment": "dense_urban"},
                           "fading": "rayleigh", "fading_samples": 8, "rss_noise_std_db": 1.0,
                           "rate_noise_std_rel": 0.1}}


# ---------------------------------------------------------------------------- correlated shadowing

@pytest.fixture(scope="module")
def fields():
    """4000 independent one-user fields with D = 20 m."""
    k, phi = channel.draw_shadowing_fields(20.0, 4000, np.random.default_rng(5))
    return k[:, None], phi[:, None]


def _at(fields, point):
    k, phi = fields
    return channel.shadowing_std_normal(np.broadcast_to(np.asarray(point, float), (len(phi), 2)), k, phi)[:, 0]


@pytest.mark.parametrize("d,tol", [(2.0, 0.01), (20.0, 0.04), (100.0, 0.04)])
def test_shadowing_correlation_is_exp_minus_d_over_d(fields, d, tol):
    # Gudmundson's exponential model, rho(d) = exp(-d / D): e^-1 at d = D, ~0.905 at 2 m,
    # ~0 at 100 m; along x and along a diagonal (the field is isotropic).
    p = np.array([31.7, 42.3])
    for direction in ([1.0, 0.0], [math.sqrt(0.5), math.sqrt(0.5)]):
        a, b = _at(fields, p), _at(fields, p + d * np.array(direction))
        assert np.corrcoef(a, b)[0, 1] == pytest.approx(math.exp(-d / 20.0), abs=tol)


def test_shadowing_field_has_unit_variance_and_zero_mean(fields):
    x = np.concatenate([_at(fields, p) for p in ([0, 0], [50, 50], [99.5, 3.2])])
    assert abs(x.mean()) < 0.05 and x.std() == pytest.approx(1.0, abs=0.03)


def test_correlated_shadowing_is_mean_corrected_and_has_its_std_in_db():
    ch = ChannelParams(shadowing_std_db=8.0, shadowing_model="correlated", decorrelation_m=20.0)
    n = 6000
    draw = channel.draw_episode_channel(ch, n, 1, np.random.default_rng(1))
    q = np.full((n, 2), 50.0)
    users = np.full((n, 1, 2), 50.0)
    g = channel.large_scale_gain(q, users, np.ones((n, 1)), ch, draw)[:, 0] * 900.0   # / path loss at 30 m
    s = 8.0 * channel.LN10_OVER_10
    # E[gain] = 1 (mean-corrected log-normal); its std in dB is 8.
    assert g.mean() == pytest.approx(1.0, abs=4 * math.sqrt(math.exp(s * s) - 1) / math.sqrt(n))
    assert (10 * np.log10(g)).std() == pytest.approx(8.0, rel=0.03)


def test_readings_2m_apart_are_nearly_equal_along_one_path():
    ch = ChannelParams(shadowing_std_db=8.0, shadowing_model="correlated", decorrelation_m=20.0)
    draw = channel.draw_episode_channel(ch, 1, 1, np.random.default_rng(2))
    path = np.stack([np.linspace(0, 100, 51), np.full(51, 40.0)], -1)        # 2 m steps
    db = 10 * np.log10(channel.large_scale_gain(path, np.zeros((51, 1, 2)), np.ones(1), ch, draw,
                                                np.zeros(51, int))[:, 0]
                       * (np.sum(path ** 2, 1) + 900.0))
    step = np.diff(db)
    # E[(X(q) - X(q + 2 m))^2] = 2 (1 - rho(2 m)) sigma^2: about 2.5 dB rms for 8 dB, not 11 dB.
    assert np.sqrt(np.mean(step ** 2)) < 0.6 * 8.0 * math.sqrt(2)


# ---------------------------------------------------------------------------- LoS / NLoS

@pytest.mark.parametrize("env,theta,expect", [
    # P = 1 / (1 + a exp(-b (theta - a))), worked by hand from the paper's (a, b).
    ("suburban", 10.0, 1 / (1 + 4.88 * math.exp(-0.43 * (10 - 4.88)))),
    ("urban", 30.0, 1 / (1 + 9.61 * math.exp(-0.16 * (30 - 9.61)))),
    ("dense_urban", 45.0, 1 / (1 + 12.08 * math.exp(-0.11 * (45 - 12.08)))),
    ("high_rise", 60.0, 1 / (1 + 27.23 * math.exp(-0.08 * (60 - 27.23)))),
    ("high_rise", 90.0, 1 / (1 + 27.23 * math.exp(-0.08 * (90 - 27.23)))),
])
def test_los_probability_is_al_hourani(env, theta, expect):
    assert channel.los_probability(theta, env) == pytest.approx(expect, rel=1e-12)
    # The geometry: a user at horizontal distance H / tan(theta) sees the UAV at theta.
    h = 30.0
    r = h / math.tan(math.radians(theta))
    got = channel.elevation_deg(np.array([r, 0.0]), np.zeros((1, 2)), h)[0]
    assert got == pytest.approx(theta, abs=1e-9)


def test_los_probability_values_and_monotone():
    theta = np.linspace(0, 90, 91)
    for env in channel.LOS_ENVIRONMENTS:
        p = channel.los_probability(theta, env)
        assert np.all(np.diff(p) > 0) and 0 < p[0] < p[-1] <= 1
    assert channel.los_probability(90.0, "suburban") == pytest.approx(1.0, abs=1e-6)
    assert channel.los_probability(20.0, "urban") == pytest.approx(0.3543, abs=1e-4)


def test_mean_excess_loss_is_the_expected_excess_in_db():
    ch = ChannelParams(los_model="mean_excess", los_environment="urban")
    q, users = np.array([40.0, 0.0]), np.zeros((1, 2))
    p = channel.los_probability(math.degrees(math.atan2(30.0, 40.0)), "urban")
    excess = p * 1.0 + (1 - p) * 20.0
    got = channel.large_scale_gain(q, users, np.ones(1), ch)
    assert 10 * math.log10(channel.mean_gain(q, users, np.ones(1), ch)[0] / got[0]) == pytest.approx(excess)


def test_realised_los_state_frequency_is_p_los_and_consistent_along_a_path():
    ch = ChannelParams(los_model="realised", los_environment="dense_urban")
    n = 20000
    draw = channel.draw_episode_channel(ch, n, 1, np.random.default_rng(3))
    q, users = np.full((n, 2), 25.0), np.zeros((n, 1, 2))
    excess = channel.excess_loss_db(q, users, ch, draw.los_u)[:, 0]
    theta = math.degrees(math.atan2(30.0, 25.0 * math.sqrt(2)))
    p = channel.los_probability(theta, "dense_urban")
    los = excess == 1.6
    assert set(np.unique(excess)) <= {1.6, 23.0}
    assert los.mean() == pytest.approx(p, abs=4 * math.sqrt(p * (1 - p) / n))
    # One uniform per user and episode: flying closer (higher elevation) never loses LoS.
    closer = channel.excess_loss_db(q * 0.5, users, ch, draw.los_u)[:, 0] == 1.6
    assert np.all(closer[los])


# ---------------------------------------------------------------------------- M-sample fading

@pytest.mark.parametrize("m", [1, 10, 100])
def test_rayleigh_average_of_m_samples_has_std_one_over_sqrt_m(m):
    ch = ChannelParams(fading="rayleigh", fading_samples=m)
    n = 20000
    q, users = np.zeros((n, 2)), np.zeros((n, 1, 2))
    meas = channel.measure(q, users, np.ones((n, 1)), ch, np.random.default_rng(m))
    g = 10 ** (meas.rss_dbw[:, 0] / 10) * 900.0          # received / mean received
    assert g.mean() == pytest.approx(1.0, abs=4 / math.sqrt(n * m))
    assert g.std() == pytest.approx(1 / math.sqrt(m), rel=0.04)
    # The rate of the slot is the mean of the M instantaneous rates: below log2(1 + mean SNR)
    # (Jensen), and the gap closes as M grows... only in spread: its mean is E[log2(1 + s g)].
    assert np.all(meas.true_rate == pytest.approx(math.log2(1 + 1 / 900.0)))
    assert meas.reward.std() == pytest.approx(math.log2(1 + 1 / 900.0) / math.sqrt(m), rel=0.06)


def test_rician_average_reduces_the_spread_too():
    one = ChannelParams(fading="rician", rician_k_db=3.0)
    k = 10 ** 0.3
    rng = np.random.default_rng(4)
    g = channel.random_gain((50000,), one, rng, samples=16).mean(0)
    # Var of |h|^2 for Rician with unit mean: (2K + 1) / (K + 1)^2, divided by M.
    assert g.var() == pytest.approx((2 * k + 1) / (k + 1) ** 2 / 16, rel=0.05)


def test_rate_noise_is_relative_and_clipped_at_zero():
    ch = ChannelParams(rate_noise_std_rel=0.2)
    n = 50000
    q, users = np.zeros((n, 2)), np.zeros((n, 1, 2))
    meas = channel.measure(q, users, np.ones((n, 1)), ch, np.random.default_rng(6))
    ratio = meas.reward / meas.true_rate
    assert ratio.mean() == pytest.approx(1.0, abs=0.005) and ratio.std() == pytest.approx(0.2, rel=0.03)
    big = channel.measure(q, users, np.ones((n, 1)), replace(ch, rate_noise_std_rel=2.0), np.random.default_rng(6))
    assert big.reward.min() == 0.0 and np.mean(big.reward == 0) == pytest.approx(0.31, abs=0.02)


# ---------------------------------------------------------------------------- the paper's channel is untouched

def test_paper_channel_draws_nothing_and_reads_the_true_rate():
    rng = np.random.default_rng(0)
    before = rng.bit_generator.state
    ch = ChannelParams()
    assert channel.draw_episode_channel(ch, 5, 3, rng) is None
    users = np.random.default_rng(1).uniform(0, 100, (5, 3, 2))
    m = channel.measure(np.zeros((5, 2)), users, np.ones((5, 3)), ch, rng)
    assert rng.bit_generator.state == before
    np.testing.assert_array_equal(m.reward, m.true_rate)
    np.testing.assert_array_equal(m.true_rate, channel.sum_rate(np.zeros((5, 2)), users, np.ones((5, 3)), ch))
    scn = load_scenario("heterogeneous")
    a = draw_users(scn, 4, np.random.default_rng(7))
    np.testing.assert_array_equal(a.starts, np.full((4, 2), 10.0))
    assert a.channel is None


# ---------------------------------------------------------------------------- start, determinism, yardstick

def test_random_start_is_uniform_per_episode_and_known_to_the_uav():
    scn = scenario_from_dict({"start": {"uniform": True}, "horizon": 5})
    assert scn.random_start and scenario_from_dict({"start": "uniform"}).random_start
    users = eval_users(scn, 400, 1)
    assert users.starts.shape == (400, 2) and len(np.unique(users.starts[:, 0])) == 400
    assert users.starts.min() >= 0 and users.starts.max() <= 100
    assert abs(users.starts.mean() - 50) < 4 and users.starts.std() == pytest.approx(100 / math.sqrt(12), rel=0.1)
    sim = BatchedSim(scn, 400, seed=0, users=users)
    obs = sim.reset()
    np.testing.assert_array_equal(sim.q, users.starts)
    np.testing.assert_array_equal(obs.start, users.starts)
    # The oracle flies from the episode's start, not from the scenario's.
    ro = rollout(make_baseline("oracle", scn, 0), scn, users.select(slice(0, 3)), 1)
    np.testing.assert_array_equal(ro.trajectories[:, 0], users.starts[:3])
    step = np.linalg.norm(np.diff(ro.trajectories, axis=1), axis=-1)
    assert np.all(step <= scn.max_step + 1e-9)


def test_every_draw_is_deterministic_under_a_seed_and_policies_meet_the_same_channel():
    scn = scenario_from_dict(ALL_OPTIONS)
    a, b = eval_users(scn, 3, 11), eval_users(scn, 3, 11)
    for x, y in ((a.tracks, b.tracks), (a.starts, b.starts), (a.channel.phases, b.channel.phases),
                 (a.channel.los_u, b.channel.los_u)):
        np.testing.assert_array_equal(x, y)
    r1 = rollout(make_baseline("es", scn, 0), scn, a, 11)
    r2 = rollout(make_baseline("es", scn, 0), scn, b, 11)
    np.testing.assert_array_equal(r1.returns, r2.returns)
    np.testing.assert_array_equal(r1.observed, r2.observed)
    assert not np.array_equal(r1.observed, r1.rewards)          # readings are noisy, J is not
    c = eval_users(scn, 3, 12)
    assert not np.array_equal(a.channel.phases, c.channel.phases)


def test_sim_core_meets_the_batched_channel_and_publishes_the_start():
    from uav_rl_ros.nodes.sim_core import SimCore

    scn = scenario_from_dict(ALL_OPTIONS)
    users = eval_users(scn, 3, 4)
    ro = rollout(Hover(scn.max_step), scn, users, 4)
    core = SimCore(scn, seed=4, episodes=3)
    events = core.begin_episode()
    for e in range(3):
        start = next(x.payload for x in events if x.kind == "episode" and x.payload["event"] == "start")
        assert start["start"] == pytest.approx(users.starts[e].tolist())
        truth = next(x.payload for x in events if x.kind == "truth")
        assert '"start": [%r, %r]' % tuple(users.starts[e].tolist()) in truth
        for _ in range(scn.horizon):
            events = core.step(0.0, 0.0)
        end = next(x.payload for x in events if x.kind == "episode" and x.payload["event"] == "end")
        assert end["return"] == pytest.approx(ro.returns[e], rel=1e-12)


def test_optimum_on_a_shadowed_channel_is_the_sca_trajectory_scored_on_the_truth(tmp_path, monkeypatch):
    monkeypatch.setenv("UAV_RL_CACHE", str(tmp_path))
    scn = scenario_from_dict({"horizon": 20, "users": {"count": 3, "region": [[20, 40], [20, 40]]},
                              "channel": CORRELATED, "start": "uniform"})
    users = eval_users(scn, 2, 3)
    js, trajs = optimal_returns(scn, users)
    plain = replace(scn, channel=ChannelParams())
    for i in range(2):
        draw = users.channel.select(slice(i, i + 1))
        j_sca, q_sca = optimal_episode(plain, users.tracks[i], users.powers[i], start=users.starts[i])
        np.testing.assert_array_equal(trajs[i, 0], users.starts[i])
        sca_on_truth = channel.large_scale_return(q_sca, users.tracks[i], users.powers[i], scn.channel, draw)
        # The yardstick: the better of the SCA trajectory and the best hover point of the true map,
        # each scored on the true channel; its J is the J of the trajectory it returns.
        assert js[i] >= sca_on_truth and sca_on_truth != pytest.approx(j_sca, rel=1e-3)
        assert js[i] == pytest.approx(channel.large_scale_return(trajs[i], users.tracks[i], users.powers[i],
                                                                 scn.channel, draw))
        np.testing.assert_array_equal(optimal_returns(scn, users)[0], js)     # the cached answer
    # The cache is keyed by the start: two starts, two entries.
    k0 = _truth_key(scn, users.tracks[0], users.powers[0], users.starts[0])
    assert k0 != _truth_key(scn, users.tracks[0], users.powers[0], users.starts[1])
    # Flying the optimum's trajectory earns exactly its J.
    from uav_rl_ros.evaluate import OptimalReplay
    ro = rollout(OptimalReplay(trajs, scn.max_step), scn, users, 3)
    np.testing.assert_allclose(ro.returns, js, rtol=1e-9)


def test_with_moving_users_the_yardstick_pursues_the_best_point_of_each_slots_map(tmp_path,
                                                                                monkeypatch):
    """Found by a user: with users moving on a high-rise LoS map the yardstick was the SCA's
    path-loss trajectory alone, and plain es flew 1.2-1.9x it. Pursuing each slot's best
    point of the true map is a candidate too, and its J is the J of the trajectory given."""
    monkeypatch.setenv("UAV_RL_CACHE", str(tmp_path))
    scn = scenario_from_dict({"users": {"count": 8, "cluster": 10, "clusters": 2},
                              "mobility": {"model": "random_waypoint", "speed": 1.0, "pause": 3},
                              "channel": {"los": {"model": "mean_excess",
                                                  "environment": "high_rise"}}})
    users = eval_users(scn, 5, 1)
    js, trajs = optimal_returns(scn, users)
    for name in ("es", "oracle"):
        ratio = rollout(make_baseline(name, scn), scn, users, 1).returns / js
        assert ratio.max() < 1.0, (name, ratio)
    for i in range(5):
        assert js[i] == pytest.approx(channel.large_scale_return(
            trajs[i], users.tracks[i], users.powers[i], scn.channel), rel=1e-12)
        assert np.all(np.linalg.norm(np.diff(trajs[i], axis=0), axis=-1) <= scn.max_step + 1e-9)


def test_the_cached_yardstick_knows_the_area_its_candidates_searched(tmp_path, monkeypatch):
    """Found in review: the same users on a smaller area got the 100 m area's cached J."""
    monkeypatch.setenv("UAV_RL_CACHE", str(tmp_path))
    scn = replace(load_scenario("heterogeneous"),
                  channel=ChannelParams(los_model="mean_excess", los_environment="high_rise"))
    users = eval_users(scn, 1, 0)
    small = replace(scn, area=((0.0, 75.0), (0.0, 75.0)))
    j_big = optimal_episode(scn, users.tracks[0], users.powers[0])[0]
    j_small = optimal_episode(small, users.tracks[0], users.powers[0])[0]
    assert j_small < j_big      # its best spot is out of reach
    assert j_small == pytest.approx(optimal_episode(small, users.tracks[0], users.powers[0],
                                                    use_cache=False)[0], rel=1e-9)
    assert j_big == pytest.approx(optimal_episode(scn, users.tracks[0], users.powers[0],
                                                  use_cache=False)[0], rel=1e-9)


def test_oracle_with_the_scenario_start_when_the_uav_is_not_told():
    obs = BatchedSim(load_scenario("heterogeneous"), 2, seed=0).reset()
    obs = replace(obs, start=None)
    z, th = Oracle(2.0, start=(10.0, 10.0)).act(obs, np.full((2, 1, 2), 20.0))
    np.testing.assert_allclose(th, math.pi / 4)


# ---------------------------------------------------------------------------- validation and memory

BAD = [
    ("channel: {shadowing: {model: gaussian}}", "channel.shadowing.model"),
    ("channel: {shadowing: {model: correlated, std_db: -1}}", "channel.shadowing.std_db"),
    ("channel: {shadowing: {model: correlated, std_db: 4, decorrelation_m: 0}}", "channel.shadowing.decorrelation_m"),
    ("channel: {shadowing: {model: iid, std_db: 4, decorrelation_m: 20}}", "channel.shadowing.decorrelation_m"),
    ("channel: {shadowing: {model: correlated, sigma: 4}}", "channel.shadowing.sigma"),
    ("channel: {shadowing: 4}", "channel.shadowing"),
    ("channel: {shadowing_std_db: 3, shadowing: {std_db: 4}}", "channel.shadowing_std_db"),
    ("channel: {los: {model: probabilistic}}", "channel.los.model"),
    ("channel: {los: {model: realised, environment: rural}}", "channel.los.environment"),
    ("channel: {los: urban}", "channel.los"),
    ("channel: {fading_samples: 0}", "channel.fading_samples"),
    ("channel: {fading_samples: 2.5}", "channel.fading_samples"),
    ("channel: {fading_samples: 1000000}", "channel.fading_samples"),
    ("channel: {rate_noise_std_rel: -0.1}", "channel.rate_noise_std_rel"),
    ("start: random", "start"),
    ("start: {uniform: false}", "start"),
    ("horizon: 1.0e+12", "horizon"),
    ("users: {count: 100000000}", "users.count"),
    # found by a new user: each was run as if the field were not there (or a huge window
    # was taken, and the first reset asked for 24 GB)
    ("window: 100000000", "window"),
    ("channel: []", "channel"),
    ("channel: 0", "channel"),
    ("mobility: false", "mobility"),
    ("users: {cluster: 20, region: [[70, 90], [30, 50]]}", "users.region"),
    ("users: {cluster: 20, uniform: true}", "users.uniform"),
    ("users: {positions: [[1, 2], [3, 4]], count: '2'}", "users.count"),
    # accepted until refused: users teleporting, a K no message should carry
    ("mobility: {model: random_waypoint, speed: 1.0e+6}", "mobility.speed"),
    ("mobility: {model: gauss_markov, speed: 101}", "mobility.speed"),
    ("users: {count: 10001}", "users.count"),
]


@pytest.mark.parametrize("text,field", BAD, ids=[b[1] + ":" + b[0] for b in BAD])
def test_bad_channel_option_is_one_line_naming_the_field(tmp_path, text, field):
    path = tmp_path / "bad.yaml"
    path.write_text(text + "\n")
    with pytest.raises(ScenarioError) as exc:
        load_scenario(path)
    msg = str(exc.value)
    assert "\n" not in msg and f"'{field}'" in msg, msg


@pytest.mark.parametrize("text,match", [
    ("users: {count: 100000000}", r"'users.count': must be <= 10000"),
    ("horizon: 10000\nusers: {count: 10000}",
     r"'horizon'.*needs [0-9.]+ [KMGTP]iB of memory"),
    # a horizon is capped before its tracks are sized (the SCA's memory runs out first)
    ("horizon: 1.0e+12", r"'horizon': must be <= 10000"),
])
def test_what_cannot_fit_is_refused_before_allocating_with_the_memory(tmp_path, monkeypatch,
                                                                     text, match):
    # a fixed 1 GiB limit: the 1.5 GiB of 10,000 slots x 10,000 users is refused anywhere
    monkeypatch.setattr("uav_rl_ros.loaders.memory_limit_bytes", lambda: 1 << 30)
    path = tmp_path / "huge.yaml"
    path.write_text(text + "\n")
    with pytest.raises(ScenarioError, match=match):
        load_scenario(path)


def test_a_draw_of_too_many_episodes_is_refused_before_allocating():
    scn = scenario_from_dict({"horizon": 1000, "users": {"count": 1000}})
    with pytest.raises(ScenarioError, match=r"^1000000 episodes: their user tracks "
                                            r"\(1001 slots x 1000 users each\) would take"):
        draw_users(scn, 1_000_000, np.random.default_rng(0))


def test_yaml_numbers_like_1e_minus_3_are_numbers(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("altitude: 1e-3\nmax_step: 2E0\nchannel: {rate_noise_std_rel: 5e-2}\n")
    scn = load_scenario(path)
    assert scn.channel.altitude == 1e-3 and scn.max_step == 2.0 and scn.channel.rate_noise_std_rel == 0.05


def test_options_load_from_a_file_into_the_channel(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("start: uniform\nchannel:\n  shadowing: {model: correlated, std_db: 4, decorrelation_m: 50}\n"
                    "  los: {model: mean_excess, environment: high_rise}\n  fading: rician\n  fading_samples: 10\n"
                    "  rate_noise_std_rel: 0.1\n")
    ch = load_scenario(path).channel
    assert (ch.shadowing_model, ch.shadowing_std_db, ch.decorrelation_m) == ("correlated", 4.0, 50.0)
    assert (ch.los_model, ch.los_environment, ch.fading_samples, ch.rate_noise_std_rel) == \
        ("mean_excess", "high_rise", 10, 0.1)
    assert ch.is_deterministic is False and ch.needs_episode_draw and not ch.is_paper_large_scale
    iid = scenario_from_dict({"channel": {"shadowing_std_db": 3}}).channel
    assert (iid.shadowing_model, iid.iid_shadowing_std_db) == ("iid", 3.0)
    assert scenario_from_dict({"channel": {"shadowing": {"std_db": 3}}}).channel == iid


@pytest.mark.parametrize("damage", ["cut", "empty", "no_trajectory", "wrong_shape", "nan"])
@pytest.mark.parametrize("shadowed", [False, True])
def test_a_damaged_cache_entry_is_solved_again(fresh_cache, damage, shadowed):
    """Found by a walkthrough: a cut or empty entry (what a killed writer or a full disk
    leaves) raised BadZipFile / EOFError from every later eval instead of being solved again."""
    d = {"horizon": 12, "users": {"count": 3, "region": [[20, 40], [20, 40]]}}
    if shadowed:
        d["channel"] = CORRELATED          # two entries: the SCA's, and the true map's best
    scn = scenario_from_dict(d)
    users = eval_users(scn, 1, 5)
    want = optimal_returns(scn, users)
    entries = sorted(fresh_cache.rglob("*.npz"))
    assert len(entries) == (2 if shadowed else 1)
    for f in entries:
        if damage == "cut":
            f.write_bytes(f.read_bytes()[:50])
        elif damage == "empty":
            f.write_bytes(b"")
        elif damage == "no_trajectory":
            np.savez(f, objective=1.0)
        elif damage == "wrong_shape":
            np.savez(f, objective=1.0, trajectory=np.zeros((3, 2)))
        else:
            np.savez(f, objective=float("nan"), trajectory=np.zeros((13, 2)))
    got = optimal_returns(scn, users)
    # Solved again, to the solver's tolerance (a cut entry's J is not the old one's bits)
    np.testing.assert_allclose(got[0], want[0], rtol=1e-6)
    np.testing.assert_allclose(got[1], want[1], atol=1e-4)
    again = optimal_returns(scn, users)             # the entries were written anew
    np.testing.assert_array_equal(again[0], got[0])
