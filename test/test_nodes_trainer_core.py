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

"""TrainerCore without middleware: the transitions it assembles from the topic stream are
the learner's own, gaps and bad values drop an episode's rest, and checkpoints resume."""
from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from uav_rl_ros.learner.agent import load_agent
from uav_rl_ros.learner.checkpoint import CheckpointError
from uav_rl_ros.learner.config import TrainConfig
from uav_rl_ros.learner.networks import DISC_FULL, to_move
from uav_rl_ros.learner.train import Trainer
from uav_rl_ros.nodes.common import RSS_MOVE_OFFSET, RSS_OFFSET, rss_data
from uav_rl_ros.nodes.sim_core import SimCore
from uav_rl_ros.nodes.trainer_core import TrainerCore
from uav_rl_ros.scenarios import MAX_USERS, load_scenario

from helpers.nodes import write_tracking_bag


def _cfg(**kw):
    base = dict(hidden=[16, 16], num_envs=1, buffer_size=2000, learning_starts=10**9,
                relocate_prob=0.0, train_scenarios=["heterogeneous"], val_episodes=2)
    base.update(kw)
    return TrainConfig(**base)


class Log:
    def __init__(self):
        self.warnings = []

    def warn(self, key, text):
        self.warnings.append((key, text))

    def keys(self):
        return [k for k, _ in self.warnings]


def _stream(sim, trainer, events, reward_first=True, drop=(), late_moves=None, echo=False):
    """Deliver SimCore events to the trainer as the topics would carry them.

    ``late_moves``: a list; a move is then delivered only after the next slot's rss.
    ``echo``: the rss carries the move flown into its slot, as sim_node sends it.
    """
    for e in events:
        if e.kind == "episode":
            trainer.on_episode(e.payload)
        elif e.kind == "slot":
            s = e.payload
            if (s.episode, s.slot) in drop:
                continue
            msg = rss_data(s.episode, s.slot, s.rss_dbw, s.move if echo else None)
            if reward_first:
                trainer.on_reward(s.reward)
            trainer.on_rss(msg, RSS_MOVE_OFFSET if echo else RSS_OFFSET)
            if not reward_first:
                trainer.on_reward(s.reward)
            if late_moves:
                trainer.on_move(*late_moves.pop())


def _fly(sim, trainer, moves, late=False, **kw):
    """Feed the moves (z, theta) for consecutive slots, episode after episode."""
    pending = [] if late else None
    _stream(sim, trainer, sim.begin_episode(), late_moves=pending, **kw)
    for z, th in moves:
        if late:
            pending.append((z, th))
        else:
            trainer.on_move(z, th)
        _stream(sim, trainer, sim.step(z, th), late_moves=pending, **kw)


def _buffer(b):
    n = len(b)
    return b.state[:n], b.action[:n], b.reward[:n], b.next_state[:n], b.terminal[:n]


@pytest.mark.parametrize("transform", ["linear", "log_diff"])
def test_transitions_equal_the_offline_trainers_for_the_same_moves(tmp_path, transform):
    """Run the learner's own rollout (Trainer.run_batch, one episode), then replay its moves
    through SimCore and TrainerCore: the same (S, A, R, S', terminal)."""
    cfg = _cfg(reward_transform=transform)
    ref = Trainer(cfg, tmp_path / "ref", log=lambda m: None, show_progress=False)
    twin = copy.deepcopy(ref)
    scn, users = twin._batch_scenario()      # the users run_batch is about to draw
    ref.run_batch()
    S, A, R, S2, D = _buffer(ref.buffer)
    assert len(R) == scn.horizon
    # The move run_batch flew: the action read in the egocentric frame of S (its last
    # two entries are cos and sin of the frame angle).
    z, th = to_move(A.astype(float), cfg.action, scn.max_step)
    theta = th + np.arctan2(S[:, -1], S[:, -2])
    core = TrainerCore(cfg, tmp_path / "live", resume=False)
    _fly(SimCore(scn, 0, users=users), core, zip(z.tolist(), theta.tolist()))
    s, a, r, s2, d = _buffer(core.buffer)
    # Replaying float32 actions moves the UAV by ~1e-7 m: states agree to float32 noise.
    np.testing.assert_allclose(s, S, atol=1e-5)
    np.testing.assert_allclose(s2, S2, atol=1e-5)
    np.testing.assert_allclose(r, R, rtol=1e-4, atol=1e-5)
    np.testing.assert_array_equal(d, D)
    assert d[-1] == 1.0 and d[:-1].sum() == 0
    # A Twist carries z <= V: an action beyond the full-step radius reads back on it.
    radius = np.linalg.norm(A, axis=1, keepdims=True)
    np.testing.assert_allclose(a, A * np.minimum(1.0, DISC_FULL / radius), atol=1e-5)
    assert core.trainer.episodes == 1 and core.transitions == scn.horizon


def _moves(n, seed=0):
    rng = np.random.default_rng(seed)
    return list(zip(rng.uniform(0, 2, n).tolist(), rng.uniform(0, 6.28, n).tolist()))


ROBUST = dict(state="robust", actor_base="es", actor_init="random")
"""The shipped default's state: built from the observed rate, so it waits for /uav/reward."""


@pytest.mark.parametrize("state", [{}, ROBUST], ids=["pooled", "robust"])
@pytest.mark.parametrize("order", [dict(reward_first=False), dict(late=True),
                                   dict(late=True, reward_first=False)])
def test_reward_or_move_after_the_rss_gives_the_same_buffer(tmp_path, order, state):
    """Across publishers the order is not guaranteed: the reward of slot t may come after
    its rss, the move answering slot t after the rss of slot t+1."""
    scn = dataclasses.replace(load_scenario("heterogeneous"), horizon=6)
    log = Log()
    a = TrainerCore(_cfg(**state), tmp_path / "a", resume=False)
    b = TrainerCore(_cfg(**state), tmp_path / "b", resume=False, warn=log.warn)
    moves = _moves(12)
    _fly(SimCore(scn, 1, 2), a, moves)
    _fly(SimCore(scn, 1, 2), b, moves, **order)
    for x, y in zip(_buffer(a.buffer), _buffer(b.buffer)):
        np.testing.assert_array_equal(x, y)
    assert b.transitions == 12 and b.trainer.episodes == 2 and log.warnings == []


@pytest.mark.parametrize("state", [{}, ROBUST], ids=["pooled", "robust"])
def test_a_lost_move_shifts_no_later_slot_when_the_rss_carries_it(tmp_path, state):
    """/uav/cmd_move has no slot stamp: a reader that pairs moves with slots by order took
    the next episode's first move for a lost last move, and every later move for the slot
    before its own, for the rest of the run, without a warning. sim_node's rss carries the
    move flown into its slot: the buffer is the clean run's whatever cmd_move does."""
    scn = dataclasses.replace(load_scenario("heterogeneous"), horizon=6)
    moves = _moves(18, seed=5)
    clean = TrainerCore(_cfg(**state), tmp_path / "clean", resume=False)
    _fly(SimCore(scn, 1, 3), clean, moves)
    assert clean.transitions == 18 and clean.trainer.episodes == 3

    def run(name, lost, echo, **kw):
        log = Log()
        core = TrainerCore(_cfg(**state), tmp_path / name, resume=False, warn=log.warn)
        sim = SimCore(scn, 1, 3)
        _stream(sim, core, sim.begin_episode(), echo=echo, **kw)
        for i, move in enumerate(moves):
            if i not in lost:
                core.on_move(*move)
            _stream(sim, core, sim.step(*move), echo=echo, **kw)
        return core, log

    # The last move of episode 0 and one in episode 1 lost, paired by order: wrong pairs.
    shifted, log = run("by_order", {5, 8}, echo=False)
    assert log.warnings == [] and shifted.trainer.episodes < 3
    a = _buffer(shifted.buffer)[1]
    assert not np.array_equal(a[5:10], _buffer(clean.buffer)[1][6:11])
    for lost, kw in [({5, 8}, {}), (set(range(18)), {}), ({5}, dict(reward_first=False))]:
        core, log = run("echo", lost, echo=True, **kw)
        for x, y in zip(_buffer(clean.buffer), _buffer(core.buffer)):
            np.testing.assert_array_equal(x, y)
        assert core.transitions == 18 and core.trainer.episodes == 3 and log.warnings == []


def test_a_start_event_of_another_episode_changes_nothing_in_this_one(tmp_path):
    """A start event of episode 99 (horizon 2) heard in slot 3 of episode 0 (a stray
    publisher): taken at once it would end episode 0 early (a wrong terminal, its last
    moves refused); it applies from episode 99's first rss, so the buffer is the clean one."""
    scn = dataclasses.replace(load_scenario("heterogeneous"), horizon=6)
    moves = _moves(12, seed=2)
    clean = TrainerCore(_cfg(), tmp_path / "clean", resume=False)
    _fly(SimCore(scn, 1, 2), clean, moves, echo=True)
    core = TrainerCore(_cfg(), tmp_path / "stray", resume=False)
    sim = SimCore(scn, 1, 2)
    _stream(sim, core, sim.begin_episode(), echo=True)
    for i, move in enumerate(moves):
        if i == 3:
            core.on_episode({"event": "start", "episode": 99, "horizon": 2, "max_step": 0.5,
                             "start": [50.0, 50.0]})
        core.on_move(*move)
        _stream(sim, core, sim.step(*move), echo=True)
    for x, y in zip(_buffer(clean.buffer), _buffer(core.buffer)):
        np.testing.assert_array_equal(x, y)
    assert core.transitions == 12 and core.trainer.episodes == 2


def test_late_copies_of_a_move_are_not_paired_with_the_next_slot(tmp_path):
    """Every rss comes twice (a retransmission) and policy_node answers both copies; the
    answer to the copy comes after the next rss: the buffer is the clean run's."""
    scn = dataclasses.replace(load_scenario("heterogeneous"), horizon=6)
    a = TrainerCore(_cfg(), tmp_path / "a", resume=False)
    b = TrainerCore(_cfg(), tmp_path / "b", resume=False)
    moves = _moves(12, seed=3)
    _fly(SimCore(scn, 1, 2), a, moves)
    sim = SimCore(scn, 1, 2)
    late = []
    events = sim.begin_episode()
    for move in moves + [None]:
        for e in events:
            if e.kind == "episode":
                b.on_episode(e.payload)
            elif e.kind == "slot":
                msg = rss_data(e.payload.episode, e.payload.slot, e.payload.rss_dbw)
                b.on_reward(e.payload.reward)
                b.on_rss(msg)
                b.on_rss(msg)
                while late:
                    b.on_move(*late.pop())
        if move is None:
            break
        b.on_move(*move)
        late.append(move)
        events = sim.step(*move)
    for x, y in zip(_buffer(a.buffer), _buffer(b.buffer)):
        np.testing.assert_array_equal(x, y)
    assert b.transitions == 12 and b.late.dropped == 12


def test_dropped_slot_drops_the_rest_of_the_episode_only(tmp_path):
    scn = dataclasses.replace(load_scenario("heterogeneous"), horizon=6)
    log = Log()
    core = TrainerCore(_cfg(), tmp_path, resume=False, warn=log.warn)
    _fly(SimCore(scn, 1, 2), core, _moves(12), drop={(0, 3)})
    # Episode 0: slots 0->1, 1->2 kept, then nothing; episode 1 whole.
    assert core.transitions == 2 + 6 and core.trainer.episodes == 1
    assert log.keys() == ["transition_drop"] and "jumped" in log.warnings[0][1]


def test_a_negative_reward_drops_the_rest_of_its_episode_only(tmp_path):
    """No sum rate is negative: stored under log_diff it would be a -270 reward."""
    scn = dataclasses.replace(load_scenario("heterogeneous"), horizon=6)
    log = Log()
    core = TrainerCore(_cfg(), tmp_path, resume=False, warn=log.warn)
    heard, real = [], core.on_reward

    def on_reward(r):
        heard.append(r)
        return real(-5.0 if len(heard) == 4 else r)     # R_3 of episode 0
    core.on_reward = on_reward
    _fly(SimCore(scn, 1, 2), core, _moves(12))
    assert core.transitions == 2 + 6 and core.trainer.episodes == 1
    assert log.keys() == ["transition_drop"]
    assert "negative /uav/reward -5.0" in log.warnings[0][1]
    assert (core.buffer.reward[:len(core.buffer)] > -50).all()


def test_missing_move_nonfinite_and_duplicates(tmp_path):
    scn = dataclasses.replace(load_scenario("heterogeneous"), horizon=4)
    log = Log()
    core = TrainerCore(_cfg(), tmp_path, resume=False, warn=log.warn)
    sim = SimCore(scn, 2, 3)
    _stream(sim, core, sim.begin_episode())
    core.on_rss(rss_data(0, 0, sim.current.rss_dbw))      # a retransmission: ignored
    _stream(sim, core, sim.step(1.0, 0.2))                # no move heard: slot 1 waits
    core.on_rss(rss_data(0, 1, sim.current.rss_dbw))      # its retransmission: ignored
    assert core.transitions == 0 and log.warnings == []
    _stream(sim, core, sim.step(1.0, 0.2))                # slots 2 and 3 are held ...
    _stream(sim, core, sim.step(1.0, 0.2))
    assert log.warnings == []
    _stream(sim, core, sim.step(1.0, 0.2))                # ... slot 4: it is not coming
    assert log.keys() == ["transition_drop"] and "cmd_move" in log.warnings[0][1]
    # Episode 1: a non-finite reward drops it.
    core.on_move(1.0, 0.2)
    core.on_reward(float("nan"))
    assert log.keys()[-1] == "transition_drop"
    for _ in range(4):
        sim.step(1.0, 0.2)
    # Episode 2: two moves for slot 0 -- the first counts, as in sim_node.
    _stream(sim, core, sim.begin_episode())
    core.on_move(1.0, 0.2)
    core.on_move(2.0, 3.0)
    _stream(sim, core, sim.step(1.0, 0.2))
    assert core.transitions == 1
    a = core.buffer.action[0]
    assert np.linalg.norm(a) == pytest.approx(DISC_FULL * 0.5, rel=1e-6)


@pytest.mark.parametrize("robust", [False, True], ids=["pooled_best", "robust"])
def test_a_start_event_heard_after_the_first_slots_still_starts_the_episode(tmp_path, robust):
    """The latched start event of a late-matched /uav/episode reader can arrive after
    slot 0's rss, its move and reward (another topic): the same transitions as in order."""
    scn = load_scenario("heterogeneous")
    kw = ROBUST if robust else {}
    moves = _moves(12)
    ref = TrainerCore(_cfg(**kw), tmp_path / "ref", resume=False)
    _fly(SimCore(scn, 0, 1), ref, moves)
    log = Log()
    core = TrainerCore(_cfg(**kw), tmp_path / "late", resume=False, warn=log.warn)
    sim = SimCore(scn, 0, 1)
    events = sim.begin_episode()
    start = [e for e in events if e.kind == "episode"]
    _stream(sim, core, [e for e in events if e.kind != "episode"])
    core.on_move(*moves[0])
    _stream(sim, core, sim.step(*moves[0]))               # slot 1 heard too
    _stream(sim, core, start)                              # and now the start
    for z, th in moves[1:]:
        core.on_move(z, th)
        _stream(sim, core, sim.step(z, th))
    assert log.keys() == [] and core.transitions == ref.transitions == len(moves)
    for a, b in zip(_buffer(core.buffer), _buffer(ref.buffer)):
        np.testing.assert_array_equal(a, b)


def test_nonfinite_or_resized_rss_and_missing_horizon(tmp_path):
    log = Log()
    core = TrainerCore(_cfg(), tmp_path, resume=False, warn=log.warn)
    core.on_rss(rss_data(0, 0, [-80.0] * 15))             # no start event yet: waits
    assert log.keys() == []
    for slot in (1, 2, 3):                                 # ... but not forever
        core.on_rss(rss_data(0, slot, [-80.0] * 15))
    assert log.keys() == ["no_horizon"]
    core.on_episode({"event": "start", "episode": 0, "horizon": 5, "max_step": 2.0,
                     "start": [1e308, 0.0]})
    assert log.keys()[-1] == "episode_start" and core.start.tolist() == [10.0, 10.0]
    core.on_rss(rss_data(0, 0, [float("nan")] + [-80.0] * 14))
    assert log.keys()[-1] == "rss_nonfinite"
    core.on_rss(rss_data(0, 0, [1e300] + [-80.0] * 14))   # finite, not a reading
    assert log.keys()[-1] == "rss_range" and "1e+300 dBW" in log.warnings[-1][1]
    core.on_rss(rss_data(0, 0, [-80.0] * 15), 2, [("users", 16)])
    assert log.keys()[-1] == "rss_dims" and core.transitions == 0
    core.on_rss(rss_data(0, 0, [-80.0] * 15))
    core.on_move(1.0, 0.0)
    core.on_reward(0.02)
    core.on_rss(rss_data(0, 1, [-80.0] * 9))              # K changed mid-episode
    assert log.keys()[-1] == "transition_drop" and core.transitions == 0
    core.on_rss([0.0, 0.0], 2)
    assert log.keys()[-1] == "rss_length"
    core.on_rss(rss_data(0, 0, [-80.0] * (MAX_USERS + 1)))  # 2,000,000 took 744 MB
    assert log.keys()[-1] == "rss_size" and core.transitions == 0


def test_learns_checkpoints_and_resumes(tmp_path):
    scn = dataclasses.replace(load_scenario("heterogeneous"), horizon=10)
    cfg = _cfg(learning_starts=8, batch_size=8, updates_per_step=2.0, num_envs=1)
    core = TrainerCore(cfg, tmp_path, resume=False)
    assert core.updates_per_transition == 2.0
    _fly(SimCore(scn, 0, 2), core, _moves(20))
    assert core.transitions == 20 and core.agent.updates == 2 * (20 - 8 + 1)
    path = core.checkpoint()
    assert path == (tmp_path / "checkpoint.safetensors").resolve() and core.unsaved == 0
    assert not (tmp_path / "policy.safetensors").exists()      # nothing announced yet
    agent, progress = load_agent(path)
    assert progress["transitions"] == 20 and progress["episodes"] == 2
    assert progress["updates"] == core.agent.updates
    again = TrainerCore(cfg, tmp_path, resume=True)
    assert again.resumed and again.agent.updates == core.agent.updates
    assert again.trainer.episodes == 2
    with pytest.raises(CheckpointError, match="hidden"):
        TrainerCore(_cfg(hidden=[8]), tmp_path, resume=True)


@pytest.mark.parametrize("transform, state", [("linear", {}), ("log_diff", {}), ("log_diff", ROBUST)],
                         ids=["linear", "log_diff", "robust"])
def test_live_assembly_agrees_with_the_learner_reading_a_recorded_run(tmp_path, transform, state):
    """The same stream, once live through TrainerCore and once recorded as a rosbag2 MCAP
    and read back by learner.logs.fill_buffer_from_logs (what trainer_node's logs_dir
    does), gives the same transitions -- shaped rewards too, whose first one needs the
    R_0 that sim_node publishes at slot 0."""
    from uav_rl_ros.learner.logs import fill_buffer_from_logs

    # A 300 x 50 m area: its start events name it, and both readers must aim for its centre.
    scn = dataclasses.replace(load_scenario("heterogeneous"), horizon=6,
                              area=((0.0, 300.0), (0.0, 50.0)), region=((250.0, 290.0), (10.0, 40.0)))
    moves = _moves(12, seed=3)
    live = TrainerCore(_cfg(reward_transform=transform, **state), tmp_path / "live", resume=False)
    _fly(SimCore(scn, 4, 2), live, moves)
    path = write_tracking_bag(tmp_path / "logs" / "run.mcap", scn, 4, 2, moves)
    logged = TrainerCore(_cfg(reward_transform=transform, **state), tmp_path / "logged", resume=False)
    assert fill_buffer_from_logs(logged.trainer, path.parent) == 12
    a, b = _buffer(live.buffer), _buffer(logged.buffer)
    order = np.lexsort(a[0].T[::-1])   # the reader may group episodes differently
    order_b = np.lexsort(b[0].T[::-1])
    for i in range(5):              # S, A, R, S', terminal
        np.testing.assert_allclose(a[i][order], b[i][order_b], rtol=1e-6, atol=1e-6)


def _messages(sim, moves):
    """The topic stream of a lockstep run in publish order: (kind, payload) tuples."""
    out = []

    def slots(events):
        for e in events:
            if e.kind == "episode":
                out.append(("episode", e.payload))
            elif e.kind == "slot":
                s = e.payload
                out.append(("reward", s.reward))
                out.append(("rss", rss_data(s.episode, s.slot, s.rss_dbw)))

    slots(sim.begin_episode())
    for z, th in moves:
        out.append(("move", (z, th)))
        slots(sim.step(z, th))
    return out


def _deliver(core, messages):
    for kind, payload in messages:
        {"episode": core.on_episode, "reward": core.on_reward, "rss": core.on_rss,
         "move": lambda m: core.on_move(*m)}[kind](payload)


def _delay_moves(messages, delays):
    """Deliver each move after `delays[i]` more messages (moves keep their own order)."""
    out, held = [], []
    delays = iter(delays)
    for kind, payload in messages:
        if kind == "move":
            held.append([next(delays), (kind, payload)])
        else:
            out.append((kind, payload))
            for h in held:
                h[0] -= 1
        while held and held[0][0] <= 0:
            out.append(held.pop(0)[1])
    return out + [h[1] for h in held]


def test_late_moves_even_across_an_episode_boundary_give_the_same_buffer(tmp_path):
    """Under load a move from policy_node can reach the trainer after sim_node's next rss,
    even after the next episode's first rss: the transitions still pair correctly."""
    scn = dataclasses.replace(load_scenario("heterogeneous"), horizon=4)
    moves = _moves(12, seed=5)
    ref = TrainerCore(_cfg(), tmp_path / "ref", resume=False)
    _deliver(ref, _messages(SimCore(scn, 2, 3), moves))
    rng = np.random.default_rng(1)
    for trial in range(6):
        log = Log()
        core = TrainerCore(_cfg(), tmp_path / f"t{trial}", resume=False, warn=log.warn)
        delays = rng.integers(0, 4, len(moves))
        delays[3] = 6        # the last move of episode 0: past episode 1's first rss
        stream = _delay_moves(_messages(SimCore(scn, 2, 3), moves), delays)
        kinds = [(k, p[:2] if k == "rss" else p) for k, p in stream]
        assert kinds.index(("move", moves[3])) > kinds.index(("rss", [1.0, 0.0]))
        _deliver(core, stream)
        assert log.warnings == [] and core.transitions == 12
        for x, y in zip(_buffer(ref.buffer), _buffer(core.buffer)):
            np.testing.assert_array_equal(x, y)


def test_only_a_policy_that_learned_and_validates_no_worse_is_announced(tmp_path):
    """Issue 12 item 6: a checkpoint with 0 updates (before learning_starts) is not
    announced; after updates it is, unless its validation score is below that of the
    policy flying; with no new updates since the last announcement it is not again."""
    scn = dataclasses.replace(load_scenario("heterogeneous"), horizon=6)
    core = TrainerCore(_cfg(learning_starts=8, batch_size=4, updates_per_step=1.0), tmp_path,
                       resume=False)
    _fly(SimCore(scn, 0, 1), core, _moves(3))
    core.checkpoint()
    assert core.agent.updates == 0
    assert "no updates" in core.worth_announcing(flying=None)
    _fly(SimCore(scn, 1, 1), core, _moves(6, seed=1))
    assert core.agent.updates > 0
    core.flying_score = 1e9                   # a policy flying that nothing can beat
    assert "below that of the policy flying" in core.worth_announcing(flying=None)
    core.flying_score = -1e9
    assert core.worth_announcing(flying=None) is None
    assert core.flying_score == core.trainer.val_score     # the new one is now flying
    assert "no updates since the last" in core.worth_announcing(flying=None)


def test_the_shipped_policy_is_the_first_bar(tmp_path):
    """With ``flying='dpg'`` the first candidate is compared with the shipped policy's
    validation score, computed as Trainer.validate scores its own agent."""
    core = TrainerCore(_cfg(), tmp_path, resume=False)
    core.trainer.validate()
    shipped = core._score_of("dpg")
    assert np.isfinite(shipped)
    # the trainer's untrained agent is far below the shipped policy
    assert core.trainer.val_score < shipped


BAD_STARTS = [
    {"max_step": True}, {"max_step": 1e300}, {"max_step": -1.0}, {"max_step": "2"},
    {"horizon": True}, {"horizon": 0}, {"start": [10**400, 0]}, {"start": [True, 1.0]},
    {"start": [float("nan"), 1.0]}, {"area": [[0, 100]]}, {"area": [[0, "x"], [0, 1]]},
    {"area": [[5, 1], [0, 1]]}, {"area": [[0, float("inf")], [0, 1]]}, {"area": 7},
    {"area": [[0, 1e300], [0, 1]]}, {"area": [[0, True], [0, 1]]}, {"area": [[0, "5"], [0, 1]]},
]


@pytest.mark.parametrize("bad", BAD_STARTS, ids=lambda b: repr(b)[:24])
def test_trainer_and_policy_refuse_the_same_bad_start_events(tmp_path, bad):
    """One parse of the start event for both cores: what the policy refuses (a bool, a V
    beyond MAX_STEP_LIMIT, an int beyond the double range) the trainer refuses too, so
    both fly the same T, V and q_0."""
    from test_nodes_policy_core import _core
    trainer = TrainerCore(_cfg(), tmp_path / "t", resume=False)
    policy, _ = _core("hover")
    before = [(c.horizon, c.max_step) for c in (trainer, policy)]
    start_before = trainer.start.copy()
    event = {"event": "start", "episode": 0, "horizon": 75, "max_step": 2.0, **bad}
    for core in (trainer, policy):
        core.on_episode(dict(event))
    good = {k: v for k, v in event.items() if k not in bad}
    assert [(c.horizon, c.max_step) for c in (trainer, policy)] == [
        (good.get("horizon", h), good.get("max_step", v)) for h, v in before]
    if "start" in bad:
        assert np.array_equal(trainer.start, start_before) and policy._start is None
    square = ((0.0, 100.0), (0.0, 100.0))
    assert trainer.area == policy.factory.area == square
    for core in (trainer, policy):
        core.on_episode({**good, "area": [[-5, 295], [0, 50]]})
    assert trainer.area == policy.factory.area == ((-5.0, 295.0), (0.0, 50.0))


def test_a_refused_candidate_never_reaches_the_file_that_is_flown(tmp_path):
    """Found in a walkthrough: policy.safetensors was rewritten at every checkpoint, so a
    policy_node that restarted (or a trainer that resumed) flew a policy validation had
    refused (J 1.25 -> 0.21). It holds the last announced policy only, and a resumed run
    announces it again only if it still meets the bar."""
    from uav_rl_ros.learner.agent import load_agent

    scn = dataclasses.replace(load_scenario("heterogeneous"), horizon=6)
    cfg = _cfg(learning_starts=8, batch_size=4, updates_per_step=1.0)
    core = TrainerCore(cfg, tmp_path, resume=False)
    _fly(SimCore(scn, 0, 1), core, _moves(6))
    _fly(SimCore(scn, 1, 1), core, _moves(6, seed=1))
    core.checkpoint()
    core.flying_score = -1e9
    assert core.worth_announcing(flying=None) is None
    announced = core.publish_policy()
    first = load_agent(announced)[1]["updates"]
    _fly(SimCore(scn, 2, 1), core, _moves(6, seed=2))
    core.checkpoint()
    core.flying_score = 1e9                       # this candidate is refused ...
    assert "below that of the policy flying" in core.worth_announcing(flying=None)
    assert load_agent(announced)[1]["updates"] == first       # ... and the file is unchanged
    assert load_agent(tmp_path / "checkpoint.safetensors")[1]["updates"] > first
    # A restart announces the file again where it meets the bar, with that bar for later ones.
    again = TrainerCore(cfg, tmp_path, resume=True)
    path, why_not = again.resumed_policy(flying=None)
    assert path == announced and why_not is None and again.announced_updates == first
    assert again.flying_score == again._score_of(f"dpg:{announced}")
    # ... and not where the policy flying now scores better.
    again = TrainerCore(cfg, tmp_path, resume=True)
    again._score_of = lambda spec: 1.0 if spec == "dpg" else 0.5
    path, why_not = again.resumed_policy(flying="dpg")
    assert path is None and "scores 0.5 on validation, below the policy flying (1)" in why_not
    assert again.flying_score == 1.0
    assert TrainerCore(cfg, tmp_path / "fresh", resume=True).resumed_policy("dpg") == (None, None)
    # A candidate whose file cannot be written does not become the bar.
    _fly(SimCore(scn, 3, 1), core, _moves(6, seed=3))
    core.flying_score = -1e9
    before = (core.flying_score, core.announced_updates)

    def full_disk():
        raise OSError(28, "No space left on device")

    core.publish_policy = full_disk
    with pytest.raises(OSError):
        core.announce_candidate(flying=None)
    assert (core.flying_score, core.announced_updates) == before
    del core.publish_policy
    path, why_not = core.announce_candidate(flying=None)
    assert path == announced and why_not is None
    assert load_agent(announced)[1]["updates"] == core.agent.updates
