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

"""ROS 2 command-line arguments and name resolution, as rcl does them.

Covers the parts this suite needs: ``--ros-args ... [--]`` sections, ``-p/--param``,
``--params-file``, ``-r/--remap`` (topic rules, ``__ns``, ``__node``, node-targeted
``node:from:=to``), ``--log-level`` and the flags rcl accepts without a value. Values are
typed like rcl's YAML parser: unquoted ``true``/``yes``/``on`` are bools, integers are
int64, anything ``strtod`` reads is a double, quoted scalars are strings.

Parameter precedence follows rcl + rclpy: all sources land in one table keyed by node
name as written (``-p name:=v`` goes to ``/**``, ``-p node:name:=v`` to ``node``; nested
file names are joined as rcl joins them, and a name rcl refuses is refused), in the order
the keys first appear; within a key a later source replaces an earlier one. A node gets, key
by key in that order, the values of every key that matches its fully qualified name
(``/*`` one name token, ``/**`` any number), a later key's value replacing an earlier one:
so ``-p sim_node:rate:=3 -p rate:=1`` gives sim_node rate 1, as rclpy does.

Errors in user input raise :class:`RosArgsError` with one line naming the bad value.
"""

import math
import os
import re
from dataclasses import dataclass, field

import yaml

from ..param_files import join_node_key, node_key_problem, node_pattern_matches

__all__ = [
    'RosArgsError', 'RosArgs', 'RemapRule', 'parse_ros_args', 'expand_topic_name',
    'validate_node_name', 'validate_namespace', 'LOG_LEVELS',
]

LOG_LEVELS = ('debug', 'info', 'warn', 'error', 'fatal', 'unset')

_FLAGS = {  # rcl flags that take no value; accepted and ignored here
    '--enable-rosout-logs', '--disable-rosout-logs', '--enable-stdout-logs',
    '--disable-stdout-logs', '--enable-external-lib-logs', '--disable-external-lib-logs',
}
_VALUE_OPTIONS = {'-e', '--enclave', '--log-config-file', '--log-file-name'}

_TOKEN = r'[A-Za-z_][A-Za-z0-9_]*'
_NODE_NAME_RE = re.compile(r'^[A-Za-z_][A-Za-z0-9_]*$')
_PARAM_NAME_RE = re.compile(rf'^{_TOKEN}(\.{_TOKEN})*$')
_NODE_PREFIX_RE = re.compile(rf'^({_TOKEN}):(?!//)(.+)$')
_SUBST_RE = re.compile(r'\{([^{}]*)\}')


class RosArgsError(ValueError):
    """A user error in ROS arguments; the message is one line naming the bad value."""


@dataclass(frozen=True)
class RemapRule:
    """One remap rule, ``[node:]match:=replacement``.

    ``kind`` is 'topic', 'ns' (``__ns``), 'node' (``__node``) or 'service'
    (``rosservice://`` rules, kept but unused here).
    """

    kind: str
    match: str
    replacement: str
    node: str | None = None


@dataclass
class RosArgs:
    """Parsed command line: ROS parts plus the untouched non-ROS arguments."""

    remaps: list[RemapRule] = field(default_factory=list)
    # node key as written ('/**', 'sim_node', '/**/sim_node', 'uav2/sim_node') -> {param: value}
    param_table: dict[str, dict[str, object]] = field(default_factory=dict)
    # (node key, parameter) -> 'cli' (-p) or 'file'; a -p stays 'cli' if a later file repeats it
    param_origin: dict[tuple[str, str], str] = field(default_factory=dict)
    params_files: list[str] = field(default_factory=list)
    log_level: str | None = None
    logger_levels: dict[str, str] = field(default_factory=dict)
    enclave: str | None = None
    non_ros_args: list[str] = field(default_factory=list)

    def node_name(self, name: str) -> str:
        """Node name after the first applicable ``__node`` rule."""
        for rule in self.remaps:
            if rule.kind == 'node' and rule.node in (None, name):
                return rule.replacement
        return name

    def node_namespace(self, name: str, namespace: str = '/') -> str:
        """Return the namespace after the first applicable ``__ns`` rule.

        Rules match the node's original name; a relative default namespace is made
        absolute.
        """
        for rule in self.remaps:
            if rule.kind == 'ns' and rule.node in (None, name):
                return rule.replacement
        if not namespace:
            return '/'
        ns = namespace if namespace.startswith('/') else '/' + namespace
        validate_namespace(ns)
        return ns

    def resolve_topic(self, topic: str, node_name: str, namespace: str) -> str:
        """Expand ``topic`` for the node, then apply the first matching topic remap."""
        expanded = expand_topic_name(topic, node_name, namespace)
        for rule in self.remaps:
            if rule.kind != 'topic' or rule.node not in (None, node_name):
                continue
            if expand_topic_name(rule.match, node_name, namespace) == expanded:
                return expand_topic_name(rule.replacement, node_name, namespace)
        return expanded

    def parameter_overrides(self, node_fqn: str) -> dict[str, object]:
        """Return the parameter values for the node ``node_fqn`` (e.g. '/uav2/sim_node').

        Every node key that matches, in table order, later ones replacing earlier values
        (rclpy's _populate_node_parameters_from_rcl_params).
        """
        values: dict[str, object] = {}
        for pattern, params in self.param_table.items():
            if node_pattern_matches(pattern, node_fqn):
                values.update(params)
        return values

    def addressed_names(self, node_fqn: str) -> set[str]:
        """Names given to this node on purpose: by ``-p``, or by a file key naming the node.

        A key that names the node (``/sim_node``, ``/**/sim_node``) addresses it; one whose
        node name is a wildcard (``/**``, ``/uav2/*``) is a shared file's entry for many
        nodes, and a node that lacks one of its parameters is not told off for it.
        """
        def names_the_node(pattern):
            return pattern.rstrip('/').rsplit('/', 1)[-1] not in ('*', '**')

        return {name for pattern, params in self.param_table.items()
                if node_pattern_matches(pattern, node_fqn) for name in params
                if self.param_origin.get((pattern, name)) == 'cli' or names_the_node(pattern)}

    def node_log_level(self, node_name: str) -> str | None:
        return self.logger_levels.get(node_name, self.log_level)


# --- names ---------------------------------------------------------------------------

def validate_node_name(name: str) -> str:
    if not _NODE_NAME_RE.match(name or ''):
        raise RosArgsError(
            f"invalid node name {name!r}: use letters, digits and '_', not starting "
            'with a digit')
    return name


def validate_namespace(ns: str) -> str:
    if ns == '/':
        return ns
    if not ns.startswith('/') or ns.endswith('/') or '//' in ns:
        raise RosArgsError(f'invalid namespace {ns!r}: must be absolute like /uav2')
    for token in ns[1:].split('/'):
        if not _NODE_NAME_RE.match(token):
            raise RosArgsError(f'invalid namespace {ns!r}: bad token {token!r}')
    return ns


def expand_topic_name(name: str, node_name: str, namespace: str) -> str:
    """Expand a topic name as rcl_expand_topic_name does, then validate it.

    ``{node}``/``{ns}`` substitutions, ``~`` (the node's private namespace) and the node
    namespace for relative names.
    """
    original = name
    if not name:
        raise RosArgsError('invalid topic name: empty')

    def subst(m):
        key = m.group(1)
        if key == 'node':
            return node_name
        if key in ('ns', 'namespace'):
            return namespace
        raise RosArgsError(f'invalid topic name {original!r}: unknown substitution {{{key}}}')

    name = _SUBST_RE.sub(subst, name)
    if name.startswith('//'):  # '{ns}/x' in the root namespace
        name = name[1:]
    private = f'/{node_name}' if namespace == '/' else f'{namespace}/{node_name}'
    if name == '~':
        name = private
    elif name.startswith('~/'):
        name = private + name[1:]
    elif name.startswith('~'):
        raise RosArgsError(f"invalid topic name {original!r}: '~' must be followed by '/'")
    elif not name.startswith('/'):
        name = namespace.rstrip('/') + '/' + name
    _validate_full_topic(name, original)
    return name


def _validate_full_topic(name: str, original: str):
    if name == '/':
        raise RosArgsError(f'invalid topic name {original!r}: resolves to /')
    if name.endswith('/') or '//' in name:
        raise RosArgsError(f'invalid topic name {original!r}: empty token')
    for token in name[1:].split('/'):
        if not re.match(r'^[A-Za-z0-9_]+$', token):
            raise RosArgsError(f'invalid topic name {original!r}: bad token {token!r}')
        if token[0].isdigit():
            raise RosArgsError(
                f'invalid topic name {original!r}: token {token!r} starts with a digit')


# --- values --------------------------------------------------------------------------

_BOOL_TRUE = {'y', 'Y', 'yes', 'Yes', 'YES', 'true', 'True', 'TRUE', 'on', 'On', 'ON'}
_BOOL_FALSE = {'n', 'N', 'no', 'No', 'NO', 'false', 'False', 'FALSE', 'off', 'Off', 'OFF'}
_INT_RE = re.compile(r'^[+-]?(0|[1-9][0-9]*|0[xX][0-9a-fA-F]+)$')
_SPECIAL_FLOATS = {
    '.nan': math.nan, '.NaN': math.nan, '.NAN': math.nan,
    '.inf': math.inf, '.Inf': math.inf, '.INF': math.inf,
    '+.inf': math.inf, '+.Inf': math.inf, '+.INF': math.inf,
    '-.inf': -math.inf, '-.Inf': -math.inf, '-.INF': -math.inf,
}


def _plain_scalar(text: str, where: str):
    """Type an unquoted YAML scalar the way rcl_yaml_param_parser does."""
    if text == '' or text in ('~', 'null', 'Null', 'NULL'):
        raise RosArgsError(f'{where}: no value given')
    if text in _BOOL_TRUE:
        return True
    if text in _BOOL_FALSE:
        return False
    if _INT_RE.match(text):
        value = int(text, 0)
        if not -2**63 <= value < 2**63:
            raise RosArgsError(f'{where}: integer {text} out of int64 range')
        return value
    if text in _SPECIAL_FLOATS:
        return _SPECIAL_FLOATS[text]
    if '_' not in text:
        try:
            return float(text)
        except ValueError:
            pass
    return text


_STR_TAG = 'tag:yaml.org,2002:str'


def _node_value(node, where: str):
    """Python value of a composed YAML node (scalar or flat sequence)."""
    if isinstance(node, yaml.ScalarNode):
        if node.style is not None:  # quoted or block scalar: always a string
            return node.value
        implicit = yaml.resolver.Resolver().resolve(yaml.ScalarNode, node.value, (True, False))
        if node.tag == _STR_TAG and implicit != _STR_TAG:  # explicit '!!str 5'
            return node.value
        return _plain_scalar(node.value, where)
    if isinstance(node, yaml.SequenceNode):
        values = [_node_value(item, where) for item in node.value]
        if any(isinstance(v, list) for v in values):
            raise RosArgsError(f'{where}: nested lists are not parameter values')
        kinds = {_kind(v) for v in values}
        if len(kinds) > 1:
            raise RosArgsError(f'{where}: list mixes types {sorted(kinds)}')
        return values
    raise RosArgsError(f'{where}: a mapping is not a parameter value')


def _kind(v) -> str:
    if isinstance(v, bool):
        return 'bool'
    if isinstance(v, int):
        return 'integer'
    if isinstance(v, float):
        return 'double'
    return 'string'


def parse_param_value(text: str, where: str):
    """Type the value of ``-p name:=VALUE`` as rcl does (YAML rules)."""
    try:
        node = yaml.compose(text)
    except yaml.YAMLError as exc:
        raise RosArgsError(f'{where}: malformed YAML value {text!r} ({_yaml_problem(exc)})')
    if node is None:
        raise RosArgsError(f'{where}: no value given')
    return _node_value(node, where)


def _yaml_problem(exc) -> str:
    mark = getattr(exc, 'problem_mark', None)
    problem = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
    return f'{problem} at line {mark.line + 1}' if mark is not None else problem


# --- params files --------------------------------------------------------------------

def _load_params_file(path: str, table: dict, origin: dict):
    if not os.path.isfile(path):
        raise RosArgsError(f'params file not found: {path}')
    try:
        with open(path, encoding='utf-8') as f:
            root = yaml.compose(f)
    except yaml.YAMLError as exc:
        raise RosArgsError(f'params file {path}: malformed YAML ({_yaml_problem(exc)})')
    except (OSError, UnicodeError) as exc:
        raise RosArgsError(f'params file {path}: cannot read ({exc})')
    if root is None:
        return
    if not isinstance(root, yaml.MappingNode):
        raise RosArgsError(f'params file {path}: top level must map node names to '
                           'ros__parameters')
    found = _walk_nodes(root, [], path, table, origin)
    if not found:
        raise RosArgsError(f'params file {path}: no ros__parameters section')


def _scalar_key(key_node, path, what) -> str:
    if not isinstance(key_node, yaml.ScalarNode):
        raise RosArgsError(f'params file {path}: a {what} must be a plain name, got a '
                           f'{"list" if isinstance(key_node, yaml.SequenceNode) else "mapping"}')
    return key_node.value


def _walk_nodes(node, names, path, table, origin) -> bool:
    keys = [_scalar_key(k, path, 'node name') for k, _ in node.value]
    if 'ros__parameters' in keys and len(keys) > 1:
        # rcl: "Internal error creating param namespace"
        raise RosArgsError(f'params file {path}: {"/".join(names) or "the top level"} holds '
                           'ros__parameters and other node names side by side')
    found = False
    for key, (_, value_node) in zip(keys, node.value):
        if key == 'ros__parameters':
            if not names:
                raise RosArgsError(f'params file {path}: ros__parameters needs a node name '
                                   'above it (e.g. /**: or /sim_node:)')
            # Kept as written (rcl stores the joined name as is; rclpy adds the leading '/'
            # only to match), so 'sim_node' and '/sim_node' stay two keys in their order.
            pattern = ''
            for name in names:
                pattern = join_node_key(pattern, name)
            problem = node_key_problem(pattern)
            if problem:
                raise RosArgsError(f'params file {path}: node name {pattern!r} is not valid '
                                   f'({problem})')
            params = table.setdefault(pattern, {})
            if isinstance(value_node, yaml.MappingNode):
                _flatten_params(value_node, '', path, params, pattern, origin)
            elif not (isinstance(value_node, yaml.ScalarNode) and value_node.value == ''):
                raise RosArgsError(f'params file {path}: ros__parameters of {pattern} must '
                                   'be a mapping')
            found = True
        elif isinstance(value_node, yaml.MappingNode):
            found = _walk_nodes(value_node, names + [key], path, table, origin) or found
        else:
            raise RosArgsError(f'params file {path}: {key!r} is neither a node name nor '
                               'ros__parameters')
    return found


def _flatten_params(node, prefix, path, params, pattern, origin):
    for key_node, value_node in node.value:
        name = f'{prefix}{_scalar_key(key_node, path, "parameter name")}'
        if isinstance(value_node, yaml.MappingNode):
            _flatten_params(value_node, name + '.', path, params, pattern, origin)
        else:
            params[name] = _node_value(value_node, f'params file {path}: parameter {name!r}')
            # a -p stays the parameter's origin even when a later file repeats the name
            if origin.get((pattern, name)) != 'cli':
                origin[(pattern, name)] = 'file'


# --- the parser ----------------------------------------------------------------------

def _parse_remap(rule: str) -> RemapRule:
    if ':=' not in rule:
        raise RosArgsError(f"bad remap rule {rule!r}: expected from:=to")
    lhs, rhs = rule.split(':=', 1)
    node = None
    m = _NODE_PREFIX_RE.match(lhs)
    if m:
        node, lhs = m.group(1), m.group(2)
    if not lhs or not rhs:
        raise RosArgsError(f"bad remap rule {rule!r}: empty side")
    if lhs == '__ns':
        ns = rhs if rhs.startswith('/') else None
        if ns is None:
            raise RosArgsError(f"bad remap rule {rule!r}: namespace must start with '/'")
        try:
            validate_namespace(ns)
        except RosArgsError as exc:
            raise RosArgsError(f'bad remap rule {rule!r}: {exc}') from None
        return RemapRule('ns', lhs, ns, node)
    if lhs in ('__node', '__name'):
        if not _NODE_NAME_RE.match(rhs):
            raise RosArgsError(f"bad remap rule {rule!r}: invalid node name {rhs!r}")
        return RemapRule('node', lhs, rhs, node)
    if lhs.startswith('rosservice://'):
        return RemapRule('service', lhs[len('rosservice://'):], rhs, node)
    if lhs.startswith('rostopic://'):
        lhs = lhs[len('rostopic://'):]
    for side in (lhs, rhs):
        try:
            expand_topic_name(side, 'node', '/')
        except RosArgsError as exc:
            raise RosArgsError(f'bad remap rule {rule!r}: {exc}') from None
    return RemapRule('topic', lhs, rhs, node)


def _parse_param_rule(rule: str, table: dict, origin: dict):
    where = f'bad parameter -p {rule!r}'
    if ':=' not in rule:
        raise RosArgsError(f'{where}: expected name:=value')
    lhs, text = rule.split(':=', 1)
    pattern = '/**'
    m = _NODE_PREFIX_RE.match(lhs)
    if m and _PARAM_NAME_RE.match(m.group(2)):
        pattern, lhs = m.group(1), m.group(2)       # as rcl stores it: no leading '/'
    if not _PARAM_NAME_RE.match(lhs):
        raise RosArgsError(f'{where}: invalid parameter name {lhs!r}')
    table.setdefault(pattern, {})[lhs] = parse_param_value(text, where)
    origin[(pattern, lhs)] = 'cli'


def _parse_log_level(arg: str, args: RosArgs):
    if ':=' in arg:
        logger, level = arg.split(':=', 1)
        if not logger:
            raise RosArgsError(f'bad --log-level {arg!r}: empty logger name')
    else:
        logger, level = None, arg
    if level.lower() not in LOG_LEVELS:
        raise RosArgsError(f'bad --log-level {arg!r}: level must be one of '
                           f'{", ".join(LOG_LEVELS)}')
    if logger is None:
        args.log_level = level.lower()
    else:
        args.logger_levels[logger] = level.lower()


def parse_ros_args(argv: list[str] | None) -> RosArgs:
    """Split ``argv`` into ROS arguments (parsed) and the rest (kept in order)."""
    out = RosArgs()
    argv = list(argv or [])
    i, in_ros = 0, False
    while i < len(argv):
        arg = argv[i]
        if arg == '--ros-args':
            in_ros = True
            i += 1
            continue
        if not in_ros:
            out.non_ros_args.append(arg)
            i += 1
            continue
        if arg == '--':
            in_ros = False
            i += 1
            continue
        if arg in _FLAGS:
            i += 1
            continue
        takes_value = arg in ('-r', '--remap', '-p', '--param', '--params-file',
                              '--log-level') or arg in _VALUE_OPTIONS
        if not takes_value:
            raise RosArgsError(f'unknown ROS argument {arg!r}')
        if i + 1 >= len(argv) or argv[i + 1] in ('--', '--ros-args'):
            raise RosArgsError(f'ROS argument {arg} needs a value')
        value = argv[i + 1]
        if arg in ('-r', '--remap'):
            out.remaps.append(_parse_remap(value))
        elif arg in ('-p', '--param'):
            _parse_param_rule(value, out.param_table, out.param_origin)
        elif arg == '--params-file':
            _load_params_file(value, out.param_table, out.param_origin)
            out.params_files.append(value)
        elif arg == '--log-level':
            _parse_log_level(value, out)
        elif arg in ('-e', '--enclave'):
            out.enclave = value
        i += 2
    return out
