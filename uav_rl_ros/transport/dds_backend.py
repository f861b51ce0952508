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

"""Transport backend on the ``cyclonedds`` PyPI binding, speaking ROS 2 Jazzy's wire.

It follows rmw_cyclonedds' conventions: topics ``rt/<name>``, DDS type names
``pkg::msg::dds_::Name_``, XCDR1 payloads, ``typehash=RIHS01_...;`` in endpoint
USER_DATA, ``enclave=/;`` in participant USER_DATA and a ``ros_discovery_info`` sample
listing this process's nodes with their reader and writer GIDs, so ROS 2 tools on the
same network see the nodes and topics.

One DomainParticipant per process (domain ``ROS_DOMAIN_ID``, default 0). Each node has
its own WaitSet; ``spin`` blocks in it (woken by data, by the next timer deadline, or
every 50 ms to notice signals) and runs callbacks in the calling thread. Samples taken
in one wake-up are delivered in source-timestamp order across the node's topics.

Like an rclpy node, each node serves the rcl_interfaces parameter services
(``<node>/list_parameters``, ``get_parameters``, ``get_parameter_types``,
``set_parameters``, ``set_parameters_atomically``, ``describe_parameters``) in
rmw_cyclonedds' request/reply format, publishes its parameter changes on
/parameter_events and its log lines on /rosout, so ``ros2 param``, ``ros2 topic echo
/rosout`` and rqt work on it as on an rclpy node.
"""

import atexit
import os
import sys
import threading
import time

from cyclonedds.core import (
    GuardCondition, InstanceState, ReadCondition, SampleState, ViewState, WaitSet)
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy, Qos
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds._clayer import ddspy_take, ddspy_write

from ..wire import cdr, msgs
from .common import (
    ParameterError, ParameterStore, QoS, SEVERITY_LEVELS, StderrLogger, TransportError,
    check_parameter_defaults, domain_id_from_env, parameter_type, unknown_overrides)
from .common import shutdown_event as _shutdown
from .ros_args import parse_ros_args, validate_node_name

__all__ = ['DdsNode', 'message_class', 'serialize', 'deserialize', 'try_shutdown',
           'shutting_down', 'EXIT_EXCEPTIONS']

_ANY = SampleState.Any | ViewState.Any | InstanceState.Any
_TAKE_BATCH = 64
_MAX_WAIT_NS = 50_000_000      # wake at least this often so signals are noticed
_MAX_BLOCKING_NS = 1_000_000_000  # reliable write blocking bound (rmw uses infinity)
EXIT_EXCEPTIONS = (KeyboardInterrupt,)
# rcl's QoS for /rosout (rcl_qos_profile_rosout_default) and for /parameter_events and
# services (rmw_qos_profile_parameter_events / services).
ROSOUT_QOS = QoS(depth=1000, reliable=True, transient_local=True)
ROSOUT_LIFESPAN_NS = 10 * 10**9
"""rcl's 10 s /rosout lifespan. Without it the transient-local history keeps the last
1000 lines for late joiners: a node logging a line per episode grows by that history
for half an hour (sim_node at 50 Hz: +0.1 MB/min in the 10-minute soak)."""
PARAMETER_EVENTS_QOS = QoS(depth=1000, reliable=True, transient_local=False)
SERVICE_QOS = QoS(depth=10, reliable=True, transient_local=False)
_REPLY_WAIT_NS = 2_000_000_000   # how long a reply waits for the client's reader to match
_PARAMETER_SERVICES = (
    ('describe_parameters', 'rcl_interfaces/srv/DescribeParameters'),
    ('get_parameter_types', 'rcl_interfaces/srv/GetParameterTypes'),
    ('get_parameters', 'rcl_interfaces/srv/GetParameters'),
    ('list_parameters', 'rcl_interfaces/srv/ListParameters'),
    ('set_parameters', 'rcl_interfaces/srv/SetParameters'),
    ('set_parameters_atomically', 'rcl_interfaces/srv/SetParametersAtomically'),
)
_SIM_TIME_REASON = ('simulated time needs the rclpy transport; this node runs on the Cyclone '
                    'DDS binding (UAV_RL_TRANSPORT=dds or no rclpy)')


def message_class(ros_type: str) -> type:
    name = msgs.normalize_type_name(ros_type)
    try:
        return msgs.TYPES[name]
    except KeyError:
        raise TransportError(f'message type {ros_type!r} is not available on the DDS '
                             f'transport (known: {", ".join(sorted(msgs.TYPES))})') from None


def serialize(msg) -> bytes:
    return cdr.encode(msg)


def deserialize(ros_type: str, data: bytes):
    return cdr.decode(message_class(ros_type), data)


def shutting_down() -> bool:
    return _shutdown.is_set()


def _endpoint_qos(qos: QoS, ros_type: str, user_data: str = '',
                  lifespan_ns: int | None = None) -> Qos:
    """Build rmw_cyclonedds' create_readwrite_qos for the knobs QoS carries.

    ``user_data`` goes before the type hash (``serviceid=...;`` for service endpoints);
    ``lifespan_ns`` None is rmw's infinite lifespan.
    """
    policies = [
        Policy.History.KeepLast(qos.depth),
        (Policy.Reliability.Reliable(max_blocking_time=_MAX_BLOCKING_NS) if qos.reliable
         else Policy.Reliability.BestEffort),
        Policy.Durability.TransientLocal if qos.transient_local else Policy.Durability.Volatile,
        Policy.WriterDataLifecycle(autodispose=False),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    ]
    if qos.transient_local:
        # Cyclone keeps historical data per the durability service history.
        policies.append(Policy.DurabilityService(
            cleanup_delay=0, history=Policy.History.KeepLast(qos.depth),
            max_samples=-1, max_instances=-1, max_samples_per_instance=-1))
    type_hash = msgs.TYPE_HASHES.get(ros_type)
    if lifespan_ns is not None:
        policies.append(Policy.Lifespan(lifespan_ns))
    if type_hash:
        user_data += f'typehash={type_hash};'
    if user_data:
        policies.append(Policy.Userdata(user_data.encode()))
    return Qos(*policies)


def _delete(entity):
    """Delete a binding entity now (its __del__ is idempotent)."""
    if entity is not None:
        try:
            entity.__del__()
        except Exception:  # noqa: BLE001 -- best effort during teardown
            pass


class _Participant:
    """The process's DomainParticipant, its topics and the graph announcement."""

    def __init__(self, domain_id: int):
        self.domain_id = domain_id
        try:
            self.dp = DomainParticipant(domain_id, qos=Qos(Policy.Userdata(b'enclave=/;')))
        except Exception as exc:  # noqa: BLE001 -- report config problems in one line
            raise TransportError(f'cannot create a DDS participant in domain {domain_id}: '
                                 f'{exc} (check CYCLONEDDS_URI)') from None
        self.gid = self.dp.guid.bytes
        self.topics: dict[str, tuple[Topic, type]] = {}
        self.nodes: list['DdsNode'] = []
        self._services = 0
        info_type = 'rmw_dds_common/msg/ParticipantEntitiesInfo'
        info_topic = Topic(self.dp, 'ros_discovery_info', msgs.ParticipantEntitiesInfo)
        self.info_writer = DataWriter(self.dp, info_topic, qos=_endpoint_qos(
            QoS(depth=1, reliable=True, transient_local=True), info_type))

    def topic(self, dds_name: str, cls: type) -> Topic:
        known = self.topics.get(dds_name)
        if known is not None:
            if known[1] is not cls:
                raise TransportError(f'topic {dds_name[2:]!r} is already used with type '
                                     f'{msgs.ros_type_name(known[1])} in this process')
            return known[0]
        topic = Topic(self.dp, dds_name, cls)
        self.topics[dds_name] = (topic, cls)
        return topic

    def next_service_id(self) -> str:
        self._services += 1
        return '.'.join(f'{b:x}' for b in self.gid[:12]) + f'.{self._services:x}'

    def announce(self):
        """Publish ParticipantEntitiesInfo for all live nodes (what rmw does)."""
        info = msgs.ParticipantEntitiesInfo(
            gid=msgs.Gid(self.gid),
            node_entities_info_seq=[msgs.NodeEntitiesInfo(
                node_namespace=n.namespace, node_name=n.name,
                reader_gid_seq=[msgs.Gid(g) for g in n._reader_gids()],
                writer_gid_seq=[msgs.Gid(g) for g in n._writer_gids()]) for n in self.nodes])
        _write(self.info_writer._ref, cdr.encode(info))

    def close(self):
        _delete(self.info_writer)
        _delete(self.dp)


_participant: _Participant | None = None
_participant_lock = threading.Lock()


def _get_participant() -> _Participant:
    global _participant
    with _participant_lock:
        if _participant is None:
            _participant = _Participant(domain_id_from_env())
        return _participant


def _release_participant(part: _Participant):
    """Delete the participant once its last node is gone (rmw does the same)."""
    global _participant
    with _participant_lock:
        if part.nodes or _participant is not part:
            return
        _participant = None
    part.close()


def try_shutdown():
    """Shut down every node still alive (the participant goes with the last one)."""
    part = _participant
    if part is not None:
        for node in list(part.nodes):
            node.shutdown()


atexit.register(try_shutdown)


def _write(writer_ref: int, data: bytes):
    # The binding pads payloads to a multiple of 4 bytes (the DDSI serdata does the
    # same); padding after the last field is ignored by every CDR reader.
    pad = (-len(data)) & 3
    if pad:
        data += bytes(pad)
    ret = ddspy_write(writer_ref, data)
    if ret < 0:
        raise TransportError(f'DDS write failed with code {ret}')


class DdsPublisher:
    """Writer for one topic; ``publish(msg)`` or ``publish_raw(cdr_bytes)``."""

    def __init__(self, node: 'DdsNode', ros_type: str, topic: str, qos: QoS,
                 lifespan_ns: int | None = None):
        self.ros_type = msgs.normalize_type_name(ros_type)
        self.msg_type = message_class(self.ros_type)
        self.topic_name = node.resolve_topic(topic)
        self.qos = qos
        part = node._part
        dds_topic = part.topic('rt' + self.topic_name, self.msg_type)
        self._writer = DataWriter(part.dp, dds_topic, qos=_endpoint_qos(
            qos, self.ros_type, lifespan_ns=lifespan_ns))
        self._ref = self._writer._ref
        self.gid = self._writer.guid.bytes

    def publish(self, msg):
        if type(msg) is not self.msg_type:
            raise TypeError(f'{self.topic_name} publishes {self.ros_type}, '
                            f'got {type(msg).__name__}')
        _write(self._ref, cdr.encode(msg))

    def publish_raw(self, data: bytes):
        """Publish an already serialised CDR payload (4-byte header included)."""
        data = bytes(data)
        if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
            raise ValueError(f'{self.topic_name}: not an XCDR1 payload '
                             f'(header {data[:4].hex()})')
        _write(self._ref, data)

    def get_subscription_count(self) -> int:
        return len(self._writer.get_matched_subscriptions())

    def _close(self):
        _delete(self._writer)


class DdsSubscription:
    def __init__(self, node: 'DdsNode', ros_type: str, topic: str, callback, qos: QoS,
                 raw: bool, stamped: bool = False):
        self.ros_type = msgs.normalize_type_name(ros_type)
        self.msg_type = message_class(self.ros_type)
        self.topic_name = node.resolve_topic(topic)
        self.callback = callback
        self.qos = qos
        self.raw = raw
        self.stamped = stamped
        part = node._part
        dds_topic = part.topic('rt' + self.topic_name, self.msg_type)
        self._reader = DataReader(part.dp, dds_topic, qos=_endpoint_qos(qos, self.ros_type))
        self._ref = self._reader._ref
        self._condition = ReadCondition(
            self._reader, SampleState.NotRead | ViewState.Any | InstanceState.Any)
        self.gid = self._reader.guid.bytes

    def get_publisher_count(self) -> int:
        return len(self._reader.get_matched_publications())

    def _take(self):
        """All valid samples now in the reader: [(source_timestamp, payload)]."""
        out = []
        while True:
            batch = ddspy_take(self._ref, _ANY, _TAKE_BATCH)
            if isinstance(batch, int):
                raise TransportError(f'DDS take on {self.topic_name} failed with code {batch}')
            for data, info in batch:
                if info.valid_data:
                    out.append((info.source_timestamp, data))
            if len(batch) < _TAKE_BATCH:
                return out

    def _close(self):
        _delete(self._condition)
        _delete(self._reader)


class DdsTimer:
    """Periodic callback driven by the owning node's spin loop (monotonic clock)."""

    def __init__(self, period_s: float, callback):
        if not period_s > 0:
            raise ValueError(f'timer period must be > 0 s, got {period_s!r}')
        self.timer_period_ns = int(round(period_s * 1e9))
        self.callback = callback
        self._next_ns = time.monotonic_ns() + self.timer_period_ns
        self._canceled = False

    def cancel(self):
        self._canceled = True

    def is_canceled(self) -> bool:
        return self._canceled

    def reset(self):
        self._canceled = False
        self._next_ns = time.monotonic_ns() + self.timer_period_ns

    def _due(self, now: int) -> bool:
        if self._canceled or now < self._next_ns:
            return False
        # Skip missed periods rather than firing a burst (rcl does the same).
        missed = (now - self._next_ns) // self.timer_period_ns + 1
        self._next_ns += missed * self.timer_period_ns
        return True


def _user_data(endpoint, key: str):
    """Return the ``key=value;`` entry of a discovered endpoint's USER_DATA, or None."""
    for policy in endpoint.qos if endpoint is not None else ():
        if isinstance(policy, Policy.Userdata):
            for entry in bytes(policy.data).decode('utf-8', 'replace').split(';'):
                name, _, value = entry.partition('=')
                if name == key:
                    return value
    return None


class DdsService:
    """A service server in rmw_cyclonedds' format.

    Requests come on ``rq<name>Request``, replies go on ``rr<name>Reply``, each sample
    the request header (client id, sequence number) followed by the request or reply
    fields. ``handler(request)`` returns the reply (header fields are copied from the
    request).
    """

    def __init__(self, node: 'DdsNode', srv_type: str, name: str, handler):
        self.srv_type = srv_type
        self.name = name
        self.handler = handler
        self.request_type, self.reply_type = msgs.SERVICES[srv_type]
        part = node._part
        # rmw puts one id per service in the USER_DATA of both its endpoints, so that
        # clients can tell which reply writer belongs to which request reader.
        user_data = f'serviceid={part.next_service_id()};'
        self._reader = DataReader(part.dp, part.topic(f'rq{name}Request', self.request_type),
                                  qos=_endpoint_qos(SERVICE_QOS, '', user_data))
        self.gid = self._reader.guid.bytes
        self._writer = DataWriter(part.dp, part.topic(f'rr{name}Reply', self.reply_type),
                                  qos=_endpoint_qos(SERVICE_QOS, '', user_data))
        self._ref = self._reader._ref
        self.writer_gid = self._writer.guid.bytes
        self._condition = ReadCondition(
            self._reader, SampleState.NotRead | ViewState.Any | InstanceState.Any)
        self._waiting = []   # (deadline, client id, reply payload) for unmatched clients

    def _take(self):
        batch = ddspy_take(self._ref, _ANY, _TAKE_BATCH)
        return [] if isinstance(batch, int) else [(d, i) for d, i in batch if i.valid_data]

    def _client_id(self, publication_handle):
        try:
            return _user_data(self._reader.get_matched_publication_data(publication_handle),
                              'clientid')
        except Exception:  # noqa: BLE001 -- a writer gone in the meantime
            return None

    def _client_reader_matched(self, client_id) -> bool:
        if client_id is None:          # a client without an id: rmw assumes all is well
            return True
        for handle in self._writer.get_matched_subscriptions():
            try:
                found = _user_data(self._writer.get_matched_subscription_data(handle),
                                   'clientid')
            except Exception:  # noqa: BLE001 -- a reader gone in the meantime
                continue
            if found == client_id:
                return True
        return False

    def handle(self, logger) -> int:
        """Answer every request waiting; returns how many were handled."""
        handled = 0
        for data, info in self._take():
            try:
                request = cdr.decode(self.request_type, data)
                reply = self.handler(request)
            except Exception as exc:  # noqa: BLE001 -- a bad request must not stop the node
                logger.warn_throttled(f'service:{self.name}', 5.0,
                                      f'{self.name}: bad request ({type(exc).__name__}: {exc})')
                continue
            reply.client_guid = request.client_guid
            reply.sequence_number = request.sequence_number
            payload = cdr.encode(reply)
            client = self._client_id(info.publication_handle)
            self._waiting.append((time.monotonic_ns() + _REPLY_WAIT_NS, client, payload))
            handled += 1
        self.flush()
        return handled

    def flush(self):
        """Send the replies whose client reader is matched; drop those too old."""
        now = time.monotonic_ns()
        keep = []
        for deadline, client, payload in self._waiting:
            if self._client_reader_matched(client):
                _write(self._writer._ref, payload)
            elif now < deadline:
                keep.append((deadline, client, payload))
        self._waiting = keep

    def _close(self):
        _delete(self._condition)
        _delete(self._reader)
        _delete(self._writer)


class DdsLogger(StderrLogger):
    """Logger: rcutils' console format on stderr, and /rosout.

    Every line that passes the level also goes to /rosout as rcl_interfaces/msg/Log
    (with the caller's file, function and line).
    """

    def __init__(self, name: str, level, publish):
        super().__init__(name, level)
        self._publish = publish

    def _emit(self, severity: str, msg: str):
        if SEVERITY_LEVELS[severity] < self.level:
            return
        super()._emit(severity, msg)
        frame = sys._getframe(1)
        here = (os.path.realpath(__file__), os.path.realpath(
            os.path.join(os.path.dirname(__file__), 'common.py')))
        while frame is not None and os.path.realpath(frame.f_code.co_filename) in here:
            frame = frame.f_back
        where = (frame.f_code.co_filename, frame.f_code.co_name, frame.f_lineno) if frame \
            else ('', '', 0)
        try:
            self._publish(SEVERITY_LEVELS[severity], msg, *where)
        except Exception:  # noqa: BLE001 -- logging must never take a node down
            pass


def _reply(service: str) -> type:
    return msgs.service_class(service, 'Response')


def _to_value(value) -> 'msgs.ParameterValue':
    """Wrap a plain parameter value as rcl_interfaces/msg/ParameterValue."""
    kind = parameter_type(value)
    field_name = {1: 'bool_value', 2: 'integer_value', 3: 'double_value', 4: 'string_value',
                  6: 'bool_array_value', 7: 'integer_array_value',
                  8: 'double_array_value', 9: 'string_array_value'}[kind]
    return msgs.ParameterValue(type=kind, **{field_name: list(value) if kind > 5 else value})


def _from_value(v: 'msgs.ParameterValue'):
    """rcl_interfaces/msg/ParameterValue as a plain value; ParameterError if not set."""
    fields = {1: 'bool_value', 2: 'integer_value', 3: 'double_value', 4: 'string_value',
              5: 'byte_array_value', 6: 'bool_array_value', 7: 'integer_array_value',
              8: 'double_array_value', 9: 'string_array_value'}
    if v.type not in fields:
        raise ParameterError('a declared parameter cannot be unset')
    value = getattr(v, fields[v.type])
    return list(value) if v.type >= 5 else value


class DdsNode:
    """A ROS node on the DDS transport. Use ``transport.create_node`` to make one."""

    transport_name = 'dds'

    def __init__(self, name: str, args: list[str] | None = None, namespace: str = ''):
        argv = sys.argv if args is None else args
        self.ros_args = parse_ros_args(argv)
        base = validate_node_name(name)
        self.name = self.ros_args.node_name(base)
        self.namespace = self.ros_args.node_namespace(base, namespace)
        self.fully_qualified_name = (f'/{self.name}' if self.namespace == '/'
                                     else f'{self.namespace}/{self.name}')
        self.non_ros_args = list(self.ros_args.non_ros_args)
        logger_name = (self.name if self.namespace == '/'
                       else self.namespace[1:].replace('/', '.') + '.' + self.name)
        level = (self.ros_args.logger_levels.get(logger_name)
                 or self.ros_args.node_log_level(self.name))
        self.logger_name = logger_name
        self._pubs: list[DdsPublisher] = []
        self._subs: list[DdsSubscription] = []
        self._timers: list[DdsTimer] = []
        self._services: list[DdsService] = []
        self._alive = True
        self._part = _get_participant()
        self._waitset = WaitSet(self._part.dp)
        self._wake = GuardCondition(self._part.dp)
        self._waitset.attach(self._wake)
        self._part.nodes.append(self)
        # What every rclpy node has: /rosout, /parameter_events, the parameter services.
        self._rosout = self._add_publisher('rcl_interfaces/msg/Log', '/rosout', ROSOUT_QOS,
                                           ROSOUT_LIFESPAN_NS)
        self._parameter_events = self._add_publisher(
            'rcl_interfaces/msg/ParameterEvent', '/parameter_events', PARAMETER_EVENTS_QOS)
        self.logger = DdsLogger(logger_name, level, self._publish_log)
        self._params = ParameterStore()
        self._sim_time_reason = _SIM_TIME_REASON
        # Checked when the node declares its own parameters (after refuse_sim_time).
        self._params.declare({'use_sim_time': False},
                             self.ros_args.parameter_overrides(self.fully_qualified_name),
                             self._check_sim_time, ('use_sim_time',), validate_now=False)
        for name, srv_type in _PARAMETER_SERVICES:
            service = DdsService(self, srv_type, f'{self.fully_qualified_name}/{name}',
                                 getattr(self, f'_srv_{name}'))
            self._services.append(service)
            self._waitset.attach(service._condition)
        self._part.announce()
        self.logger.info(f'transport: cyclonedds (ROS 2 wire compatible), domain '
                         f'{self._part.domain_id}')

    # --- parameters ------------------------------------------------------------------

    def declare_parameters(self, defaults: dict, validate=None, live=(), on_change=None,
                           descriptions=None) -> dict:
        """Declare, type and validate ``defaults`` (name -> default).

        Names in ``live`` may be set while running (``on_change(changed)`` applies
        them), the others are read-only. Returns the values in force.
        """
        return self._declare(defaults, validate, live, on_change, descriptions)

    def _declare(self, defaults, validate, live, on_change, descriptions):
        problem = self._check_sim_time(self._params.values)
        if problem:
            raise ParameterError(problem)
        defaults = {k: list(v) if isinstance(v, tuple) else v for k, v in defaults.items()}
        check_parameter_defaults(defaults)
        overrides = self.ros_args.parameter_overrides(self.fully_qualified_name)
        values = self._params.declare(defaults, overrides, validate, live, on_change,
                                      descriptions)
        self._parameter_event(new=values)
        return dict(values)

    def refuse_sim_time(self, reason: str):
        """Refuse ``use_sim_time`` true (now and when set): this node owns time."""
        self._sim_time_reason = reason

    def unknown_overrides(self) -> list[str]:
        """Parameters given on the command line or in a params file that were never declared."""
        given = self.ros_args.addressed_names(self.fully_qualified_name)
        return unknown_overrides(given, self._params.defaults)

    def _check_sim_time(self, values):
        if values['use_sim_time']:
            return f"parameter 'use_sim_time' = True: {self._sim_time_reason}"
        return None

    def _parameter_event(self, new=None, changed=None):
        def params(values):
            return [msgs.Parameter(name=n, value=_to_value(v)) for n, v in (values or {}).items()]
        ns = self.now_ns()
        try:
            self._parameter_events.publish(msgs.ParameterEvent(
                stamp=msgs.Time(sec=ns // 10**9, nanosec=ns % 10**9),
                node=self.fully_qualified_name, new_parameters=params(new),
                changed_parameters=params(changed)))
        except TransportError:  # noqa: PERF203 -- an event nobody can take is no error
            pass

    def _publish_log(self, level, text, file, function, line):
        ns = self.now_ns()
        self._rosout.publish(msgs.Log(
            stamp=msgs.Time(sec=ns // 10**9, nanosec=ns % 10**9), level=level,
            name=self.logger_name, msg=text, file=file, function=function, line=line))

    def _set(self, changes: dict) -> str | None:
        """Check and apply ``changes`` all together; the reason when refused."""
        unknown = [n for n in changes if n not in self._params.defaults]
        if unknown:
            return f'parameter {unknown[0]!r} is not declared'
        problem = self._params.check(changes)
        if problem is None:
            self._params.apply(changes)
            self._parameter_event(changed=changes)
        return problem

    def _srv_list_parameters(self, request):
        names = sorted(self._params.defaults)
        if request.prefixes:
            names = [n for n in names if any(n == p or n.startswith(p + '.')
                                             for p in request.prefixes)]
        if request.depth:
            names = [n for n in names if n.count('.') < request.depth]
        return _reply('ListParameters')(result=msgs.ListParametersResult(names=names))

    def _srv_get_parameters(self, request):
        return _reply('GetParameters')(values=[
            _to_value(self._params.values[n]) if n in self._params.values
            else msgs.ParameterValue() for n in request.names])

    def _srv_get_parameter_types(self, request):
        return _reply('GetParameterTypes')(types=bytes(
            parameter_type(self._params.values[n]) if n in self._params.values else 0
            for n in request.names))

    def _srv_describe_parameters(self, request):
        out = []
        for n in request.names:
            if n not in self._params.values:
                out.append(msgs.ParameterDescriptor(name=n))
                continue
            out.append(msgs.ParameterDescriptor(
                name=n, type=parameter_type(self._params.values[n]),
                description=self._params.descriptions.get(n, ''),
                read_only=self._params.read_only(n)))
        return _reply('DescribeParameters')(descriptors=out)

    def _srv_set_parameters(self, request):
        return _reply('SetParameters')(results=[
            self._try_set([p]) for p in request.parameters])

    def _srv_set_parameters_atomically(self, request):
        return _reply('SetParametersAtomically')(result=self._try_set(request.parameters))

    def _try_set(self, parameters) -> 'msgs.SetParametersResult':
        try:
            problem = self._set({p.name: _from_value(p.value) for p in parameters})
        except ParameterError as exc:
            problem = str(exc)
        return msgs.SetParametersResult(successful=problem is None, reason=problem or '')

    def _reader_gids(self):
        return [s.gid for s in self._subs] + [s.gid for s in self._services]

    def _writer_gids(self):
        return [p.gid for p in self._pubs] + [s.writer_gid for s in self._services]

    # --- endpoints -------------------------------------------------------------------

    def create_publisher(self, ros_type: str, topic: str, qos: QoS) -> DdsPublisher:
        self._check_alive()
        pub = self._add_publisher(ros_type, topic, qos)
        self.logger.name_topic(topic, self.resolve_topic(topic))
        self._part.announce()
        return pub

    def _add_publisher(self, ros_type: str, topic: str, qos: QoS,
                       lifespan_ns: int | None = None) -> DdsPublisher:
        pub = DdsPublisher(self, ros_type, topic, qos, lifespan_ns)
        self._pubs.append(pub)
        return pub

    def create_subscription(self, ros_type: str, topic: str, callback, qos: QoS,
                            raw: bool = False, stamped: bool = False) -> DdsSubscription:
        self._check_alive()
        sub = DdsSubscription(self, ros_type, topic, callback, qos, raw, stamped)
        self._subs.append(sub)
        self.logger.name_topic(topic, self.resolve_topic(topic))
        self._waitset.attach(sub._condition)
        self._part.announce()
        return sub

    def create_timer(self, period_s: float, callback, steady: bool = False) -> DdsTimer:
        # (every timer here runs on time.monotonic: there is no sim time on this transport)
        self._check_alive()
        timer = DdsTimer(period_s, callback)
        self._timers.append(timer)
        self._wake.set(True)  # let a blocked wait recompute its deadline
        return timer

    def destroy_timer(self, timer: DdsTimer):
        timer.cancel()
        if timer in self._timers:
            self._timers.remove(timer)

    def resolve_topic(self, name: str) -> str:
        return self.ros_args.resolve_topic(name, self.name, self.namespace)

    def now_ns(self) -> int:
        return time.time_ns()

    # --- executor --------------------------------------------------------------------

    def spin(self):
        """Run callbacks until shutdown() or SIGINT/SIGTERM (under run_node)."""
        while self._alive and not _shutdown.is_set():
            self._run_once(_MAX_WAIT_NS)

    def spin_once(self, timeout_s: float | None = None):
        """Wait up to ``timeout_s`` (None: until there is work), run what is ready.

        That is all taken samples and due timers.
        """
        deadline = None if timeout_s is None else time.monotonic_ns() + int(timeout_s * 1e9)
        while self._alive and not _shutdown.is_set():
            remaining = _MAX_WAIT_NS if deadline is None else deadline - time.monotonic_ns()
            ran = self._run_once(max(0, min(remaining, _MAX_WAIT_NS)))
            if ran or (deadline is not None and time.monotonic_ns() >= deadline):
                return

    def drain(self, max_s: float) -> int:
        """Run the callbacks of what is already received, also after SIGINT; return how many.

        Stops when nothing is ready or after ``max_s``. Timers run too: destroy them first.
        """
        ran, deadline = 0, time.monotonic() + max_s
        while self._alive and time.monotonic() < deadline:
            n = self._run_once(0)
            if not n:
                break
            ran += n
        return ran

    def _run_once(self, max_wait_ns: int) -> int:
        wait_ns = max_wait_ns
        live_timers = [t for t in self._timers if not t._canceled]
        if live_timers:
            next_due = min(t._next_ns for t in live_timers)
            wait_ns = min(wait_ns, max(0, next_due - time.monotonic_ns()))
        self._waitset.wait(wait_ns)
        self._wake.take()
        ran = 0
        for service in self._services:
            ran += service.handle(self.logger)
        ready = []
        for sub in list(self._subs):
            for stamp, data in sub._take():
                ready.append((stamp, sub, data))
        if len(self._subs) > 1:
            ready.sort(key=lambda item: item[0])
        for stamp, sub, data in ready:
            if not self._alive:
                return ran
            msg = data if sub.raw else cdr.decode(sub.msg_type, data)
            if sub.stamped:
                sub.callback(msg, stamp)    # the writer's source timestamp, ns since epoch
            else:
                sub.callback(msg)
            ran += 1
        now = time.monotonic_ns()
        for timer in list(self._timers):
            if self._alive and timer._due(now):
                timer.callback()
                ran += 1
        return ran

    # --- lifecycle -------------------------------------------------------------------

    def shutdown(self):
        """Destroy the node's endpoints and withdraw it from the ROS graph."""
        if not self._alive:
            return
        self._alive = False
        part = self._part
        if self in part.nodes:
            part.nodes.remove(self)
        for reader in self._subs + self._services:
            try:
                self._waitset.detach(reader._condition)
            except Exception:  # noqa: BLE001 -- teardown
                pass
            reader._close()
        for pub in self._pubs:
            pub._close()
        self._subs, self._pubs, self._timers, self._services = [], [], [], []
        _delete(self._waitset)
        _delete(self._wake)
        try:
            part.announce()
        except Exception:  # noqa: BLE001 -- teardown
            pass
        _release_participant(part)

    destroy_node = shutdown

    def _check_alive(self):
        if not self._alive:
            raise RuntimeError(f'node {self.name!r} is shut down')
