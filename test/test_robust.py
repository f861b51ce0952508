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

"""The robust default: the rate fit, es_filtered, the residual actor and the map's symmetries."""
from dataclasses import replace

import numpy as np
import pytest
import torch

from uav_rl_ros.baselines import make_baseline
from uav_rl_ros.evaluate import eval_users, rollout
from uav_rl_ros.features import EDGE_DB, DifferenceWindow, state_dim
from uav_rl_ros.learner.agent import DpgPolicy, load_dpg_policy
from uav_rl_ros.learner.config import ConfigError, TrainConfig
from uav_rl_ros.learner.dpg import DPGAgent
from uav_rl_ros.learner.family import draw_family_scenario, family_dict
from uav_rl_ros.scenarios import load_scenario
from uav_rl_ros.symmetry import (MIRRORS, ROTATIONS, SYMMETRIES, map_episode, map_points,
                                 scale_episode)


def _walk(window, grad, noise, steps, rng):
    """Fly a zig-zag through a field log R = 0.5 + grad . q (+ noise), pushing into `window`.

    The RSS pushed is a placeholder (0 dBW, constant): the windows these tests build fit the
    heard rate alone (rss_rate=False); the RSS's own reading of the rate is tested below.
    """
    pos = np.zeros(2)
    window.reset(np.zeros((1, 1)), np.exp([0.5 + rng.normal(0, noise)]))
    for t in range(steps):
        move = np.array([1.5, 0.8 if t % 2 else -0.8])
        pos = pos + move
        window.push(np.zeros((1, 1)), move[None], np.exp([0.5 + grad @ pos + rng.normal(0, noise)]))


def test_rate_fit_recovers_the_slope_and_judges_the_noise():
    rng = np.random.default_rng(0)
    grad = np.array([0.02, -0.01])
    w = DifferenceWindow(4, rss_rate=False)
    _walk(w, grad, 0.0, 10, rng)
    g, t, sd, _, valid = w.rate_fit()
    assert valid[0] and np.allclose(g[0], grad, atol=1e-6)
    assert t[0] > 1e3 and w.rate_noise()[0] < 1e-6        # a clean plane: no noise seen
    # With noise 0.1 in log R the noise estimate is near it and the slope's t-statistic small.
    est, ts = [], []
    for seed in range(40):
        w = DifferenceWindow(4, rss_rate=False)
        _walk(w, grad, 0.1, 12, np.random.default_rng(seed))
        est.append(w.rate_noise()[0])
        ts.append(w.rate_fit()[1][0])
    assert 0.06 < np.median(est) < 0.14
    assert np.median(ts) < 5.0


def _level_change(steps, level):
    """Walk a clean plane for `steps` slots, then step 1.5 m and hear log R raised by `level`."""
    grad = np.array([0.02, 0.0])
    w = DifferenceWindow(4, rss_rate=False)
    _walk(w, grad, 0.0, steps, np.random.default_rng(0))
    pos = w.position[0] + [1.5, 0.0]
    # The RSS the change comes with: a link turning LoS is a user's RSS up by tens of dB.
    w.push(np.full((1, 1), EDGE_DB + 10.0), np.array([[1.5, 0.0]]),
           np.exp([0.5 + level + grad @ pos]))
    g, _, _, _, valid = w.rate_fit()
    assert valid[0] and np.allclose(g[0], grad, atol=1e-6)
    return w


def test_a_jump_in_the_rate_shifts_the_history_and_keeps_the_slope():
    # x 7 at once (users moved, or links turned LoS): more than any 2 m move can do.
    w = _level_change(6, 2.0)
    assert w.rate_count[0] == 8 and w.d_log_rate[0, 0] == pytest.approx(np.log(2.0))
    assert w.best_log_rate[0] == pytest.approx(w.log_rate[0, 0])     # the old peak is forgotten


def test_a_small_level_change_on_a_clean_map_shifts_the_history_but_noise_does_not():
    # A link turning LoS moves log R by 0.2, far less than the users-moved jump (log 2) but
    # far above a clean map's noise: the fit keeps the slope instead of tilting towards it
    # (asserted in _level_change).
    _level_change(8, 0.2)
    # The same change of 0.2 amid reading noise of 0.05 is not taken for a level change:
    # the history is fitted through as it was heard (none of it moved).
    w = DifferenceWindow(4, rss_rate=False)
    _walk(w, np.array([0.02, 0.0]), 0.05, 11, np.random.default_rng(1))
    before = w.log_rate[0].copy()
    w.push(np.zeros((1, 1)), np.array([[1.5, 0.0]]), np.exp([w.log_rate[0, 0] + 0.2]))
    assert np.array_equal(w.log_rate[0, 1:], before[:-1])


def test_a_steep_smooth_map_is_a_slope_not_a_level_change():
    """Found off the suite: at 5 m altitude every move near a user changes log R by more
    than SHIFT_FLOOR; taken for level changes, the slope was shifted out of the history at
    every step (es_filtered 0.78 of the optimum, plain es 0.92). Steps like their neighbours
    are a slope; a level change stands out from them."""
    grad = np.array([0.12, 0.0])           # 0.18 in log R per 1.5 m move, clean
    w = DifferenceWindow(4, rss_rate=False)
    _walk(w, grad, 0.0, 10, np.random.default_rng(0))
    assert np.all(np.abs(w.d_log_rate[0]) > 0.1) and np.all(w.shift[0] == 0.0)
    g, _, _, _, valid = w.rate_fit()
    assert valid[0] and np.allclose(g[0], grad, atol=1e-6)
    # the same map and a level change of 0.5 on top of a move, with the RSS's edge: shifted
    pos = w.position[0] + [1.5, 0.0]
    w.push(np.full((1, 1), 30.0), np.array([[1.5, 0.0]]), np.exp([0.5 + 0.5 + grad @ pos]))
    assert np.any(w.shift[0] != 0.0)
    g, _, _, _, valid = w.rate_fit()
    assert valid[0] and np.allclose(g[0], grad, atol=1e-6)


def test_passing_over_a_user_on_a_steep_map_is_a_slope_not_an_edge():
    """Found off the suite: at 5 m altitude log R rises and falls near a user by more than
    the level-change bar; taken for LoS edges and shifted out, the fit missed the peak and
    kept climbing past it, out to the area's edge (0.34 of one episode lost). No user's RSS
    jumped: it was the slope."""
    users = np.array([[30.0, 0.4]] + [[40.0, 15.0]] * 5)     # one on the path, a group aside
    w = DifferenceWindow(4)
    pos, shifted = np.zeros(2), False

    def read(at):
        snr = 1.0 / (((at - users) ** 2).sum(axis=1) + 5.0 ** 2)
        return 10.0 * np.log10(snr)[None], np.array([np.log2(1.0 + snr).sum()])

    w.reset(*read(pos))
    while pos[0] < 36.0:                   # straight over the first user and 6 m past it
        move = np.array([2.0, 0.2 if w.slot % 2 else -0.2])
        pos = pos + move
        w.push(read(pos)[0], move[None], read(pos)[1])
        shifted |= bool(np.any(w.shift[0] != 0.0))
    assert not shifted
    g, _, _, _, valid = w.rate_fit()
    assert valid[0] and g[0, 0] < 0.0     # back towards the user


def _shannon_walk(window, rng, steps=14, rate_noise=0.0, rss_noise_db=0.0, sigma_db=10.0,
                  rss_offset_m=0.0):
    """Fly a zig-zag past three users under the paper's channel (RSS and rate of eq. 2).

    Noise power sigma_db; rate_noise: relative noise on the heard rate; rss_noise_db: on the
    RSS; rss_offset_m: the RSS is heard from users that far east of those the rate comes
    from (an RSS that is not the rate's channel). Returns the clean log R.
    """
    users = np.array([[40.0, 30.0], [55.0, 20.0], [35.0, 45.0]])
    power = np.array([1e3, 3e3, 2e3])
    pos, clean = np.array([5.0, 5.0]), []

    def read():
        def gain(at):
            return power / (((at - pos) ** 2).sum(axis=1) + 10.0 ** 2)

        r = np.log2(1.0 + gain(users) / 10.0 ** (sigma_db / 10.0)).sum()
        clean.append(np.log(r))
        rss = 10.0 * np.log10(gain(users + [rss_offset_m, 0.0]))
        if rss_noise_db:
            rss = rss + rng.normal(0.0, rss_noise_db, 3)
        return rss[None], np.array([r * (1.0 + rate_noise * rng.standard_normal())])

    window.reset(*read())
    for t in range(1, steps + 1):
        move = np.array([1.8, 0.9 if t % 2 else -0.9])
        pos = pos + move
        rss, r = read()
        window.push(rss, move[None], r)
    return np.array(clean[::-1])          # newest first, as the ring


def test_the_rss_pins_down_the_noise_floor_and_a_clean_channel_keeps_the_heard_rate():
    # No reading noise: the rate the RSS gives is the heard one to rounding, so the ring is
    # the heard rate bit for bit (the shipped policy's inputs on every deterministic channel).
    w, plain = DifferenceWindow(4), DifferenceWindow(4, rss_rate=False)
    _shannon_walk(w, np.random.default_rng(0))
    _shannon_walk(plain, np.random.default_rng(0))
    assert np.array_equal(w.log_rate, plain.log_rate) and w.rss_mix[0] == 0.0
    assert w.sigma_sums[0, 1] / w.sigma_sums[0, 0] == pytest.approx(np.log(10.0), abs=1e-9)


def test_the_noise_floor_solve_converges_far_from_and_close_to_the_users():
    from uav_rl_ros.features import _log_sigma_evidence
    # Per-user RSS (W) and sum rate: low SNR (R ~ 1e-40), high SNR (30 bit/s/Hz), one user
    # heard only, and starting guesses far on either side of the root.
    e = np.array([[1e-3, 2e-3, 5e-4], [1e3, 1e5, 1.0], [1e-30, 1e-30, 1e-30], [0.0, 0.0, 1e30]])
    r = np.array([0.01, 30.0, 1e-40, 20.0])
    for guess in (None, np.array([40.0, -40.0, 60.0, -80.0])):
        with np.errstate(all="raise"):
            w = _log_sigma_evidence(e, r, guess)
        u = w[:, 1] / w[:, 0]
        assert (w[:, 0] > 0).all()
        assert np.allclose(np.log1p(e * np.exp(-u)[:, None]).sum(axis=1) / np.log(2.0), r,
                           rtol=1e-9, atol=0.0)
    # Nothing to solve: no rate heard, or no power heard.
    w = _log_sigma_evidence(np.array([[1.0, 1.0], [0.0, 0.0]]), np.array([0.0, 1.0]))
    assert (w == 0).all()


def test_a_noisy_heard_rate_is_replaced_by_the_rate_of_clean_rss():
    # 5 % noise on the rate, clean RSS: the fit runs on the RSS's rate, and its noise is gone.
    errs = {True: [], False: []}
    for seed in range(10):
        for mix in (True, False):
            w = DifferenceWindow(4, rss_rate=mix)
            clean = _shannon_walk(w, np.random.default_rng(seed), rate_noise=0.05)
            n = w.rate_count[0]
            errs[mix].append(np.abs(w.log_rate[0, :n] - clean[:n]).max())
            if mix:
                assert w.rss_mix[0] > 0.9
    # Measured: median 0.002 (the noise floor's estimate) vs 0.06 for the heard rate.
    assert np.median(errs[True]) < 0.2 * np.median(errs[False])


def test_noisy_rss_leaves_the_heard_rate():
    for seed in range(5):
        w = DifferenceWindow(4)
        _shannon_walk(w, np.random.default_rng(seed), rss_noise_db=1.0)    # the RSS is the noisy one
        assert w.rss_mix[0] == 0.0
        # Both noisy: 1 dB on each of 3 users makes the RSS's rate the noisier of the two.
        w = DifferenceWindow(4)
        _shannon_walk(w, np.random.default_rng(seed), rss_noise_db=1.0, rate_noise=0.05)
        assert w.rss_mix[0] == 0.0


def test_an_rss_from_another_channel_is_followed_when_the_rate_noise_hides_it():
    # The mix's stated limit (features._rss_rate_mix): eq. 2 ties the RSS to the rate; an
    # RSS of users 30 m off, smooth, beside a rate with 5 % noise, is taken as the cleaner
    # reading. Kept as a test so that a change to this is a decision, not an accident.
    w = DifferenceWindow(4)
    _shannon_walk(w, np.random.default_rng(0), rate_noise=0.05, rss_offset_m=30.0)
    assert w.rss_mix[0] > 0.9


def test_es_filtered_climbs_the_rss_rate_when_the_heard_rate_is_noisy():
    clean = load_scenario("heterogeneous")
    users = eval_users(clean, 8, 5)
    noisy = replace(clean, channel=replace(clean.channel, rate_noise_std_rel=0.05))
    j_clean, j_noisy = _mean_j("es_filtered", clean, users), _mean_j("es_filtered", noisy, users)
    # Measured (100 episodes, bench_robust rate_noise5pct): 0.991 vs 0.994 clean; 0.860
    # fitting the heard rate alone.
    assert j_noisy / j_clean > 0.99


def _mean_j(policy, scn, users):
    return rollout(make_baseline(policy, scn), scn, users, 5).returns.mean()


def test_es_filtered_flies_like_es_when_clean_and_averages_when_noisy():
    clean = load_scenario("heterogeneous")
    users = eval_users(clean, 16, 5)
    assert _mean_j("es_filtered", clean, users) / _mean_j("es", clean, users) > 0.997
    noisy = replace(clean, channel=replace(clean.channel, fading="rayleigh"))
    # Measured: 0.38 vs 0.25 of the optimum with 30 episodes (one Rayleigh sample per slot).
    assert _mean_j("es_filtered", noisy, users) / _mean_j("es", noisy, users) > 1.15


def _robust_config(**kw):
    return TrainConfig.from_dict(dict(state="robust", action="disc", actor_base="es", actor_init="random",
                                      hidden=[16, 16], **kw))


def test_the_untrained_residual_actor_flies_es_filtered():
    cfg = _robust_config()
    agent = DPGAgent(cfg, state_dim(cfg.state, cfg.window, 15))
    for name in ("heterogeneous", "two-stage"):
        scn = load_scenario(name)
        users = eval_users(scn, 8, 2)
        a = rollout(DpgPolicy(agent, scn.horizon, scn.max_step, start=scn.start, area=scn.area), scn, users, 2)
        b = rollout(make_baseline("es_filtered", scn), scn, users, 2)
        # (the same moves up to the round trip through sin/cos/atan2, which the loop carries on)
        assert np.abs(a.trajectories - b.trajectories).max() < 1e-5
        np.testing.assert_allclose(a.returns, b.returns, rtol=1e-9)


def test_without_residual_dither_the_actor_changes_the_step_only():
    import torch
    from uav_rl_ros.learner.networks import Actor

    f = torch.tensor([[0.0, 0.3, 0.1], [1.0, -0.2, 0.05]], dtype=torch.float64)
    g = torch.tensor([[0.5, 0.9], [-0.5, -0.7]], dtype=torch.float64)
    es_angle = torch.atan2(f[:, -1], f[:, -2])
    for dither, angle in ((True, es_angle * (1.0 + g[:, 1])), (False, es_angle)):
        u = Actor(3, [4], "disc", residual_scale=1.0, residual_dither=dither).double().from_gains(f, g)
        torch.testing.assert_close(torch.atan2(u[:, 1], u[:, 0]), angle)
        # the step is scaled by 2^g0 either way
        torch.testing.assert_close(u.norm(dim=-1), f[:, -2:].norm(dim=-1) * 2.0 ** g[:, 0])
    with pytest.raises(ConfigError, match="'residual_dither'"):
        _robust_config(residual_dither="no")


def test_actor_base_es_needs_the_robust_state_and_the_disc_action():
    with pytest.raises(ConfigError, match="actor_base"):
        TrainConfig.from_dict(dict(state="pooled_best", actor_base="es"))
    with pytest.raises(ConfigError, match="scenario_family"):
        TrainConfig.from_dict(dict(scenario_family="everything"))


def test_the_training_family_is_seeded_and_always_valid():
    a = [family_dict(np.random.default_rng(s)) for s in range(50)]
    b = [family_dict(np.random.default_rng(s)) for s in range(50)]
    assert a == b
    scns = [draw_family_scenario(np.random.default_rng(s)) for s in range(50)]
    assert len({s.num_users for s in scns}) > 10 and sum(s.random_start for s in scns) > 10
    # Every draw is a scenario the loader accepts: a training run draws one per batch, and
    # one refused draw ends it (a two-stage switch after the horizon did, 70 in 20,000).
    rng = np.random.default_rng(0)
    for _ in range(20000):
        draw_family_scenario(rng)


def test_symmetries_are_isometries_of_the_square():
    area = ((0.0, 100.0), (0.0, 100.0))
    pts = np.random.default_rng(0).uniform(0, 100, (20, 2))
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    for name in SYMMETRIES:
        m = map_points(name, pts, area)
        assert np.allclose(np.linalg.norm(m[:, None] - m[None], axis=-1), d)
        assert m.min() >= 0 and m.max() <= 100
    assert len({tuple(map_points(n, np.array([10.0, 20.0]), area).round(9)) for n in SYMMETRIES}) == 8


@pytest.mark.parametrize("name", ["homogeneous", "heterogeneous", "two-stage"])
def test_the_shipped_default_flies_the_same_j_on_every_symmetry_of_the_map(name):
    """Rotations: the same J per episode within 1e-3 (the state has no world frame);
    mirrors reverse the dither's handedness, so: the mean of 50 episodes within 1 %."""
    scn = load_scenario(name)
    users = eval_users(scn, 50, 3)
    ref = rollout(load_dpg_policy(None, scn), scn, users, 3).returns
    for sym in SYMMETRIES:
        s2, u2 = map_episode(sym, scn, users)
        j = rollout(load_dpg_policy(None, s2), s2, u2, 3).returns
        if sym in ROTATIONS:
            assert np.abs(j / ref - 1).max() < 1e-3, sym
        assert sym in ROTATIONS + MIRRORS
        assert abs(j.mean() / ref.mean() - 1) < 0.01, sym


@pytest.mark.parametrize("factor", [0.25, 10.0])
def test_a_map_in_other_units_flies_the_same_j(factor):
    """Every length times s, every SNR kept (a 1 km area at 300 m, 20 m per slot): the
    same J per episode within 1e-3 for the shipped default and both extremum seekers."""
    scn = load_scenario("heterogeneous")
    users = eval_users(scn, 10, 4)
    s2, u2 = scale_episode(factor, scn, users)
    assert s2.area == ((0.0, 100.0 * factor), (0.0, 100.0 * factor))
    for make in (lambda s: load_dpg_policy(None, s), lambda s: make_baseline("es", s),
                 lambda s: make_baseline("es_filtered", s)):
        ref = rollout(make(scn), scn, users, 4)
        got = rollout(make(s2), s2, u2, 4)
        assert np.abs(got.returns / ref.returns - 1).max() < 1e-3
        # Rounding differs by unit; near the peak the orbit amplifies it, so: the approach.
        np.testing.assert_allclose(got.trajectories[:, :21], ref.trajectories[:, :21] * factor,
                                   atol=1e-2 * factor)


def test_the_step_gain_goes_with_the_maps_shape_not_the_declared_area_alone():
    """A 20 m courtyard under a 30 m UAV (a user's file): a gain from the area alone was 25
    times too small and es_filtered crawled (0.880 of the optimum, plain es 0.897); from the
    area's side times the altitude it flies 0.998, and the dpg base with it. The paper's
    shape (30 m over 100 m) keeps the area's gain exactly, and a map x s in every length
    gets s, as before."""
    from uav_rl_ros.evaluate import optimal_returns
    from uav_rl_ros.features import gain_scale, length_scale
    paper = ((0.0, 100.0), (0.0, 100.0))
    assert gain_scale(paper, 30.0) == length_scale(paper) == gain_scale(paper, None) == 1.0
    for s in (0.25, 10.0):
        box = ((0.0, 100.0 * s), (0.0, 100.0 * s))
        assert gain_scale(box, 30.0 * s) == pytest.approx(s, rel=1e-15)
        assert gain_scale(box, None) == gain_scale(box, float("nan")) == length_scale(box)
    het = load_scenario("heterogeneous")
    court = replace(het, area=((0.0, 20.0), (0.0, 20.0)), start=(0.0, 0.0), horizon=40,
                    num_users=8, region=((15.0, 20.0), (15.0, 20.0)))
    users = eval_users(court, 6, 1)
    opt = optimal_returns(court, users)[0]
    ratio = {p: (rollout(make_baseline(p, court), court, users, 1).returns / opt).mean()
             for p in ("es_filtered", "es")}
    ratio["dpg"] = (rollout(load_dpg_policy(None, court), court, users, 1).returns / opt).mean()
    assert ratio["es_filtered"] > 0.99 and ratio["dpg"] > 0.99 and ratio["es"] < 0.9


def test_scaling_refuses_what_it_cannot_keep():
    scn = load_scenario("heterogeneous")
    users = eval_users(scn, 2, 4)
    with pytest.raises(ValueError, match="-1"):
        scale_episode(-1, scn, users)
    sh = replace(scn, channel=replace(scn.channel, shadowing_model="correlated",
                                      shadowing_std_db=4.0))
    with pytest.raises(ValueError, match="drawn"):
        scale_episode(2.0, sh, eval_users(sh, 2, 4))


def test_a_learned_policy_replaces_the_untrained_one_only_by_scoring_higher(tmp_path):
    """Model selection compares every validated policy, the untrained one included (for the
    residual actor, es_filtered itself, margin 0): a learned one is kept only by beating it.
    (It used to be kept whatever it scored: a run that fell from 0.99 to 0.20 kept 0.20.)"""
    from uav_rl_ros.learner.train import POLICY, Trainer

    cfg = _robust_config(val_episodes=2, val_scenario="heterogeneous", val_select="margin_es",
                         val_baseline="es_filtered", num_envs=2)
    tr = Trainer(cfg, tmp_path, log=lambda m: None, show_progress=False)
    tr.out.mkdir(parents=True, exist_ok=True)
    tr.checkpoint(0.0)
    assert (tmp_path / POLICY).is_file() and tr.best_at == {"episodes": 0, "updates": 0}
    assert tr.val_score == pytest.approx(0.0, abs=1e-12)     # es_filtered against itself
    assert tr.best_val == tr.val_score
    torch.manual_seed(0)
    with torch.no_grad():                        # a learned actor that flies worse
        for p in tr.agent.actor.parameters():
            p.add_(torch.randn_like(p))
    tr.agent.updates = cfg.critic_warmup + 1
    tr.checkpoint(0.0)
    assert tr.val_score < tr.best_val and tr.best_at["updates"] == 0


def test_the_compact_table_counts_the_symmetries_flown(bench_script):
    """--only homogeneous/identity flew one symmetry and the table said "8 symmetries"."""
    br = bench_script("bench_robust")
    row = {"dpg_minus_es_filtered": 0.0, "dpg_minus_es_filtered_se": 0.0,
           **{p: {"mean": 1.0, "p05": 1.0} for p in ("dpg", "es", "es_filtered", "oracle")}}
    rows = [dict(row, case=c) for c in ("homogeneous/a", "heterogeneous/a", "heterogeneous/b")]
    table = br.compact_table(rows)
    assert "| homogeneous, 1 symmetry | 1 |" in table
    assert "| heterogeneous, 2 symmetries | 2 |" in table and "8 symmetries" not in table
    rows = [dict(row, case=f"two-stage/{i}") for i in range(8)]
    assert "| two-stage, 8 symmetries | 8 |" in br.compact_table(rows)


def test_the_suite_holds_every_case_the_issue_asks_for_and_each_loads(bench_script):
    br = bench_script("bench_robust")
    cases = br.suite()
    names = {c["name"] for c in cases}
    wanted = ({f"{p}/{s}" for p in ("homogeneous", "heterogeneous", "two-stage") for s in SYMMETRIES}
              | {"start_anywhere", "K_varies", "clusters2", "clusters3", "waypoint0.5",
                 "waypoint1.0", "horizon50", "horizon150", "fading_M10", "fading_M100",
                 "both_noisy0.5dB_2pct", "both_noisy1dB_5pct"}
              | {f"K{k}" for k in (1, 5, 15, 50, 100)}
              | {f"spread{s}dB" for s in (0, 10, 20)}
              | {f"rss_noise{s}dB" for s in (0.5, 1.0, 3.0)}
              | {f"shadow{s}dB_{d}m" for s in (4, 8) for d in (20, 50)}
              | {f"los_{e}" for e in ("suburban", "urban", "dense_urban", "high_rise")}
              | {"altitude50", "altitude100", "pathloss2.5", "pathloss3.0"})
    assert wanted <= names, sorted(wanted - names)
    assert len(names) == len(cases)                     # no name flies twice
    from uav_rl_ros.scenarios import scenario_from_dict
    for c in cases:
        assert c["why"]
        scenario_from_dict(dict(c["scenario"], name=c["name"]))     # raises on a bad case
    both = [c for c in cases if c["name"].startswith("both_noisy")]
    assert all(c["scenario"]["channel"]["rss_noise_std_db"] > 0
               and c["scenario"]["channel"]["rate_noise_std_rel"] > 0 for c in both)
    # Every case is in one row of the compact table.
    assert all(any(n.startswith(p) for p, _ in br.GROUPS) for n in names)
