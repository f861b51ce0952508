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

"""The node API on the DDS backend inside one process (real Cyclone DDS, loopback):
callbacks in the spinning thread, timers, raw payloads, delivery order, latched QoS,
type checks and lifecycle."""

import threading
import time

import pytest

from uav_rl_ros import transport as tp
from uav_rl_ros.transport.testing import LOOPBACK_CYCLONEDDS_URI, claim_domain_id


@pytest.fixture
def nodes(monkeypatch):
    """make(name, args=None) -> node on a fresh domain; all shut down afterwards."""
    monkeypatch.setenv('CYCLONEDDS_URI', LOOPBACK_CYCLONEDDS_URI)
    monkeypatch.setenv('ROS_DOMAIN_ID', str(claim_domain_id()))
    made = []

    def make(name, args=None):
        node = tp.create_node(name, ['test'] + list(args or []), transport='dds')
        made.append(node)
        return node

    yield make
    for node in made:
        node.shutdown()


def _spin_until(node, cond, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not cond() and time.monotonic() < deadline:
        node.spin_once(0.05)
    return cond()


def test_messages_flow_and_callbacks_run_in_the_spinning_thread(nodes):
    node = nodes('a')
    Twist, V3 = tp.msg('geometry_msgs/msg/Twist'), tp.msg('geometry_msgs/Vector3')
    got, threads = [], set()

    def on_msg(m):
        got.append(m)
        threads.add(threading.get_ident())

    node.create_subscription('geometry_msgs/msg/Twist', 'cmd', on_msg, tp.RELIABLE)
    pub = node.create_publisher('geometry_msgs/msg/Twist', 'cmd', tp.RELIABLE)
    assert _spin_until(node, lambda: pub.get_subscription_count() == 1)
    pub.publish(Twist(linear=V3(x=1.5), angular=V3(z=-0.25)))
    assert _spin_until(node, lambda: got)
    assert (got[0].linear.x, got[0].angular.z) == (1.5, -0.25)
    assert threads == {threading.get_ident()}


def test_raw_subscription_and_publish_raw(nodes):
    node = nodes('rec')
    F64 = tp.msg('std_msgs/msg/Float64MultiArray')
    raws, decoded = [], []
    node.create_subscription('std_msgs/msg/Float64MultiArray', 'rss', raws.append,
                             tp.RELIABLE, raw=True)
    node.create_subscription('std_msgs/msg/Float64MultiArray', 'replay', decoded.append,
                             tp.RELIABLE)
    pub = node.create_publisher('std_msgs/msg/Float64MultiArray', 'rss', tp.RELIABLE)
    replay = node.create_publisher('std_msgs/msg/Float64MultiArray', 'replay', tp.RELIABLE)
    original = F64(data=[0.0, 3.0, -71.5, -80.25])
    pub.publish(original)
    assert _spin_until(node, lambda: raws)
    assert isinstance(raws[0], bytes) and raws[0].startswith(tp.serialize(original))
    assert tp.deserialize('std_msgs/msg/Float64MultiArray', raws[0]) == original
    replay.publish_raw(raws[0])
    assert _spin_until(node, lambda: decoded)
    assert decoded[0] == original
    with pytest.raises(ValueError):
        replay.publish_raw(b'\x07\x07\x00\x00')


def test_delivery_follows_publication_order_across_topics(nodes):
    sender, receiver = nodes('sender'), nodes('receiver')
    order = []
    F64 = tp.msg('std_msgs/msg/Float64')
    for topic in ('uav/reward', 'uav/pose_like'):
        receiver.create_subscription('std_msgs/msg/Float64', topic,
                                     lambda m, t=topic: order.append((t, m.data)), tp.RELIABLE)
    a = sender.create_publisher('std_msgs/msg/Float64', 'uav/reward', tp.RELIABLE)
    b = sender.create_publisher('std_msgs/msg/Float64', 'uav/pose_like', tp.RELIABLE)
    assert _spin_until(receiver, lambda: a.get_subscription_count() and b.get_subscription_count())
    expected = []
    for i in range(5):
        for pub, topic in ((b, 'uav/pose_like'), (a, 'uav/reward')):
            pub.publish(F64(data=float(i)))
            expected.append((topic, float(i)))
    assert _spin_until(receiver, lambda: len(order) == len(expected))
    assert order == expected


def test_latched_topic_reaches_late_subscriber(nodes):
    node = nodes('latch')
    String = tp.msg('std_msgs/msg/String')
    pub = node.create_publisher('std_msgs/msg/String', 'uav/episode', tp.LATCHED)
    pub.publish(String(data='old'))
    pub.publish(String(data='newest'))
    late = nodes('late')
    got = []
    late.create_subscription('std_msgs/msg/String', 'uav/episode', got.append, tp.LATCHED)
    assert _spin_until(late, lambda: got)
    late.spin_once(0.2)
    assert [m.data for m in got] == ['newest']


def test_timers_fire_in_spin_and_stop_when_cancelled(nodes):
    node = nodes('tick')
    calls = []
    timer = node.create_timer(0.01, lambda: calls.append(threading.get_ident()))
    assert _spin_until(node, lambda: len(calls) >= 3)
    assert set(calls) == {threading.get_ident()}
    timer.cancel()
    n = len(calls)
    node.spin_once(0.1)
    assert len(calls) == n and timer.is_canceled()


def test_names_remaps_and_namespace(nodes):
    node = nodes('sim_node', ['--ros-args', '-r', '__ns:=/uav2', '-r', 'uav/rss:=measured'])
    assert (node.name, node.namespace) == ('sim_node', '/uav2')
    assert node.resolve_topic('uav/rss') == '/uav2/measured'
    assert node.resolve_topic('/uav/rss') == '/uav/rss'
    assert node.resolve_topic('~/debug') == '/uav2/sim_node/debug'
    pub = node.create_publisher('std_msgs/msg/Float64MultiArray', 'uav/rss', tp.RELIABLE)
    assert pub.topic_name == '/uav2/measured'
    assert node.non_ros_args == ['test']


def test_log_lines_name_a_remapped_topic_as_the_user_named_it(nodes, capsys):
    """The cores' lines say the contract's names (/uav/rss ... holds NaN); under a remap or a
    namespace the user would look for /uav/rss in vain: the line says where it really is."""
    node = nodes('policy_node', ['--ros-args', '-r', '__ns:=/uav2', '-r', 'uav/rss:=measured'])
    node.create_subscription('std_msgs/msg/Float64MultiArray', 'uav/rss', lambda m: None,
                             tp.RELIABLE)
    node.create_publisher('geometry_msgs/msg/Twist', 'uav/cmd_move', tp.RELIABLE)
    node.create_publisher('std_msgs/msg/String', '/trainer/checkpoint', tp.RELIABLE)
    capsys.readouterr()
    node.logger.warning('/uav/rss (0, 3) holds NaN or inf: hovering')
    node.logger.warn_throttled('k', 60.0, '/uav/cmd_move: a bad move; /trainer/checkpoint, '
                               '/uav/rss_raw and /uav2/uav/rss are left as they are')
    err = capsys.readouterr().err
    assert '[uav2.policy_node]: /uav2/measured (0, 3) holds NaN or inf' in err
    assert ('/uav2/uav/cmd_move: a bad move; /trainer/checkpoint, /uav/rss_raw and '
            '/uav2/uav/rss are left') in err


def test_parameters_from_command_line(nodes, tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text('/uav2/sim_node:\n  ros__parameters:\n    horizon: 30\n    users: [1, 2]\n')
    node = nodes('sim_node', ['--ros-args', '-r', '__ns:=/uav2', '--params-file', str(f),
                              '-p', 'slot_rate:=4'])
    got = node.declare_parameters({'slot_rate': 10.0, 'horizon': 100, 'users': [0.0],
                                   'frame': 'map'})
    assert got == {'slot_rate': 4.0, 'horizon': 30, 'users': [1.0, 2.0], 'frame': 'map'}
    with pytest.raises(ValueError):
        node.declare_parameters({'horizon': 5})
    with pytest.raises(tp.ParameterError):
        node.declare_parameters({'other': 1.0}, validate=lambda v: 'other is wrong')


def test_type_errors_and_lifecycle(nodes):
    node = nodes('n')
    pub = node.create_publisher('std_msgs/msg/Float64', 'x', tp.SENSOR)
    with pytest.raises(TypeError):
        pub.publish(tp.msg('std_msgs/msg/String')(data='no'))
    with pytest.raises(tp.TransportError):
        node.create_publisher('std_msgs/msg/String', 'x', tp.RELIABLE)  # x is Float64 here
    with pytest.raises(tp.TransportError):
        tp.msg('sensor_msgs/msg/LaserScan')
    assert tp.SENSOR.best_effort() == tp.SENSOR and not tp.RELIABLE.best_effort().reliable
    assert tp.LATCHED.transient_local and tp.LATCHED.depth == 1
    node.shutdown()
    node.spin()  # returns at once on a shut-down node
    with pytest.raises(RuntimeError):
        node.create_publisher('std_msgs/msg/Float64', 'y', tp.RELIABLE)


def test_stamp_helpers_and_logger(nodes, capsys):
    node = nodes('log')
    t = tp.stamp(1_700_000_000_123_456_789)
    assert (t.sec, t.nanosec) == (1_700_000_000, 123_456_789)
    assert tp.stamp_to_ns(t) == 1_700_000_000_123_456_789
    assert abs(node.now_ns() - time.time_ns()) < 10**9 * 60
    capsys.readouterr()
    assert node.logger.warn_throttled('k', 60.0, 'first') is True
    assert node.logger.warn_throttled('k', 60.0, 'second') is False
    err = capsys.readouterr().err
    assert '[WARN]' in err and '[log]: first' in err and 'second' not in err
    assert tp.backend_name() == 'dds'
