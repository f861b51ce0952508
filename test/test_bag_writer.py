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

"""BagWriter output is a rosbag2 Jazzy MCAP bag that rosbags and the mcap library read."""

from pathlib import Path
import threading
import time

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_typestore, Stores
import yaml

from uav_rl_ros.bag import BagError, BagWriter, cdr, msgdefs, open_bag, qos


TS = get_typestore(Stores.ROS2_JAZZY)
SHARED = Path(__file__).resolve().parents[1] / '..' / 'shared' / 'data' / 'rosbag2_mcap'

TOPICS = [
    ('/uav/cmd_move', 'geometry_msgs/msg/Twist', 'reliable'),
    ('/uav/rss', 'std_msgs/msg/Float64MultiArray', 'reliable'),
    ('/uav/reward', 'std_msgs/msg/Float64', 'reliable'),
    ('/uav/pose', 'geometry_msgs/msg/PointStamped', 'sensor'),
    ('/uav/path', 'nav_msgs/msg/Path', 'latched'),
    ('/users/markers', 'visualization_msgs/msg/MarkerArray', 'latched'),
    ('/uav/episode', 'std_msgs/msg/String', 'latched'),
]


def _sample_messages(n_slots=40, k=15, seed=0):
    """(topic, cdr, log_time, expected-values) covering every tracking type."""
    rng = np.random.default_rng(seed)
    out = []
    t = 1_700_000_000_000_000_000
    users = rng.uniform(0, 500, (k, 2))
    markers = [{'stamp_ns': t, 'frame_id': 'map', 'ns': 'users', 'id': i, 'type': 3,
                'position': (float(x), float(y), 0.0), 'scale': (5.0, 5.0, 1.0),
                'color': (1.0, 0.5, 0.0, 1.0)} for i, (x, y) in enumerate(users)]
    out.append(('/users/markers', cdr.encode_marker_array(markers), t, markers))
    out.append(('/uav/episode', cdr.encode_string('{"event": "start", "episode": 0}'), t + 1,
                '{"event": "start", "episode": 0}'))
    path = []
    for s in range(n_slots):
        t += 10_000_000
        pos = rng.uniform(0, 500, 2)
        path.append((pos[0], pos[1], 100.0))
        rss = rng.normal(-90, 6, k)
        if s:
            reward = float(rng.uniform(0, 20))
            out.append(('/uav/reward', cdr.encode_float64(reward), t, reward))
        out.append(('/uav/pose', cdr.encode_point_stamped(pos[0], pos[1], 100.0, stamp_ns=t),
                    t + 1, (t, pos[0], pos[1], 100.0)))
        out.append(('/uav/path', cdr.encode_path(path, stamp_ns=t), t + 2, list(path)))
        out.append(('/uav/rss', cdr.encode_rss(0, s, rss), t + 3, np.r_[0, s, rss]))
        z, theta = rng.uniform(0, 30), rng.uniform(-np.pi, np.pi)
        out.append(('/uav/cmd_move', cdr.encode_twist(z, theta), t + 4, (z, theta)))
    return out


def _write(path, messages, **kw):
    with BagWriter(path, **kw) as w:
        for name, ros_type, profile in TOPICS:
            w.add_topic(name, ros_type, profile)
        for topic, raw, log_time, _ in messages:
            w.write(topic, raw, log_time, publish_time_ns=log_time - 5)
    return w


def _check_rosbags_value(topic, msg, want):
    if topic == '/uav/rss':
        assert msg.layout.data_offset == 2
        assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == [('users', 15, 15)]
        np.testing.assert_array_equal(msg.data, want)
    elif topic == '/uav/cmd_move':
        assert (msg.linear.x, msg.angular.z) == want
        assert (msg.linear.y, msg.linear.z, msg.angular.x, msg.angular.y) == (0, 0, 0, 0)
    elif topic == '/uav/reward':
        assert msg.data == want
    elif topic == '/uav/pose':
        t, x, y, z = want
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == t
        assert msg.header.frame_id == 'map'
        assert (msg.point.x, msg.point.y, msg.point.z) == (x, y, z)
    elif topic == '/uav/path':
        assert [(p.pose.position.x, p.pose.position.y, p.pose.position.z)
                for p in msg.poses] == want
        assert all(p.pose.orientation.w == 1.0 for p in msg.poses)
    elif topic == '/users/markers':
        assert [(m.id, m.ns, m.pose.position.x, m.pose.position.y) for m in msg.markers] == \
            [(m['id'], m['ns'], m['position'][0], m['position'][1]) for m in want]
    elif topic == '/uav/episode':
        assert msg.data == want
    else:
        raise AssertionError(topic)


@pytest.mark.parametrize('compression', ['zstd', 'lz4', 'none'])
def test_mcap_file_reads_back_through_rosbags(tmp_path, compression):
    messages = _sample_messages()
    path = tmp_path / 'run.mcap'
    _write(path, messages, compression=compression, chunk_size=8192)
    with Reader(path) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert {name: c.msgtype for name, c in conns.items()} == \
            {name: t for name, t, _ in TOPICS}
        for name, _, profile in TOPICS:
            got = conns[name].ext.offered_qos_profiles[0]
            assert got.depth == qos.PROFILES[profile]['depth']
            assert got.reliability.name.lower() == qos.PROFILES[profile]['reliability']
            assert got.durability.name.lower() == qos.PROFILES[profile]['durability']
        got = [(c.topic, t, TS.deserialize_cdr(raw, c.msgtype)) for c, t, raw in
               reader.messages()]
    assert [(topic, t) for topic, t, _ in got] == [(m[0], m[2]) for m in messages]
    for (topic, _, msg), want in zip(got, messages):
        _check_rosbags_value(topic, msg, want[3])


def test_mcap_file_reads_back_through_mcap_ros2_with_crcs(tmp_path):
    messages = _sample_messages(n_slots=60)
    path = tmp_path / 'run.mcap'
    _write(path, messages, chunk_size=4096)
    with open(path, 'rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()], validate_crcs=True)
        header = reader.get_header()
        assert header.profile == 'ros2' and 'uav_rl_ros' in header.library
        summary = reader.get_summary()
        assert summary.statistics.message_count == len(messages)
        assert summary.statistics.chunk_count > 3
        for schema in summary.schemas.values():
            assert schema.encoding == 'ros2msg'
            assert schema.data.decode() == msgdefs.msgdef(schema.name)
        for channel in summary.channels.values():
            assert channel.message_encoding == 'cdr'
            schema = summary.schemas[channel.schema_id]
            assert channel.metadata['topic_type_hash'] == msgdefs.TYPE_HASHES[schema.name]
            assert set(channel.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
        decoded = list(reader.iter_decoded_messages(log_time_order=False))
        assert len(decoded) == len(messages)
        for (_, channel, message, value), want in zip(decoded, messages):
            assert (channel.topic, message.log_time, message.publish_time) == \
                (want[0], want[2], want[2] - 5)
            assert message.sequence == 0
            _check_rosbags_value(channel.topic, value, want[3])
        records = {m.name: m.metadata for m in reader.iter_metadata()}
    meta = yaml.safe_load(records['rosbag2']['serialized_metadata'])
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    assert meta['message_count'] == len(messages)
    assert meta['relative_file_paths'] == ['run.mcap']
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert counts['/uav/rss'] == 60 and counts['/uav/reward'] == 59
    first = meta['topics_with_message_count'][0]['topic_metadata']
    assert first['offered_qos_profiles'][0]['history'] == 'keep_last'
    assert first['type_description_hash'] == msgdefs.TYPE_HASHES[first['type']]
    assert meta['starting_time']['nanoseconds_since_epoch'] == messages[0][2]
    assert meta['duration']['nanoseconds'] == messages[-1][2] - messages[0][2]


def test_qos_text_is_yaml_cpp_dump_of_string_enums():
    text = qos.dump([qos.profile('reliable')])
    assert text == (
        '- history: keep_last\n  depth: 10\n  reliability: reliable\n  durability: volatile\n'
        '  deadline:\n    sec: 9223372036\n    nsec: 854775807\n'
        '  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n'
        '  liveliness: automatic\n'
        '  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n'
        '  avoid_ros_namespace_conventions: false')
    assert qos.parse(text) == [qos.profile('reliable')]
    two = qos.dump([qos.profile('sensor'), qos.profile('latched')])
    assert [p['reliability'] for p in qos.parse(two)] == ['best_effort', 'reliable']


def test_qos_text_equals_a_real_jazzy_bag():
    bag = SHARED / 'nav2_turtlebot.mcap'
    if not bag.exists():
        pytest.skip(f'real bags not present at {SHARED}')
    with open(bag, 'rb') as fh:
        channels = make_reader(fh).get_summary().channels.values()
        real = {c.topic: c.metadata['offered_qos_profiles'] for c in channels}
    # /odom: rclpy's default publisher; /amcl_pose: a latched keep-last-1 publisher.
    assert qos.dump([qos.profile('reliable')]) == real['/odom']
    assert qos.dump([qos.profile('latched')]) == real['/amcl_pose']


def test_bag_directory_reads_back_through_rosbags(tmp_path):
    messages = _sample_messages(n_slots=10)
    bag = tmp_path / 'run1'
    _write(bag, messages, bag_dir=True, custom_data={'scenario': 'demo'})
    assert sorted(p.name for p in bag.iterdir()) == ['metadata.yaml', 'run1_0.mcap']
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['ros_distro'] == 'jazzy'
    assert info['custom_data'] == {'scenario': 'demo'}
    assert info['files'][0]['message_count'] == len(messages)
    with Reader(bag) as reader:
        assert reader.message_count == len(messages)
        assert {c.topic: c.digest for c in reader.connections}['/uav/rss'] == \
            msgdefs.TYPE_HASHES['std_msgs/msg/Float64MultiArray']
        n = 0
        for (c, t, raw), want in zip(reader.messages(), messages):
            _check_rosbags_value(c.topic, TS.deserialize_cdr(raw, c.msgtype), want[3])
            n += 1
    assert n == len(messages)
    with open_bag(bag) as ours:
        assert ours.bag_metadata['version'] == 9
        assert ours.topics['/uav/rss'].count == 10


def _recording(path, messages, **kw):
    """A bag directory writer that has written `messages` and is still open."""
    w = BagWriter(path, bag_dir=True, flush_interval_s=0.05, **kw)
    for name, ros_type, profile in TOPICS:
        w.add_topic(name, ros_type, profile)
    for topic, raw, log_time, _ in messages:
        w.write(topic, raw, log_time)
    return w


def _metadata_once_it_counts(bag, n):
    """metadata.yaml's bag information once it counts n messages (a tick during the writes
    may have counted a part), or what it holds after 10 s."""
    def on_disk():
        path = bag / 'metadata.yaml'
        return (yaml.safe_load(path.read_text())['rosbag2_bagfile_information']
                if path.exists() else {})

    deadline = time.monotonic() + 10
    while on_disk().get('message_count') != n and time.monotonic() < deadline:
        time.sleep(0.02)
    return on_disk()


def test_a_bag_directory_has_its_metadata_while_recording(tmp_path):
    """A recorder killed with -9 left a bag directory without metadata.yaml, which `ros2 bag
    info` and `ros2 bag play` refuse; it is now rewritten at every timed flush, and counts
    what is on disk then."""
    messages = _sample_messages(n_slots=10)
    bag = tmp_path / 'live'
    w = _recording(bag, messages)
    try:
        info = _metadata_once_it_counts(bag, len(messages))
        assert info['message_count'] == len(messages) == info['files'][0]['message_count']
        assert info['relative_file_paths'] == ['live_0.mcap']
        counts = {t['topic_metadata']['name']: t['message_count']
                  for t in info['topics_with_message_count']}
        assert counts['/uav/rss'] == 10 and sum(counts.values()) == len(messages)
        with open_bag(bag) as b:                    # before close: truncated, but readable
            assert b.truncated and b.topics['/uav/rss'].count == 10
    finally:
        w.close()
    assert not (bag / 'metadata.yaml.tmp').exists()
    # Chunks that fill by size are flushed by write(), not by the timer: the same.
    full = tmp_path / 'full'
    w = _recording(full, messages, chunk_size=64)
    try:
        assert _metadata_once_it_counts(full, len(messages))['message_count'] == len(messages)
    finally:
        w.close()


AWKWARD = {'yes': 'no', 'colon': 'a: b # c', 'quote': "it's \"q\"", 'number': '1e-3',
           'null': 'null', 'tilde': '~', 'hex': '0x1F', 'empty': '', 'lines': 'one\ntwo\n',
           'tab': '\tx', 'unicode': 'caf\u00e9 \u2192 \u65e5', 'key with spaces': '- [x]',
           '-lead': '&anchor *ref !tag %p @a `b'}


def test_metadata_yaml_round_trips_awkward_strings(tmp_path):
    """metadata.yaml is what yaml.safe_dump writes: any string comes back as itself."""
    bag = tmp_path / 'odd'
    messages = _sample_messages(n_slots=2)
    _write(bag, messages, bag_dir=True, custom_data=AWKWARD)
    text = (bag / 'metadata.yaml').read_text(encoding='utf-8')
    info = yaml.safe_load(text)['rosbag2_bagfile_information']
    assert info['custom_data'] == AWKWARD
    with Reader(bag) as reader:
        assert reader.ros_distro == 'jazzy' and reader.message_count == len(messages)
    with open_bag(bag) as ours:
        assert ours.bag_metadata['custom_data'] == AWKWARD


def test_chunks_are_flushed_by_time_at_low_rates(tmp_path):
    path = tmp_path / 'slow.mcap'
    writer = BagWriter(path, flush_interval_s=0.2)
    try:
        writer.add_topic('/uav/reward', 'std_msgs/msg/Float64')
        writer.write('/uav/reward', cdr.encode_float64(1.0), 1)
        writer.write('/uav/reward', cdr.encode_float64(2.0), 2)
        # Before the first chunk lands the file holds no message: a BagError.
        deadline = time.monotonic() + 10
        values = None
        while values is None and time.monotonic() < deadline:
            try:
                with open_bag(path) as bag:
                    assert bag.truncated
                    values = [cdr.decode_float64(raw) for _, _, raw in bag.messages()]
            except BagError as err:
                assert 'truncated before any readable message' in str(err)
                time.sleep(0.05)
        assert values == [1.0, 2.0]
    finally:
        writer.close()
    with open_bag(path) as bag:
        assert not bag.truncated and bag.message_count == 2


def test_concurrent_writers_lose_nothing(tmp_path):
    path = tmp_path / 'threads.mcap'
    with BagWriter(path, chunk_size=2048) as writer:
        writer.add_topic('/uav/reward', 'std_msgs/msg/Float64')

        def work(base):
            for i in range(500):
                writer.write('/uav/reward', cdr.encode_float64(base + i), base + i)

        threads = [threading.Thread(target=work, args=(k * 1000,)) for k in range(4)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
    with open_bag(path) as bag:
        values = sorted(cdr.decode_float64(raw) for _, _, raw in bag.messages())
    assert values == sorted(float(k * 1000 + i) for k in range(4) for i in range(500))


def test_writer_errors_are_one_line_bag_errors(tmp_path):
    path = tmp_path / 'a.mcap'
    with BagWriter(path) as writer:
        writer.add_topic('/uav/rss', 'std_msgs/msg/Float64MultiArray')
        writer.add_topic('/uav/rss', 'std_msgs/msg/Float64MultiArray')  # same again is fine
        cases = [
            lambda: writer.write('/nope', b'\x00\x01\x00\x00', 1),
            lambda: writer.add_topic('/uav/rss', 'std_msgs/msg/String'),
            lambda: writer.add_topic('/x', 'sensor_msgs/msg/Image'),
            lambda: writer.add_topic('/y', 'std_msgs/msg/String', 'fast'),
            lambda: writer.add_metadata('m', {'k': 1}),
            lambda: writer.write('/uav/rss', cdr.encode_rss(0, 0, [1.0]), -5),
        ]
        for case in cases:
            with pytest.raises(BagError) as info:
                case()
            assert '\n' not in str(info.value) and str(path) in str(info.value)
        writer.add_topic('/img', 'sensor_msgs/msg/CompressedImage',
                         msgdef_text=msgdefs.msgdef('sensor_msgs/msg/CompressedImage'))
    with pytest.raises(BagError, match='exists'):
        BagWriter(path)
    BagWriter(path, overwrite=True).close()
    (tmp_path / 'dir').mkdir()
    with pytest.raises(BagError, match='exists'):
        BagWriter(tmp_path / 'dir', bag_dir=True)
    writer = BagWriter(tmp_path / 'b.mcap')
    writer.add_topic('/t', 'std_msgs/msg/String')
    writer.close()
    writer.close()
    with pytest.raises(BagError, match='closed'):
        writer.write('/t', cdr.encode_string('late'), 1)
