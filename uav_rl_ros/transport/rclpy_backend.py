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

"""Transport backend on rclpy (ROS 2 Jazzy).

A thin wrapper over ``rclpy.node.Node`` with the same surface as the DDS backend.
``transport/__init__`` imports it only when rclpy is importable; nothing else in the
package touches rclpy.

Parameters are declared statically typed, with a ``ParameterDescriptor`` that says
whether they are read-only: overrides (``-p``, params files) are read from the node's
overrides and typed exactly as the DDS backend types them (ints promoted where a float
is declared, anything else mismatched is a ParameterError), then declared with that
value. ``ros2 param set`` of a read-only parameter is refused by rclpy with the reason;
a live one is typed (an int is promoted to a float before rclpy checks the type),
checked by the node's validator in an on-set callback and handed to the node's
``on_change`` after it is set. The same ``ParameterStore`` does this on the DDS backend.

Logging: rclpy binds a severity to the line that calls its logger, so the wrapper's
file is registered as an rclpy-internal caller: the node's own call site is what rclpy
sees (and what /rosout reports as file and line).
"""

import importlib
import os
import sys
import time

import rclpy
import rclpy.utilities
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.executors import (
    ExternalShutdownException, ShutdownException, SingleThreadedExecutor, TimeoutException)
from rclpy.impl.implementation_singleton import rclpy_implementation
import rclpy.impl.rcutils_logger as _rcutils_logger
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.signals import SignalHandlerOptions

from .common import (
    LoggerBase, ParameterError, ParameterStore, QoS, TransportError, check_parameter_defaults,
    domain_id_from_env, normalize_type_name, shutdown_event, unknown_overrides)
from .ros_args import parse_ros_args, validate_node_name

__all__ = ['RclpyNode', 'message_class', 'serialize', 'deserialize', 'try_shutdown',
           'shutting_down', 'EXIT_EXCEPTIONS']

EXIT_EXCEPTIONS = (KeyboardInterrupt, ExternalShutdownException)

_init_args: list[str] | None = None


SPIN_POLL_S = 0.1
"""How often an idle spin looks at shutdown_event (a signal's exit is at most this late)."""
DRAIN_POLL_S = 0.01
"""drain() ends when nothing more has been ready for this long."""


def message_class(ros_type: str) -> type:
    pkg, kind, name = normalize_type_name(ros_type).split('/')
    try:
        return getattr(importlib.import_module(f'{pkg}.{kind}'), name)
    except (ImportError, AttributeError):
        raise TransportError(f'message type {ros_type!r} not found in the sourced ROS '
                             'workspace') from None


def serialize(msg) -> bytes:
    return serialize_message(msg)


def deserialize(ros_type: str, data: bytes):
    return deserialize_message(bytes(data), message_class(ros_type))


def try_shutdown():
    rclpy.try_shutdown()


_initialised = False
"""rclpy.init succeeded in this process: only then is a context that is not ok() a shutdown
(a failed init also leaves rclpy.ok() False, and was taken for a clean Ctrl-C, exit 0)."""


def shutting_down() -> bool:
    """Tell whether SIGINT/SIGTERM or an external shutdown invalidated the context.

    What a node does then (publish, create_publisher) may raise, and means nothing.
    """
    return shutdown_event.is_set() or (_initialised and not rclpy.ok())


_RCLError = rclpy_implementation.RCLError


def _rcl_text(exc) -> str:
    # rcl appends ", at /path/file.c:49" and sometimes a second line: one line, no source path.
    return str(exc).splitlines()[0].split(', at /')[0] if str(exc) else type(exc).__name__


# rclpy's logger skips frames of its "internal callers" to find the call site; the
# wrapper below forwards from one line per severity, so register it as one of them
# (rclpy keeps entries added by third parties, see rcutils_logger._find_caller).
for _path in (__file__, os.path.join(os.path.dirname(__file__), 'common.py')):
    _rcutils_logger._internal_callers.append(os.path.realpath(_path))


def _profile(qos: QoS) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=qos.depth,
        reliability=(ReliabilityPolicy.RELIABLE if qos.reliable
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if qos.transient_local
                    else DurabilityPolicy.VOLATILE),
    )


def _plain(value):
    """Return rclpy parameter values as plain Python (arrays -> lists)."""
    if isinstance(value, (list, tuple)) or type(value).__name__ in ('array', 'ndarray'):
        return [v.item() if hasattr(v, 'item') else v for v in value]
    return value


class RclpyLogger(LoggerBase):
    """The node's rclpy logger behind the transport's logger front end."""

    def __init__(self, logger):
        super().__init__()
        self._logger = logger

    def _log(self, severity: str, msg: str):
        if rclpy.ok():
            getattr(self._logger, severity)(msg)
            return
        # After the context is gone (Ctrl-C, then the last checkpoint's line) rclpy would
        # still try /rosout and rcl prints "publisher's context is invalid": the console
        # line alone, in rclpy's format.
        if severity != 'debug':
            tag = 'WARN' if severity == 'warning' else severity.upper()
            print(f'[{tag}] [{time.time():.9f}] [{self._logger.name}]: {msg}',
                  file=sys.stderr, flush=True)

    def debug(self, msg: str):
        self._log('debug', self.named(msg))

    def info(self, msg: str):
        self._log('info', self.named(msg))

    def warning(self, msg: str):
        self._log('warning', self.named(msg))

    warn = warning

    def error(self, msg: str):
        self._log('error', self.named(msg))

    def fatal(self, msg: str):
        self._log('fatal', self.named(msg))

    def _emit(self, severity: str, msg: str):   # msg is named already (warn_throttled)
        self._log('warning' if severity == 'warn' else severity, msg)


class RclpyPublisher:
    def __init__(self, node: 'RclpyNode', ros_type: str, topic: str, qos: QoS):
        self.ros_type = normalize_type_name(ros_type)
        self.msg_type = message_class(self.ros_type)
        self.qos = qos
        self._pub = node._node.create_publisher(self.msg_type, topic, _profile(qos))
        self.topic_name = self._pub.topic_name
        node.logger.name_topic(topic, self.topic_name)

    def publish(self, msg):
        self._pub.publish(msg)

    def publish_raw(self, data: bytes):
        # rclpy's Publisher.publish takes serialised bytes as well as messages.
        self._pub.publish(bytes(data))

    def get_subscription_count(self) -> int:
        return self._pub.get_subscription_count()


class RclpySubscription:
    def __init__(self, node: 'RclpyNode', ros_type: str, topic: str, callback, qos: QoS,
                 raw: bool, stamped: bool = False):
        self.ros_type = normalize_type_name(ros_type)
        self.msg_type = message_class(self.ros_type)
        self.callback = callback
        self.qos = qos
        self.raw = raw
        self._node = node._node
        if stamped:
            # rclpy passes rmw's MessageInfo to a callback of two arguments.
            def callback(msg, info, _user=callback):
                _user(msg, info['source_timestamp'])
        self._sub = node._node.create_subscription(
            self.msg_type, topic, callback, _profile(qos), raw=raw)
        self.topic_name = self._sub.topic_name
        node.logger.name_topic(topic, self.topic_name)

    def get_publisher_count(self) -> int:
        return self._node.count_publishers(self.topic_name)


class RclpyNode:
    """A ROS node on rclpy. Use ``transport.create_node`` to make one."""

    transport_name = 'rclpy'

    def __init__(self, name: str, args: list[str] | None = None, namespace: str = ''):
        global _init_args, _initialised
        argv = list(sys.argv if args is None else args)
        # Parse first so malformed input gives the same one-line errors as on DDS.
        self.ros_args = parse_ros_args(argv)
        validate_node_name(name)
        kwargs = {}
        if namespace:
            kwargs['namespace'] = namespace
        if not rclpy.ok():
            domain_id_from_env()      # a bad one: the DDS transport's line, not rcl's
            # No rclpy signal handlers: run_node's own turn SIGINT/SIGTERM into a clean stop,
            # and rclpy's would also shut the context down at once, before a node could take
            # what it has already been sent (trainer_node's drain). Jazzy: returns None.
            try:
                rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
            except _RCLError as exc:
                raise TransportError(f'rclpy.init failed: {_rcl_text(exc)}') from None
            _initialised = True
            _init_args = argv
        elif argv != _init_args:
            kwargs['cli_args'] = argv
        try:
            self._node = Node(name, **kwargs)
        except _RCLError as exc:
            if shutting_down():
                raise
            raise TransportError(f'cannot create node {name!r}: {_rcl_text(exc)}') from None
        self.name = self._node.get_name()
        self.namespace = self._node.get_namespace()
        self.fully_qualified_name = self._node.get_fully_qualified_name()
        self.non_ros_args = list(self.ros_args.non_ros_args)
        self.logger = RclpyLogger(self._node.get_logger())
        self._params = ParameterStore()
        self._sim_time_refusal = None
        self._declaring = False
        self._node.add_pre_set_parameters_callback(self._promote_ints)
        self._node.add_on_set_parameters_callback(self._on_set_parameters)
        self._node.add_post_set_parameters_callback(self._post_set_parameters)
        self._alive = True
        try:
            domain = self._node.context.get_domain_id()
        except Exception:  # noqa: BLE001 -- informational only
            domain = '?'
        rmw = rclpy.utilities.get_rmw_implementation_identifier()
        self.logger.info(f'transport: rclpy ({rmw}), domain {domain}')

    # --- parameters ------------------------------------------------------------------

    def declare_parameters(self, defaults: dict, validate=None, live=(), on_change=None,
                           descriptions=None) -> dict:
        """Declare, type and validate ``defaults`` (name -> default).

        Names in ``live`` may be set while running (``on_change(changed)`` applies
        them), the others are read-only. Returns the values in force.
        """
        defaults = {k: list(v) if isinstance(v, tuple) else v for k, v in defaults.items()}
        check_parameter_defaults(defaults)
        overrides = getattr(self._node, '_parameter_overrides', {})
        given = {n: _plain(overrides[n].value) for n in defaults
                 if n in overrides and overrides[n].type_ != Parameter.Type.NOT_SET}
        values = self._params.declare(defaults, given, validate, live, on_change,
                                      descriptions)
        self._declaring = True   # rclpy runs the on-set callbacks for declarations too
        try:
            for name, value in values.items():
                self._declare_one(name, value, (descriptions or {}).get(name, ''))
        finally:
            self._declaring = False
        return dict(values)

    def _declare_one(self, name, value, description):
        descriptor = ParameterDescriptor(
            name=name, description=description, read_only=name not in self._params.live)
        if isinstance(value, list) and not value:
            descriptor.dynamic_typing = True   # an empty list has no element type
        self._node.declare_parameter(name, value, descriptor, ignore_override=True)

    def unknown_overrides(self) -> list[str]:
        """Parameters given on the command line or in a params file that were never declared."""
        # rclpy's own overrides, less what only a shared file's wildcard keys gave
        given = set(getattr(self._node, '_parameter_overrides', {}))
        given &= self.ros_args.addressed_names(self.fully_qualified_name)
        return unknown_overrides(given, {n for n in given if self._node.has_parameter(n)})

    def refuse_sim_time(self, reason: str):
        """Refuse ``use_sim_time`` true (now and when set): this node owns time."""
        self._sim_time_refusal = reason
        if self._node.get_parameter('use_sim_time').value:
            raise ParameterError(f"parameter 'use_sim_time' = True: {reason}")

    def _promote_ints(self, params):
        """Turn an int set on a float parameter into that float (as at start)."""
        out = []
        for p in params:
            default = self._params.defaults.get(p.name)
            if isinstance(default, float) and p.type_ == Parameter.Type.INTEGER:
                p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
            elif (isinstance(default, list) and default and isinstance(default[0], float)
                  and p.type_ == Parameter.Type.INTEGER_ARRAY):
                p = Parameter(p.name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in p.value])
            out.append(p)
        return out

    def _on_set_parameters(self, params) -> SetParametersResult:
        if self._declaring:
            return SetParametersResult(successful=True)
        if self._sim_time_refusal:
            for p in params:
                if p.name == 'use_sim_time' and p.value:
                    return SetParametersResult(
                        successful=False,
                        reason=f"parameter 'use_sim_time' = True: {self._sim_time_refusal}")
        changes = {p.name: _plain(p.value) for p in params if p.name in self._params.defaults}
        if not changes:
            return SetParametersResult(successful=True)
        if any(p.type_ == Parameter.Type.NOT_SET for p in params if p.name in changes):
            return SetParametersResult(successful=False, reason='a declared parameter '
                                       'cannot be unset')
        problem = self._params.check(changes)
        return SetParametersResult(successful=problem is None, reason=problem or '')

    def _post_set_parameters(self, params):
        if self._declaring:
            return
        changes = {p.name: _plain(p.value) for p in params if p.name in self._params.defaults}
        if changes and self._params.check(changes) is None:
            self._params.apply(changes)

    # --- endpoints -------------------------------------------------------------------

    def create_publisher(self, ros_type: str, topic: str, qos: QoS) -> RclpyPublisher:
        return RclpyPublisher(self, ros_type, topic, qos)

    def create_subscription(self, ros_type: str, topic: str, callback, qos: QoS,
                            raw: bool = False, stamped: bool = False) -> RclpySubscription:
        return RclpySubscription(self, ros_type, topic, callback, qos, raw, stamped)

    def create_timer(self, period_s: float, callback, steady: bool = False):
        # steady: wall time even under use_sim_time (a watchdog, a checkpoint against kill -9;
        # on the ROS clock it would never fire while no /clock comes).
        if steady:
            from rclpy.clock import Clock, ClockType
            return self._node.create_timer(period_s, callback,
                                           clock=Clock(clock_type=ClockType.STEADY_TIME))
        return self._node.create_timer(period_s, callback)

    def destroy_timer(self, timer):
        self._node.destroy_timer(timer)

    def resolve_topic(self, name: str) -> str:
        resolve = getattr(self._node, 'resolve_topic_name', None)
        if resolve is not None:
            return resolve(name)
        return self.ros_args.resolve_topic(name, self.name, self.namespace)

    def now_ns(self) -> int:
        return self._node.get_clock().now().nanoseconds

    # --- executor --------------------------------------------------------------------

    def spin(self):
        # Not rclpy.spin: run_node's SIGINT/SIGTERM handler only sets shutdown_event, and a
        # spin with nothing to do never looked at it (an idle policy_node outlived Ctrl-C).
        executor = SingleThreadedExecutor()
        executor.add_node(self._node)
        try:
            while not shutdown_event.is_set() and rclpy.ok():
                executor.spin_once(timeout_sec=SPIN_POLL_S)
        finally:
            executor.remove_node(self._node)
            executor.shutdown(timeout_sec=0.0)

    def spin_once(self, timeout_s: float | None = None):
        rclpy.spin_once(self._node, timeout_sec=timeout_s)

    def drain(self, max_s: float) -> int:
        """Run the callbacks of what is already received, also after SIGINT; return how many.

        Stops when nothing is ready or after ``max_s``. Timers run too: destroy them first.
        """
        if not rclpy.ok():
            return 0        # the context is gone (an external shutdown): nothing to take
        executor = SingleThreadedExecutor()
        executor.add_node(self._node)
        ran, deadline = 0, time.monotonic() + max_s
        try:
            while rclpy.ok() and time.monotonic() < deadline:
                try:
                    # Not 0: with a zero timeout rclpy's wait reports a subscription ready
                    # once and then never again, with 29 of 30 samples still queued.
                    handler, _, _ = executor.wait_for_ready_callbacks(timeout_sec=DRAIN_POLL_S)
                except (TimeoutException, ShutdownException):
                    break
                handler()
                if handler.exception() is not None:
                    raise handler.exception()
                ran += 1
        finally:
            executor.remove_node(self._node)
            executor.shutdown(timeout_sec=0.0)
        return ran

    def shutdown(self):
        if self._alive:
            self._alive = False
            self._node.destroy_node()

    destroy_node = shutdown
