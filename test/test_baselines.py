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

"""Baseline policies, and the acceptance check that the SCA optimum beats every one of them.

The optimum is solved for real (cvxpy); solves are cached per session (see conftest), so
the fast and slow checks and test_cli share them.
"""
from __future__ import annotations

import numpy as np
import pytest

from uav_rl_ros import channel
from uav_rl_ros.baselines import BASELINES, make_baseline
from uav_rl_ros.policy_registry import policy_seed
from uav_rl_ros.evaluate import eval_users, evaluate, optimal_returns, rollout
from uav_rl_ros.scenarios import BUILTIN, load_scenario

REL_SLACK = 1e-9


def _sca_beats_every_baseline(name: str, episodes: int, seed: int) -> dict:
    scn = load_scenario(name)
    users = eval_users(scn, episodes, seed)
    opt_j, _ = optimal_returns(scn, users)
    ratios = {}
    for b in BASELINES:
        ro = rollout(make_baseline(b, scn, seed=policy_seed(seed)), scn, users, seed)
        worse = np.flatnonzero(opt_j < ro.returns * (1 - REL_SLACK))
        assert worse.size == 0, (f"{name}: SCA J below {b}'s on episodes {worse.tolist()}: "
                                 f"{opt_j[worse].tolist()} < {ro.returns[worse].tolist()}")
        ratios[b] = ro.returns / opt_j
    return ratios


@pytest.mark.parametrize("name", BUILTIN)
def test_sca_optimum_beats_every_baseline_fast(name):
    ratios = _sca_beats_every_baseline(name, episodes=10, seed=2)
    assert ratios["hover"].max() < 0.9 or name == "anywhere"     # the check is not vacuous
    assert ratios["es"].min() > ratios["hover"].min()


@pytest.mark.slow
@pytest.mark.parametrize("name", BUILTIN)
def test_sca_optimum_beats_every_baseline_50_episodes(name):
    _sca_beats_every_baseline(name, episodes=50, seed=1)


# ---------------------------------------------------------------------------- the baselines themselves

def test_hover_stays_at_start():
    scn = load_scenario("heterogeneous")
    users = eval_users(scn, 4, 0)
    ro = rollout(make_baseline("hover", scn), scn, users)
    assert np.all(ro.trajectories == np.asarray(scn.start))
    per_slot = channel.sum_rate(np.asarray(scn.start), users.tracks[:, 0], users.powers, scn.channel)
    np.testing.assert_allclose(ro.returns, scn.horizon * per_slot, rtol=1e-12)


def test_random_moves_are_seeded_and_within_V():
    scn = load_scenario("spread")
    users = eval_users(scn, 5, 0)
    a = rollout(make_baseline("random", scn, seed=1), scn, users)
    b = rollout(make_baseline("random", scn, seed=1), scn, users)
    c = rollout(make_baseline("random", scn, seed=2), scn, users)
    np.testing.assert_array_equal(a.moves, b.moves)
    assert not np.array_equal(a.moves, c.moves)
    z, th = a.moves[..., 0], a.moves[..., 1]
    assert z.min() >= 0 and z.max() <= scn.max_step and th.min() >= 0 and th.max() < 2 * np.pi
    assert z.std() > 0.3


def test_oracle_flies_to_the_centroid_and_hovers():
    scn = load_scenario("homogeneous")
    users = eval_users(scn, 5, 0)
    ro = rollout(make_baseline("oracle", scn), scn, users)
    centroid = users.tracks[:, 0].mean(axis=1)
    np.testing.assert_allclose(ro.trajectories[:, -1], centroid, atol=1e-9)
    steps = np.linalg.norm(np.diff(ro.trajectories, axis=1), axis=-1)
    # Full speed V until it arrives, no longer than that.
    far = np.linalg.norm(centroid - np.asarray(scn.start), axis=-1)
    np.testing.assert_allclose(steps.sum(1), far, rtol=1e-9)
    assert np.all(steps <= scn.max_step + 1e-12)


def test_extremum_seeking_sees_no_truth_and_climbs():
    scn = load_scenario("heterogeneous")
    es = make_baseline("es", scn)
    assert not es.needs_truth
    users = eval_users(scn, 6, 5)
    ro = rollout(es, scn, users)
    hover = rollout(make_baseline("hover", scn), scn, users)
    assert np.all(ro.returns > 3 * hover.returns)
    centroid = users.tracks[:, 0].mean(axis=1)
    assert np.all(np.linalg.norm(ro.trajectories[:, -1] - centroid, axis=-1) < 10.0)


def test_optimal_replay_reproduces_the_sca_return():
    scn = load_scenario("two-stage")
    res = evaluate("optimal", scn, 4, 7)
    np.testing.assert_allclose(res.ratios, 1.0, rtol=1e-9)


def test_same_seed_same_users_and_optimum_for_every_policy():
    scn = load_scenario("anywhere")
    results = {b: evaluate(make_baseline(b, scn, seed=policy_seed(4)), scn, 5, 4) for b in BASELINES}
    first = results["hover"].optimal_returns
    for r in results.values():
        np.testing.assert_array_equal(r.optimal_returns, first)
    assert len(set(np.round(r.returns.sum(), 9) for r in results.values())) == len(BASELINES)
    other = evaluate(make_baseline("hover", scn), scn, 5, 5).optimal_returns
    assert not np.allclose(other, first)


def test_extremum_seeking_mean_ratio_heterogeneous_10_episodes():
    res = evaluate(make_baseline("es", load_scenario("heterogeneous")), load_scenario("heterogeneous"), 10, 1)
    assert res.ratios.mean() >= 0.85
