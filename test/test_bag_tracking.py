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

"""read_tracking_run turns a recorded run into per-episode arrays, tolerating damage."""

import json
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosbags.typesys import get_typestore, Stores

from uav_rl_ros.bag import BagError, BagWriter, cdr, NotATrackingRun, read_tracking_run


SHARED = Path(__file__).resolve().parents[1] / '..' / 'shared' / 'data' / 'rosbag2_mcap'
TOPICS = [('uav/rss', 'std_msgs/msg/Float64MultiArray', 'reliable'),
          ('uav/reward', 'std_msgs/msg/Float64', 'reliable'),
          ('uav/pose', 'geometry_msgs/msg/PointStamped', 'reliable'),
          ('uav/path', 'nav_msgs/msg/Path', 'latched'),
          ('uav/cmd_move', 'geometry_msgs/msg/Twist', 'reliable'),
          ('uav/episode', 'std_msgs/msg/String', 'latched')]


class Run:
    """Emits what sim_node and policy_node publish in a lockstep run, with the truth."""

    def __init__(self, sink, *, horizon=6, users=4, seed=0, ns=''):
        self.sink = sink          # sink(topic, cdr, log_time_ns, publish_time_ns)
        self.horizon = horizon
        self.k = users
        self.rng = np.random.default_rng(seed)
        self.ns = ns
        self.t = 1_700_000_000_000_000_000
        self.episodes = []

    def send(self, key, raw, log_delay=0):
        self.t += 1000
        self.sink(f'{self.ns}/{key}', raw, self.t + log_delay, self.t)

    def episode(self, ep, *, stop_after=None, metadata=None, skip=(), late=(), same=()):
        """``late``: slots whose move is answered twice more after the next rss (copies of a
        re-published rss); ``same``: slots whose move repeats the one before."""
        horizon, k, rng = self.horizon, self.k, self.rng
        truth = {'rss': rng.normal(-85, 5, (horizon + 1, k)), 'reward': rng.uniform(0, 9, horizon),
                 'moves': np.c_[rng.uniform(0, 30, horizon), rng.uniform(-3, 3, horizon)],
                 'pose': rng.uniform(0, 500, (horizon + 1, 2)),
                 'users': rng.uniform(0, 500, (horizon + 1, k, 2)), 'episode': ep}
        for t in same:
            truth['moves'][t] = truth['moves'][t - 1]
        event = {'episode': ep, 'slot': 0, 'horizon': horizon, 'num_users': k, 'return': 0.0}
        self.send('uav/episode', cdr.encode_string(json.dumps({'event': 'start', **event})))
        last = horizon if stop_after is None else stop_after
        for s in range(last + 1):
            if s and 'reward' not in skip:
                # A recorder may log the reward after the rss; publish time keeps order.
                self.send('uav/reward', cdr.encode_float64(truth['reward'][s - 1]),
                          log_delay=5000 if s == 2 else 0)
            x, y = truth['pose'][s]
            if 'pose' not in skip:
                self.send('uav/pose', cdr.encode_point_stamped(x, y, 100.0, stamp_ns=self.t))
            self.send('uav/path', cdr.encode_path(truth['pose'][:s + 1], stamp_ns=self.t))
            self.send('uav/rss', cdr.encode_rss(ep, s, truth['rss'][s]))
            if s - 1 in late:
                for _ in range(2):
                    self.send('uav/cmd_move', cdr.encode_twist(*truth['moves'][s - 1]))
            if s < horizon:
                z, theta = truth['moves'][s]
                self.send('uav/cmd_move', cdr.encode_twist(z, theta))
        if stop_after is None:
            end = {**event, 'slot': horizon, 'return': float(truth['reward'].sum())}
            self.send('uav/episode', cdr.encode_string(json.dumps({'event': 'end', **end})))
            if metadata is not None:
                metadata(f'uav_rl_ros.episode.{ep}', {
                    'scenario': json.dumps({'num_users': k, 'horizon': horizon}),
                    'users': json.dumps(truth['users'].tolist()),
                    'powers': json.dumps([0.1] * k), 'start': json.dumps([0.0, 0.0]),
                    'channel': json.dumps({'alpha': 2.2, 'sigma_db': 4.0})})
        self.episodes.append(truth)
        return truth


def _our_bag(path, ns=''):
    writer = BagWriter(path, chunk_size=4096)
    for key, ros_type, profile in TOPICS:
        writer.add_topic(f'{ns}/{key}', ros_type, profile)
    return writer


def _check(ep, truth, n=None):
    n = truth['rss'].shape[0] if n is None else n
    assert ep.episode == truth['episode']
    np.testing.assert_array_equal(ep.slot, np.arange(n))
    np.testing.assert_array_equal(ep.rss_db, truth['rss'][:n])
    np.testing.assert_array_equal(ep.reward, truth['reward'][:n - 1])
    np.testing.assert_array_equal(ep.moves, truth['moves'][:n - 1])
    np.testing.assert_array_equal(ep.pose, truth['pose'][:n])
    assert ep.rss_db.shape == (n, truth['rss'].shape[1]) and ep.moves.shape == (n - 1, 2)


def test_complete_and_partial_episodes_with_truth(tmp_path):
    path = tmp_path / 'run.mcap'
    with _our_bag(path) as w:
        run = Run(w.write)
        for ep in range(3):
            run.episode(ep, metadata=w.add_metadata)
        run.episode(3, stop_after=2, metadata=w.add_metadata)
    episodes = read_tracking_run(path)
    assert [e.episode for e in episodes] == [0, 1, 2, 3]
    assert [e.complete for e in episodes] == [True, True, True, False]
    assert episodes[3].partial and episodes[3].truth is None
    for ep, truth in zip(episodes, run.episodes):
        _check(ep, truth, None if ep.complete else 3)
    first = episodes[0]
    assert (first.horizon, first.num_users) == (6, 4)
    assert first.ret == pytest.approx(run.episodes[0]['reward'].sum())
    assert first.truth['users'].shape == (7, 4, 2)
    np.testing.assert_array_equal(first.truth['users'], run.episodes[0]['users'])
    assert first.truth['channel'] == {'alpha': 2.2, 'sigma_db': 4.0}
    assert first.truth['scenario']['horizon'] == 6
    np.testing.assert_array_equal(first.truth['powers'], [0.1] * 4)


def test_late_copies_of_a_move_are_not_read_as_the_next_slots(tmp_path):
    path = tmp_path / 'run.mcap'
    with _our_bag(path) as w:
        run = Run(w.write)
        run.episode(0, late=(1, 2), same=(3,))
    (ep,) = read_tracking_run(path)
    _check(ep, run.episodes[0])


def test_restarted_sim_reuses_episode_ids(tmp_path):
    path = tmp_path / 'restart.mcap'
    with _our_bag(path) as w:
        run = Run(w.write, seed=1)
        run.episode(0, metadata=w.add_metadata)
        run.episode(1, metadata=w.add_metadata)
        run.episode(0, metadata=w.add_metadata)  # sim_node restarted
    episodes = read_tracking_run(path)
    assert [e.episode for e in episodes] == [0, 1, 0]
    assert all(e.complete for e in episodes)
    for ep, truth in zip(episodes, run.episodes):
        _check(ep, truth)
        np.testing.assert_array_equal(ep.truth['users'], truth['users'])


def test_missing_pose_and_reward_read_as_nan_in_a_namespace(tmp_path):
    path = tmp_path / 'ns.mcap'
    with _our_bag(path, ns='/uav2') as w:
        run = Run(w.write, ns='/uav2', seed=2)
        run.episode(0, skip=('pose', 'reward'))
    (ep,) = read_tracking_run(path)
    assert np.isnan(ep.pose).all() and np.isnan(ep.reward).all()
    np.testing.assert_array_equal(ep.moves, run.episodes[0]['moves'])
    (same,) = read_tracking_run(path, namespace='uav2')
    np.testing.assert_array_equal(same.rss_db, ep.rss_db)
    with pytest.raises(NotATrackingRun):
        read_tracking_run(path, namespace='/uav3')


def test_a_run_recorded_by_rosbags_reads_the_same(tmp_path):
    typestore = get_typestore(Stores.ROS2_JAZZY)
    bag = tmp_path / 'rosbags_run'
    with RosbagsWriter(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {f'/{key}': writer.add_connection(f'/{key}', ros_type, typestore=typestore)
                 for key, ros_type, _ in TOPICS}
        run = Run(lambda topic, raw, log, pub: writer.write(conns[topic], log, raw), seed=3)
        run.episode(0)
        run.episode(1)
    episodes = read_tracking_run(bag)
    assert [e.complete for e in episodes] == [True, True]
    for ep, truth in zip(episodes, run.episodes):
        assert ep.episode == truth['episode']
        np.testing.assert_array_equal(ep.rss_db, truth['rss'])
        np.testing.assert_array_equal(ep.moves, truth['moves'])
        np.testing.assert_array_equal(ep.pose, truth['pose'])
        # rosbags keeps no separate publish time, so the late-logged reward of slot 2
        # sits after that slot's rss: slot 3's own reward wins there, slot 2 has none.
        assert np.isnan(ep.reward[1])
        np.testing.assert_array_equal(np.delete(ep.reward, 1), np.delete(truth['reward'], 1))


def test_cut_short_run_keeps_finished_episodes(tmp_path):
    path = tmp_path / 'run.mcap'
    with _our_bag(path) as w:
        run = Run(w.write, seed=4, horizon=40)
        for ep in range(4):
            run.episode(ep, metadata=w.add_metadata)
    data = path.read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:int(len(data) * 0.6)])
    episodes = read_tracking_run(cut)
    assert 1 <= len(episodes) <= 4
    assert all(e.complete for e in episodes[:-1]) and not episodes[-1].complete
    for ep, truth in zip(episodes, run.episodes):
        _check(ep, truth, len(ep.slot))


def test_other_bags_are_not_tracking_runs(tmp_path):
    path = tmp_path / 'chatter.mcap'
    with BagWriter(path) as w:
        w.add_topic('/chatter', 'std_msgs/msg/String')
        w.write('/chatter', cdr.encode_string('hi'), 1)
    with pytest.raises(NotATrackingRun) as info:
        read_tracking_run(path)
    assert isinstance(info.value, BagError)
    assert '/chatter (std_msgs/msg/String, 1)' in str(info.value)
    assert '\n' not in str(info.value)
    real = SHARED / 'nav2_turtlebot.mcap'
    if not real.exists():
        pytest.skip(f'real ROS 2 bags not present at {SHARED}')
    with pytest.raises(NotATrackingRun, match=r'/odom \(nav_msgs/msg/Odometry, 2639\)'):
        read_tracking_run(real)


def test_two_runs_in_one_bag_need_a_namespace(tmp_path):
    path = tmp_path / 'two.mcap'
    with BagWriter(path) as w:
        for ns in ('/a', '/b'):
            w.add_topic(f'{ns}/uav/rss', 'std_msgs/msg/Float64MultiArray')
            w.write(f'{ns}/uav/rss', cdr.encode_rss(0, 0, np.zeros(3)), 1)
    with pytest.raises(BagError, match='several tracking runs'):
        read_tracking_run(path)
    (ep,) = read_tracking_run(path, namespace='/b')
    assert ep.rss_db.shape == (1, 3) and not ep.complete


def test_events_logged_out_of_order_still_match(tmp_path):
    # Without publish times a recorder may log an episode event a little before the
    # last /uav/rss of the previous episode; the events must still be found.
    path = tmp_path / 'races.mcap'
    rng = np.random.default_rng(7)
    with BagWriter(path) as w:
        w.add_topic('/uav/rss', 'std_msgs/msg/Float64MultiArray')
        w.add_topic('/uav/episode', 'std_msgs/msg/String', 'latched')

        def event(kind, ep, t):
            w.write('/uav/episode', cdr.encode_string(json.dumps(
                {'event': kind, 'episode': ep, 'slot': 0, 'horizon': 2, 'num_users': 3,
                 'return': 1.5})), t)

        t = 1000
        event('start', 0, t)
        for ep in range(2):
            for s in range(3):
                t += 100
                w.write('/uav/rss', cdr.encode_rss(ep, s, rng.normal(size=3)), t)
            event('end', ep, t - 10)
            if ep == 0:
                event('start', 1, t - 5)
    episodes = read_tracking_run(path)
    got = [(e.episode, e.complete, e.ret) for e in episodes]
    assert got == [(0, True, 1.5), (1, True, 1.5)]
    assert np.isnan(episodes[0].reward).all() and episodes[0].reward.shape == (2,)


def test_moves_carried_by_the_rss_survive_a_lost_twist(tmp_path):
    """sim_node's rss carries the move flown into its slot: a Twist missing from the
    recording leaves its slot without a move when the Twists are matched by recording
    order, and nothing is missing when the moves are read by stamp."""
    import dataclasses

    from uav_rl_ros.scenarios import load_scenario

    from helpers.nodes import write_tracking_bag

    scn = dataclasses.replace(load_scenario('heterogeneous'), horizon=5)
    moves = [(0.5 + 0.1 * i, 0.3 * i) for i in range(10)]
    want = np.array(moves, float).reshape(2, 5, 2)
    old = read_tracking_run(write_tracking_bag(tmp_path / 'old.mcap', scn, 1, 2, moves,
                                               lost={4}))
    assert np.isnan(old[0].moves[4]).all() and np.allclose(old[0].moves[:4], want[0][:4])
    eps = read_tracking_run(write_tracking_bag(tmp_path / 'new.mcap', scn, 1, 2, moves,
                                               flown=True, lost={4}))
    assert [e.complete for e in eps] == [True, True]
    for ep, m in zip(eps, want):
        np.testing.assert_allclose(ep.moves, m, rtol=0, atol=1e-12)
    store = get_typestore(Stores.ROS2_JAZZY)     # an independent reader sees the layout
    from rosbags.rosbag2 import Reader
    with Reader(tmp_path / 'new.mcap') as r:
        for conn, _, raw in r.messages():
            if conn.topic == '/uav/rss':
                msg = store.deserialize_cdr(raw, conn.msgtype)
                assert msg.layout.data_offset == 4 and len(msg.data) == 4 + 15


@pytest.mark.parametrize('stray', [
    cdr.encode_float64_multiarray([]),                       # ros2 topic pub ... '{}'
    cdr.encode_float64_multiarray([1.0, 2.0, 3.0]),          # no [episode, slot] prefix
    cdr.encode_float64_multiarray([float('nan'), 0.0, -80.0], data_offset=2),
    b'\x00\x01\x00\x00garbage',                              # not CDR of the type at all
])
@pytest.mark.parametrize('first', [False, True])
def test_a_stray_rss_message_is_skipped_not_fatal(tmp_path, caplog, stray, first):
    # One malformed /uav/rss (a stray `ros2 topic pub`) made the whole bag unreadable: an
    # IndexError from uav-rl replay and trainer_node's logs_dir; first in the bag, its
    # layout decided how every other message was read.
    path = tmp_path / 'run.mcap'
    with _our_bag(path) as w:
        run = Run(w.write)
        if first:
            run.send('uav/rss', stray)
        run.episode(0, metadata=w.add_metadata)
        run.send('uav/rss', stray)
        run.episode(1, metadata=w.add_metadata)
    with caplog.at_level('WARNING', logger='uav_rl_ros.bag'):
        episodes = read_tracking_run(path)
    assert [e.episode for e in episodes] == [0, 1] and all(e.complete for e in episodes)
    for ep, truth in zip(episodes, run.episodes):
        _check(ep, truth)
    assert 'skipped' in caplog.text and '/uav/rss' in caplog.text
