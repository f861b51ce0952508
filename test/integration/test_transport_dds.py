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

"""The DDS backend between real OS processes, checked from the wire side with a plain
cyclonedds participant (the package's IDL types, pinned to rosbags' Jazzy ones in
test_transport_msgs, but not its transport): topic names, DDS type names, USER_DATA, QoS,
``ros_discovery_info`` and latched delivery."""

import json
import select
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from cyclonedds.builtin import (
    BuiltinDataReader, BuiltinTopicDcpsParticipant, BuiltinTopicDcpsPublication,
    BuiltinTopicDcpsSubscription)
from cyclonedds.domain import DomainParticipant
from cyclonedds.qos import Policy, Qos
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from helpers.nodes import node_env, wait_for, wire_types

from uav_rl_ros.transport.testing import LOOPBACK_CYCLONEDDS_URI, loopback_env

REPO = Path(__file__).resolve().parents[2]
TWIST_HASH = 'RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a'


# --- the wire types, by the names helpers.nodes gives them ---------------------------

_WIRE = wire_types()
WTwist, WString = _WIRE["Twist"], _WIRE["String"]
WParticipantInfo = _WIRE["ParticipantInfo"]


# --- node scripts run as separate processes -----------------------------------------

RESPONDER = textwrap.dedent('''
    import sys
    from uav_rl_ros import transport as tp

    def build(args):
        node = tp.create_node('responder', args)
        p = node.declare_parameters({'gain': 2.0})
        Twist, V3 = tp.msg('geometry_msgs/msg/Twist'), tp.msg('geometry_msgs/msg/Vector3')
        cmd = node.create_publisher('geometry_msgs/msg/Twist', 'cmd', tp.RELIABLE)
        status = node.create_publisher('std_msgs/msg/String', 'status', tp.LATCHED)
        status.publish(tp.msg('std_msgs/msg/String')(data='ready'))

        def on_rss(m):
            d, off = list(m.data), m.layout.data_offset
            cmd.publish(Twist(linear=V3(x=p['gain'] * sum(d[off:])), angular=V3(z=d[1])))

        node.create_subscription('std_msgs/msg/Float64MultiArray', 'rss', on_rss, tp.RELIABLE)
        print('READY', node.resolve_topic('cmd'), flush=True)
        return node

    sys.exit(tp.run_node(build, sys.argv))
''')

PINGER = textwrap.dedent('''
    import json, sys, time
    from uav_rl_ros import transport as tp

    node = tp.create_node('pinger', sys.argv)
    F64MA = tp.msg('std_msgs/msg/Float64MultiArray')
    Layout = tp.msg('std_msgs/msg/MultiArrayLayout')
    Dim = tp.msg('std_msgs/msg/MultiArrayDimension')
    replies = {}
    pub = node.create_publisher('std_msgs/msg/Float64MultiArray', 'rss', tp.RELIABLE)
    sub = node.create_subscription(
        'geometry_msgs/msg/Twist', 'cmd',
        lambda m: replies.setdefault(int(m.angular.z), (m.linear.x, m.angular.z)), tp.RELIABLE)
    deadline = time.monotonic() + 20
    while pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1:
        node.spin_once(0.05)
        assert time.monotonic() < deadline, 'no match'
    sent = []
    for slot in range(25):
        rss = [-90.0 + slot, -80.5, -70.25 * (slot % 3)]
        msg = F64MA(layout=Layout(dim=[Dim(label='users', size=3, stride=3)], data_offset=2),
                    data=[0.0, float(slot)] + rss)
        sent.append((slot, rss))
        # Seeing the match is not the far reader's being ready: on a loaded machine the
        # first sample could go before it was (volatile), so a slot unanswered for 2 s is
        # sent again; the replies are keyed by slot.
        again = 0.0
        while slot not in replies:
            if time.monotonic() >= again:
                pub.publish(msg)
                again = time.monotonic() + 2.0
            node.spin_once(0.1)
            assert time.monotonic() < deadline + 20, f'no reply to slot {slot}'
    print(json.dumps({'sent': sent, 'replies': [replies[k] for k in sorted(replies)]}), flush=True)
    node.shutdown()
''')


def _script(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def _start(script, args, env):
    return subprocess.Popen([sys.executable, script] + args, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=REPO)


def _read_line(proc, prefix, timeout=30.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.2)
        if ready:
            line = proc.stdout.readline()
            if line.startswith(prefix):
                return line.strip()
            if line == '' and proc.poll() is not None:
                break
    proc.kill()
    raise AssertionError(f'no {prefix!r} line; stderr: {proc.stderr.read()}')


def _stop(proc, sig=signal.SIGTERM):
    proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    return proc.returncode, err


@pytest.fixture
def wire(monkeypatch):
    """A plain cyclonedds participant on a fresh loopback domain: (participant, domain)."""
    env = loopback_env()
    monkeypatch.setenv('CYCLONEDDS_URI', LOOPBACK_CYCLONEDDS_URI)
    domain = int(env['ROS_DOMAIN_ID'])
    dp = DomainParticipant(domain)
    yield dp, domain
    del dp


def _reliable(*extra):
    return Qos(Policy.Reliability.Reliable(max_blocking_time=10**8),
               Policy.History.KeepLast(50), *extra)


def test_two_processes_exchange_twist_and_array(tmp_path, wire):
    dp, domain = wire
    env = node_env(domain)
    wire_cmd = DataReader(dp, Topic(dp, 'rt/cmd', WTwist), qos=_reliable())
    responder = _start(_script(tmp_path, 'responder.py', RESPONDER),
                       ['--ros-args', '-p', 'gain:=3'], env)
    try:
        assert _read_line(responder, 'READY').split() == ['READY', '/cmd']
        pinger = subprocess.run([sys.executable, _script(tmp_path, 'pinger.py', PINGER)],
                                capture_output=True, text=True, env=env, cwd=REPO, timeout=60)
        assert pinger.returncode == 0, pinger.stderr
        result = json.loads(pinger.stdout.strip().splitlines()[-1])
        assert len(result['replies']) == 25
        for (slot, rss), (x, z) in zip(result['sent'], result['replies']):
            assert x == pytest.approx(3.0 * sum(rss))  # gain from -p, int promoted
            assert z == slot
        seen = wait_for(lambda: wire_cmd.take(N=100), 15.0,
                        'a Twist on rt/cmd at the plain DDS reader')
        pairs = {(s.linear.x, s.angular.z) for s in seen}
        assert pairs <= {tuple(r) for r in result['replies']}
    finally:
        rc, err = _stop(responder)
    assert rc == 0 and 'Traceback' not in err, err
    assert 'transport: cyclonedds (ROS 2 wire compatible), domain %d' % domain in err


def _find(reader, pred):
    return next((s for s in reader.take(N=200) if pred(s)), None)


def test_wire_names_qos_and_discovery_info(tmp_path, wire):
    dp, domain = wire
    pubs = BuiltinDataReader(dp, BuiltinTopicDcpsPublication)
    subs = BuiltinDataReader(dp, BuiltinTopicDcpsSubscription)
    parts = BuiltinDataReader(dp, BuiltinTopicDcpsParticipant)
    latched_qos = Qos(Policy.Reliability.Reliable(max_blocking_time=10**8),
                      Policy.Durability.TransientLocal, Policy.History.KeepLast(1))
    info_reader = DataReader(dp, Topic(dp, 'ros_discovery_info', WParticipantInfo),
                             qos=latched_qos)
    responder = _start(_script(tmp_path, 'responder.py', RESPONDER),
                       ['--ros-args', '-r', '__ns:=/uav7', '-r', 'cmd:=cmd_remapped',
                        '-r', '__node:=resp2'], node_env(domain))
    try:
        assert _read_line(responder, 'READY').split() == ['READY', '/uav7/cmd_remapped']
        seen_pubs, seen_subs = {}, {}

        def collect():
            for s in pubs.take(N=200):
                seen_pubs[s.topic_name] = s
            for s in subs.take(N=200):
                seen_subs[s.topic_name] = s
            return {'rt/rosout', 'rt/parameter_events', 'rr/uav7/resp2/get_parametersReply'} \
                <= set(seen_pubs) and 'rq/uav7/resp2/get_parametersRequest' in seen_subs \
                and 'rt/uav7/cmd_remapped' in seen_pubs and 'rt/uav7/rss' in seen_subs \
                and 'rt/uav7/status' in seen_pubs

        wait_for(collect, 15.0, lambda: f'topics; seen: {sorted(seen_pubs)} {sorted(seen_subs)}')
        assert not {'rt/cmd', 'rt/uav7/cmd', 'rt/cmd_remapped'} & set(seen_pubs)
        cmd = seen_pubs['rt/uav7/cmd_remapped']
        assert cmd.type_name == 'geometry_msgs::msg::dds_::Twist_'
        assert cmd.qos[Policy.Userdata].data == f'typehash={TWIST_HASH};'.encode()
        assert cmd.qos[Policy.DataRepresentation].use_cdrv0_representation
        assert not cmd.qos[Policy.DataRepresentation].use_xcdrv2_representation
        assert cmd.qos[Policy.Reliability] != Policy.Reliability.BestEffort
        assert cmd.qos[Policy.Durability] == Policy.Durability.Volatile
        assert cmd.qos[Policy.History] == Policy.History.KeepLast(10)
        status = seen_pubs['rt/uav7/status']
        assert status.type_name == 'std_msgs::msg::dds_::String_'
        assert status.qos[Policy.Durability] == Policy.Durability.TransientLocal
        rss = seen_subs['rt/uav7/rss']
        assert rss.type_name == 'std_msgs::msg::dds_::Float64MultiArray_'

        participant = wait_for(lambda: _find(parts, lambda p: p.key == cmd.participant_key),
                               15.0, "the responder's participant")
        assert participant.qos[Policy.Userdata].data == b'enclave=/;'

        rosout, events = seen_pubs['rt/rosout'], seen_pubs['rt/parameter_events']
        expected = {cmd.key.bytes, status.key.bytes, rosout.key.bytes, events.key.bytes}

        def node_entry():
            # The newest entry that lists them all: the node re-publishes its entry as it
            # adds endpoints, and an earlier sample can still be in the reader.
            for sample in info_reader.take(N=50):
                for n in sample.node_entities_info_seq:
                    # cmd, status, /rosout, /parameter_events and 6 parameter services
                    if n.node_name == 'resp2' and len(n.writer_gid_seq) == 10 \
                            and expected <= {bytes(g.data) for g in n.writer_gid_seq} \
                            and rss.key.bytes in {bytes(g.data) for g in n.reader_gid_seq}:
                        return sample, n
            return None

        sample, entry = wait_for(node_entry, 15.0, 'node resp2 in ros_discovery_info, listing '
                                 'its cmd, status, /rosout, /parameter_events writers and rss '
                                 'reader')
        assert entry.node_namespace == '/uav7'
        assert bytes(sample.gid.data) == cmd.participant_key.bytes
        writer_gids = {bytes(g.data) for g in entry.writer_gid_seq}
        assert expected <= writer_gids
        assert rosout.type_name == 'rcl_interfaces::msg::dds_::Log_'
        assert rosout.qos[Policy.Durability] == Policy.Durability.TransientLocal
        readers = {bytes(g.data) for g in entry.reader_gid_seq}
        assert rss.key.bytes in readers and len(readers) == 1 + 6
        # A service as rmw_cyclonedds makes one: both endpoints share a serviceid.
        request = seen_subs['rq/uav7/resp2/get_parametersRequest']
        reply = seen_pubs['rr/uav7/resp2/get_parametersReply']
        assert request.type_name == 'rcl_interfaces::srv::dds_::GetParameters_Request_'
        assert reply.type_name == 'rcl_interfaces::srv::dds_::GetParameters_Response_'
        ids = [q.qos[Policy.Userdata].data.split(b';')[0] for q in (request, reply)]
        assert ids[0].startswith(b'serviceid=') and ids[0] == ids[1]
        assert request.key.bytes in readers and reply.key.bytes in writer_gids

        # Latched: a reader that joins now still gets the 'ready' sample.
        late = DataReader(dp, Topic(dp, 'rt/uav7/status', WString), qos=latched_qos)
        got = wait_for(lambda: late.take(N=5), 15.0, 'the latched status at a late reader')
        assert got[0].data == 'ready'
    finally:
        rc, err = _stop(responder, signal.SIGINT)
    assert rc == 0 and 'Traceback' not in err, err


NODE_WITH_CHECK = textwrap.dedent('''
    import sys
    from uav_rl_ros import transport as tp

    def positive(v):
        if v['slot_rate'] <= 0:
            return f"parameter 'slot_rate' = {v['slot_rate']}: must be > 0"

    def build(args):
        node = tp.create_node('checker', args)
        values = node.declare_parameters({'slot_rate': 10.0, 'name': 'x', 'k': 1},
                                         validate=positive)
        print('VALUES', values, flush=True)
        return node

    sys.exit(tp.run_node(build, sys.argv))
''')


@pytest.mark.parametrize('args, env_extra, fragments', [
    (['-p', 'slot_rate:=fast'], {}, ["'slot_rate'", "'fast'"]),
    (['-p', 'slot_rate:=-2'], {}, ["'slot_rate' = -2.0", 'must be > 0']),
    (['-p', 'k:=1.5'], {}, ["'k'", '1.5']),
    (['-p', 'name:=123'], {}, ["'name'", '123']),
    (['-p', 'slot_rate'], {}, ["'slot_rate'"]),
    (['--params-file', '/nonexistent/p.yaml'], {}, ['/nonexistent/p.yaml']),
    (['-r', '__ns:=no_slash'], {}, ["'__ns:=no_slash'"]),
    ([], {'UAV_RL_TRANSPORT': 'carrier_pigeon'}, ["'carrier_pigeon'"]),
    ([], {'ROS_DOMAIN_ID': 'seven'}, ["'seven'"]),
])
def test_user_errors_exit_2_with_one_line(tmp_path, args, env_extra, fragments):
    env = node_env()
    env.update(env_extra)
    proc = subprocess.run([sys.executable, _script(tmp_path, 'checker.py', NODE_WITH_CHECK),
                           '--ros-args'] + args, capture_output=True, text=True, env=env,
                          cwd=REPO, timeout=60)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip() and '[INFO]' not in ln]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1, proc.stderr
    assert 'Traceback' not in proc.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def test_params_file_and_validator_accept_good_values(tmp_path):
    params = tmp_path / 'p.yaml'
    params.write_text('/checker:\n  ros__parameters:\n    slot_rate: 20\n    name: sim\n')
    script = _script(tmp_path, 'checker.py', NODE_WITH_CHECK)
    proc = _start(script, ['--ros-args', '--params-file', str(params)],
                  node_env())
    line = _read_line(proc, 'VALUES')
    rc, err = _stop(proc, signal.SIGTERM)
    assert line == "VALUES {'slot_rate': 20.0, 'name': 'sim', 'k': 1}"
    assert rc == 0 and 'Traceback' not in err
