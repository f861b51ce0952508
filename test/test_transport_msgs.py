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

"""The DDS backend's message classes against rosbags' Jazzy typestore: same fields in the
same order, byte-identical CDR for random non-trivial values, round trips through our
codec and the cyclonedds binding, DDS type names, and the RIHS01 hash constants."""

import random

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.base import Nodetype

from uav_rl_ros.wire import cdr, msgs

TS = get_typestore(Stores.ROS2_JAZZY)
NAMES = sorted(msgs.TYPES)

_NP = {'float64': np.float64, 'float32': np.float32, 'uint8': np.uint8, 'char': np.uint8,
       'int32': np.int32, 'uint32': np.uint32, 'bool': np.bool_, 'int64': np.int64,
       'uint64': np.uint64, 'octet': np.uint8, 'byte': np.uint8}


def _base_value(rng, base, bound):
    if base == 'float64':
        return rng.uniform(-1e6, 1e6)
    if base == 'float32':
        return rng.randint(-4000, 4000) / 8.0  # exactly representable in float32
    if base == 'int32':
        return rng.randint(-2**31, 2**31 - 1)
    if base == 'uint32':
        return rng.randint(0, 2**32 - 1)
    if base == 'int64':
        return rng.randint(-2**63, 2**63 - 1)
    if base == 'uint64':
        return rng.randint(0, 2**64 - 1)
    if base in ('uint8', 'char', 'octet', 'byte'):
        return rng.randint(0, 255)
    if base == 'bool':
        return rng.random() < 0.5
    if base == 'string':
        n = rng.randint(0, min(bound or 9, 9))
        return ''.join(rng.choice('abcxyz_/é ') for _ in range(n))
    raise AssertionError(f'no generator for {base}')


def _make(rng, typename, depth=0):
    """(our message, rosbags message) with the same random content."""
    _, fields = TS.fielddefs[typename]
    ours, theirs = {}, {}
    for fname, (ntype, desc) in fields:
        ours[fname], theirs[fname] = _make_field(rng, ntype, desc, depth)
    return msgs.TYPES[typename](**ours), TS.types[typename](**theirs)


def _make_field(rng, ntype, desc, depth):
    if ntype == Nodetype.BASE:
        v = _base_value(rng, desc[0], desc[1])
        return v, v
    if ntype == Nodetype.NAME:
        return _make(rng, desc, depth + 1)
    if ntype in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        (sub_ntype, sub_desc), count = desc
        if ntype == Nodetype.SEQUENCE:
            # desc carries the bound of a bounded sequence (0: unbounded)
            count = rng.randint(0, min(3 if depth < 2 else 1, count or 3))
        pairs = [_make_field(rng, sub_ntype, sub_desc, depth + 1) for _ in range(count)]
        ours = [p[0] for p in pairs]
        if sub_ntype == Nodetype.BASE and sub_desc[0] != 'string':
            theirs = np.array(ours, dtype=_NP[sub_desc[0]])
            if sub_desc[0] in ('uint8', 'char', 'octet', 'byte'):
                ours = bytes(ours)
            return ours, theirs
        return ours, [p[1] for p in pairs]
    raise AssertionError(f'unhandled node type {ntype}')


def test_registry_covers_the_suite_types():
    wanted = {
        'builtin_interfaces/msg/Time', 'builtin_interfaces/msg/Duration',
        'std_msgs/msg/Header', 'std_msgs/msg/Float64', 'std_msgs/msg/String',
        'std_msgs/msg/ColorRGBA', 'std_msgs/msg/MultiArrayDimension',
        'std_msgs/msg/MultiArrayLayout', 'std_msgs/msg/Float64MultiArray',
        'geometry_msgs/msg/Vector3', 'geometry_msgs/msg/Twist', 'geometry_msgs/msg/Point',
        'geometry_msgs/msg/Quaternion', 'geometry_msgs/msg/Pose',
        'geometry_msgs/msg/PoseStamped', 'geometry_msgs/msg/PointStamped',
        'nav_msgs/msg/Path', 'visualization_msgs/msg/Marker',
        'visualization_msgs/msg/MarkerArray', 'visualization_msgs/msg/UVCoordinate',
        'visualization_msgs/msg/MeshFile', 'sensor_msgs/msg/CompressedImage',
        'rmw_dds_common/msg/Gid', 'rmw_dds_common/msg/NodeEntitiesInfo',
        'rmw_dds_common/msg/ParticipantEntitiesInfo',
    }
    assert wanted <= set(msgs.TYPES)


@pytest.mark.parametrize('name', NAMES)
def test_fields_and_dds_type_name_match_jazzy(name):
    cls = msgs.TYPES[name]
    _, fields = TS.fielddefs[name]
    assert list(cls.__annotations__) == [f for f, _ in fields]
    pkg, _, short = name.split('/')
    assert cls.__idl_typename__ == f'{pkg}::msg::dds_::{short}_'
    assert msgs.dds_type_name(name) == cls.__idl_typename__
    cls()  # every field has a default


@pytest.mark.parametrize('name', NAMES)
def test_cdr_bytes_identical_to_rosbags_and_round_trip(name):
    cls = msgs.TYPES[name]
    rng = random.Random(name)
    for _ in range(6):
        ours, theirs = _make(rng, name)
        expected = bytes(TS.serialize_cdr(theirs, name))
        data = msgs.serialize(ours)
        assert data[:4] == b'\x00\x01\x00\x00'
        assert data == expected
        # the cyclonedds binding's own serialiser agrees as well
        assert ours.serialize(use_version_2=False) == expected
        assert msgs.deserialize(name, data) == ours
        # rmw pads payloads to 4 bytes; padding must not matter
        assert cdr.decode(cls, data + bytes((-len(data)) % 4)) == ours
        back = TS.deserialize_cdr(data, name)
        assert bytes(TS.serialize_cdr(back, name)) == expected


def test_defaults_match_rclpy_conventions():
    assert msgs.Quaternion().w == 1.0
    t = msgs.TYPES['geometry_msgs/msg/Twist'](linear=msgs.Vector3(x=1.0))
    assert (t.linear.x, t.angular.z) == (1.0, 0.0)
    assert msgs.Marker.DELETEALL == 3 and msgs.Marker.SPHERE == 2
    assert 'SPHERE' not in msgs.Marker.__annotations__


def test_rihs01_constants_match_rosbags():
    assert set(msgs.TYPE_HASHES) == set(msgs.TYPES)
    for name in NAMES:
        assert msgs.TYPE_HASHES[name] == TS.hash_rihs01(name), name


def test_malformed_payloads_are_value_errors():
    data = msgs.serialize(msgs.String(data='hello'))
    with pytest.raises(ValueError):
        cdr.decode(msgs.String, data[:9])
    with pytest.raises(ValueError):
        cdr.decode(msgs.String, b'\x01\x02')
    with pytest.raises(TypeError):
        msgs.serialize(msgs.Time(sec=1.5))
    with pytest.raises(TypeError):
        msgs.serialize(msgs.NodeEntitiesInfo(node_name='x' * 300))


def test_big_endian_payload_falls_back_to_binding():
    # CDR_BE header 00 00: Time{sec=1, nanosec=2}
    data = b'\x00\x00\x00\x00' + (1).to_bytes(4, 'big') + (2).to_bytes(4, 'big')
    assert cdr.decode(msgs.Time, data) == msgs.Time(sec=1, nanosec=2)
