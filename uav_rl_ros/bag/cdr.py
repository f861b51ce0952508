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

"""The tracking types in CDR as plain Python/numpy values, for bags.

Bags hold messages as the CDR bytes that went over the wire, so recording and reading
need no middleware. The package has one CDR codec, ``wire.cdr``, generated from the
message classes of ``wire.msgs``; the functions here only turn plain values (floats,
tuples, numpy arrays, flat marker dicts) into those classes and back. The ``*_rows``
decoders turn many payloads of one layout into one numpy array at once: they take the
layout from the first payload (through the codec) and then read every payload's numbers
as one numpy block, which is what makes reading a large bag fast.

Layout rules (OMG XCDR1): a 4-byte encapsulation header (``00 01 00 00`` for little
endian), then each primitive aligned to its own size counted from the end of that
header; strings are a uint32 length that includes the NUL, the bytes, and the NUL;
sequences are a uint32 count and the elements.
"""

from collections import namedtuple
import struct

import numpy as np

from .errors import CdrError
from ..wire import cdr as codec
from ..wire import msgs


CDR_LE = codec.CDR_LE_HEADER

_DD = struct.Struct('<2d')

Twist = namedtuple('Twist', 'linear angular')
MultiArray = namedtuple('MultiArray', 'dims data_offset data')
PointStamped = namedtuple('PointStamped', 'stamp_ns frame_id x y z')
Path = namedtuple('Path', 'stamp_ns frame_id stamps_ns poses')


def _decoding(fn):
    """Turn the codec's errors on a malformed payload into CdrError naming the type."""
    def wrapper(data, *args, **kwargs):
        try:
            return fn(data, *args, **kwargs)
        except CdrError:
            raise
        except Exception as err:  # the codec, or the binding for big-endian input
            what = fn.__name__.lstrip('_')[7:]
            if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
                raise CdrError(f'not a CDR payload (header {bytes(data[:4]).hex() or "empty"})'
                               ) from None
            raise CdrError(f'malformed {what} payload: {err}') from None
    wrapper.__name__ = fn.__name__
    wrapper.__doc__ = fn.__doc__
    wrapper.__wrapped__ = fn
    return wrapper


def _stamp(ns):
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return msgs.Time(sec=sec, nanosec=nanosec)


def _header(stamp_ns, frame_id):
    return msgs.Header(stamp=_stamp(stamp_ns), frame_id=frame_id)


def _ns(time):
    return time.sec * 1_000_000_000 + time.nanosec


# ---------------------------------------------------------------- encoders

def encode_float64(x) -> bytes:
    """std_msgs/msg/Float64 ``data = x``."""
    return codec.encode(msgs.Float64(data=x))


def encode_string(s: str) -> bytes:
    """std_msgs/msg/String ``data = s``."""
    return codec.encode(msgs.String(data=s))


def encode_twist_vectors(linear, angular) -> bytes:
    """geometry_msgs/msg/Twist from two (x, y, z) vectors."""
    lx, ly, lz = linear
    ax, ay, az = angular
    return codec.encode(msgs.Twist(linear=msgs.Vector3(lx, ly, lz),
                                   angular=msgs.Vector3(ax, ay, az)))


def encode_twist(z, theta) -> bytes:
    """geometry_msgs/msg/Twist of one polar move: ``linear.x = z`` (m), ``angular.z = theta``."""
    return encode_twist_vectors((z, 0.0, 0.0), (0.0, 0.0, theta))


def _multiarray(data, dims=(), data_offset=0):
    layout = msgs.MultiArrayLayout(
        dim=[msgs.MultiArrayDimension(str(label), int(size), int(stride))
             for label, size, stride in dims], data_offset=int(data_offset))
    return msgs.Float64MultiArray(layout=layout, data=data)


def encode_float64_multiarray(data, dims=(), data_offset=0) -> bytes:
    """std_msgs/msg/Float64MultiArray.

    ``dims`` is a sequence of ``(label, size, stride)``; ``data`` any float sequence.
    """
    values = np.asarray(data, dtype=float).reshape(-1).tolist()
    return codec.encode(_multiarray(values, dims, data_offset))


_RSS_PREFIXES = {}  # (K, data_offset) -> the codec's bytes of an /uav/rss up to its values


def _rss_prefix_bytes(k, offset=2):
    prefix = _RSS_PREFIXES.get((k, offset))
    if prefix is None:
        n = k + offset
        whole = codec.encode(_multiarray([0.0] * n, (('users', k, k),), offset))
        prefix = _RSS_PREFIXES[k, offset] = whole[:len(whole) - 8 * n]
    return prefix


def encode_rss(episode, slot, rss_db, move=None) -> bytes:
    """``/uav/rss`` of msg_docs/topics.md: ``data = [episode, slot, rss_1..rss_K]`` in dBW.

    The layout is ``dim = [{users, K, K}]`` with ``data_offset = 2``; with ``move`` (z,
    theta), sim_node's ``[episode, slot, z, theta, rss_1..rss_K]`` with ``data_offset = 4``.
    It is the same for every slot, so its bytes come from the codec once per K and only
    the values are packed here (this runs once per slot).
    """
    arr = rss_db if isinstance(rss_db, np.ndarray) else np.asarray(rss_db, dtype='<f8')
    if arr.dtype != np.float64 or arr.ndim != 1:
        arr = np.asarray(arr, dtype='<f8').reshape(-1)
    head = _DD.pack(episode, slot)
    if move is not None:
        head += _DD.pack(float(move[0]), float(move[1]))
    return _rss_prefix_bytes(arr.shape[0], 2 if move is None else 4) + head + arr.tobytes()


def encode_point_stamped(x, y, z, *, stamp_ns=0, frame_id='map') -> bytes:
    """geometry_msgs/msg/PointStamped; ``stamp_ns`` is the header stamp in nanoseconds."""
    return codec.encode(msgs.PointStamped(header=_header(stamp_ns, frame_id),
                                          point=msgs.Point(x, y, z)))


def encode_path(positions, *, stamp_ns=0, frame_id='map', stamps_ns=None,
                orientations=None) -> bytes:
    """nav_msgs/msg/Path through ``positions`` ((n, 2) or (n, 3) metres; z = 0 if absent).

    Each pose gets ``stamps_ns[i]`` (default ``stamp_ns``), ``frame_id`` and
    ``orientations[i]`` as (x, y, z, w) (default identity).
    """
    pos = np.asarray(positions, dtype=float).reshape(len(positions), -1) \
        if len(positions) else np.zeros((0, 3))
    if pos.shape[1] == 2:
        pos = np.hstack([pos, np.zeros((len(pos), 1))])
    if pos.shape[1] != 3:
        raise ValueError(f'path positions must be (n, 2) or (n, 3), got {pos.shape}')
    poses = []
    for i, (x, y, z) in enumerate(pos.tolist()):
        q = (0.0, 0.0, 0.0, 1.0) if orientations is None else orientations[i]
        poses.append(msgs.PoseStamped(
            header=_header(stamp_ns if stamps_ns is None else stamps_ns[i], frame_id),
            pose=msgs.Pose(msgs.Point(x, y, z), msgs.Quaternion(*map(float, q)))))
    return codec.encode(msgs.Path(header=_header(stamp_ns, frame_id), poses=poses))


MARKER_DEFAULTS = {
    'stamp_ns': 0, 'frame_id': '', 'ns': '', 'id': 0, 'type': 0, 'action': 0,
    'position': (0.0, 0.0, 0.0), 'orientation': (0.0, 0.0, 0.0, 1.0),
    'scale': (0.0, 0.0, 0.0), 'color': (0.0, 0.0, 0.0, 0.0), 'lifetime_ns': 0,
    'frame_locked': False, 'points': (), 'colors': (), 'texture_resource': '',
    'texture_stamp_ns': 0, 'texture_frame_id': '', 'texture_format': '',
    'texture_data': b'', 'uv_coordinates': (), 'text': '', 'mesh_resource': '',
    'mesh_filename': '', 'mesh_data': b'', 'mesh_use_embedded_materials': False,
}


def _rows_of(values, width, dtype):
    return np.asarray(values, dtype=dtype).reshape(-1, width).tolist()


def _marker(given) -> msgs.Marker:
    unknown = set(given) - set(MARKER_DEFAULTS)
    if unknown:
        raise ValueError(f'unknown marker field {sorted(unknown)[0]!r}')
    m = {**MARKER_DEFAULTS, **given}
    f32 = np.float32
    return msgs.Marker(
        header=_header(m['stamp_ns'], m['frame_id']), ns=m['ns'], id=int(m['id']),
        type=int(m['type']), action=int(m['action']),
        pose=msgs.Pose(msgs.Point(*map(float, m['position'])),
                       msgs.Quaternion(*map(float, m['orientation']))),
        scale=msgs.Vector3(*map(float, m['scale'])),
        color=msgs.ColorRGBA(*_rows_of(m['color'], 4, f32)[0]),
        lifetime=msgs.Duration(*divmod(int(m['lifetime_ns']), 1_000_000_000)),
        frame_locked=bool(m['frame_locked']),
        points=[msgs.Point(*p) for p in _rows_of(m['points'], 3, float)],
        colors=[msgs.ColorRGBA(*c) for c in _rows_of(m['colors'], 4, f32)],
        texture_resource=m['texture_resource'],
        texture=msgs.CompressedImage(
            header=_header(m['texture_stamp_ns'], m['texture_frame_id']),
            format=m['texture_format'], data=bytes(m['texture_data'])),
        uv_coordinates=[msgs.UVCoordinate(*uv) for uv in _rows_of(m['uv_coordinates'], 2, f32)],
        text=m['text'], mesh_resource=m['mesh_resource'],
        mesh_file=msgs.MeshFile(filename=m['mesh_filename'], data=bytes(m['mesh_data'])),
        mesh_use_embedded_materials=bool(m['mesh_use_embedded_materials']))


def encode_marker_array(markers) -> bytes:
    """visualization_msgs/msg/MarkerArray from dicts keyed as MARKER_DEFAULTS (flat).

    Missing keys take the defaults; ``points`` is (n, 3), ``colors`` (n, 4) RGBA,
    ``uv_coordinates`` (n, 2).
    """
    return codec.encode(msgs.MarkerArray(markers=[_marker(m) for m in markers]))


# ---------------------------------------------------------------- decoders

def _decode(cls, data):
    return codec.decode(cls, data)


@_decoding
def decode_float64(data) -> float:
    """std_msgs/msg/Float64 -> ``data``."""
    return _decode(msgs.Float64, data).data


@_decoding
def decode_string(data) -> str:
    """std_msgs/msg/String -> ``data``."""
    return _decode(msgs.String, data).data


@_decoding
def decode_twist(data) -> Twist:
    """geometry_msgs/msg/Twist -> ``Twist(linear=(x, y, z), angular=(x, y, z))``."""
    t = _decode(msgs.Twist, data)
    return Twist((t.linear.x, t.linear.y, t.linear.z), (t.angular.x, t.angular.y, t.angular.z))


def decode_move(data):
    """``/uav/cmd_move`` -> ``(z, theta)``: ``linear.x`` and ``angular.z``."""
    t = decode_twist(data)
    return t.linear[0], t.angular[2]


# The layout part of the last Float64MultiArray decoded: a stream of one topic repeats
# it, so the next payload with the same prefix is read as a numpy view at once.
_last_head = [(b'\xff', None)]


def decode_float64_multiarray(data) -> MultiArray:
    """std_msgs/msg/Float64MultiArray -> ``MultiArray(dims, data_offset, data)``.

    ``dims`` is a list of ``(label, size, stride)``; ``data`` a float64 array.
    """
    prefix, head = _last_head[0]
    if data[:len(prefix)] == prefix and len(data) >= head[3]:
        dims, data_offset, n, end = head
        return MultiArray(list(dims), data_offset,
                          np.frombuffer(data, dtype='<f8', count=n, offset=len(prefix)))
    arr = _decode_float64_multiarray(data)
    if data[1] == 1:
        start = _data_start(arr)
        n = arr.data.size
        _last_head[0] = (bytes(data[:start]), (tuple(arr.dims), arr.data_offset, n, start + 8 * n))
    return arr


@_decoding
def _decode_float64_multiarray(data):
    msg = _decode(msgs.Float64MultiArray, data)
    dims = [(d.label, d.size, d.stride) for d in msg.layout.dim]
    return MultiArray(dims, msg.layout.data_offset, np.array(msg.data, dtype=float))


def _data_start(arr: MultiArray) -> int:
    """Offset of the first value in the payload of ``arr``'s layout (little endian)."""
    n = arr.data.size
    return len(encode_float64_multiarray(np.zeros(n), arr.dims, arr.data_offset)) - 8 * n


def decode_rss(data):
    """``/uav/rss`` -> ``(episode, slot, rss_db)`` (ints, float64 array of K).

    Either layout: data_offset 4 ([episode, slot, z, theta], sim_node's) or 2 ([episode,
    slot], older recordings); the move is skipped.
    """
    arr = decode_float64_multiarray(data)
    if arr.data_offset not in (2, 4) or arr.data.size < arr.data_offset:
        raise CdrError(f'not an /uav/rss layout (data_offset {arr.data_offset}, '
                       f'{arr.data.size} values)')
    return int(arr.data[0]), int(arr.data[1]), arr.data[arr.data_offset:]


@_decoding
def decode_point_stamped(data) -> PointStamped:
    """geometry_msgs/msg/PointStamped -> ``PointStamped(stamp_ns, frame_id, x, y, z)``."""
    msg = _decode(msgs.PointStamped, data)
    p = msg.point
    return PointStamped(_ns(msg.header.stamp), msg.header.frame_id, p.x, p.y, p.z)


@_decoding
def decode_path(data) -> Path:
    """nav_msgs/msg/Path -> ``Path(stamp_ns, frame_id, stamps_ns (n,), poses (n, 7))``.

    Each pose row is ``x, y, z, qx, qy, qz, qw``; per-pose frame ids are not kept.
    """
    msg = _decode(msgs.Path, data)
    stamps = np.array([_ns(p.header.stamp) for p in msg.poses], dtype=np.int64)
    poses = np.array([(p.pose.position.x, p.pose.position.y, p.pose.position.z,
                       p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z,
                       p.pose.orientation.w) for p in msg.poses], dtype=float).reshape(-1, 7)
    return Path(_ns(msg.header.stamp), msg.header.frame_id, stamps, poses)


def _marker_dict(m: msgs.Marker) -> dict:
    pose = m.pose
    return {
        'stamp_ns': _ns(m.header.stamp), 'frame_id': m.header.frame_id, 'ns': m.ns,
        'id': m.id, 'type': m.type, 'action': m.action,
        'position': (pose.position.x, pose.position.y, pose.position.z),
        'orientation': (pose.orientation.x, pose.orientation.y, pose.orientation.z,
                        pose.orientation.w),
        'scale': (m.scale.x, m.scale.y, m.scale.z),
        'color': (m.color.r, m.color.g, m.color.b, m.color.a),
        'lifetime_ns': _ns(m.lifetime), 'frame_locked': m.frame_locked,
        'points': np.array([(p.x, p.y, p.z) for p in m.points], dtype=float).reshape(-1, 3),
        'colors': np.array([(c.r, c.g, c.b, c.a) for c in m.colors],
                           dtype=np.float32).reshape(-1, 4),
        'texture_resource': m.texture_resource,
        'texture_stamp_ns': _ns(m.texture.header.stamp),
        'texture_frame_id': m.texture.header.frame_id, 'texture_format': m.texture.format,
        'texture_data': bytes(m.texture.data),
        'uv_coordinates': np.array([(c.u, c.v) for c in m.uv_coordinates],
                                   dtype=np.float32).reshape(-1, 2),
        'text': m.text, 'mesh_resource': m.mesh_resource,
        'mesh_filename': m.mesh_file.filename, 'mesh_data': bytes(m.mesh_file.data),
        'mesh_use_embedded_materials': m.mesh_use_embedded_materials,
    }


@_decoding
def decode_marker_array(data) -> list:
    """visualization_msgs/msg/MarkerArray -> list of flat dicts keyed as MARKER_DEFAULTS."""
    return [_marker_dict(m) for m in _decode(msgs.MarkerArray, data).markers]


# ---------------------------------------------------------------- batch decoders

def payload_matrix(payloads):
    """Return the payloads as an (n, L) uint8 array when all have length L, else None.

    A 2-D uint8 array is returned unchanged.
    """
    if isinstance(payloads, np.ndarray):
        if payloads.ndim != 2 or payloads.dtype != np.uint8:
            raise ValueError('a payload matrix must be a 2-D uint8 array')
        return payloads
    n = len(payloads)
    if n == 0:
        return np.zeros((0, 0), dtype=np.uint8)
    length = len(payloads[0])
    joined = b''.join(payloads)
    if len(joined) != n * length:
        return None
    return np.frombuffer(joined, dtype=np.uint8).reshape(n, length)


def _rows(payloads):
    if isinstance(payloads, np.ndarray):
        return [row.tobytes() for row in payloads]
    return payloads


def _uniform_prefix(mat, end):
    """Tell whether every row has the bytes of row 0 in [0, end) (one layout)."""
    if mat.shape[1] < end:
        return False
    return bool((mat[:, :end] == mat[0, :end]).all())


def _f8_block(mat, start, count, endian='<'):
    block = np.ascontiguousarray(mat[:, start:start + 8 * count])
    return block.view(endian + 'f8').reshape(len(mat), count)


def decode_float64_rows(payloads) -> np.ndarray:
    """Many std_msgs/msg/Float64 payloads -> (n,) float64."""
    mat = payload_matrix(payloads)
    if mat is not None and (len(mat) == 0 or (mat.shape[1] == 12
                                              and _uniform_prefix(mat, 4))):
        if len(mat) == 0:
            return np.zeros(0)
        return _f8_block(mat, 4, 1, '<' if mat[0, 1] == 1 else '>')[:, 0].copy()
    return np.array([decode_float64(p) for p in _rows(payloads)], dtype=float)


def decode_twist_rows(payloads) -> np.ndarray:
    """Many geometry_msgs/msg/Twist payloads -> (n, 6): linear xyz, angular xyz."""
    mat = payload_matrix(payloads)
    if mat is not None and (len(mat) == 0 or (mat.shape[1] == 52
                                              and _uniform_prefix(mat, 4))):
        if len(mat) == 0:
            return np.zeros((0, 6))
        return _f8_block(mat, 4, 6, '<' if mat[0, 1] == 1 else '>').copy()
    rows = [decode_twist(p) for p in _rows(payloads)]
    return np.array([t.linear + t.angular for t in rows], dtype=float).reshape(-1, 6)


def decode_float64_multiarray_rows(payloads) -> np.ndarray:
    """Many Float64MultiArray payloads of one data length N -> (n, N) float64 ``data``.

    Layout fields are not returned; decode one payload for them. Raises CdrError when
    the payloads hold different numbers of values.
    """
    mat = payload_matrix(payloads)
    if mat is not None and len(mat) == 0:
        return np.zeros((0, 0))
    if mat is not None and mat[0, 1] == 1:
        first = decode_float64_multiarray(mat[0].tobytes())
        start, count = _data_start(first), first.data.size
        # The prefix holds the value count, so equal prefixes mean equal layouts.
        if start + 8 * count <= mat.shape[1] and _uniform_prefix(mat, start):
            return _f8_block(mat, start, count).copy()
    arrays = [decode_float64_multiarray(p).data for p in _rows(payloads)]
    lengths = {a.size for a in arrays}
    if len(lengths) > 1:
        raise CdrError(f'Float64MultiArray payloads of different lengths {sorted(lengths)}')
    return np.array(arrays, dtype=float).reshape(len(arrays), -1)


def decode_point_stamped_rows(payloads):
    """Many geometry_msgs/msg/PointStamped payloads -> (stamps_ns (n,) int64, xyz (n, 3))."""
    mat = payload_matrix(payloads)
    if mat is not None and len(mat) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 3))
    if mat is not None and mat[0, 1] == 1 and mat.shape[1] >= 16:
        first = decode_point_stamped(mat[0].tobytes())
        start = len(encode_point_stamped(0.0, 0.0, 0.0, frame_id=first.frame_id)) - 24
        if (mat.shape[1] == start + 24 and _uniform_prefix(mat[:, :4], 4)
                and bool((mat[:, 12:start] == mat[0, 12:start]).all())):
            sec = np.ascontiguousarray(mat[:, 4:8]).view('<i4')[:, 0].astype(np.int64)
            nsec = np.ascontiguousarray(mat[:, 8:12]).view('<u4')[:, 0].astype(np.int64)
            return sec * 1_000_000_000 + nsec, _f8_block(mat, start, 3).copy()
    points = [decode_point_stamped(p) for p in _rows(payloads)]
    stamps = np.array([p.stamp_ns for p in points], dtype=np.int64)
    xyz = np.array([(p.x, p.y, p.z) for p in points], dtype=float).reshape(-1, 3)
    return stamps, xyz
