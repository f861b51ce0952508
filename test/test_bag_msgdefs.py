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

"""The bag layer's message definitions and type hashes agree with ROS 2 Jazzy (rosbags)."""

import pytest
from rosbags.typesys import get_types_from_msg, get_typestore, Stores

from uav_rl_ros.bag import msgdefs


JAZZY = get_typestore(Stores.ROS2_JAZZY)


def _sections(text):
    """Split a rosbag2 schema text into {pkg/msg/Type: own text} (root first)."""
    parts = text.split(msgdefs.SEPARATOR + '\n')
    out = [(None, parts[0])]
    for part in parts[1:]:
        first, rest = part.split('\n', 1)
        assert first.startswith('MSG: '), first
        out.append((msgdefs.full_name(first[len('MSG: '):]), rest))
    return out


@pytest.mark.parametrize('ros_type', msgdefs.TRACKING_TYPES)
def test_type_hash_constant_equals_rosbags_jazzy_hash(ros_type):
    assert msgdefs.TYPE_HASHES[ros_type] == JAZZY.hash_rihs01(ros_type)


@pytest.mark.parametrize('ros_type', msgdefs.TRACKING_TYPES)
def test_schema_text_defines_exactly_the_jazzy_types(ros_type):
    text = msgdefs.MSGDEFS[ros_type]
    sections = _sections(text)
    types = {}
    for name, body in sections:
        types.update(get_types_from_msg(body, name or ros_type))
    for name, fields in types.items():
        assert fields == JAZZY.fielddefs[name], name
    store = get_typestore(Stores.EMPTY)
    store.register(types)
    # The hash covers every nested field, so equal hashes mean equal definitions.
    assert store.hash_rihs01(ros_type) == msgdefs.TYPE_HASHES[ros_type]


@pytest.mark.parametrize('ros_type', msgdefs.TRACKING_TYPES)
def test_schema_text_lists_each_jazzy_dependency_once_in_short_form(ros_type):
    text = msgdefs.MSGDEFS[ros_type]
    names = [line[len('MSG: '):] for line in text.splitlines() if line.startswith('MSG: ')]
    assert len(names) == len(set(names))
    assert all(name.count('/') == 1 for name in names)
    jazzy_text, _ = JAZZY.generate_msgdef(ros_type, ros_version=2)
    jazzy_names = {line[len('MSG: '):] for line in jazzy_text.splitlines()
                   if line.startswith('MSG: ')}
    assert set(names) == jazzy_names
    assert f'\n{"=" * 80}\nMSG: ' in text or not names
    assert not text.startswith('MSG:')


def test_quaternion_keeps_its_identity_default():
    # Jazzy's Quaternion.msg gives w a default of 1; viewers rely on it.
    assert 'float64 w 1' in msgdefs.msgdef('geometry_msgs/msg/Quaternion')
    assert 'float64 w 1' in msgdefs.MSGDEFS['nav_msgs/msg/Path']


def test_unknown_type_is_a_key_error():
    with pytest.raises(KeyError):
        msgdefs.msgdef('std_msgs/msg/Nope')
