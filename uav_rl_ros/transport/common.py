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

"""Pieces both transport backends share.

QoS presets, user-error types, the logger front end and parameter typing. Nothing here
touches a middleware.
"""

import os
import re
import signal
import sys
import threading
import time
from dataclasses import dataclass, replace

from ..wire.msgs import normalize_type_name

__all__ = [
    'QoS', 'RELIABLE', 'SENSOR', 'LATCHED', 'ParameterError', 'TransportError',
    'LoggerBase', 'StderrLogger', 'coerce_parameter', 'check_parameter_defaults',
    'resolve_parameters', 'shutdown_event', 'install_signal_handlers', 'ignore_exit_signals',
    'normalize_type_name', 'ParameterStore', 'SEVERITY_LEVELS', 'parameter_type',
]

# Set by SIGINT/SIGTERM under run_node; spin loops of the DDS backend watch it.
shutdown_event = threading.Event()


def install_signal_handlers():
    """Make SIGINT/SIGTERM request a clean shutdown instead of raising.

    Returns a function restoring the previous handlers. (rclpy.init installs its own.)
    """
    previous = {}
    stopping = []

    def handler(signum, frame):
        # Python runs a second signal's handler inside the first one, between any two
        # bytecodes: inside Event.set, which holds its Condition's lock, a second
        # Event.set waited on that lock forever (a node hung on ros2 launch's double
        # SIGINT; found by the Ctrl-C test). The lock is taken only once `stopping` is
        # marked, and a handler that finds it marked returns at once.
        if stopping:
            return
        stopping.append(signum)
        ignore_exit_signals()
        shutdown_event.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            previous[sig] = signal.signal(sig, handler)
        except ValueError:  # not the main thread: leave signals alone
            pass

    def restore():
        if shutdown_event.is_set():
            ignore_exit_signals()      # on the way out: a second signal must not kill it
            return
        for sig, old in previous.items():
            signal.signal(sig, old)
    return restore


def ignore_exit_signals() -> None:
    """Ignore further SIGINT/SIGTERM: the process is already on its way out.

    `ros2 launch` and a terminal's Ctrl-C both deliver SIGINT (the terminal to the process
    group, then launch to each node). A second one during the teardown -- or after main
    returned, when Python's finalisation has put the default handler back (it leaves an
    ignored signal ignored) while torch unloads -- killed the node by signal: launch
    printed "process has died [exit code -2]".
    """
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            signal.signal(sig, signal.SIG_IGN)
        except ValueError:  # not the main thread
            pass


class ParameterError(ValueError):
    """A parameter value a user supplied is wrong; one line naming name and value."""


class TransportError(RuntimeError):
    """The transport cannot be set up as asked (bad env, missing rclpy, ...)."""


MAX_DOMAIN_ID = 232
"""The largest ROS_DOMAIN_ID whose default DDS ports fit in 16 bits (ROS 2's own bound)."""


def domain_id_from_env() -> int:
    """ROS_DOMAIN_ID (default 0); raise TransportError naming a value that is not 0..232.

    Both transports read it here, so a bad one is the same one line on rclpy as on DDS
    (rclpy itself gave a traceback for 300, and its init failure for 'abc' looked like a
    clean Ctrl-C).
    """
    text = os.environ.get('ROS_DOMAIN_ID', '').strip()
    if not text:
        return 0
    # Plain decimal only: rcl reads it with strtoul base 0 (010 is 8 there, 10 to int()),
    # so anything else could put the two transports on different domains without a word.
    value = int(text) if re.fullmatch(r'0|[1-9][0-9]{0,2}', text) else -1
    if not 0 <= value <= MAX_DOMAIN_ID:
        raise TransportError(f'ROS_DOMAIN_ID={text!r}: must be a whole number 0..{MAX_DOMAIN_ID} '
                             '(plain decimal)')
    return value


@dataclass(frozen=True)
class QoS:
    """The QoS knobs this suite uses. ``depth`` is the keep-last history depth."""

    depth: int = 10
    reliable: bool = True
    transient_local: bool = False

    def __post_init__(self):
        if not isinstance(self.depth, int) or self.depth < 1:
            raise ValueError(f'QoS depth must be a positive int, got {self.depth!r}')

    def best_effort(self) -> 'QoS':
        """Return the same profile with best-effort reliability."""
        return replace(self, reliable=False)

    def with_depth(self, depth: int) -> 'QoS':
        return replace(self, depth=depth)


# rclpy's default for create_publisher(T, topic, 10): commands and per-slot data.
RELIABLE = QoS(depth=10, reliable=True, transient_local=False)
# rmw's sensor-data profile: high-rate measurements where the newest sample matters.
SENSOR = QoS(depth=5, reliable=False, transient_local=False)
# Latched state: late joiners get the last sample.
LATCHED = QoS(depth=1, reliable=True, transient_local=True)


_SEVERITY = {'debug': 10, 'info': 20, 'warn': 30, 'error': 40, 'fatal': 50}
SEVERITY_LEVELS = _SEVERITY
"""rcutils severities as /rosout ``Log.level`` values."""


class LoggerBase:
    """Logger front end: info/warning/error/debug/fatal plus ``warn_throttled``.

    Backends implement ``_emit(severity, msg)``.
    """

    def __init__(self):
        self._throttle: dict[str, float] = {}
        self._names: dict[str, str] = {}
        self._names_rx = None

    def name_topic(self, topic: str, resolved: str):
        """Say ``resolved`` where a line names the contract's ``topic`` (/uav/rss).

        Under a remap or a namespace that is the name the user gave and can echo.
        """
        if topic.startswith('~'):
            return
        canonical = '/' + topic.lstrip('/')
        if resolved == canonical or self._names.get(canonical) == resolved:
            return
        self._names[canonical] = resolved
        alternatives = '|'.join(map(re.escape, sorted(self._names, key=len, reverse=True)))
        # a whole name only: not the tail of /uav2/uav/rss, nor the head of /uav/rss_raw
        self._names_rx = re.compile(rf'(?<![\w/~])({alternatives})(?![\w/])')

    def named(self, msg: str) -> str:
        """``msg`` with each remapped topic under its resolved name."""
        if self._names_rx is None:
            return msg
        return self._names_rx.sub(lambda m: self._names[m.group(1)], msg)

    def debug(self, msg: str):
        self._emit('debug', self.named(msg))

    def info(self, msg: str):
        self._emit('info', self.named(msg))

    def warning(self, msg: str):
        self._emit('warn', self.named(msg))

    warn = warning

    def error(self, msg: str):
        self._emit('error', self.named(msg))

    def fatal(self, msg: str):
        self._emit('fatal', self.named(msg))

    def warn_throttled(self, key: str, period_s: float, msg: str) -> bool:
        """Log ``msg`` as a warning at most once per ``period_s`` for each ``key``.

        Returns whether it was logged.
        """
        now = time.monotonic()
        last = self._throttle.get(key)
        if last is not None and now - last < period_s:
            return False
        self._throttle[key] = now
        self._emit('warn', self.named(msg))
        return True

    def _emit(self, severity: str, msg: str):
        raise NotImplementedError


class StderrLogger(LoggerBase):
    """rcutils' default console format: ``[INFO] [<epoch s>.<ns>] [<logger>]: msg``."""

    def __init__(self, name: str, level: str | None = None):
        super().__init__()
        self.name = name
        self.level = _SEVERITY.get((level or 'info').lower(), 20) if level != 'unset' else 20

    def _emit(self, severity: str, msg: str):
        if _SEVERITY[severity] < self.level:
            return
        now = time.time_ns()
        label = 'WARN' if severity == 'warn' else severity.upper()
        sys.stderr.write(f'[{label}] [{now // 10**9}.{now % 10**9:09d}] [{self.name}]: {msg}\n')
        sys.stderr.flush()


def _kind_name(value) -> str:
    if isinstance(value, bool):
        return 'bool'
    if isinstance(value, int):
        return 'int'
    if isinstance(value, float):
        return 'float'
    if isinstance(value, str):
        return 'string'
    if isinstance(value, (list, tuple)):
        return 'list'
    return type(value).__name__


def check_parameter_defaults(defaults: dict):
    """Programmer errors in declared defaults (not user errors)."""
    for name, value in defaults.items():
        if not isinstance(name, str) or not name:
            raise ValueError(f'parameter names must be non-empty strings, got {name!r}')
        if isinstance(value, (list, tuple)):
            kinds = {_kind_name(v) for v in value}
            if len(kinds) > 1 or kinds - {'bool', 'int', 'float', 'string'}:
                raise ValueError(f'default of parameter {name!r} must be a list of one '
                                 f'scalar type, got {value!r}')
        elif not isinstance(value, (bool, int, float, str)):
            raise ValueError(f'default of parameter {name!r} has unsupported type '
                             f'{type(value).__name__}')


def coerce_parameter(name: str, default, value):
    """Return ``value`` typed like ``default``.

    Ints are promoted where a float is declared (also inside lists); anything else that
    differs raises ParameterError.
    """
    if isinstance(value, tuple) or type(value).__name__ == 'array':
        value = list(value)

    def bad(expected):
        hint = ''
        if expected == 'a string' and not isinstance(value, (list, str)):
            hint = f" (quote it: -p {name}:=\"'{value}'\")"
        return ParameterError(f'parameter {name!r} = {value!r}: expected {expected}{hint}')

    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise bad('a bool (true/false)')
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad('an integer')
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad('a float')
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise bad('a string')
        return value
    if isinstance(default, list):
        if not isinstance(value, list):
            raise bad('a list')
        if not default:  # empty default: any list of one scalar type
            kinds = {_kind_name(v) for v in value}
            if len(kinds) > 1 or kinds - {'bool', 'int', 'float', 'string'}:
                raise bad('a list of one scalar type')
            return list(value)
        try:
            return [coerce_parameter(name, default[0], v) for v in value]
        except ParameterError:
            raise bad(f'a list of {_kind_name(default[0])}s') from None
    raise ValueError(f'unsupported default for parameter {name!r}: {default!r}')


# Set by ROS itself on any node (rclpy declares them; -p qos_overrides.* is rclcpp's).
ROS_PARAMETERS = ('use_sim_time', 'start_type_description_service')


def unknown_overrides(given, declared) -> list[str]:
    """Names in ``given`` (overrides) that are not in ``declared``, nor ROS's own, sorted."""
    return sorted(n for n in given if n not in declared and n not in ROS_PARAMETERS
                  and not n.startswith('qos_overrides.'))


def resolve_parameters(defaults: dict, overrides: dict, validate=None) -> dict:
    """Apply overrides to declared defaults, typed and validated."""
    defaults = {k: list(v) if isinstance(v, tuple) else v for k, v in defaults.items()}
    check_parameter_defaults(defaults)
    values = {name: coerce_parameter(name, default, overrides.get(name, default))
              for name, default in defaults.items()}
    if validate is not None:
        problem = validate(dict(values))
        if problem:
            raise ParameterError(str(problem))
    return values


def parameter_type(default) -> int:
    """Return the rcl_interfaces ParameterType of a declared default.

    3 = double, 9 = string array, ...
    """
    scalar = {'bool': 1, 'int': 2, 'float': 3, 'string': 4}
    if isinstance(default, list):
        return scalar[_kind_name(default[0]) if default else 'string'] + 5
    return scalar[_kind_name(default)]


class ParameterStore:
    """Declared parameters of one node: typed values, which are read-only, validation.

    Both backends keep their parameters here so that ``ros2 param set`` means the same
    on each: a parameter not declared ``live`` is read-only (the set is refused with
    the reason, as rclpy does for a read-only descriptor), a live one is typed like
    its default, validated with its group's validator and then handed to the node's
    ``on_change`` callback, which applies it.
    """

    def __init__(self):
        self.defaults: dict[str, object] = {}
        self.values: dict[str, object] = {}
        self.live: set[str] = set()
        self.descriptions: dict[str, str] = {}
        self._groups: list[tuple[list[str], object, object]] = []

    def declare(self, defaults: dict, overrides: dict, validate=None, live=(),
                on_change=None, descriptions=None, validate_now: bool = True) -> dict:
        """Declare ``defaults`` with ``overrides`` applied.

        ``validate`` runs now (unless ``validate_now`` is false) and on every set.
        """
        defaults = {k: list(v) if isinstance(v, tuple) else v for k, v in defaults.items()}
        already = [n for n in defaults if n in self.defaults]
        if already:
            raise ValueError(f'parameters already declared: {", ".join(already)}')
        unknown = [n for n in live if n not in defaults]
        if unknown:
            raise ValueError(f'live parameters not declared: {", ".join(unknown)}')
        values = resolve_parameters(defaults, overrides, validate if validate_now else None)
        self.defaults.update(defaults)
        self.values.update(values)
        self.live.update(live)
        self.descriptions.update(descriptions or {})
        self._groups.append((list(defaults), validate, on_change))
        return dict(values)

    def read_only(self, name: str) -> bool:
        return name in self.defaults and name not in self.live

    def check(self, changes: dict):
        """Return None if ``changes`` (name -> value) can be applied, else the reason.

        The values are typed in place (int -> float where a float is declared).
        """
        pending = dict(self.values)
        for name, value in list(changes.items()):
            if name not in self.defaults:
                continue
            if self.read_only(name):
                return f'Trying to set a read-only parameter: {name}.'   # rclpy's words
            try:
                pending[name] = changes[name] = coerce_parameter(
                    name, self.defaults[name], value)
            except ParameterError as exc:
                return str(exc)
        for names, validate, _ in self._groups:
            if validate is not None and any(n in changes for n in names):
                problem = validate({n: pending[n] for n in names})
                if problem:
                    return str(problem)
        return None

    def apply(self, changes: dict):
        """Store checked ``changes`` and tell each group's ``on_change`` what changed."""
        mine = {n: v for n, v in changes.items() if n in self.defaults}
        self.values.update(mine)
        for names, _, on_change in self._groups:
            changed = {n: mine[n] for n in names if n in mine}
            if changed and on_change is not None:
                on_change(changed)
