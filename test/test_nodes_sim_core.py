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

"""SimCore without middleware: draws and seeding as `uav-rl eval`, slot and episode order,
the truth it hands out, and bad moves."""
from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from uav_rl_ros.policy_registry import make_policy
from uav_rl_ros.evaluate import eval_users, rollout
from uav_rl_ros.nodes.common import (BadMessage, parse_rss, RSS_MOVE_OFFSET, RSS_OFFSET,
                                     rss_data)
from uav_rl_ros.nodes.policy_core import PolicyCore, PolicyFactory
from uav_rl_ros.nodes.sim_core import BLOCK, SimCore, block_seed
from uav_rl_ros.scenarios import load_scenario
from uav_rl_ros.sim import polar_to_xy, sanitize_move

from helpers.nodes import fly


def _noisy(scn):
    ch = dataclasses.replace(scn.channel, shadowing_std_db=3.0, rss_noise_std_db=1.0,
                             fading="rayleigh")
    return dataclasses.replace(scn, channel=ch)


@pytest.mark.parametrize("name, noisy", [("heterogeneous", False), ("two-stage", False),
                                         ("heterogeneous", True)])
def test_closed_loop_reproduces_eval_rollout(name, noisy):
    """SimCore + PolicyCore (es) earn, episode by episode, the J of evaluate.rollout
    (what `uav-rl eval` computes) for the same seed -- also with a random channel,
    whose batched draws SimCore reproduces row by row."""
    scn = load_scenario(name)
    if noisy:
        scn = _noisy(scn)
    episodes, seed = 3, 4
    ref = rollout(make_policy("es", scn, seed), scn, eval_users(scn, episodes, seed), seed)
    core = SimCore(scn, seed, episodes)
    returns, moves = fly(core, PolicyCore(PolicyFactory("es", seed=seed)))
    assert core.finished and len(returns) == episodes
    np.testing.assert_allclose(returns, ref.returns, rtol=1e-12)
    flown = np.stack(sanitize_move(ref.moves[..., 0], ref.moves[..., 1], scn.max_step), -1)
    np.testing.assert_allclose(np.array(moves).reshape(episodes, scn.horizon, 2), flown,
                               rtol=1e-12, atol=1e-12)   # policy_node sends theta wrapped


def test_a_different_seed_meets_different_users():
    scn = load_scenario("heterogeneous")
    a = json.loads(SimCore(scn, 0, 1).begin_episode()[1].payload)
    b = json.loads(SimCore(scn, 1, 1).begin_episode()[1].payload)
    assert a["users"] != b["users"]


def test_slot_order_and_episode_boundaries():
    scn = dataclasses.replace(load_scenario("heterogeneous"), horizon=4)
    core = SimCore(scn, 0, 2)
    first = core.begin_episode()
    assert [e.kind for e in first] == ["episode", "truth", "markers", "slot"]
    start = first[0].payload
    assert start == {"event": "start", "episode": 0, "slot": 0, "horizon": 4, "num_users": 15,
                     "max_step": 2.0, "start": [10.0, 10.0],
                     "area": [[0.0, 100.0], [0.0, 100.0]], "altitude": 30.0}
    slot0 = first[-1].payload
    assert (slot0.episode, slot0.slot, slot0.index) == (0, 0, 0) and slot0.reward > 0
    assert slot0.position == (10.0, 10.0) and len(slot0.rss_dbw) == 15
    kinds, rewards = [], []
    for t in range(1, 5):
        events = core.step(2.0, math.pi / 4)
        kinds.append([e.kind for e in events])
        s = [e.payload for e in events if e.kind == "slot"][0]
        assert (s.episode, s.slot) == (0, t) and s.reward > 0
        rewards.append(s.reward)
        assert s.position == pytest.approx((10 + t * math.sqrt(2), 10 + t * math.sqrt(2)))
    assert kinds[:3] == [["slot"]] * 3
    # Slot T: the slot, the end event, then the next episode from its start event on.
    assert kinds[3] == ["slot", "episode", "episode", "truth", "markers", "slot"]
    end = [e.payload for e in events if e.kind == "episode"][0]
    assert end["event"] == "end" and end["episode"] == 0 and end["slot"] == 4
    assert end["return"] == pytest.approx(sum(rewards), rel=1e-12)
    nxt = [e.payload for e in events if e.kind == "slot"][1]
    assert (nxt.episode, nxt.slot, nxt.index) == (1, 0, 5)
    for _ in range(4):
        events = core.step(0.0, 0.0)
    assert core.finished and not core.in_episode and len(core.returns) == 2
    assert core.completed == 2 and core.return_sum == pytest.approx(sum(core.returns), rel=1e-12)
    assert [e.kind for e in events] == ["slot", "episode"]       # no third episode
    assert core.begin_episode() == []
    with pytest.raises(RuntimeError):
        core.step(1.0, 0.0)


def test_truth_is_the_eval_draw_and_markers_follow_moving_users():
    scn = load_scenario("two-stage")
    users = eval_users(scn, 2, 7)
    core = SimCore(scn, 7, 2)
    assert core.scenario.to_dict()["mobility"]["model"] == "two_stage"
    first = core.begin_episode()
    text = first[1].payload
    truth = json.loads(text)
    assert text == json.dumps({"episode": 0, "scenario": scn.to_dict(),
                               "channel": scn.to_dict()["channel"], "start": [10.0, 10.0],
                               "users": users.tracks[0].tolist(),
                               "powers": users.powers[0].tolist()})
    np.testing.assert_array_equal(np.array(truth["users"]), users.tracks[0])
    np.testing.assert_array_equal(np.array(truth["powers"]), users.powers[0])
    assert truth["scenario"]["name"] == "two-stage" and truth["start"] == [10.0, 10.0]
    np.testing.assert_array_equal(first[2].payload, users.tracks[0, 0])
    marker_slots = []
    for _ in range(scn.horizon):
        for e in core.step(1.0, 0.3):
            if e.kind == "markers" and core.episode == 0:
                marker_slots.append(core.slot)
                np.testing.assert_array_equal(e.payload, users.tracks[0, core.slot])
    # The users relocate once, at switch_slot: markers are re-sent then and only then.
    assert marker_slots == [scn.mobility.switch_slot]


def test_endless_run_draws_blocks_of_the_eval_draw():
    scn = dataclasses.replace(load_scenario("heterogeneous"), horizon=1)
    core = SimCore(scn, 5, 0)
    truths = [json.loads(core.begin_episode()[1].payload)]
    for _ in range(BLOCK + 1):
        truths += [json.loads(e.payload) for e in core.step(0.0, 0.0) if e.kind == "truth"]
    assert not core.finished
    first = eval_users(scn, BLOCK, 5)
    second = eval_users(scn, BLOCK, block_seed(5, 1))
    np.testing.assert_array_equal(np.array(truths[3]["users"]), first.tracks[3])
    np.testing.assert_array_equal(np.array(truths[BLOCK]["users"]), second.tracks[0])
    np.testing.assert_array_equal(np.array(truths[BLOCK + 1]["users"]), second.tracks[1])
    assert block_seed(5, 0) == 5 and block_seed(5, 1) != block_seed(5, 2)


@pytest.mark.parametrize("z, theta, flown, problem", [
    (1.0, 0.5, (1.0, 0.5), None),
    (float("nan"), 0.5, (0.0, 0.0), "non-finite"),
    (1.0, float("inf"), (0.0, 0.0), "non-finite"),
    (-1.0, 0.5, (0.0, 0.5), "clipped"),
    (1e9, 0.5, (2.0, 0.5), "clipped"),
    (2.0, -7.0, (2.0, -7.0 + 4 * math.pi), None),
    # theta wrapped to [0, 2 pi): 1e308 rad was echoed (and flown) as sent
    (1.0, 1e308, (1.0, float(np.mod(1e308, 2 * np.pi))), None),
    (1.0, -1e-20, (1.0, 0.0), None),         # its mod rounds to 2 pi itself
])
def test_bad_moves_are_clipped_or_hover_never_nonfinite(z, theta, flown, problem):
    core = SimCore(load_scenario("heterogeneous"), 0, 1)
    core.begin_episode()
    got_z, got_th, why = core.check_move(z, theta)
    assert (got_z, got_th) == flown
    assert (why is None) == (problem is None) and (problem is None or problem in why)
    before = np.array(core.current.position)
    s = [e.payload for e in core.step(z, theta) if e.kind == "slot"][0]
    step = np.array(s.position) - before
    assert np.all(np.isfinite(s.position)) and np.all(np.isfinite(s.rss_dbw))
    assert np.linalg.norm(step) == pytest.approx(flown[0], abs=1e-12)
    assert s.move == flown          # what the slot's /uav/rss says was flown
    assert 0.0 <= s.move[1] < 2 * math.pi
    # ... and where it took the UAV, bit for bit
    assert s.position == tuple(before + polar_to_xy(np.array(flown[0]), np.array(flown[1])))


def test_the_rss_carries_the_move_flown_and_both_layouts_parse():
    core = SimCore(load_scenario("heterogeneous"), 0, 1)
    first = [e.payload for e in core.begin_episode() if e.kind == "slot"][0]
    s = [e.payload for e in core.step(1.5, 0.25) if e.kind == "slot"][0]
    assert first.move == (0.0, 0.0) and s.move == (1.5, 0.25)
    data = rss_data(s.episode, s.slot, s.rss_dbw, s.move)
    got = parse_rss(data, RSS_MOVE_OFFSET)
    assert got.key == (0, 1) and got.move == (1.5, 0.25)
    np.testing.assert_array_equal(got.rss_dbw, s.rss_dbw)
    old = parse_rss(rss_data(0, 1, s.rss_dbw), RSS_OFFSET)       # older recordings
    assert old.move is None and old.rss_dbw.tolist() == s.rss_dbw
    for offset, values, fragment in [(3, data, "data_offset is 3"),
                                     (4, [0.0, 1.0, 1.5, 0.25], "4 leading values"),
                                     (4, [0.0, 1.0, float("nan"), 0.0, -70.0], "move"),
                                     (4, [0.0, 1.0, -1.0, 0.0, -70.0], "move")]:
        with pytest.raises(BadMessage, match=fragment):
            parse_rss(values, offset)


def test_the_area_clips_the_flight_but_not_the_episode():
    core = SimCore(load_scenario("heterogeneous"), 0, 1)
    core.begin_episode()
    for _ in range(10):
        events = core.step(2.0, math.pi)        # west, into the x = 0 edge
    s = [e.payload for e in events if e.kind == "slot"][0]
    assert s.position == (0.0, 10.0)


def test_negative_seed_or_episodes_refused():
    with pytest.raises(ValueError):
        SimCore(load_scenario("heterogeneous"), -1, 1)
    with pytest.raises(ValueError):
        SimCore(load_scenario("heterogeneous"), 0, -2)


def test_late_copies_are_told_from_the_next_move():
    from uav_rl_ros.nodes.common import LateCopies

    late = LateCopies()
    assert not late.is_late_copy(1.0, 0.5)          # nothing taken yet
    late.taken(1.0, 0.5, copies=1)                  # no copy went out: none can come
    assert not late.is_late_copy(1.0, 0.5)
    late.taken(1.0, 0.5, copies=3)                  # two answers to copies may follow
    assert late.is_late_copy(1.0, 0.5) and late.is_late_copy(1.0, 0.5)
    assert not late.is_late_copy(1.0, 0.5)          # used up: a real repeat of the move
    late.taken(2.0, 0.1, copies=3)
    assert not late.is_late_copy(2.0, 0.2)          # a different move ends the copies...
    assert not late.is_late_copy(2.0, 0.1)          # ...none can come after it
    late.taken(math.nan, 0.0, copies=2)
    assert not late.is_late_copy(math.nan, 0.0)     # NaN equals nothing: never dropped
    assert late.dropped == 2
    late.taken(1.0, 0.5, copies=50)                 # a long outage: bounded by the QoS depth
    assert sum(late.is_late_copy(1.0, 0.5) for _ in range(50)) == LateCopies.MAX_LATE


def test_an_endless_run_remembers_a_bounded_number_of_returns(monkeypatch):
    import uav_rl_ros.nodes.sim_core as sim_core

    monkeypatch.setattr(sim_core, "RETURNS_KEPT", 3)
    scn = dataclasses.replace(load_scenario("heterogeneous"), horizon=2)
    core = SimCore(scn, 0, 0)           # no episode limit
    ends = []
    core.begin_episode()
    for _ in range(5 * 2):
        ends += [e.payload["return"] for e in core.step(1.0, 0.0)
                 if e.kind == "episode" and e.payload["event"] == "end"]
    assert len(ends) == 5 and core.completed == 5 and not core.finished
    assert list(core.returns) == ends[-3:]
    assert core.return_sum == pytest.approx(sum(ends), rel=1e-12)
