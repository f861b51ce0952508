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

"""Transport backend on rclpy (ROS 2 Jazzy): a thin wrapper over ``rclpy.node.Node``
with the same surface as the DDS backend. ``transport/__init__`` imports it only when
rclpy is importable; nothing else in the package touches rclpy.

Parameters are declared with dynamic typing so that rclpy applies ``-p`` and params-file
overrides of any type, and this module then types them exactly as the DDS backend does
(ints promoted where a float is declared, anything else mismatched is a ParameterError).
The same validator runs again in an on-set-parameters callback, so ``ros2 param set``
cannot install a value the node would have refused at start. The dict returned by
``declare_parameters`` is a snapshot; later accepted changes are not pushed to it.
"""

import importlib
import sys

import rclpy
import rclpy.utilities
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message

from .common import (
    LoggerBase, ParameterError, QoS, TransportError, check_parameter_defaults,
    coerce_parameter, normalize_type_name, resolve_parameters)
from .ros_args import parse_ros_args, validate_node_name

__all__ = ['RclpyNode', 'message_class', 'serialize', 'deserialize', 'try_shutdown',
           'EXIT_EXCEPTIONS']

EXIT_EXCEPTIONS = (KeyboardInterrupt, ExternalShutdownException)

_init_args: list[str] | None = None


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
    """rclpy parameter values as plain Python (arrays -> lists)."""
    if isinstance(value, (list, tuple)) or type(value).__name__ in ('array', 'ndarray'):
        return [v.item() if hasattr(v, 'item') else v for v in value]
    return value


def _same_typed(a, b) -> bool:
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(type(x) is type(y) for x, y in zip(a, b))
    return type(a) is type(b)


class RclpyLogger(LoggerBase):
    def __init__(self, logger):
        super().__init__()
        self._logger = logger

    def _emit(self, severity: str, msg: str):
        method = {'debug': self._logger.debug, 'info': self._logger.info,
                  'warn': self._logger.warning, 'error': self._logger.error,
                  'fatal': self._logger.fatal}[severity]
        method(msg)


class RclpyPublisher:
    def __init__(self, node: 'RclpyNode', ros_type: str, topic: str, qos: QoS):
        self.ros_type = normalize_type_name(ros_type)
        self.msg_type = message_class(self.ros_type)
        self.qos = qos
        self._pub = node._node.create_publisher(self.msg_type, topic, _profile(qos))
        self.topic_name = self._pub.topic_name

    def publish(self, msg):
        self._pub.publish(msg)

    def publish_raw(self, data: bytes):
        # rclpy's Publisher.publish takes serialised bytes as well as messages.
        self._pub.publish(bytes(data))

    def get_subscription_count(self) -> int:
        return self._pub.get_subscription_count()


class RclpySubscription:
    def __init__(self, node: 'RclpyNode', ros_type: str, topic: str, callback, qos: QoS,
                 raw: bool):
        self.ros_type = normalize_type_name(ros_type)
        self.msg_type = message_class(self.ros_type)
        self.callback = callback
        self.qos = qos
        self.raw = raw
        self._node = node._node
        self._sub = node._node.create_subscription(
            self.msg_type, topic, callback, _profile(qos), raw=raw)
        self.topic_name = self._sub.topic_name

    def get_publisher_count(self) -> int:
        return self._node.count_publishers(self.topic_name)


class RclpyNode:
    """A ROS node on rclpy. Use ``transport.create_node`` to make one."""

    transport_name = 'rclpy'

    def __init__(self, name: str, args: list[str] | None = None, namespace: str = ''):
        global _init_args
        argv = list(sys.argv if args is None else args)
        # Parse first so malformed input gives the same one-line errors as on DDS.
        self.ros_args = parse_ros_args(argv)
        validate_node_name(name)
        kwargs = {}
        if namespace:
            kwargs['namespace'] = namespace
        if not rclpy.ok():
            rclpy.init(args=argv)  # Jazzy: returns None, not a context manager
            _init_args = argv
        elif argv != _init_args:
            kwargs['cli_args'] = argv
        self._node = Node(name, **kwargs)
        self.name = self._node.get_name()
        self.namespace = self._node.get_namespace()
        self.fully_qualified_name = self._node.get_fully_qualified_name()
        self.non_ros_args = list(self.ros_args.non_ros_args)
        self.logger = RclpyLogger(self._node.get_logger())
        self._defaults: dict[str, object] = {}
        self._groups: list[tuple[list[str], object]] = []
        self._param_values: dict[str, object] = {}
        self._on_set_added = False
        self._alive = True
        try:
            domain = self._node.context.get_domain_id()
        except Exception:  # noqa: BLE001 -- informational only
            domain = '?'
        rmw = rclpy.utilities.get_rmw_implementation_identifier()
        self.logger.info(f'transport: rclpy ({rmw}), domain {domain}')

    # --- parameters ------------------------------------------------------------------

    def declare_parameters(self, defaults: dict, validate=None) -> dict:
        defaults = {k: list(v) if isinstance(v, tuple) else v for k, v in defaults.items()}
        check_parameter_defaults(defaults)
        already = [n for n in defaults if n in self._defaults]
        if already:
            raise ValueError(f'parameters already declared: {", ".join(already)}')
        given = {}
        for name, default in defaults.items():
            param = self._node.declare_parameter(
                name, default, ParameterDescriptor(dynamic_typing=True))
            given[name] = _plain(param.value)
        values = resolve_parameters(defaults, given, validate)
        # Store promoted values (int -> float) so `ros2 param get` shows the real type.
        promoted = [Parameter(n, value=v) for n, v in values.items()
                    if not _same_typed(v, given[n])]
        if promoted:
            self._node.set_parameters(promoted)
        self._defaults.update(defaults)
        self._groups.append((list(defaults), validate))
        self._param_values.update(values)
        if not self._on_set_added:
            self._node.add_on_set_parameters_callback(self._on_set_parameters)
            self._on_set_added = True
        return dict(values)

    def _on_set_parameters(self, params) -> SetParametersResult:
        pending = dict(self._param_values)
        for p in params:
            if p.name not in self._defaults:
                continue
            if p.type_ == Parameter.Type.NOT_SET:
                return SetParametersResult(successful=False,
                                           reason=f'parameter {p.name!r} cannot be unset')
            try:
                pending[p.name] = coerce_parameter(p.name, self._defaults[p.name],
                                                   _plain(p.value))
            except ParameterError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        for names, validate in self._groups:
            if validate is not None:
                problem = validate({n: pending[n] for n in names})
                if problem:
                    return SetParametersResult(successful=False, reason=str(problem))
        self._param_values = pending
        return SetParametersResult(successful=True)

    # --- endpoints -------------------------------------------------------------------

    def create_publisher(self, ros_type: str, topic: str, qos: QoS) -> RclpyPublisher:
        return RclpyPublisher(self, ros_type, topic, qos)

    def create_subscription(self, ros_type: str, topic: str, callback, qos: QoS,
                            raw: bool = False) -> RclpySubscription:
        return RclpySubscription(self, ros_type, topic, callback, qos, raw)

    def create_timer(self, period_s: float, callback):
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
        rclpy.spin(self._node)

    def spin_once(self, timeout_s: float | None = None):
        rclpy.spin_once(self._node, timeout_sec=timeout_s)

    def shutdown(self):
        if self._alive:
            self._alive = False
            self._node.destroy_node()

    destroy_node = shutdown
