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

"""Which entries of a ROS 2 params file apply to a node, as rclpy decides it.

Plain Python (``re`` only), so the launch file can use it in ``ros2 launch``'s own
interpreter, which need not have the package's dependencies.
"""

import re

__all__ = ['clock_remapping', 'join_node_key', 'node_entries', 'node_key_problem',
           'node_pattern_matches', 'params_for_node']

_NAME = re.compile(r'[A-Za-z_][A-Za-z0-9_]*')     # used with fullmatch: no trailing newline


def join_node_key(prefix: str, name: str) -> str:
    """Join nested params-file node names as rcl does (``uav2``, ``sim_node``: ``uav2/sim_node``).

    No separator is added after a prefix that ends with one; none is removed either, so
    ``/uav2`` + ``/sim_node`` is ``/uav2//sim_node``, which `node_key_problem` refuses.
    """
    if not prefix:
        return name
    return prefix + ('' if prefix.endswith('/') else '/') + name


def node_key_problem(key: str) -> str | None:
    """Why rcl refuses a params-file node key (rcl_yaml_param_parser's _validate_name), or None.

    Namespace tokens and the node name are names (letters, digits, '_', not starting with
    a digit) or the wildcards ``*`` / ``**``; an empty token is a repeated slash.
    """
    if key in ('/**', '/*'):
        return None
    cut = key.rfind('/') + 1
    namespace, node = key[:cut], key[cut:]
    if namespace:
        if not namespace.startswith('/'):
            namespace = '/' + namespace
        for token in namespace[1:-1].split('/') if len(namespace) > 1 else []:
            if not token:
                return f'{namespace} contains a repeated forward slash'
            if token not in ('*', '**') and not _NAME.fullmatch(token):
                return (f'namespace token {token!r}: use letters, digits and _, not '
                        'starting with a digit, or a wildcard * / **')
    if node not in ('*', '**') and not _NAME.fullmatch(node):
        return (f'node name {node!r}: use letters, digits and _, not starting with a digit, '
                'or a wildcard * / **')
    return None


def node_pattern_matches(pattern: str, node_fqn: str) -> bool:
    """Tell whether a params-file node key matches a fully qualified node name.

    As rclpy does it: each ``/*`` becomes one ``/name`` token, so ``/**`` is any number of
    them (``/**/sim_node`` matches ``/sim_node`` and ``/a/b/sim_node``); the rest is literal.
    """
    if not pattern.startswith('/'):
        pattern = '/' + pattern
    parts = pattern.split('/*')
    regex = [re.escape(parts[0])]
    for part in parts[1:]:
        regex.append(r'(/\w+)')
        if part.startswith('*'):
            regex.append('*')
            part = part[1:]
        regex.append(re.escape(part))
    return re.fullmatch(''.join(regex), node_fqn) is not None


def node_entries(data: dict, prefix: str = '') -> list:
    """Return the ``(node key, ros__parameters)`` pairs of a loaded params file, in file order.

    Nested node names are joined as rcl joins them. What rcl refuses raises ValueError
    naming it: a node name rcl would not take, a name that is not a string, a value that
    is neither a node's mapping nor ``ros__parameters``, and ``ros__parameters`` beside
    other node names or at the top level.
    """
    out = []
    keys = list(data or {})
    if 'ros__parameters' in keys and (len(keys) > 1 or not prefix):
        raise ValueError(f'{prefix or "the top level"}: ros__parameters must be the only '
                         'entry under a node name')
    for key in keys:
        block = data[key]
        if not isinstance(key, str):
            raise ValueError(f'node name {key!r} is not a string')
        if key == 'ros__parameters':
            if block not in (None, '') and not isinstance(block, dict):
                raise ValueError(f'ros__parameters of {prefix} must be a mapping')
            problem = node_key_problem(prefix)
            if problem:
                raise ValueError(f'node name {prefix!r} is not valid: {problem}')
            out.append((prefix, dict(block or {})))
            continue
        if not isinstance(block, dict):
            raise ValueError(f'{join_node_key(prefix, key)!r} is neither a node name nor '
                             'ros__parameters')
        out.extend(node_entries(block, join_node_key(prefix, key)))
    return out


def params_for_node(data: dict, *node_fqns: str) -> dict:
    """Return the ``ros__parameters`` a loaded params file holds for a node.

    The node keys (``/**``, ``/**/sim_node``, ``/uav2/sim_node``, ``sim_node``, nested ones)
    that match any of ``node_fqns``, merged in file order as rclpy merges them; a key
    without a leading slash is taken from the root. The launchers pass the node's full
    name and its bare ``/<node>``: a file handed to one node keeps applying under a launch
    namespace.
    """
    values: dict = {}
    for key, block in node_entries(data):
        if any(node_pattern_matches(key, fqn) for fqn in node_fqns):
            values.update(block)
    return values


def clock_remapping(topic: str) -> list[tuple[str, str]]:
    """Remappings that move sim_node's absolute ``/clock`` to `topic` (none for ``/clock``).

    Raises ValueError (one line) for a name that is not an absolute ROS topic name.
    """
    tokens = topic[1:].split('/') if topic.startswith('/') else []
    if not tokens or not all(_NAME.fullmatch(t) for t in tokens):
        raise ValueError(f'clock topic {topic!r} is not an absolute ROS topic name '
                         'like /uav2/clock')
    return [] if topic == '/clock' else [('/clock', topic)]
