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

"""CDR (XCDR1, as ROS 2 Jazzy's rmw sends it) encoders and decoders for the tracking types.

Bags hold messages as the CDR bytes that went over the wire, so recording and reading
need no middleware: these functions turn plain Python/numpy values into those bytes and
back. The per-slot ones (``/uav/rss``, ``/uav/cmd_move``, ``/uav/reward``,
``/uav/pose``) sit on hot paths and are written with precompiled structs; the
``*_rows`` decoders turn many payloads of one layout into one numpy array at once.

Layout rules (OMG XCDR1): a 4-byte encapsulation header (``00 01 00 00`` for little
endian), then each primitive aligned to its own size counted from the end of that
header; strings are a uint32 length that includes the NUL, the bytes, and the NUL;
sequences are a uint32 count and the elements.
"""

from collections import namedtuple
import struct

import numpy as np

from .errors import CdrError


CDR_LE = b'\x00\x01\x00\x00'

_FORMATS = ('i', 'I', 'f', 'd', 'B', '2d', '3d', '4d', '4f', '7d', '6d', 'iI', '2f')
_LE = {k: struct.Struct('<' + k) for k in _FORMATS}
_BE = {k: struct.Struct('>' + k) for k in _LE}
_TWIST = struct.Struct('<4s6d')
_FLOAT64 = struct.Struct('<4sd')
_DD = struct.Struct('<2d')

Twist = namedtuple('Twist', 'linear angular')
MultiArray = namedtuple('MultiArray', 'dims data_offset data')
PointStamped = namedtuple('PointStamped', 'stamp_ns frame_id x y z')
Path = namedtuple('Path', 'stamp_ns frame_id stamps_ns poses')


class _Out:
    """An append-only CDR little-endian buffer."""

    __slots__ = ('b',)

    def __init__(self):
        self.b = bytearray(CDR_LE)

    def align(self, n):
        pad = -(len(self.b) - 4) % n
        if pad:
            self.b.extend(bytes(pad))

    def i32(self, v):
        self.align(4)
        self.b += _LE['i'].pack(v)

    def u32(self, v):
        self.align(4)
        self.b += _LE['I'].pack(v)

    def f32s(self, values):
        self.align(4)
        self.b += np.asarray(values, dtype='<f4').tobytes()

    def f64s(self, values):
        self.align(8)
        self.b += np.asarray(values, dtype='<f8').tobytes()

    def boolean(self, v):
        self.b.append(1 if v else 0)

    def string(self, s):
        raw = s.encode('utf-8')
        self.u32(len(raw) + 1)
        self.b += raw
        self.b.append(0)

    def octets(self, data):
        self.u32(len(data))
        self.b += bytes(data)

    def time(self, ns):
        sec, nanosec = divmod(int(ns), 1_000_000_000)
        self.i32(sec)
        self.u32(nanosec)

    def header(self, stamp_ns, frame_id):
        self.time(stamp_ns)
        self.string(frame_id)

    def to_bytes(self):
        return bytes(self.b)


class _In:
    """A CDR reader over one payload, either endianness."""

    __slots__ = ('b', 'p', 's', 'e')

    def __init__(self, data):
        if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
            raise CdrError(f'not a CDR payload (header {bytes(data[:4]).hex() or "empty"})')
        self.b = data
        self.p = 4
        self.s = _LE if data[1] == 1 else _BE
        self.e = '<' if data[1] == 1 else '>'

    def align(self, n):
        self.p += -(self.p - 4) % n

    def take(self, fmt, alignment):
        self.align(alignment)
        value = self.s[fmt].unpack_from(self.b, self.p)
        self.p += self.s[fmt].size
        return value

    def i32(self):
        self.align(4)
        v = self.s['i'].unpack_from(self.b, self.p)[0]
        self.p += 4
        return v

    def u32(self):
        self.align(4)
        v = self.s['I'].unpack_from(self.b, self.p)[0]
        self.p += 4
        return v

    def count(self, elem_size):
        n = self.u32()
        if n * elem_size > len(self.b) - self.p:
            raise CdrError(f'sequence of {n} elements runs past the payload end')
        return n

    def doubles(self, n):
        if not n:
            return np.zeros(0, dtype=self.e + 'f8')
        self.align(8)
        end = self.p + 8 * n
        if end > len(self.b):
            raise CdrError('float64 data runs past the payload end')
        arr = np.frombuffer(self.b, dtype=self.e + 'f8', count=n, offset=self.p)
        self.p = end
        return arr

    def floats(self, n):
        if not n:
            return np.zeros(0, dtype=self.e + 'f4')
        self.align(4)
        end = self.p + 4 * n
        if end > len(self.b):
            raise CdrError('float32 data runs past the payload end')
        arr = np.frombuffer(self.b, dtype=self.e + 'f4', count=n, offset=self.p)
        self.p = end
        return arr

    def boolean(self):
        v = self.b[self.p]
        self.p += 1
        return bool(v)

    def string(self):
        n = self.count(1)
        if n == 0:
            return ''
        raw = bytes(self.b[self.p:self.p + n - 1])
        self.p += n
        return raw.decode('utf-8')

    def octets(self):
        n = self.count(1)
        raw = bytes(self.b[self.p:self.p + n])
        self.p += n
        return raw

    def time_ns(self):
        sec = self.i32()
        nanosec = self.u32()
        return sec * 1_000_000_000 + nanosec

    def header(self):
        stamp = self.time_ns()
        return stamp, self.string()


def _decoding(fn):
    """Turn the low-level errors of a malformed payload into CdrError."""
    def wrapper(data, *args, **kwargs):
        try:
            return fn(data, *args, **kwargs)
        except CdrError:
            raise
        except (struct.error, IndexError, ValueError, TypeError, UnicodeDecodeError) as err:
            raise CdrError(f'malformed {fn.__name__.lstrip("_")[7:]} payload: {err}') from None
    wrapper.__name__ = fn.__name__
    wrapper.__doc__ = fn.__doc__
    wrapper.__wrapped__ = fn
    return wrapper


# ---------------------------------------------------------------- encoders

def encode_float64(x) -> bytes:
    """std_msgs/msg/Float64 ``data = x``."""
    return _FLOAT64.pack(CDR_LE, x)


def encode_string(s: str) -> bytes:
    """std_msgs/msg/String ``data = s``."""
    raw = s.encode('utf-8')
    return CDR_LE + _LE['I'].pack(len(raw) + 1) + raw + b'\x00'


def encode_twist(z, theta) -> bytes:
    """geometry_msgs/msg/Twist of one polar move: ``linear.x = z`` (m), ``angular.z = theta``."""
    return _TWIST.pack(CDR_LE, z, 0.0, 0.0, 0.0, 0.0, theta)


def encode_twist_vectors(linear, angular) -> bytes:
    """geometry_msgs/msg/Twist from two (x, y, z) vectors."""
    lx, ly, lz = linear
    ax, ay, az = angular
    return _TWIST.pack(CDR_LE, lx, ly, lz, ax, ay, az)


_ARRAY_PREFIXES = {}


def _multiarray_prefix(dims, data_offset, n):
    key = (dims, data_offset, n)
    prefix = _ARRAY_PREFIXES.get(key)
    if prefix is None:
        out = _Out()
        out.u32(len(dims))
        for label, size, stride in dims:
            out.string(label)
            out.u32(size)
            out.u32(stride)
        out.u32(data_offset)
        out.u32(n)
        if n:  # an empty sequence gets no padding
            out.align(8)
        prefix = out.to_bytes()
        if len(_ARRAY_PREFIXES) > 256:
            _ARRAY_PREFIXES.clear()
        _ARRAY_PREFIXES[key] = prefix
    return prefix


def encode_float64_multiarray(data, dims=(), data_offset=0) -> bytes:
    """std_msgs/msg/Float64MultiArray.

    ``dims`` is a sequence of ``(label, size, stride)``; ``data`` any float sequence.
    """
    arr = np.asarray(data, dtype='<f8').reshape(-1)
    dims = tuple((str(label), int(size), int(stride)) for label, size, stride in dims)
    return _multiarray_prefix(dims, int(data_offset), arr.size) + arr.tobytes()


def encode_rss(episode, slot, rss_db) -> bytes:
    """``/uav/rss`` of msg_docs/topics.md: ``data = [episode, slot, rss_1..rss_K]`` in dBW.

    The layout is ``dim = [{users, K, K}]`` with ``data_offset = 2``.
    """
    arr = rss_db if isinstance(rss_db, np.ndarray) else np.asarray(rss_db, dtype='<f8')
    if arr.dtype != np.float64 or arr.ndim != 1:
        arr = np.asarray(arr, dtype='<f8').reshape(-1)
    k = arr.shape[0]
    prefix = _ARRAY_PREFIXES.get(k)
    if prefix is None:
        prefix = _ARRAY_PREFIXES[k] = _multiarray_prefix((('users', k, k),), 2, k + 2)
    return prefix + _DD.pack(episode, slot) + arr.tobytes()


def encode_point_stamped(x, y, z, *, stamp_ns=0, frame_id='map') -> bytes:
    """geometry_msgs/msg/PointStamped; ``stamp_ns`` is the header stamp in nanoseconds."""
    out = _Out()
    out.header(stamp_ns, frame_id)
    out.align(8)
    out.b += _LE['3d'].pack(x, y, z)
    return out.to_bytes()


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
    out = _Out()
    out.header(stamp_ns, frame_id)
    out.u32(len(pos))
    for i, p in enumerate(pos.tolist()):
        out.header(stamp_ns if stamps_ns is None else stamps_ns[i], frame_id)
        out.align(8)
        q = (0.0, 0.0, 0.0, 1.0) if orientations is None else orientations[i]
        out.b += _LE['7d'].pack(p[0], p[1], p[2], *q)
    return out.to_bytes()


MARKER_DEFAULTS = {
    'stamp_ns': 0, 'frame_id': '', 'ns': '', 'id': 0, 'type': 0, 'action': 0,
    'position': (0.0, 0.0, 0.0), 'orientation': (0.0, 0.0, 0.0, 1.0),
    'scale': (0.0, 0.0, 0.0), 'color': (0.0, 0.0, 0.0, 0.0), 'lifetime_ns': 0,
    'frame_locked': False, 'points': (), 'colors': (), 'texture_resource': '',
    'texture_stamp_ns': 0, 'texture_frame_id': '', 'texture_format': '',
    'texture_data': b'', 'uv_coordinates': (), 'text': '', 'mesh_resource': '',
    'mesh_filename': '', 'mesh_data': b'', 'mesh_use_embedded_materials': False,
}


def encode_marker_array(markers) -> bytes:
    """visualization_msgs/msg/MarkerArray from dicts keyed as MARKER_DEFAULTS (flat).

    Missing keys take the defaults; ``points`` is (n, 3), ``colors`` (n, 4) RGBA,
    ``uv_coordinates`` (n, 2).
    """
    out = _Out()
    out.u32(len(markers))
    for given in markers:
        unknown = set(given) - set(MARKER_DEFAULTS)
        if unknown:
            raise ValueError(f'unknown marker field {sorted(unknown)[0]!r}')
        m = {**MARKER_DEFAULTS, **given}
        out.header(m['stamp_ns'], m['frame_id'])
        out.string(m['ns'])
        out.i32(m['id'])
        out.i32(m['type'])
        out.i32(m['action'])
        out.f64s(list(m['position']) + list(m['orientation']) + list(m['scale']))
        out.f32s(m['color'])
        out.time(m['lifetime_ns'])
        out.boolean(m['frame_locked'])
        points = np.asarray(m['points'], dtype='<f8').reshape(-1, 3)
        out.u32(len(points))
        if len(points):
            out.f64s(points)
        colors = np.asarray(m['colors'], dtype='<f4').reshape(-1, 4)
        out.u32(len(colors))
        if len(colors):
            out.f32s(colors)
        out.string(m['texture_resource'])
        out.header(m['texture_stamp_ns'], m['texture_frame_id'])
        out.string(m['texture_format'])
        out.octets(m['texture_data'])
        uv = np.asarray(m['uv_coordinates'], dtype='<f4').reshape(-1, 2)
        out.u32(len(uv))
        if len(uv):
            out.f32s(uv)
        out.string(m['text'])
        out.string(m['mesh_resource'])
        out.string(m['mesh_filename'])
        out.octets(m['mesh_data'])
        out.boolean(m['mesh_use_embedded_materials'])
    return out.to_bytes()


# ---------------------------------------------------------------- decoders

@_decoding
def decode_float64(data) -> float:
    """std_msgs/msg/Float64 -> ``data``."""
    r = _In(data)
    return r.take('d', 8)[0]


@_decoding
def decode_string(data) -> str:
    """std_msgs/msg/String -> ``data``."""
    return _In(data).string()


@_decoding
def decode_twist(data) -> Twist:
    """geometry_msgs/msg/Twist -> ``Twist(linear=(x, y, z), angular=(x, y, z))``."""
    v = _In(data).take('6d', 8)
    return Twist(v[:3], v[3:])


def decode_move(data):
    """``/uav/cmd_move`` -> ``(z, theta)``: ``linear.x`` and ``angular.z``."""
    t = decode_twist(data)
    return t.linear[0], t.angular[2]


def _multiarray_head(r):
    dims = []
    for _ in range(r.count(12)):
        label = r.string()
        size = r.u32()
        stride = r.u32()
        dims.append((label, size, stride))
    data_offset = r.u32()
    n = r.count(8)
    if n:
        r.align(8)
    return dims, data_offset, n


# The layout part of the last Float64MultiArray decoded: a stream of one topic repeats it.
_last_head = [(b'\xff', None)]


def decode_float64_multiarray(data) -> MultiArray:
    """std_msgs/msg/Float64MultiArray -> ``MultiArray(dims, data_offset, data)``.

    ``dims`` is a list of ``(label, size, stride)``; ``data`` a read-only float64 array
    viewing the payload.
    """
    prefix, head = _last_head[0]
    if data[:len(prefix)] == prefix and len(data) >= head[4]:
        dims, data_offset, n, start, _, endian = head
        return MultiArray(list(dims), data_offset,
                          np.frombuffer(data, dtype=endian, count=n, offset=start))
    return _decode_float64_multiarray(data)


@_decoding
def _decode_float64_multiarray(data):
    r = _In(data)
    dims, data_offset, n = _multiarray_head(r)
    values = r.doubles(n)
    _last_head[0] = (bytes(data[:r.p - 8 * n]),
                     (tuple(dims), data_offset, n, r.p - 8 * n, r.p, r.e + 'f8'))
    return MultiArray(dims, data_offset, values)


_RSS_HEAD = struct.Struct('<2d')
_rss_prefix = [(b'\xff', 0, 0)]


def decode_rss(data):
    """``/uav/rss`` -> ``(episode, slot, rss_db)`` (ints, float64 array of K)."""
    prefix, start, k = _rss_prefix[0]
    if data[:start] == prefix and len(data) >= start + 16 + 8 * k:
        episode, slot = _RSS_HEAD.unpack_from(data, start)
        return int(episode), int(slot), np.frombuffer(data, dtype='<f8', count=k,
                                                      offset=start + 16)
    arr = decode_float64_multiarray(data)
    if arr.data_offset == 2 and arr.data.size >= 2 and data[1] == 1:
        # Remember this layout when it is the canonical one, for the fast path above.
        k = arr.data.size - 2
        prefix = _multiarray_prefix(tuple(arr.dims), 2, k + 2)
        if data[:len(prefix)] == prefix:
            _rss_prefix[0] = (prefix, len(prefix), k)
    if arr.data_offset != 2 or arr.data.size < 2:
        raise CdrError(f'not an /uav/rss layout (data_offset {arr.data_offset}, '
                       f'{arr.data.size} values)')
    return int(arr.data[0]), int(arr.data[1]), arr.data[2:]


@_decoding
def decode_point_stamped(data) -> PointStamped:
    """geometry_msgs/msg/PointStamped -> ``PointStamped(stamp_ns, frame_id, x, y, z)``."""
    r = _In(data)
    stamp, frame = r.header()
    x, y, z = r.take('3d', 8)
    return PointStamped(stamp, frame, x, y, z)


@_decoding
def decode_path(data) -> Path:
    """nav_msgs/msg/Path -> ``Path(stamp_ns, frame_id, stamps_ns (n,), poses (n, 7))``.

    Each pose row is ``x, y, z, qx, qy, qz, qw``; per-pose frame ids are not kept.
    """
    r = _In(data)
    stamp, frame = r.header()
    n = r.count(16)
    stamps = np.empty(n, dtype=np.int64)
    poses = np.empty((n, 7))
    for i in range(n):
        stamps[i] = r.header()[0]
        poses[i] = r.take('7d', 8)
    return Path(stamp, frame, stamps, poses)


@_decoding
def decode_marker_array(data) -> list:
    """visualization_msgs/msg/MarkerArray -> list of flat dicts keyed as MARKER_DEFAULTS."""
    r = _In(data)
    markers = []
    for _ in range(r.count(4)):
        m = {}
        m['stamp_ns'], m['frame_id'] = r.header()
        m['ns'] = r.string()
        m['id'] = r.i32()
        m['type'] = r.i32()
        m['action'] = r.i32()
        v = r.doubles(10)
        m['position'] = tuple(v[:3].tolist())
        m['orientation'] = tuple(v[3:7].tolist())
        m['scale'] = tuple(v[7:].tolist())
        m['color'] = tuple(r.floats(4).tolist())
        m['lifetime_ns'] = r.time_ns()
        m['frame_locked'] = r.boolean()
        m['points'] = r.doubles(3 * r.count(24)).reshape(-1, 3).copy()
        m['colors'] = r.floats(4 * r.count(16)).reshape(-1, 4).copy()
        m['texture_resource'] = r.string()
        m['texture_stamp_ns'], m['texture_frame_id'] = r.header()
        m['texture_format'] = r.string()
        m['texture_data'] = r.octets()
        m['uv_coordinates'] = r.floats(2 * r.count(8)).reshape(-1, 2).copy()
        m['text'] = r.string()
        m['mesh_resource'] = r.string()
        m['mesh_filename'] = r.string()
        m['mesh_data'] = r.octets()
        m['mesh_use_embedded_materials'] = r.boolean()
        markers.append(m)
    return markers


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
    if mat is not None:
        r = _In(mat[0].tobytes())
        try:
            count = _multiarray_head(r)[2]
        except (struct.error, IndexError, ValueError, UnicodeDecodeError) as err:
            raise CdrError(f'malformed float64_multiarray payload: {err}') from None
        start = r.p
        # The prefix holds the value count, so equal prefixes mean equal layouts.
        if start + 8 * count <= mat.shape[1] and _uniform_prefix(mat, start):
            return _f8_block(mat, start, count, r.e).copy()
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
        r = _In(mat[0].tobytes())
        try:
            r.header()
            r.align(8)
        except (struct.error, IndexError, ValueError, UnicodeDecodeError) as err:
            raise CdrError(f'malformed point_stamped payload: {err}') from None
        start = r.p
        if (mat.shape[1] == start + 24 and _uniform_prefix(mat[:, :4], 4)
                and bool((mat[:, 12:start] == mat[0, 12:start]).all())):
            sec = np.ascontiguousarray(mat[:, 4:8]).view('<i4')[:, 0].astype(np.int64)
            nsec = np.ascontiguousarray(mat[:, 8:12]).view('<u4')[:, 0].astype(np.int64)
            return sec * 1_000_000_000 + nsec, _f8_block(mat, start, 3).copy()
    points = [decode_point_stamped(p) for p in _rows(payloads)]
    stamps = np.array([p.stamp_ns for p in points], dtype=np.int64)
    xyz = np.array([(p.x, p.y, p.z) for p in points], dtype=float).reshape(-1, 3)
    return stamps, xyz
