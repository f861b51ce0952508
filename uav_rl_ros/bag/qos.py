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

"""Offered QoS profiles as rosbag2 (Jazzy, metadata version 9) stores them.

rosbag2 keeps each topic's offered QoS so that ``ros2 bag play`` can offer the same.
In the MCAP channel metadata it is the text yaml-cpp dumps for a sequence of profiles,
with string enums since version 9; older bags hold the integer enums of rmw.
"""

import yaml


# What Jazzy's rmw reports for an unset deadline/lifespan/lease: RMW_DURATION_INFINITE.
INFINITE = {'sec': 9223372036, 'nsec': 854775807}

# The three profiles of msg_docs/topics.md (and rclpy's sensor-data profile).
PROFILES = {
    'reliable': {'history': 'keep_last', 'depth': 10, 'reliability': 'reliable',
                 'durability': 'volatile'},
    'sensor': {'history': 'keep_last', 'depth': 5, 'reliability': 'best_effort',
               'durability': 'volatile'},
    'latched': {'history': 'keep_last', 'depth': 1, 'reliability': 'reliable',
                'durability': 'transient_local'},
}

_KEYS = ('history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
         'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions')

# rmw enum values, for the integer form of metadata version <= 8.
_ENUMS = {
    'history': {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'},
    'reliability': {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
                    4: 'best_available'},
    'durability': {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
                   4: 'best_available'},
    'liveliness': {0: 'system_default', 1: 'automatic', 2: 'manual_by_node',
                   3: 'manual_by_topic', 4: 'unknown', 5: 'best_available'},
}


def profile(spec) -> dict:
    """Return a complete QoS dict for a profile name of PROFILES or a partial dict."""
    if isinstance(spec, str):
        if spec not in PROFILES:
            raise ValueError(f'unknown QoS profile {spec!r}; expected one of '
                             f'{", ".join(PROFILES)}')
        spec = PROFILES[spec]
    full = {'history': 'keep_last', 'depth': 10, 'reliability': 'reliable',
            'durability': 'volatile', 'deadline': dict(INFINITE),
            'lifespan': dict(INFINITE), 'liveliness': 'automatic',
            'liveliness_lease_duration': dict(INFINITE),
            'avoid_ros_namespace_conventions': False}
    unknown = set(spec) - set(_KEYS)
    if unknown:
        raise ValueError(f'unknown QoS policy {sorted(unknown)[0]!r}')
    full.update(spec)
    return full


def _scalar(value) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    return str(value)


def dump(profiles) -> str:
    """Return the offered_qos_profiles text for a list of QoS dicts, as Jazzy writes it."""
    lines = []
    for qos in profiles:
        first = True
        for key in _KEYS:
            value = qos[key]
            lead = '- ' if first else '  '
            first = False
            if isinstance(value, dict):
                lines.append(f'{lead}{key}:')
                lines.append(f'    sec: {value["sec"]}')
                lines.append(f'    nsec: {value["nsec"]}')
            else:
                lines.append(f'{lead}{key}: {_scalar(value)}')
    # yaml-cpp's Dump ends without a newline.
    return '\n'.join(lines)


def parse(text: str) -> list:
    """Parse an offered_qos_profiles text (integer or string enums) into QoS dicts.

    Returns an empty list for empty or unreadable text: QoS is informative only.
    """
    if not text or not text.strip():
        return []
    try:
        loaded = yaml.safe_load(text)
    except yaml.YAMLError:
        return []
    if not isinstance(loaded, list):
        return []
    out = []
    for item in loaded:
        if not isinstance(item, dict):
            continue
        qos = dict(item)
        for key, names in _ENUMS.items():
            if isinstance(qos.get(key), int) and not isinstance(qos.get(key), bool):
                qos[key] = names.get(qos[key], 'unknown')
        out.append(qos)
    return out
