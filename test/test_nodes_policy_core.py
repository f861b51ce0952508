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

"""PolicyCore without middleware: the same moves as in-process evaluation, and every kind
of gap and bad input handled explicitly, never a non-finite or out-of-range move."""
from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest

from uav_rl_ros.policy_registry import make_policy
from uav_rl_ros.evaluate import eval_users, rollout
from uav_rl_ros.nodes.common import RSS_MOVE_OFFSET, rss_data
from uav_rl_ros.nodes.policy_core import PolicyCore, PolicyError, PolicyFactory
from uav_rl_ros.nodes.sim_core import SimCore
from uav_rl_ros.scenarios import MAX_USERS, UserDraw, load_scenario

from helpers.nodes import fly, make_checkpoint


@pytest.fixture(scope="module")
def ckpts(tmp_path_factory):
    d = tmp_path_factory.mktemp("ckpt")
    return make_checkpoint(d / "a.safetensors", seed=1), make_checkpoint(d / "b.safetensors", seed=2)


class Log:
    def __init__(self):
        self.warnings, self.infos = [], []

    def warn(self, key, text):
        self.warnings.append((key, text))

    def info(self, text):
        self.infos.append(text)

    def keys(self):
        return [k for k, _ in self.warnings]


def _core(spec="dpg", ckpt=None, log=None, **kw):
    log = log or Log()
    factory = PolicyFactory(spec, str(ckpt) if ckpt else "", seed=kw.pop("seed", 0), **kw)
    return PolicyCore(factory, warn=log.warn, info=log.info), log


def _samples(n=8, seed=0, k=15):
    """A hover episode's real RSS rows from the simulator: (slot, rss) pairs."""
    core = SimCore(dataclasses.replace(load_scenario("heterogeneous"), num_users=k), seed, 1)
    rows = [core.begin_episode()[-1].payload.rss_dbw]
    for _ in range(n - 1):
        rows.append([e for e in core.step(0.5, 0.7) if e.kind == "slot"][0].payload.rss_dbw)
    return rows


def _feed(core, episode, slots, rows):
    return [core.on_rss(rss_data(episode, s, rows[i])) for i, s in enumerate(slots)]


def _zt(moves):
    return [(m.z, m.theta) for m in moves]


def test_dpg_closed_loop_matches_single_episode_rollouts(ckpts):
    """The node's N = 1 inference flies exactly what rollout flies for one episode.

    (A batched `uav-rl eval` of several episodes runs the actor on a batch, whose float32
    sums round differently; the pooled state can amplify that to ~1e-5 of J.)"""
    scn = load_scenario("two-stage")
    seed, episodes = 2, 3
    core = SimCore(scn, seed, episodes)
    returns, _ = fly(core, _core("dpg", ckpts[0])[0])
    users = eval_users(scn, episodes, seed)
    for i in range(episodes):
        one = UserDraw(users.tracks[i:i + 1], users.powers[i:i + 1])
        ref = rollout(make_policy(f"dpg:{ckpts[0]}", scn, seed), scn, one, seed).returns[0]
        assert returns[i] == pytest.approx(ref, rel=1e-12)


def test_new_episode_and_restart_start_the_window_over(ckpts):
    rows = _samples()
    core, log = _core("dpg", ckpts[0])
    _feed(core, 0, range(5), rows)
    again = _feed(core, 1, range(4), rows)                # episode 1 from slot 0
    restart = _feed(core, 0, range(4), rows)              # sim_node restarted: ids from 0
    fresh = _feed(_core("dpg", ckpts[0])[0], 0, range(4), rows)
    assert _zt(again) == _zt(fresh) and _zt(restart) == _zt(fresh)
    assert core.policy.window.slot == 3 and log.warnings == []


def test_joining_a_run_late_and_restart_mid_episode(ckpts):
    rows = _samples()
    core, log = _core("dpg", ckpts[0])
    first = core.on_rss(rss_data(4, 6, rows[0]))          # first sample ever: episode 4, slot 6
    assert first is not None and core.policy.window.slot == 0
    _feed(core, 4, [7], rows[1:])
    m = core.on_rss(rss_data(0, 3, rows[2]))              # ids back to 0 mid-episode
    assert m is not None and "rss_restart" in log.keys() and core.policy.window.slot == 0


def test_dropped_slots_restart_the_window_but_keep_flying(ckpts):
    rows = _samples()
    core, log = _core("dpg", ckpts[0])
    _feed(core, 0, range(3), rows)
    position = core._position.copy()
    m = core.on_rss(rss_data(0, 5, rows[5]))
    assert m is not None and math.isfinite(m.z) and m.slot == 5
    assert log.keys() == ["rss_gap"] and "jumped" in log.warnings[0][1]
    assert core.policy.window.slot == 0 and core.policy.horizon == 75 - 5
    np.testing.assert_allclose(core._position - core._last_move, position, atol=1e-12)
    assert core.on_rss(rss_data(0, 6, rows[6])) is not None and core.policy.window.slot == 1


def test_every_duplicate_is_answered_from_cache_without_touching_the_window(ckpts):
    rows = _samples()
    core, log = _core("dpg", ckpts[0])
    plain, _ = _core("dpg", ckpts[0])
    m0 = core.on_rss(rss_data(0, 0, rows[0]))
    # Each copy gets the same move, bit for bit: sim_node drops the ones it no longer
    # needs by that (common.LateCopies), so they must not differ in the last bit.
    for _ in range(3):
        dup = core.on_rss(rss_data(0, 0, rows[0]))
        assert dup.repeat and (dup.z, dup.theta, dup.slot) == (m0.z, m0.theta, 0)
    assert core.policy.window.slot == 0
    _feed(plain, 0, [0], rows)
    assert _zt(_feed(core, 0, [1, 2], rows[1:])) == _zt(_feed(plain, 0, [1, 2], rows[1:]))
    assert log.warnings == []


def test_older_samples_are_ignored(ckpts):
    rows = _samples()
    core, log = _core("dpg", ckpts[0])
    plain, _ = _core("dpg", ckpts[0])
    _feed(core, 3, range(3), rows)
    _feed(plain, 3, range(3), rows)
    assert core.on_rss(rss_data(3, 1, rows[1])) is None
    assert core.on_rss(rss_data(2, 7, rows[1])) is None   # an older episode
    assert log.keys() == ["rss_older", "rss_older"]
    assert _zt(_feed(core, 3, [3], rows[3:])) == _zt(_feed(plain, 3, [3], rows[3:]))


def test_a_stray_newer_sample_does_not_stall_a_writer_that_re_publishes(ckpts):
    # One /uav/rss far ahead (a hand-made message, a bag played in) must not become the
    # reference for good: sim_node re-publishing its slot, waiting for the move, wins.
    rows = _samples()
    core, log = _core("dpg", ckpts[0])
    _feed(core, 8, range(4), rows)
    assert core.on_rss(rss_data(1000, 0, rows[0])) is not None    # taken: a new episode
    assert core.on_rss(rss_data(8, 4, rows[4])) is None           # older: ignored once
    again = core.on_rss(rss_data(8, 4, rows[4]))                   # re-published: followed
    assert again is not None and (again.episode, again.slot) == (8, 4)
    nxt = core.on_rss(rss_data(8, 5, rows[5]))
    assert nxt is not None and (nxt.episode, nxt.slot) == (8, 5)
    assert log.keys()[-2:] == ["rss_older", "rss_reanchor"]


@pytest.mark.parametrize("bad,key", [
    (float("nan"), "rss_nonfinite"), (float("inf"), "rss_nonfinite"),
    (-float("inf"), "rss_nonfinite"),
    (1e308, "rss_range"), (-1e4, "rss_range"), (1001.0, "rss_range"),  # finite, no reading
])
def test_an_unusable_rss_is_a_hover_naming_it_and_restarts_the_window(ckpts, bad, key):
    rows = _samples()
    core, log = _core("dpg", ckpts[0])
    _feed(core, 0, range(2), rows)
    poisoned = list(rows[2])
    poisoned[4] = bad
    m = core.on_rss(rss_data(0, 2, poisoned))
    assert (m.z, m.theta) == (0.0, 0.0) and log.keys() == [key]
    if key == "rss_range":
        assert f"{abs(bad):g} dBW" in log.warnings[0][1]
    nxt = core.on_rss(rss_data(0, 3, rows[3]))
    assert nxt is not None and math.isfinite(nxt.z) and core.policy.window.slot == 0
    assert len(log.warnings) == 1


def test_a_layout_dim_that_disagrees_is_named_and_the_values_fly(ckpts):
    rows = _samples()
    plain, _ = _core("dpg", ckpts[0])
    core, log = _core("dpg", ckpts[0])
    want = [plain.on_rss(rss_data(0, s, rows[s])) for s in range(4)]
    got = [core.on_rss(rss_data(0, 0, rows[0]), 2, [("users", 15)]),   # agrees: no word
           core.on_rss(rss_data(0, 1, rows[1]), 2, []),                # none given: allowed
           core.on_rss(rss_data(0, 2, rows[2]), 2, [("users", 14)]),
           core.on_rss(rss_data(0, 3, rows[3]), 2, [("users", 15), ("x", 1)])]
    assert [(m.z, m.theta) for m in got] == [(m.z, m.theta) for m in want]
    assert log.keys() == ["rss_dims", "rss_dims"]
    assert "('users': 14)" in log.warnings[0][1] and "15 user values" in log.warnings[0][1]


def test_changed_number_of_users_is_a_new_episode(ckpts):
    rows, small = _samples(), _samples(k=6)
    core, log = _core("dpg", ckpts[0])
    _feed(core, 0, range(3), rows)
    m = core.on_rss(rss_data(0, 3, small[0]))
    assert m is not None and log.keys() == ["rss_users"] and core.num_users == 6
    assert core.policy.window.num_users == 6 and core.policy.window.slot == 0


@pytest.mark.parametrize("data, offset", [
    ([-1.0, 0.0, -90.0], 2), ([0.0, 0.5, -90.0], 2), ([0.0, float("nan"), -90.0], 2),
    ([0.0, 1.0], 2), ([], 2), ([0.0, 0.0, -90.0], 0), ([0.0, 0.0, -90.0], 3),
])
def test_malformed_samples_are_refused_with_a_warning(ckpts, data, offset):
    core, log = _core("dpg", ckpts[0])
    assert core.on_rss(data, offset) is None
    assert len(log.keys()) == 1 and log.keys()[0] in ("rss_stamp", "rss_length", "rss_layout")
    assert core.last_key is None


@pytest.mark.parametrize("offset", [2, RSS_MOVE_OFFSET])
def test_more_users_than_a_scenario_may_have_is_not_heard(ckpts, offset):
    """A /uav/rss of 2,000,000 users was flown, on 744 MB of state."""
    core, log = _core("es_filtered")
    head = [0.0, 0.0, 0.0, 0.0][:offset]
    assert core.on_rss(head + [-90.0] * (MAX_USERS + 1), offset) is None
    assert log.keys() == ["rss_size"] and f"{MAX_USERS + 1} users" in log.warnings[0][1]
    assert core.last_key is None and core.policy is None
    assert core.on_rss(head + [-90.0] * MAX_USERS, offset) is None   # waits for R_0: taken
    assert core.last_key == (0, 0)


@pytest.mark.parametrize("z", [1e308, 2e7, -0.5])
def test_a_flown_move_no_uav_could_make_is_refused_with_a_warning_naming_it(ckpts, z):
    """Found on the real Jazzy: /uav/rss [0, 6, 1e308, 0.5, ...] was taken as flown, the
    dead-reckoned position went inf, and the warning blamed the policy's move."""
    core, log = _core("dpg", ckpts[0])
    assert core.on_rss([0.0, 0.0, 0.0, 0.0, -60.0, -61.0], 4) is not None
    assert core.on_rss([0.0, 1.0, z, 0.5, -60.0, -61.0], 4) is None
    assert log.keys() == ["rss_move"], log.keys()
    assert repr(z) in log.warnings[-1][1] and "1e+07" in log.warnings[-1][1]
    m = core.on_rss([0.0, 2.0, 2.0, 0.5, -60.0, -61.0], 4)       # the next real slot flies
    assert m is not None and math.isfinite(m.z) and math.isfinite(m.theta) and m.slot == 2


def test_no_move_after_the_horizon_and_event_sets_t_and_v(ckpts):
    rows = _samples()
    core, log = _core("es")
    core.on_episode({"event": "start", "episode": 0, "slot": 0, "horizon": 3,
                     "num_users": 15, "max_step": 1.5})
    assert (core.horizon, core.max_step) == (3, 1.5)
    moves = _feed(core, 0, [0], rows)
    for s in (1, 2, 3):
        core.on_reward(0.01 * s)
        moves += _feed(core, 0, [s], rows[s:])
    assert moves[-1] is None and all(0 <= m.z <= 1.5 for m in moves[:-1])
    core.on_episode({"event": "start", "horizon": "many", "max_step": -1})
    assert (core.horizon, core.max_step) == (3, 1.5) and log.keys() == ["episode_horizon", "episode_max_step"]
    # A JSON integer has no bound: T = 10**400 made every later /uav/rss fail to compare.
    core.on_episode({"event": "start", "episode": 1, "slot": 0, "horizon": 10 ** 400,
                     "num_users": 15, "max_step": 1.5})
    assert core.horizon == 3 and log.keys()[-1] == "episode_horizon"
    assert _feed(core, 1, [0], rows)[0] is not None
    # A bad start was dropped in silence (a ROS walkthrough's); 1e308 is no place to fly from.
    for start in ([1e308, -1e308], [1.0, float("nan")], "x"):
        fresh, flog = _core("es")
        fresh.on_episode({"event": "start", "episode": 0, "slot": 0, "horizon": 3,
                          "max_step": 1.5, "start": start})
        assert flog.keys() == ["episode_start"] and repr(start) in flog.warnings[-1][1]
        assert fresh._start is None


def test_es_pairs_each_reward_with_its_rss_in_either_order():
    rows = _samples()
    rewards = [None, 0.011, 0.012, 0.0135, 0.014, 0.0152]
    before, _ = _core("es")
    after, _ = _core("es")
    a, b = [], []
    for s in range(6):
        if rewards[s] is not None:
            assert before.on_reward(rewards[s]) is None
        a.append(before.on_rss(rss_data(0, s, rows[s])))
        got = after.on_rss(rss_data(0, s, rows[s]))
        if rewards[s] is not None:
            assert got is None                  # waits for its reward ...
            got = after.on_reward(rewards[s])   # ... which completes it
        b.append(got)
    assert _zt(a) == _zt(b)


def _closed_loop_return(scn, core, reward_first=True):
    """J of one SimCore episode flown by `core`, each reward given before or after its rss."""
    sim = SimCore(scn, 1, 1)
    events, j = sim.begin_episode(), 0.0
    for _ in range(scn.horizon + 1):
        move = None
        for e in events:
            if e.kind == "episode":
                core.on_episode(e.payload)
            elif e.kind == "slot":
                s = e.payload
                j += s.reward if s.slot > 0 else 0.0
                msg = rss_data(s.episode, s.slot, s.rss_dbw)
                if reward_first:
                    assert core.on_reward(s.reward) is None
                    move = core.on_rss(msg)
                else:
                    assert core.on_rss(msg) is None      # waits for its reward ...
                    move = core.on_reward(s.reward)      # ... which completes it
        if move is None:
            break
        events = sim.step(move.z, move.theta)
    return j


@pytest.mark.parametrize("name", ["dpg", "es_filtered"])
def test_rate_policies_wait_for_r0_and_fly_the_rollout_in_either_order(name):
    """The shipped default ('robust' state) and es_filtered start their rate fit at R_0:
    an rss that comes before its reward, slot 0 included, waits for it, and the closed
    loop flies exactly the batched rollout (regression: R_0 read as 0 cost 0.01 of J)."""
    scn = load_scenario("heterogeneous")
    want = rollout(make_policy(name, scn, 1), scn, eval_users(scn, 1, 1), 1).returns[0]
    for reward_first in (True, False):
        core = PolicyCore(PolicyFactory(name, start=scn.start, area=scn.area))
        j = _closed_loop_return(scn, core, reward_first)
        assert j == pytest.approx(want, rel=1e-9), reward_first


def _told_by_the_start_event(name, scn):
    """(eval's J, the core, its log) after a closed loop whose policy_node was told nothing
    of the map (the default area, no altitude) but what the start event says: eval's J."""
    want = rollout(make_policy(name, scn, 1), scn, eval_users(scn, 1, 1), 1).returns[0]
    log = Log()
    core = PolicyCore(PolicyFactory(name), warn=log.warn, info=log.info)
    assert core.factory.area == ((0.0, 100.0), (0.0, 100.0)) and core.factory.altitude is None
    assert _closed_loop_return(scn, core) == pytest.approx(want, rel=1e-9)
    return want, core, log


@pytest.mark.parametrize("name", ["dpg", "es_filtered"])
def test_the_start_events_area_reaches_a_policy_node_given_none(name):
    """Found by a user: `uav-rl demo` on a 300 x 50 m area flew 0.967 where eval flew 0.982,
    because policy_node aimed its first probe (and scaled its step) for [0, 100]^2."""
    scn = dataclasses.replace(load_scenario("heterogeneous"), area=((0.0, 300.0), (0.0, 50.0)),
                              region=((250.0, 290.0), (10.0, 40.0)), start=(5.0, 5.0),
                              horizon=100, max_step=3.0)
    want, core, log = _told_by_the_start_event(name, scn)
    assert core.factory.area == scn.area
    assert any("area [[0.0, 300.0], [0.0, 50.0]] from the episode start event" in m
               for m in log.infos)
    # A bad area is a warning and keeps the one flown.
    core.on_episode({"event": "start", "episode": 9, "slot": 0, "horizon": 5,
                     "area": [[0, "x"], [0, 1]]})
    assert core.factory.area == scn.area
    assert any("bad area [[0, 'x'], [0, 1]]" in m for _, m in log.warnings)


@pytest.mark.parametrize("name", ["dpg", "es_filtered"])
def test_the_start_events_altitude_sets_the_step_gain_as_eval_does(name):
    """A 20 m courtyard under a 30 m UAV: the gain goes with side x altitude, and policy_node
    told neither flies what eval flies once the start event names them; a bad altitude is
    a warning, and the parameter is the fallback."""
    scn = dataclasses.replace(load_scenario("heterogeneous"), area=((0.0, 20.0), (0.0, 20.0)),
                              region=((15.0, 20.0), (15.0, 20.0)), start=(0.0, 0.0),
                              horizon=40, num_users=8)
    want, core, log = _told_by_the_start_event(name, scn)
    assert core.factory.altitude == 30.0
    assert any("altitude 30 m from the episode start event" in m for m in log.infos)
    core.on_episode({"event": "start", "episode": 9, "slot": 0, "horizon": 5, "altitude": -1})
    assert core.factory.altitude == 30.0
    assert any("bad altitude -1" in m for _, m in log.warnings)
    # Told by its parameter (policy_node's `altitude`) from the start: the same flight.
    told = PolicyCore(PolicyFactory(name, start=scn.start, area=scn.area, altitude=30.0))
    assert _closed_loop_return(scn, told) == pytest.approx(want, rel=1e-9)


@pytest.mark.parametrize("flown", [True, False], ids=["rss_with_move", "older_layout"])
def test_the_position_follows_the_moves_sim_node_flew(flown):
    """In realtime sim_node hovers through a slot whose move came too late. The rss of
    the next slot says what was flown, and policy_node dead-reckons from that; from an rss
    without it (the older layout) it can only assume its own move was flown."""
    scn = load_scenario("heterogeneous")
    sim = SimCore(scn, 1, 1)
    core = PolicyCore(PolicyFactory("es_filtered", start=scn.start, area=scn.area))
    events = sim.begin_episode()
    drift = []
    for t in range(20):
        move = None
        for e in events:
            if e.kind == "episode":
                core.on_episode(e.payload)
            elif e.kind == "slot":
                s = e.payload
                core.on_reward(s.reward)
                move = (core.on_rss(rss_data(s.episode, s.slot, s.rss_dbw, s.move),
                                    RSS_MOVE_OFFSET) if flown
                        else core.on_rss(rss_data(s.episode, s.slot, s.rss_dbw)))
                # where its rate fit thinks this slot was measured
                here = core.policy.window.position[0]
                drift.append(np.linalg.norm(np.array(s.position) - scn.start - here))
        late = t % 3 == 1                         # every third move missed its slot
        events = sim.step(0.0, 0.0) if late else sim.step(move.z, move.theta)
    if flown:
        assert max(drift) < 1e-9
    else:
        assert max(drift) > 1.0


def _fly_with(scn, episodes, inject=None, reorder=False):
    """Closed loop of SimCore and PolicyCore (es_filtered); ``inject(t)``: events to deliver
    before slot t's messages; ``reorder``: a start event delivered before the rss it follows."""
    sim = SimCore(scn, 1, episodes)
    log = Log()
    core = PolicyCore(PolicyFactory("es_filtered", start=scn.start, area=scn.area),
                      warn=log.warn)
    events, n, moves = sim.begin_episode(), 0, []
    while events:
        if reorder:             # each start event ahead of everything else of its batch
            events = sorted(events, key=lambda e: not (e.kind == "episode"
                                                       and e.payload["event"] == "start"))
        move = None
        for extra in (inject(n) if inject else []):
            core.on_episode(extra)
        for e in events:
            if e.kind == "episode":
                core.on_episode(e.payload)
            elif e.kind == "slot":
                core.on_reward(e.payload.reward)
                got = core.on_rss(rss_data(e.payload.episode, e.payload.slot, e.payload.rss_dbw,
                                           e.payload.move), RSS_MOVE_OFFSET)
                move = got or move
        n += 1
        if move is None or not sim.in_episode:
            break
        moves.append((move.z, move.theta))
        events = sim.step(move.z, move.theta)
    return sim.returns, moves, log


def test_a_start_event_of_another_episode_waits_for_that_episode():
    """Found on the real Jazzy: a start event (`ros2 topic pub`) with horizon 10 in slot 62
    made policy_node stop answering for good, and the lockstep sim_node re-published its rss
    forever. Another episode's start applies from that episode's first rss."""
    scn = dataclasses.replace(load_scenario("heterogeneous"), horizon=30)
    want, moves, _ = _fly_with(scn, 2)
    foreign = {"event": "start", "episode": 99, "horizon": 10, "num_users": 2, "max_step": 0,
               "start": [1e308, 1e308]}
    got, moves2, log = _fly_with(scn, 2, inject=lambda t: [foreign] if t == 20 else [])
    assert got == want and moves2 == moves
    assert "episode_overlap" in log.keys()
    # sim_node's own next start, heard ahead of the last rss of the episode before it
    got, moves3, _ = _fly_with(scn, 2, reorder=True)
    assert got == want and moves3 == moves


def test_a_lost_r0_is_flown_without_at_the_rss_re_publication():
    """R_0 goes out once, before policy_node may have matched sim_node: the re-published
    rss of slot 0 is answered without it (regression: the demo waited forever)."""
    scn = load_scenario("heterogeneous")
    log = Log()
    core = PolicyCore(PolicyFactory("dpg", start=scn.start, area=scn.area), warn=log.warn)
    row = _samples(1)[0]
    assert core.on_rss(rss_data(0, 0, row)) is None          # waits for R_0 ...
    move = core.on_rss(rss_data(0, 0, row))                  # ... until the copy
    assert move is not None and math.isfinite(move.z) and 0 <= move.z <= scn.max_step
    assert "reward_missing" in log.keys()
    assert core.on_reward(0.012) is None                      # R_1 comes before rss 1
    assert core.on_rss(rss_data(0, 1, row)) is not None


def test_random_hostile_stream_never_yields_a_bad_move(ckpts):
    """Fuzz: random stamps, lengths, extreme and non-finite values, duplicates."""
    rng = np.random.default_rng(0)
    for spec in ("dpg", "es", "random"):
        core, _ = _core(spec, ckpts[0] if spec == "dpg" else None, noise_std=0.3)
        ep, slot = 0, 0
        for _ in range(400):
            r = rng.random()
            if r < 0.6:
                slot += 1
            elif r < 0.7:
                slot = 0
                ep += int(rng.integers(-1, 3))
            elif r < 0.8:
                slot = max(0, slot - int(rng.integers(0, 3)))
            k = 15 if rng.random() < 0.85 else int(rng.integers(1, 30))
            values = rng.normal(-80, 20, k)
            if rng.random() < 0.2:
                values[rng.integers(k)] = rng.choice([np.nan, np.inf, -np.inf, 1e308, -1e308])
            if rng.random() < 0.3:
                core.on_reward(float(rng.choice([0.01, np.nan, -1.0, 1e300])))
            m = core.on_rss([float(max(ep, 0)), float(slot)] + values.tolist())
            if m is not None:
                assert math.isfinite(m.z) and math.isfinite(m.theta) and 0.0 <= m.z <= 2.0


def test_extreme_rss_never_reaches_the_network_and_a_nonfinite_move_hovers(ckpts, monkeypatch):
    rows = _samples()
    core, log = _core("dpg", ckpts[0])
    _feed(core, 0, range(3), rows)
    m = core.on_rss(rss_data(0, 3, [1e298] * 15))   # finite, but 10**(x/10) is inf
    assert (m.z, m.theta) == (0.0, 0.0) and log.keys() == ["rss_range"]
    # The last guard, for whatever else a network might make of its input.
    _feed(core, 0, range(4, 6), rows[4:6])
    monkeypatch.setattr(core.policy, "act", lambda obs: (np.array([np.nan]), np.array([0.3])))
    m = core.on_rss(rss_data(0, 6, rows[6]))
    assert (m.z, m.theta) == (0.0, 0.0) and log.keys() == ["rss_range", "policy_nonfinite"]


def test_hot_reload_switches_and_a_bad_file_keeps_the_old_policy(ckpts, tmp_path):
    rows = _samples()
    core, log = _core("dpg", ckpts[0])
    plain, _ = _core("dpg", ckpts[0])
    _feed(core, 0, range(3), rows)
    _feed(plain, 0, range(3), rows)
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"not a checkpoint")
    assert not core.reload(str(junk)) and not core.reload(str(tmp_path / "missing"))
    # One warning key per path: a throttle on one key hid a second failure's line.
    assert log.keys() == [f"reload:{junk}", f"reload:{tmp_path / 'missing'}"]
    assert core.factory.checkpoint == str(ckpts[0])
    assert _zt(_feed(core, 0, [3], rows[3:])) == _zt(_feed(plain, 0, [3], rows[3:]))
    assert core.reload(str(ckpts[1])) and "loaded checkpoint" in log.infos[-1]
    assert core.policy.window.slot == 3          # the window carried over, no restart
    switched = _feed(core, 0, range(4, 8), rows[4:])
    kept = _feed(plain, 0, range(4, 8), rows[4:])
    assert all(math.isfinite(m.z) for m in switched)
    assert _zt(switched) != _zt(kept)


def test_exploration_noise_is_seeded(ckpts):
    rows = _samples()
    for spec, ck in (("dpg", ckpts[0]), ("es", None)):
        quiet = _zt(_feed(_core(spec, ck)[0], 0, range(1), rows))
        noisy1 = _zt(_feed(_core(spec, ck, noise_std=0.3, seed=5)[0], 0, range(1), rows))
        noisy2 = _zt(_feed(_core(spec, ck, noise_std=0.3, seed=5)[0], 0, range(1), rows))
        assert noisy1 == noisy2 and noisy1 != quiet


def test_policies_that_need_the_truth_and_missing_files_are_refused(tmp_path):
    for name in ("oracle", "optimal"):
        with pytest.raises(PolicyError, match="hidden truth"):
            PolicyFactory(name)
    with pytest.raises(PolicyError, match="teleport"):
        PolicyFactory("teleport")
    missing = tmp_path / "nope.safetensors"
    with pytest.raises(PolicyError, match=str(missing)):
        PolicyFactory("dpg", str(missing))


def test_shipped_default_loads_or_says_how_to_fix():
    from uav_rl_ros.learner.agent import shipped_policy_path

    if shipped_policy_path().is_file():
        assert PolicyFactory("dpg").checkpoint == str(shipped_policy_path())
    else:
        with pytest.raises(PolicyError, match="checkpoint:=PATH"):
            PolicyFactory("dpg")


def test_checkpoint_parameter_takes_a_shipped_policy_name():
    from uav_rl_ros.learner.agent import shipped_policy_path

    factory = PolicyFactory("dpg", "two-stage")
    assert factory.checkpoint == str(shipped_policy_path("two-stage"))
    with pytest.raises(PolicyError, match="no-such-policy"):
        PolicyFactory("dpg", "no-such-policy")


def test_an_rss_held_for_its_reward_is_reported_once():
    rows = _samples()
    core, log = _core("es_filtered")
    assert core.on_rss(rss_data(0, 0, rows[0])) is None          # held: R_0 not heard yet
    core.check_waiting(time.monotonic() + 1.0)
    assert "reward_wait" not in log.keys()
    core.check_waiting(time.monotonic() + 5.0)
    core.check_waiting(time.monotonic() + 9.0)
    assert log.keys().count("reward_wait") == 1
    assert core.on_reward(1.0) is not None                        # then it flies


@pytest.mark.parametrize("name", ["dpg", "es_filtered"])
def test_the_last_reward_of_an_episode_is_not_the_next_episodes_r0(name):
    """R_T comes with the episode's last rss, which gets no move; on its own topic it can
    arrive after that rss, and after the next episode's rss 0. Taken as that episode's R_0
    it changed the whole flight (on a loaded real Jazzy: J 1.2589 -> 1.2293, no warning)."""
    scn = load_scenario("heterogeneous")
    want = rollout(make_policy(name, scn, 1), scn, eval_users(scn, 2, 0), 0).returns
    sim = SimCore(scn, 0, 2)
    core = PolicyCore(PolicyFactory(name, start=scn.start, area=scn.area))
    events, js, late = sim.begin_episode(), [0.0, 0.0], None
    while events:
        move = None
        for e in events:
            if e.kind == "episode":
                core.on_episode(e.payload)
            elif e.kind == "slot":
                s = e.payload
                js[s.episode] += s.reward if s.slot > 0 else 0.0
                msg = rss_data(s.episode, s.slot, s.rss_dbw)
                if s.slot == scn.horizon:
                    assert core.on_rss(msg) is None        # the last rss, before its R_T
                    late = s.reward
                elif late is not None:                     # the next rss 0, before R_T
                    assert core.on_rss(msg) is None
                    assert core.on_reward(late) is None    # R_T: owed, not R_0
                    late, move = None, core.on_reward(s.reward)
                else:
                    assert core.on_reward(s.reward) is None
                    move = core.on_rss(msg)
        if move is None:
            if not sim.in_episode and sim.episode < 2:
                events = sim.begin_episode()
                continue
            break
        events = sim.step(move.z, move.theta)
    assert js == pytest.approx(list(want), rel=1e-9)


def test_an_empty_or_unreadable_announcement_keeps_the_policy_flown(ckpts, tmp_path):
    # An empty path loaded the shipped default in place of -p checkpoint (silently: the log
    # named a blank path); a 5000-character one raised an OSError the callback's guard
    # reported with the whole path.
    core, log = _core("dpg", ckpts[0])
    assert not core.reload("") and not core.reload("  ")
    assert core.factory.checkpoint == str(ckpts[0]) and not log.infos
    assert all("empty path" in text for _, text in log.warnings)
    long = "/tmp/" + "x" * 5000 + ".safetensors"
    assert not core.reload(long)
    (key, text), = log.warnings[2:]
    assert "cannot be read" in text and len(text) < 400 and len(key) < 200
    assert core.factory.checkpoint == str(ckpts[0])


def test_a_first_rss_heard_mid_episode_names_its_own_missing_reward():
    # A ROS walkthrough's: a restarted policy_node heard (8, 42) first, without its reward,
    # and the warning said R_0. (The shipped dpg climbs the rate: it waits for the reward.)
    rows = _samples()
    core, log = _core("dpg")
    assert core.on_rss(rss_data(8, 42, rows[0])) is None          # waits for its reward
    m = core.on_rss(rss_data(8, 42, rows[0]))                      # re-published: fly
    assert m is not None and log.keys() == ["reward_missing"]
    assert "(8, 42) (R_42)" in log.warnings[0][1]


def test_a_negative_reward_is_named_and_flown_as_not_heard():
    """No sum rate is negative: es flies as it does when that reward never came, and says so."""
    rows = _samples()
    rewards = [0.010, 0.011, 0.012, -5.0, 0.014, 0.0152]
    log = Log()
    core, _ = _core("es", log=log)
    ref, _ = _core("es")
    got, want = [], []
    for s in range(6):
        core.on_reward(rewards[s])
        got.append(core.on_rss(rss_data(0, s, rows[s])))
        if rewards[s] >= 0:
            ref.on_reward(rewards[s])
        else:
            ref.on_reward(float("nan"))
        want.append(ref.on_rss(rss_data(0, s, rows[s])))
    assert _zt(got) == _zt(want)
    assert "reward_negative" in log.keys()
    assert "-5.0" in dict(log.warnings)["reward_negative"]
