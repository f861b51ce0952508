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

__all__ = ['node_pattern_matches', 'params_for_node']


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


def params_for_node(data: dict, *node_fqns: str) -> dict:
    """Return the ``ros__parameters`` a loaded params file holds for a node.

    Top-level keys only (``/**``, ``/**/sim_node``, ``/uav2/sim_node``, ``sim_node``) that
    match any of ``node_fqns``, merged in file order as rclpy merges them; a key without a
    leading slash is taken from the root. The launchers pass the node's full name and its
    bare ``/<node>``: a file handed to one node keeps applying under a launch namespace.
    """
    values: dict = {}
    for key, block in (data or {}).items():
        if (isinstance(key, str) and isinstance(block, dict)
                and any(node_pattern_matches(key, fqn) for fqn in node_fqns)):
            values.update(block.get('ros__parameters') or {})
    return values
