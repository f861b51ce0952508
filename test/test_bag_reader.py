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

"""open_bag reads our bags, rosbags' bags, real ROS 2 bags and cut-short files."""

import logging
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from mcap.writer import Writer as McapWriter
import numpy as np
import pytest
from rosbags.interfaces import (
    Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
)
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosbags.typesys import get_typestore, Stores

from uav_rl_ros.bag import BagError, BagWriter, cdr, open_bag


TS = get_typestore(Stores.ROS2_JAZZY)
ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT / '..' / 'shared' / 'data' / 'rosbag2_mcap'

needs_shared = pytest.mark.skipif(not SHARED.exists(),
                                  reason=f'real ROS 2 bags not present at {SHARED}')


def _one_line_error(path, fn=open_bag):
    with pytest.raises(BagError) as info:
        fn(path)
    text = str(info.value)
    assert '\n' not in text and str(path) in text, text
    return text


def _qos(depth, reliability, durability):
    inf = QosTime(sec=9223372036, nsec=854775807)
    return Qos(history=QosHistory.KEEP_LAST, depth=depth, reliability=reliability,
               durability=durability, deadline=inf, lifespan=inf,
               liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=inf,
               avoid_ros_namespace_conventions=False)


def test_reads_a_bag_written_by_rosbags(tmp_path):
    bag = tmp_path / 'by_rosbags'
    rng = np.random.default_rng(0)
    written = []
    with RosbagsWriter(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        rel = _qos(10, QosReliability.RELIABLE, QosDurability.VOLATILE)
        latched = _qos(1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL)
        c_str = writer.add_connection('/uav/episode', 'std_msgs/msg/String', typestore=TS,
                                      offered_qos_profiles=[latched])
        c_imu = writer.add_connection('/imu', 'std_msgs/msg/Int32', typestore=TS,
                                      offered_qos_profiles=[rel])
        c_tw = writer.add_connection('/uav/cmd_move', 'geometry_msgs/msg/Twist', typestore=TS,
                                     offered_qos_profiles=[rel])
        for i in range(30):
            t = 10**18 + i * 10**7
            raw = cdr.encode_twist(rng.uniform(), rng.uniform())
            writer.write(c_tw, t, raw)
            written.append(('/uav/cmd_move', t, raw))
            if i % 10 == 0:
                raw = cdr.encode_string(f'event {i}')
                writer.write(c_str, t + 1, raw)
                written.append(('/uav/episode', t + 1, raw))
                raw = bytes(TS.serialize_cdr(TS.types['std_msgs/msg/Int32'](data=i),
                                             'std_msgs/msg/Int32'))
                writer.write(c_imu, t + 2, raw)
                written.append(('/imu', t + 2, raw))
    mcap_file = next(bag.glob('*.mcap'))
    for target in (bag, mcap_file):
        with open_bag(target) as ours:
            assert not ours.truncated
            assert {n: (t.type, t.count) for n, t in ours.topics.items()} == {
                '/uav/episode': ('std_msgs/msg/String', 3),
                '/imu': ('std_msgs/msg/Int32', 3),
                '/uav/cmd_move': ('geometry_msgs/msg/Twist', 30)}
            assert ours.topics['/uav/episode'].qos[0]['durability'] == 'transient_local'
            assert ours.topics['/imu'].type_hash == TS.hash_rihs01('std_msgs/msg/Int32')
            assert sorted(ours.messages(), key=lambda m: m[1]) == written
            data = ours.read_topics(['/uav/cmd_move'])['/uav/cmd_move']
            assert cdr.decode_twist_rows(data.payloads).shape == (30, 6)
            assert data.log_time.tolist() == [t for n, t, _ in written if n == '/uav/cmd_move']


REAL = {
    'talker.mcap': {'/topic': ('std_msgs/msg/String', 10),
                    '/rosout': ('rcl_interfaces/msg/Log', 10),
                    '/parameter_events': ('rcl_interfaces/msg/ParameterEvent', 0)},
    'only_topics.mcap': {'/parameter_events': ('rcl_interfaces/msg/ParameterEvent', 7)},
    'cdr_test_0.mcap': {'/test_topic': ('test_msgs/msg/BasicTypes', 3),
                        '/array_topic': ('test_msgs/msg/Arrays', 4)},
    'nav2_turtlebot.mcap': {'/odom': ('nav_msgs/msg/Odometry', 2639),
                            '/tf': ('tf2_msgs/msg/TFMessage', 5422),
                            '/tf_static': ('tf2_msgs/msg/TFMessage', 1),
                            '/amcl_pose': ('geometry_msgs/msg/PoseWithCovarianceStamped', 135)},
}


@needs_shared
@pytest.mark.parametrize('name', sorted(REAL))
def test_real_ros2_bags_open_and_list_their_topics(name):
    with open_bag(SHARED / name) as bag:
        assert not bag.truncated and bag.profile == 'ros2'
        got = {n: (t.type, t.count) for n, t in bag.topics.items()}
        for topic, want in REAL[name].items():
            assert got[topic] == want
        messages = list(bag.messages())
        assert len(messages) == bag.message_count == sum(t.count for t in bag.topics.values())
        bulk = bag.read_topics(None)
        for topic in bag.topics:
            mine = [(t, raw) for n, t, raw in messages if n == topic]
            data = bulk[topic]
            rows = data.payloads if isinstance(data.payloads, list) else \
                [row.tobytes() for row in data.payloads]
            assert list(zip(data.log_time.tolist(), rows)) == mine
        for topic, _, raw in messages[:200]:
            msgtype = bag.topics[topic].type
            if msgtype in TS.types:
                TS.deserialize_cdr(raw, msgtype)


@needs_shared
def test_real_bag_details():
    with open_bag(SHARED / 'talker.mcap') as bag:
        texts = [cdr.decode_string(raw) for _, _, raw in bag.messages(['/topic'])]
        assert len(texts) == 10 and all(t.startswith('Hello, world! ') for t in texts)
        assert bag.topics['/topic'].qos[0]['reliability'] == 'reliable'  # v8 integer enums
    with open_bag(SHARED / 'only_topics.mcap') as bag:
        names = [m.name for m in bag.metadata]
        assert names == ['rosbag2', 'rosbag2']
    with open_bag(SHARED / 'nav2_turtlebot.mcap') as bag:
        assert bag.topics['/odom'].qos[0]['history'] == 'keep_last'
        assert bag.topics['/odom'].type_hash == TS.hash_rihs01('nav_msgs/msg/Odometry')
        assert 'MSG: geometry_msgs/Pose' in bag.topics['/odom'].msgdef


def _mcap_bytes(tmp_path, profile='ros2', schema_encoding='ros2msg', messages=1):
    path = tmp_path / 'made.mcap'
    with open(path, 'wb') as fh:
        w = McapWriter(fh)
        w.start(profile=profile, library='test')
        sid = w.register_schema('std_msgs/msg/String', schema_encoding, b'string data\n')
        cid = w.register_channel('/chatter', 'cdr', sid)
        for i in range(messages):
            w.add_message(cid, i, cdr.encode_string(str(i)), i)
        w.finish()
    return path


def test_bad_inputs_raise_one_line_bag_errors(tmp_path):
    empty = tmp_path / 'empty.mcap'
    empty.write_bytes(b'')
    assert 'zero-length' in _one_line_error(empty)
    text = tmp_path / 'notes.mcap'
    text.write_text('hello, this is no bag\n' * 10)
    assert 'not an MCAP file' in _one_line_error(text)
    db3 = tmp_path / 'old.db3'
    db3.write_bytes(b'SQLite format 3\x00' + bytes(100))
    assert 'SQLite' in _one_line_error(db3)
    assert "profile ''" in _one_line_error(_mcap_bytes(tmp_path, profile=''))
    assert "'ros1'" in _one_line_error(_mcap_bytes(tmp_path, profile='ros1'))
    assert "schema encoding 'jsonschema'" in _one_line_error(
        _mcap_bytes(tmp_path, schema_encoding='jsonschema'))
    good = _mcap_bytes(tmp_path, messages=3).read_bytes()
    header_only = tmp_path / 'header_only.mcap'
    header_only.write_bytes(good[:40])
    assert 'truncated before any readable message' in _one_line_error(header_only)
    magic_only = tmp_path / 'magic.mcap'
    magic_only.write_bytes(good[:5])
    assert 'truncated before any readable message' in _one_line_error(magic_only)
    assert 'no such' in _one_line_error(tmp_path / 'missing.mcap')
    (tmp_path / 'emptydir').mkdir()
    assert 'neither metadata.yaml' in _one_line_error(tmp_path / 'emptydir')
    sqlite_bag = tmp_path / 'sqlite_bag'
    sqlite_bag.mkdir()
    (sqlite_bag / 'metadata.yaml').write_text(
        'rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: sqlite3\n'
        '  relative_file_paths: [x_0.db3]\n')
    assert "storage 'sqlite3'" in _one_line_error(sqlite_bag)
    with open_bag(_mcap_bytes(tmp_path, messages=2)) as bag:
        with pytest.raises(BagError, match='no topic /nope'):
            list(bag.messages(['/nope']))


def _reference_bag(path):
    """A bag with several chunks, metadata records and five topics."""
    rng = np.random.default_rng(5)
    with BagWriter(path, chunk_size=3000, flush_interval_s=None) as w:
        w.add_topic('/uav/rss', 'std_msgs/msg/Float64MultiArray')
        w.add_topic('/uav/reward', 'std_msgs/msg/Float64')
        w.add_topic('/uav/episode', 'std_msgs/msg/String', 'latched')
        for i in range(300):
            t = 10**9 + i * 10**6
            if i == 150:
                w.add_topic('/uav/cmd_move', 'geometry_msgs/msg/Twist')
                w.add_topic('/uav/path', 'nav_msgs/msg/Path', 'latched')
            if i % 50 == 0:
                w.write('/uav/episode', cdr.encode_string(f'{{"event": "start", "i": {i}}}'), t)
                w.add_metadata(f'uav_rl_ros.episode.{i // 50}', {'start': '[0, 0]'})
            w.write('/uav/rss', cdr.encode_rss(i // 50, i % 50, rng.normal(size=15)), t + 1)
            w.write('/uav/reward', cdr.encode_float64(float(i)), t + 2)
            if i >= 150:
                w.write('/uav/cmd_move', cdr.encode_twist(1.0, float(i)), t + 3)
                w.write('/uav/path', cdr.encode_path(rng.uniform(size=(i % 7, 3))), t + 4)
    with open_bag(path) as bag:
        return list(bag.messages())


def test_random_cuts_raise_nothing_but_bag_error(tmp_path):
    full = tmp_path / 'full.mcap'
    reference = _reference_bag(full)
    data = full.read_bytes()
    rng = np.random.default_rng(6)
    cuts = set(range(0, 80)) | set(rng.integers(0, len(data), 150).tolist())
    cuts |= {len(data) - k for k in (1, 7, 8, 9, 36, 37, 38, 100)} | {len(data)}
    cut_path = tmp_path / 'cut.mcap'
    opened = 0
    for cut in sorted(cuts):
        cut_path.write_bytes(data[:cut])
        try:
            with open_bag(cut_path) as bag:
                got = list(bag.messages())
                bag.read_topics(list(bag.topics))
                bag.metadata
                assert bag.truncated == (cut < len(data))
                assert len(got) == bag.message_count
        except BagError as err:
            assert '\n' not in str(err)
            continue
        opened += 1
        # What survives a cut is always a prefix of the whole recording.
        assert got == reference[:len(got)], cut
        assert got
    assert opened > len(cuts) // 2


def test_corrupted_bytes_raise_nothing_but_bag_error(tmp_path):
    full = tmp_path / 'full.mcap'
    _reference_bag(full)
    data = full.read_bytes()
    rng = np.random.default_rng(8)
    bad = tmp_path / 'bad.mcap'
    for _ in range(150):
        damaged = bytearray(data)
        for pos in rng.integers(0, len(data), rng.integers(1, 4)):
            damaged[pos] = int(rng.integers(0, 256))
        bad.write_bytes(bytes(damaged))
        try:
            with open_bag(bad) as bag:
                list(bag.messages())
                bag.read_topics(list(bag.topics))
                bag.metadata
        except BagError as err:
            assert '\n' not in str(err)


CHILD = r"""
import sys, time
sys.path.insert(0, sys.argv[2])
from uav_rl_ros.bag import BagWriter
from uav_rl_ros.bag.cdr import encode_float64
w = BagWriter(sys.argv[1])
w.add_topic('/uav/reward', 'std_msgs/msg/Float64')
i = 0
while True:
    w.write('/uav/reward', encode_float64(float(i)), time.time_ns())
    if i == 0:
        print('writing', flush=True)
    i += 1
    time.sleep(0.005)
"""


def test_sigkill_loses_at_most_about_a_second(tmp_path, caplog):
    path = tmp_path / 'killed.mcap'
    child = subprocess.Popen([sys.executable, '-c', CHILD, str(path), str(ROOT)],
                             stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == 'writing'
        time.sleep(2.0)
        killed_at = time.time_ns()
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        child.stdout.close()
    with caplog.at_level(logging.WARNING, logger='uav_rl_ros.bag'):
        bag = open_bag(path)
    with bag:
        assert bag.truncated
        assert any('truncated' in r.getMessage() for r in caplog.records)
        got = [(t, cdr.decode_float64(raw)) for _, t, raw in bag.messages()]
    values = [v for _, v in got]
    assert values == [float(i) for i in range(len(values))]
    assert got[-1][0] <= killed_at
    assert got[-1][0] >= killed_at - 1_000_000_000, 'lost more than 1 s of messages'


def test_bulk_read_equals_streaming_read(tmp_path):
    path = tmp_path / 'ref.mcap'
    reference = _reference_bag(path)
    with open_bag(path) as bag:
        assert bag._files[0].indexed()  # the fast path is the one under test
        data = bag.read_topics(list(bag.topics))
    merged = []
    for topic, td in data.items():
        rows = td.payloads if isinstance(td.payloads, list) else \
            [row.tobytes() for row in td.payloads]
        assert len(rows) == len(td.log_time) == len(td.publish_time)
        merged.extend(zip(td.order.tolist(), [topic] * len(rows), td.log_time.tolist(), rows))
    # The order keys put all topics back into file order.
    assert [(topic, t, raw) for _, topic, t, raw in sorted(merged)] == reference
    assert isinstance(data['/uav/rss'].payloads, np.ndarray)
    assert isinstance(data['/uav/path'].payloads, list)  # lengths differ


def test_a_bag_directory_cut_short_before_metadata_yaml(tmp_path):
    bag = tmp_path / 'live'
    writer = BagWriter(bag, bag_dir=True)
    try:
        writer.add_topic('/uav/reward', 'std_msgs/msg/Float64')
        for i in range(5):
            writer.write('/uav/reward', cdr.encode_float64(float(i)), i)
        writer.flush()
        with open_bag(bag) as live:
            assert live.truncated and live.files == [bag / 'live_0.mcap']
            assert [cdr.decode_float64(raw) for _, _, raw in live.messages()] == \
                [0.0, 1.0, 2.0, 3.0, 4.0]
    finally:
        writer.close()
    with open_bag(bag) as done:
        assert not done.truncated and done.topics['/uav/reward'].count == 5
