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

"""CDR encoders/decoders of the tracking types against rosbags' Jazzy serializer."""

import numpy as np
import pytest
from rosbags.typesys import get_typestore, Stores

from uav_rl_ros.bag import cdr
from uav_rl_ros.bag.errors import BagError, CdrError


TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types


def ser(msg, little_endian=True):
    return bytes(TS.serialize_cdr(msg, msg.__msgtype__, little_endian=little_endian))


def stamp(ns):
    sec, nanosec = divmod(ns, 1_000_000_000)
    return T['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec)


def header(ns, frame):
    return T['std_msgs/msg/Header'](stamp=stamp(ns), frame_id=frame)


def vec(x, y, z):
    return T['geometry_msgs/msg/Vector3'](x=x, y=y, z=z)


def point(x, y, z):
    return T['geometry_msgs/msg/Point'](x=x, y=y, z=z)


def multiarray(data, dims, offset):
    dim_t = T['std_msgs/msg/MultiArrayDimension']
    layout = T['std_msgs/msg/MultiArrayLayout'](
        dim=[dim_t(label=lab, size=s, stride=st) for lab, s, st in dims], data_offset=offset)
    values = np.asarray(data, dtype=np.float64)
    return T['std_msgs/msg/Float64MultiArray'](layout=layout, data=values)


def pose_stamped(ns, frame, p, q):
    pose = T['geometry_msgs/msg/Pose'](position=point(*p),
                                       orientation=T['geometry_msgs/msg/Quaternion'](
                                           x=q[0], y=q[1], z=q[2], w=q[3]))
    return T['geometry_msgs/msg/PoseStamped'](header=header(ns, frame), pose=pose)


def test_float64_twist_string_match_rosbags():
    rng = np.random.default_rng(1)
    for x in [0.0, -1.5, 1e300, float(rng.normal())]:
        assert cdr.encode_float64(x) == ser(T['std_msgs/msg/Float64'](data=x))
    z, theta = 12.5, -2.25
    want = T['geometry_msgs/msg/Twist'](linear=vec(z, 0, 0), angular=vec(0, 0, theta))
    assert cdr.encode_twist(z, theta) == ser(want)
    assert cdr.encode_twist_vectors((1, 2, 3), (4, 5, 6)) == ser(
        T['geometry_msgs/msg/Twist'](linear=vec(1, 2, 3), angular=vec(4, 5, 6)))
    for s in ['', 'a', 'abc', 'abcd', '{"event": "start", "episode": 3}', 'héllo ✓']:
        assert cdr.encode_string(s) == ser(T['std_msgs/msg/String'](data=s))


@pytest.mark.parametrize('dims,offset,n', [
    ((), 0, 0), ((), 0, 3), ((('users', 15, 15),), 2, 17), ((('a', 2, 6), ('bb', 3, 3)), 0, 6),
    ((('xyz', 1, 1),), 1, 5), ((('', 0, 0),), 0, 1)])
def test_float64_multiarray_matches_rosbags(dims, offset, n):
    data = np.random.default_rng(n).normal(size=n)
    assert cdr.encode_float64_multiarray(data, dims, offset) == ser(
        multiarray(data, dims, offset))


def test_rss_layout_is_the_topic_contract():
    rss = np.random.default_rng(2).normal(-80, 5, 15)
    raw = cdr.encode_rss(7, 42, rss)
    assert raw == ser(multiarray(np.r_[7, 42, rss], [('users', 15, 15)], 2))
    assert cdr.encode_rss(7, 42, list(rss)) == raw
    episode, slot, values = cdr.decode_rss(raw)
    assert (episode, slot) == (7, 42)
    np.testing.assert_array_equal(values, rss)
    # A second K after the first must not reuse the first layout.
    episode, slot, values = cdr.decode_rss(cdr.encode_rss(1, 2, rss[:3]))
    assert (episode, slot, values.tolist()) == (1, 2, rss[:3].tolist())
    # sim_node's layout carries the move flown into the slot before the RSS.
    raw = ser(multiarray(np.r_[7, 42, 1.5, 0.25, rss], [('users', 15, 15)], 4))
    episode, slot, values = cdr.decode_rss(raw)
    assert (episode, slot) == (7, 42)
    np.testing.assert_array_equal(values, rss)


def test_point_stamped_and_path_match_rosbags():
    ns = 1_700_000_123_456_789_012
    want = T['geometry_msgs/msg/PointStamped'](header=header(ns, 'map'), point=point(1, -2, 50))
    assert cdr.encode_point_stamped(1, -2, 50, stamp_ns=ns) == ser(want)
    assert cdr.encode_point_stamped(1, 2, 3, stamp_ns=5, frame_id='odom_frame') == ser(
        T['geometry_msgs/msg/PointStamped'](header=header(5, 'odom_frame'), point=point(1, 2, 3)))
    for n in [0, 1, 4]:
        pos = np.random.default_rng(n).uniform(0, 100, (n, 3))
        stamps = [ns + i * 1000 for i in range(n)]
        quats = [(0.0, 0.0, np.sin(i / 2), np.cos(i / 2)) for i in range(n)]
        want = T['nav_msgs/msg/Path'](
            header=header(ns, 'map'),
            poses=[pose_stamped(stamps[i], 'map', pos[i], quats[i]) for i in range(n)])
        assert cdr.encode_path(pos, stamp_ns=ns, stamps_ns=stamps, orientations=quats) == ser(want)
    pos2 = np.array([[1.0, 2.0], [3.0, 4.0]])
    want = T['nav_msgs/msg/Path'](header=header(9, 'm'), poses=[
        pose_stamped(9, 'm', (1, 2, 0), (0, 0, 0, 1)), pose_stamped(9, 'm', (3, 4, 0),
                                                                    (0, 0, 0, 1))])
    assert cdr.encode_path(pos2, stamp_ns=9, frame_id='m') == ser(want)


def _rosbags_marker(m):
    color_t = T['std_msgs/msg/ColorRGBA']
    pose = T['geometry_msgs/msg/Pose'](
        position=point(*m['position']),
        orientation=T['geometry_msgs/msg/Quaternion'](*m['orientation']))
    texture = T['sensor_msgs/msg/CompressedImage'](
        header=header(m['texture_stamp_ns'], m['texture_frame_id']),
        format=m['texture_format'], data=np.frombuffer(m['texture_data'], dtype=np.uint8))
    return T['visualization_msgs/msg/Marker'](
        header=header(m['stamp_ns'], m['frame_id']), ns=m['ns'], id=m['id'], type=m['type'],
        action=m['action'], pose=pose, scale=vec(*m['scale']), color=color_t(*m['color']),
        lifetime=T['builtin_interfaces/msg/Duration'](*divmod(m['lifetime_ns'], 10**9)),
        frame_locked=m['frame_locked'], points=[point(*p) for p in m['points']],
        colors=[color_t(*c) for c in m['colors']], texture_resource=m['texture_resource'],
        texture=texture,
        uv_coordinates=[T['visualization_msgs/msg/UVCoordinate'](*uv)
                        for uv in m['uv_coordinates']],
        text=m['text'], mesh_resource=m['mesh_resource'],
        mesh_file=T['visualization_msgs/msg/MeshFile'](
            filename=m['mesh_filename'], data=np.frombuffer(m['mesh_data'], dtype=np.uint8)),
        mesh_use_embedded_materials=m['mesh_use_embedded_materials'])


def _markers():
    users = [{**cdr.MARKER_DEFAULTS, 'stamp_ns': 10**9 + 5, 'frame_id': 'map', 'ns': 'users',
              'id': k, 'type': 3, 'position': (10.0 * k, 5.0, 0.5), 'scale': (2.0, 2.0, 1.0),
              'color': (0.25, 0.5, 1.0, 1.0), 'lifetime_ns': 1_500_000_000}
             for k in range(3)]
    busy = {**cdr.MARKER_DEFAULTS, 'frame_id': 'x', 'ns': 'all', 'id': -4, 'type': 4,
            'action': 2, 'orientation': (0.0, 0.0, 0.6, 0.8), 'frame_locked': True,
            'points': [(1.0, 2.0, 3.0), (4.0, 5.0, 6.0)],
            'colors': [(0.5, 0.5, 0.5, 1.0), (1.0, 0.0, 0.0, 0.5)],
            'texture_resource': 'tex', 'texture_stamp_ns': 77, 'texture_frame_id': 'cam',
            'texture_format': 'png', 'texture_data': b'\x01\x02\x03',
            'uv_coordinates': [(0.5, 0.25)], 'text': 'K=3', 'mesh_resource': 'package://m',
            'mesh_filename': 'm.dae', 'mesh_data': b'abcde', 'mesh_use_embedded_materials': True}
    return users + [busy]


def test_marker_array_matches_rosbags_and_round_trips():
    markers = _markers()
    want = T['visualization_msgs/msg/MarkerArray'](markers=[_rosbags_marker(m) for m in markers])
    raw = cdr.encode_marker_array(markers)
    assert raw == ser(want)
    assert cdr.encode_marker_array([]) == ser(T['visualization_msgs/msg/MarkerArray'](markers=[]))
    back = cdr.decode_marker_array(raw)
    for got, m in zip(back, markers):
        for key, value in m.items():
            if key in ('points', 'colors', 'uv_coordinates'):
                np.testing.assert_allclose(got[key], np.asarray(value, dtype=float).reshape(
                    got[key].shape), rtol=1e-6)
            elif isinstance(value, tuple):
                np.testing.assert_allclose(got[key], value, rtol=1e-6)
            else:
                assert got[key] == value, key
    with pytest.raises(ValueError):
        cdr.encode_marker_array([{'colour': (1, 1, 1, 1)}])


@pytest.mark.parametrize('little_endian', [True, False])
def test_decoders_read_rosbags_payloads(little_endian):
    rng = np.random.default_rng(3)
    x = float(rng.normal())
    assert cdr.decode_float64(ser(T['std_msgs/msg/Float64'](data=x), little_endian)) == x
    assert cdr.decode_string(ser(T['std_msgs/msg/String'](data='héllo'), little_endian)) == 'héllo'
    twist = T['geometry_msgs/msg/Twist'](linear=vec(1, 2, 3), angular=vec(4, 5, 6))
    tw = cdr.decode_twist(ser(twist, little_endian))
    assert tw == ((1, 2, 3), (4, 5, 6))
    data = rng.normal(size=9)
    arr = cdr.decode_float64_multiarray(ser(multiarray(data, [('a', 3, 9), ('bc', 3, 3)], 1),
                                            little_endian))
    assert arr.dims == [('a', 3, 9), ('bc', 3, 3)] and arr.data_offset == 1
    np.testing.assert_array_equal(arr.data, data)
    ps = cdr.decode_point_stamped(ser(T['geometry_msgs/msg/PointStamped'](
        header=header(-1_500_000_000, 'map'), point=point(1, 2, 3)), little_endian))
    assert ps == (-1_500_000_000, 'map', 1, 2, 3)
    path = cdr.decode_path(ser(T['nav_msgs/msg/Path'](header=header(3, 'map'), poses=[
        pose_stamped(4, 'map', (1, 2, 3), (0, 0, 0, 1)),
        pose_stamped(5, 'm2', (4, 5, 6), (0, 0, 1, 0))]), little_endian))
    assert path.stamp_ns == 3 and path.frame_id == 'map'
    assert path.stamps_ns.tolist() == [4, 5]
    assert path.poses.tolist() == [[1, 2, 3, 0, 0, 0, 1], [4, 5, 6, 0, 0, 1, 0]]


def test_batch_decoders_equal_single_decoders():
    rng = np.random.default_rng(4)
    rss = [cdr.encode_rss(e, s, rng.normal(size=15)) for e in range(3) for s in range(5)]
    rows = cdr.decode_float64_multiarray_rows(rss)
    assert rows.shape == (15, 17)
    for raw, row in zip(rss, rows):
        np.testing.assert_array_equal(row, cdr.decode_float64_multiarray(raw).data)
    mat = cdr.payload_matrix(rss)
    np.testing.assert_array_equal(cdr.decode_float64_multiarray_rows(mat), rows)
    # Same value count, different layouts: decoded one by one.
    mixed = [cdr.encode_float64_multiarray([1, 2, 3], [('a', 3, 3)]),
             cdr.encode_float64_multiarray([4, 5, 6], [('bcdefgh', 3, 3)])]
    assert cdr.decode_float64_multiarray_rows(mixed).tolist() == [[1, 2, 3], [4, 5, 6]]
    with pytest.raises(CdrError):
        cdr.decode_float64_multiarray_rows([cdr.encode_float64_multiarray([1]),
                                            cdr.encode_float64_multiarray([1, 2])])

    vals = rng.normal(size=6)
    assert cdr.decode_float64_rows([cdr.encode_float64(v) for v in vals]).tolist() == \
        vals.tolist()
    moves = rng.normal(size=(5, 2))
    tw = cdr.decode_twist_rows([cdr.encode_twist(z, t) for z, t in moves])
    assert tw[:, 0].tolist() == moves[:, 0].tolist() and tw[:, 5].tolist() == \
        moves[:, 1].tolist()
    assert cdr.decode_move(cdr.encode_twist(3.0, 1.0)) == (3.0, 1.0)

    pts = [cdr.encode_point_stamped(i, 2 * i, 50, stamp_ns=10**9 * i + 7) for i in range(4)]
    stamps, xyz = cdr.decode_point_stamped_rows(pts)
    assert stamps.tolist() == [10**9 * i + 7 for i in range(4)]
    assert xyz.tolist() == [[i, 2 * i, 50] for i in range(4)]
    mixed = pts[:2] + [cdr.encode_point_stamped(9, 9, 9, stamp_ns=1, frame_id='odom')]
    stamps, xyz = cdr.decode_point_stamped_rows(mixed)
    assert stamps.tolist() == [7, 10**9 + 7, 1] and xyz[2].tolist() == [9, 9, 9]
    assert cdr.decode_twist_rows([]).shape == (0, 6)


@pytest.mark.parametrize('decode,raw', [
    (cdr.decode_float64, cdr.encode_float64(1.0)),
    (cdr.decode_string, cdr.encode_string('hello')),
    (cdr.decode_twist, cdr.encode_twist(1, 2)),
    (cdr.decode_float64_multiarray, cdr.encode_rss(1, 2, np.zeros(15))),
    (cdr.decode_point_stamped, cdr.encode_point_stamped(1, 2, 3)),
    (cdr.decode_path, cdr.encode_path(np.ones((3, 3)))),
    (cdr.decode_marker_array, cdr.encode_marker_array(_markers())),
])
def test_malformed_payloads_raise_cdr_error(decode, raw):
    decode(raw)
    for cut in sorted({0, 3, 4, 5, len(raw) // 2, len(raw) - 1}):
        with pytest.raises(CdrError) as info:
            decode(raw[:cut])
        assert isinstance(info.value, BagError) and '\n' not in str(info.value)
    with pytest.raises(CdrError):
        decode(b'\x07\x07' + raw[2:])
