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

"""Throughput of the bag layer (uav_rl_ros.bag) on this machine.

Prints, as medians of ``--repeats`` runs:
- write: /uav/rss messages per second at K users (encode_rss + BagWriter.write), per
  chunk compression;
- read: /uav/rss messages per second read and decoded, one by one
  (Bag.messages + decode_rss) and in bulk (Bag.read_topics +
  decode_float64_multiarray_rows);
- versus other readers: read and decode every message of a tracking run of
  ``--compare-episodes`` (300 x 75 slots: about 91,000 messages) with ``read_topics`` and
  the bulk decoders, with the ``mcap`` library without decoding, with ``mcap_ros2``
  decoding, and with ``rosbags`` (``Reader`` + ``deserialize_cdr``): why the project keeps
  its own reader;
- tracking: the time read_tracking_run takes to load a run of ``--episodes`` x
  ``--horizon`` slots (rss, reward, pose, cmd_move, episode events and the per-episode
  truth metadata) into numpy arrays, plus the time to stack them as a replay buffer.

Usage: python bench/bench_bag.py [--messages N] [--episodes E] [--horizon T] [--users K]
"""

import json
from pathlib import Path
import statistics
import sys
import tempfile
import time

import numpy as np

# Run as a script from anywhere: make the repository's package importable.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from uav_rl_ros.cli import OneLineParser  # noqa: E402
from uav_rl_ros.bag import BagWriter, open_bag, read_tracking_run  # noqa: E402,I100
from uav_rl_ros.bag.cdr import (  # noqa: E402
    decode_float64_multiarray_rows, decode_float64_rows, decode_point_stamped_rows, decode_rss,
    decode_string, decode_twist_rows, encode_float64, encode_path, encode_point_stamped,
    encode_rss, encode_string, encode_twist)


def bench_write(path, n, k, compression):
    rss = np.random.default_rng(0).normal(-85, 6, (1024, k))
    start = time.perf_counter()
    with BagWriter(path, compression=compression, overwrite=True) as w:
        w.add_topic('/uav/rss', 'std_msgs/msg/Float64MultiArray')
        t0 = time.time_ns()
        for i in range(n):
            w.write('/uav/rss', encode_rss(i // 75, i % 75, rss[i & 1023]), t0 + i * 1000)
    return n / (time.perf_counter() - start)


def bench_read_each(path):
    start = time.perf_counter()
    n = 0
    with open_bag(path) as bag:
        for _, _, raw in bag.messages(['/uav/rss']):
            decode_rss(raw)
            n += 1
    return n / (time.perf_counter() - start)


def bench_read_bulk(path):
    start = time.perf_counter()
    with open_bag(path) as bag:
        data = bag.read_topics(['/uav/rss'])['/uav/rss']
        rows = decode_float64_multiarray_rows(data.payloads)
    return len(rows) / (time.perf_counter() - start)


def write_run(path, episodes, horizon, k, with_path, bag_dir=False):
    """Write a lockstep tracking run as sim_node and policy_node would produce it."""
    rng = np.random.default_rng(1)
    with BagWriter(path, overwrite=not bag_dir, bag_dir=bag_dir) as w:
        for name, ros_type, profile in [
                ('/uav/rss', 'std_msgs/msg/Float64MultiArray', 'reliable'),
                ('/uav/reward', 'std_msgs/msg/Float64', 'reliable'),
                ('/uav/pose', 'geometry_msgs/msg/PointStamped', 'reliable'),
                ('/uav/path', 'nav_msgs/msg/Path', 'latched'),
                ('/uav/cmd_move', 'geometry_msgs/msg/Twist', 'reliable'),
                ('/uav/episode', 'std_msgs/msg/String', 'latched')]:
            w.add_topic(name, ros_type, profile)
        t = time.time_ns()
        for ep in range(episodes):
            rss = rng.normal(-85, 6, (horizon + 1, k))
            moves = np.c_[rng.uniform(0, 30, horizon), rng.uniform(-np.pi, np.pi, horizon)]
            pose = np.cumsum(rng.normal(0, 10, (horizon + 1, 2)), axis=0)
            reward = rng.uniform(0, 20, horizon)
            users = rng.uniform(0, 1000, (k, 2)) + np.cumsum(
                rng.normal(0, 1, (horizon + 1, k, 2)), axis=0)
            head = {'episode': ep, 'slot': 0, 'horizon': horizon, 'num_users': k}
            w.write('/uav/episode', encode_string(json.dumps(
                {'event': 'start', **head, 'return': 0.0})), t)
            for s in range(horizon + 1):
                t += 1000
                if s:
                    w.write('/uav/reward', encode_float64(reward[s - 1]), t)
                w.write('/uav/pose', encode_point_stamped(pose[s, 0], pose[s, 1], 100.0,
                                                          stamp_ns=t), t + 1)
                if with_path:
                    w.write('/uav/path', encode_path(pose[:s + 1], stamp_ns=t), t + 2)
                w.write('/uav/rss', encode_rss(ep, s, rss[s]), t + 3)
                if s < horizon:
                    w.write('/uav/cmd_move', encode_twist(moves[s, 0], moves[s, 1]), t + 4)
            t += 1000
            w.write('/uav/episode', encode_string(json.dumps(
                {'event': 'end', **head, 'slot': horizon, 'return': float(reward.sum())})), t)
            t += 1000
            w.add_metadata(f'uav_rl_ros.episode.{ep}', {
                'scenario': json.dumps({'num_users': k, 'horizon': horizon}),
                'users': json.dumps(users.tolist()), 'powers': json.dumps([0.1] * k),
                'start': json.dumps([0.0, 0.0]), 'channel': json.dumps({'alpha': 2.2})})


TRACKING_ROWS = {  # topic -> bulk decoder of its payloads
    '/uav/rss': decode_float64_multiarray_rows, '/uav/reward': decode_float64_rows,
    '/uav/pose': decode_point_stamped_rows, '/uav/cmd_move': decode_twist_rows,
}


def read_ours(path):
    """Every message of the run, decoded: numeric topics in bulk, the rest one by one."""
    n = 0
    with open_bag(path) as bag:
        for topic, data in bag.read_topics().items():
            rows = TRACKING_ROWS.get(topic)
            if rows is not None:
                rows(data.payloads)
            else:
                [decode_string(p) for p in data.payloads]
            n += len(data.payloads)
    return n


def read_mcap(path):
    """Count the messages read by mcap's reader: every message's bytes, no decoding."""
    from mcap.reader import make_reader
    with open(path, 'rb') as f:
        return sum(1 for _ in make_reader(f).iter_messages())


def read_mcap_ros2(path):
    """mcap_ros2's decoder: every message as a Python object from the bag's schemas."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return sum(1 for _ in reader.iter_decoded_messages())


def read_rosbags(bag_dir):
    """Count the messages decoded by rosbags' rosbag2 Reader and its Jazzy type store."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    n = 0
    with Reader(bag_dir) as reader:
        for connection, _, raw in reader.messages():
            store.deserialize_cdr(raw, connection.msgtype)
            n += 1
    return n


def bench_readers(tmp, episodes, horizon, k, repeats):
    """Median seconds of each reader over one run written as a bag directory."""
    bag_dir = tmp / 'compare'
    write_run(bag_dir, episodes, horizon, k, False, bag_dir=True)
    mcap_file = bag_dir / 'compare_0.mcap'
    readers = [('read_topics + bulk decoders', read_ours, mcap_file),
               ('mcap, no decoding', read_mcap, mcap_file),
               ('mcap_ros2, decoded', read_mcap_ros2, mcap_file),
               ('rosbags, decoded', read_rosbags, bag_dir)]
    out = []
    for name, fn, target in readers:
        times, count = [], None
        for _ in range(repeats):
            start = time.perf_counter()
            count = fn(target)
            times.append(time.perf_counter() - start)
        out.append((name, count, statistics.median(times)))
    return out


def bench_tracking(path, episodes, horizon):
    start = time.perf_counter()
    eps = read_tracking_run(path)
    loaded = time.perf_counter() - start
    assert len(eps) == episodes and all(e.complete for e in eps)
    start = time.perf_counter()
    buffer = {
        'rss_db': np.concatenate([e.rss_db for e in eps]),
        'moves': np.concatenate([e.moves for e in eps]),
        'reward': np.concatenate([e.reward for e in eps]),
    }
    stacked = time.perf_counter() - start
    assert buffer['reward'].shape == (episodes * horizon,)
    return loaded, stacked


def main(argv=None):
    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument('--messages', type=int, default=200_000)
    parser.add_argument('--episodes', type=int, default=10_000)
    parser.add_argument('--horizon', type=int, default=75)
    parser.add_argument('--users', type=int, default=15)
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--compare-episodes', type=int, default=300,
                        help='episodes of the run the readers are compared on')
    parser.add_argument('--with-path', action='store_true',
                        help='also record /uav/path each slot (grows with the slot)')
    args = parser.parse_args(argv)
    med = statistics.median
    with tempfile.TemporaryDirectory(prefix='bench_bag_') as tmp:
        tmp = Path(tmp)
        print(f'/uav/rss at K={args.users}, {args.messages} messages, median of '
              f'{args.repeats}')
        for compression in ('zstd', 'lz4', 'none'):
            path = tmp / f'rss_{compression}.mcap'
            rates = [bench_write(path, args.messages, args.users, compression)
                     for _ in range(args.repeats)]
            size = path.stat().st_size
            each = med([bench_read_each(path) for _ in range(args.repeats)])
            bulk = med([bench_read_bulk(path) for _ in range(args.repeats)])
            print(f'  {compression:5s} write {med(rates):>10,.0f} msg/s   read+decode '
                  f'{each:>10,.0f} msg/s one by one, {bulk:>10,.0f} msg/s bulk   '
                  f'{size / args.messages:.0f} B/msg')
        results = bench_readers(tmp, args.compare_episodes, args.horizon, args.users,
                                args.repeats)
        print(f'read every message of a {args.compare_episodes} x {args.horizon}-slot run, '
              f'median of {args.repeats}')
        for name, count, seconds in results:
            print(f'  {name:28s} {count:>7,} messages {seconds * 1e3:>9,.0f} ms '
                  f'{count / seconds:>12,.0f} msg/s')
        slots = args.episodes * args.horizon
        run = tmp / 'run.mcap'
        start = time.perf_counter()
        write_run(run, args.episodes, args.horizon, args.users, args.with_path)
        written = time.perf_counter() - start
        print(f'tracking run: {args.episodes} episodes x {args.horizon} slots = {slots} '
              f'slots{" (with /uav/path)" if args.with_path else ""}, '
              f'{run.stat().st_size / 1e6:.0f} MB, written in {written:.1f} s')
        times = [bench_tracking(run, args.episodes, args.horizon)
                 for _ in range(args.repeats)]
        loaded = med(t[0] for t in times)
        stacked = med(t[1] for t in times)
        print(f'  read_tracking_run {loaded:.2f} s ({slots / loaded:,.0f} slots/s), '
              f'stacking rss_db/moves/reward {stacked:.3f} s')


if __name__ == '__main__':
    main()
