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

"""The suite's only door to the middleware.

Node logic calls this API and never imports rclpy or cyclonedds. Two backends implement
it identically: ``rclpy`` (a real ROS 2 Jazzy install) and ``dds`` (the cyclonedds PyPI
binding speaking ROS 2's wire conventions, for machines without ROS). The backend is
picked once per process: the ``transport`` argument of the first ``create_node``, else
``UAV_RL_TRANSPORT`` (``auto``/``rclpy``/``dds``), else ``auto`` = rclpy if importable.

Typical node::

    from uav_rl_ros import transport

    def check(values):
        if values['slot_rate'] <= 0:
            return f"parameter 'slot_rate' = {values['slot_rate']}: must be > 0"

    def build(args):
        node = transport.create_node('sim_node', args)
        p = node.declare_parameters({'slot_rate': 10.0}, validate=check)
        pub = node.create_publisher('std_msgs/msg/Float64', 'uav/reward', transport.RELIABLE)
        node.create_timer(1.0 / p['slot_rate'], lambda: pub.publish(
            transport.msg('std_msgs/msg/Float64')(data=1.0)))
        return node

    def main(args=None):
        return transport.run_node(build, args)
"""

import importlib
import os
import sys

from .common import (
    LATCHED, RELIABLE, SENSOR, ParameterError, QoS, TransportError, install_signal_handlers,
    shutdown_event)
from .ros_args import RosArgsError, parse_ros_args

__all__ = [
    'create_node', 'run_node', 'msg', 'serialize', 'deserialize', 'stamp', 'stamp_to_ns',
    'remove_ros_args', 'backend_name', 'QoS', 'RELIABLE', 'SENSOR', 'LATCHED',
    'RosArgsError', 'ParameterError', 'TransportError', 'USER_ERRORS',
]

# Errors that mean "the user gave bad input": run_node prints one line, exits 2.
USER_ERRORS = (RosArgsError, ParameterError, TransportError)

_CHOICES = ('auto', 'rclpy', 'dds')
_backend = None  # the chosen backend module, fixed at the first create_node


def _load(choice: str):
    if choice == 'rclpy':
        try:
            return importlib.import_module('.rclpy_backend', __name__)
        except ImportError as exc:
            raise TransportError(f'transport rclpy requested but rclpy cannot be imported '
                                 f'({exc}); source a ROS 2 Jazzy setup or use '
                                 'UAV_RL_TRANSPORT=dds') from None
    return importlib.import_module('.dds_backend', __name__)


def _requested(transport: str | None) -> str:
    choice = transport or os.environ.get('UAV_RL_TRANSPORT', '').strip() or 'auto'
    if choice not in _CHOICES:
        raise TransportError(f'transport {choice!r} (UAV_RL_TRANSPORT): use one of '
                             f'{", ".join(_CHOICES)}')
    if choice == 'auto':
        try:
            importlib.import_module('rclpy')
            choice = 'rclpy'
        except ImportError:
            choice = 'dds'
    return choice


def _select(transport: str | None = None):
    global _backend
    choice = _requested(transport)
    if _backend is None:
        _backend = _load(choice)
    elif _backend.__name__.rsplit('.', 1)[-1] != f'{choice}_backend':
        raise TransportError(f'transport {choice!r} asked for, but this process already '
                             f'uses {backend_name()!r}')
    return _backend


def _current():
    return _backend if _backend is not None else _load(_requested(None))


def backend_name() -> str:
    """'rclpy' or 'dds' -- the backend in use (or that would be chosen now)."""
    return 'rclpy' if _current().__name__.endswith('rclpy_backend') else 'dds'


def create_node(name: str, args: list[str] | None = None, *, transport: str | None = None,
                namespace: str = ''):
    """Create a node named ``name`` (before ``__node`` remaps) on the chosen backend.

    It is configured from ``args`` (``sys.argv`` when None); ``transport``: 'auto' |
    'rclpy' | 'dds'.
    """
    backend = _select(transport)
    cls = backend.RclpyNode if hasattr(backend, 'RclpyNode') else backend.DdsNode
    return cls(name, args, namespace)


def msg(ros_type: str) -> type:
    """Return the active backend's message class for ``ros_type``.

    Both 'geometry_msgs/msg/Twist' and 'geometry_msgs/Twist' are accepted.
    """
    return _current().message_class(ros_type)


def serialize(message) -> bytes:
    """Serialise a message of the active backend to CDR bytes.

    The bytes start with the 4-byte encapsulation header.
    """
    return _current().serialize(message)


def deserialize(ros_type: str, data: bytes):
    return _current().deserialize(ros_type, data)


def stamp(ns: int):
    """``builtin_interfaces/msg/Time`` for ``ns`` nanoseconds since the epoch."""
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return msg('builtin_interfaces/msg/Time')(sec=sec, nanosec=nanosec)


def stamp_to_ns(time_msg) -> int:
    return int(time_msg.sec) * 1_000_000_000 + int(time_msg.nanosec)


def remove_ros_args(argv: list[str]) -> list[str]:
    """``argv`` without its ``--ros-args`` sections (as rclpy.utilities.remove_ros_args)."""
    return parse_ros_args(argv).non_ros_args


def _node_help(prog: str, main_fn) -> str:
    """``<node> --help``: the node module's docstring and its parameters with defaults."""
    mod = sys.modules.get(getattr(main_fn, '__module__', ''), None)
    doc = (getattr(mod, '__doc__', None) or '').strip()
    lines = [f'usage: {prog} [--ros-args [-p name:=value ...] [--params-file FILE] '
             f'[-r from:=to ...]]', '', doc]
    defaults = getattr(mod, 'DEFAULTS', None)
    if isinstance(defaults, dict):
        lines += ['', 'parameters (name: default):']
        lines += [f'  {k}: {v!r}' for k, v in defaults.items()]
    lines += ['', 'All parameters and topics: msg_docs/nodes.md and msg_docs/topics.md.']
    return '\n'.join(lines)


def run_node(main_fn, args: list[str] | None = None) -> int:
    """Run a node's main the Jazzy-safe way and return the process exit code.

    ``main_fn(args)`` builds the node and returns it (or an object with a ``.node``);
    run_node spins it until SIGINT/SIGTERM or shutdown, then cleans up. Bad user input
    (RosArgsError, ParameterError, TransportError) prints one line and returns 2.
    """
    prog = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else 'node'
    argv = sys.argv[1:] if args is None else list(args)
    plain = argv[:argv.index('--ros-args')] if '--ros-args' in argv else argv
    if '-h' in plain or '--help' in plain:
        print(_node_help(prog, main_fn))
        return 0
    restore = install_signal_handlers()
    node = None
    exit_exceptions = (KeyboardInterrupt,)
    if shutdown_event.is_set():
        restore()
        return 0                # stopped while it was starting (nodes.entry): nothing to build
    try:
        built = main_fn(args)
        node = built if hasattr(built, 'spin') else getattr(built, 'node', None)
        if node is None or not hasattr(node, 'spin'):
            raise TypeError('run_node: main_fn must return the node or an object with .node')
        exit_exceptions = _current().EXIT_EXCEPTIONS
        _warn_unknown_overrides(node)
        # An explicit args list is a whole argv (rclpy.init's convention): its first entry
        # is the program.
        ignored = plain[1:] if args is not None else plain
        if ignored:
            # rclpy ignores them too, silently: `ros2 run ... sim_node -p seed:=3` ran seed 0.
            node.logger.warning(f'ignored argument(s) {" ".join(map(repr, ignored))}: node '
                                'arguments go after --ros-args (e.g. --ros-args -p seed:=3)')
        if not shutdown_event.is_set():
            node.spin()
    except USER_ERRORS as exc:
        print(f'{prog}: error: {exc}', file=sys.stderr)
        return 2
    except BaseException as exc:  # noqa: BLE001 -- filtered just below
        if (isinstance(exc, exit_exceptions) or _shutting_down()
                or type(exc).__name__ == 'ExternalShutdownException'):
            # Interrupted at any moment (even inside a publish or while building the
            # node, when rclpy's context is already invalid): a quiet, clean exit.
            return 0
        raise
    finally:
        try:
            _clean_up(node)
        finally:
            restore()
    return 0


def _warn_unknown_overrides(node) -> None:
    """Say which given parameters the node does not have (rclpy drops them silently)."""
    unknown = getattr(node, 'unknown_overrides', lambda: [])()
    if unknown:
        node.logger.warning(f'ignored parameter(s) {", ".join(map(repr, unknown))}: this '
                            'node does not declare them (msg_docs/nodes.md lists its '
                            'parameters)')


def _shutting_down() -> bool:
    """SIGINT/SIGTERM (or, on rclpy, an external shutdown) asked this process to end."""
    check = getattr(_backend, 'shutting_down', None)
    return shutdown_event.is_set() or (check is not None and check())


def _clean_up(node):
    try:
        if node is not None:
            node.shutdown()
        if _backend is not None:
            _backend.try_shutdown()
    except Exception:  # noqa: BLE001 -- re-raised unless the process is being stopped
        if not _shutting_down():
            raise
