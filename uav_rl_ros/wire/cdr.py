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

"""Fast XCDR1 (plain CDR, little endian) codec for the message classes in ``msgs``.

The cyclonedds binding serialises field by field through a generic interpreter, which
costs about 2.5 ms for a 200-pose ``nav_msgs/Path``. Here each class gets a serialiser
and a deserialiser generated once from its annotations: nested structs are flattened,
and runs of primitives that share a known alignment become one ``struct`` call. The
output is the standard CDR that rmw_cyclonedds and rosbags produce (checked byte for
byte against rosbags in the tests); big-endian or XCDR2 input falls back to the
binding's own decoder.
"""

import struct
import typing

from cyclonedds.idl import IdlStruct
from cyclonedds.idl import types as idl_types

__all__ = ['encode', 'decode', 'CDR_LE_HEADER']

CDR_LE_HEADER = b'\x00\x01\x00\x00'

_PRIMITIVES = {  # binding's annotation marker -> (struct code, size)
    'int8': ('b', 1), 'uint8': ('B', 1), 'byte': ('B', 1), 'int16': ('h', 2),
    'uint16': ('H', 2), 'int32': ('i', 4), 'uint32': ('I', 4), 'int64': ('q', 8),
    'uint64': ('Q', 8), 'float32': ('f', 4), 'float64': ('d', 8),
}
_ZEROS = [bytes(i) for i in range(8)]
_U32 = struct.Struct('<I')


def _spec(annotation):
    """Describe one field annotation as a spec tuple.

    ('prim', code, size) | ('str', bound) | ('seq', elem, bound) | ('arr', elem, length)
    | ('struct', cls).
    """
    if annotation is bool:
        return ('prim', '?', 1)
    if annotation is str:
        return ('str', None)
    if annotation is int:
        return ('prim', 'q', 8)
    if annotation is float:
        return ('prim', 'd', 8)
    if isinstance(annotation, type) and issubclass(annotation, IdlStruct):
        return ('struct', annotation)
    if typing.get_origin(annotation) is typing.Annotated:
        meta = typing.get_args(annotation)[1]
        if isinstance(meta, str) and meta in _PRIMITIVES:
            return ('prim',) + _PRIMITIVES[meta]
        if isinstance(meta, idl_types.bounded_str):
            return ('str', meta.max_length)
        if isinstance(meta, idl_types.sequence):
            return ('seq', _spec(meta.subtype), meta.max_length)
        if isinstance(meta, idl_types.array):
            return ('arr', _spec(meta.subtype), meta.length)
    raise TypeError(f'unsupported field annotation for the CDR codec: {annotation!r}')


def _fields(cls):
    return [(name, _spec(ann)) for name, ann in cls.__annotations__.items()]


class _Gen:
    """Collects generated source and the constants it refers to."""

    def __init__(self):
        self.ns = {'_Z': _ZEROS, '_U32': _U32, '_pack': struct.pack,
                   '_unpack': struct.unpack_from, '_err': _CdrError}
        self.counter = 0

    def const(self, value, prefix='_k'):
        self.counter += 1
        name = f'{prefix}{self.counter}'
        self.ns[name] = value
        return name


class _CdrError(ValueError):
    pass


def _flatten(cls, expr):
    """Leaves of a struct in wire order: (python expression, spec)."""
    leaves = []
    for name, spec in _fields(cls):
        sub = f'{expr}.{name}'
        if spec[0] == 'struct':
            leaves.extend(_flatten(spec[1], sub))
        else:
            leaves.append((sub, spec))
    return leaves


def _prim_groups(leaves):
    """Split leaves into runs of primitives and single other leaves.

    A run's alignments never exceed that of its first member, so all in-run padding is
    known statically.
    """
    runs, run, run_align, offset = [], [], 0, 0
    for expr, spec in leaves:
        if spec[0] != 'prim':
            if run:
                runs.append(('prims', run_align, run))
                run = []
            runs.append(('leaf', expr, spec))
            continue
        size = spec[2]
        if run and size <= run_align:
            pad = (-offset) % size
            run.append((expr, spec[1], pad))
            offset += pad + size
        else:
            if run:
                runs.append(('prims', run_align, run))
            run, run_align, offset = [(expr, spec[1], 0)], size, size
    if run:
        runs.append(('prims', run_align, run))
    return runs


def _prim_format(run):
    return '<' + ''.join('x' * pad + code for _, code, pad in run)


def _align_ser(lines, indent, align):
    if align > 1:
        lines.append(f'{indent}b += _Z[(4 - len(b)) & {align - 1}]')


def _align_de(lines, indent, align):
    if align > 1:
        lines.append(f'{indent}o = (o + {align - 1}) & {-align}')


def _ser_leaf(g, lines, indent, expr, spec, serializers):
    # Never a primitive: _prim_groups packs those, and sequences of them go in bulk.
    kind = spec[0]
    if kind == 'str':
        lines.append(f'{indent}_s = {expr}.encode()')
        if spec[1] is not None:
            lines.append(f'{indent}if len(_s) > {spec[1]}:')
            lines.append(f'{indent}    raise _err("string longer than {spec[1]}")')
        lines.append(f'{indent}b += _Z[(4 - len(b)) & 3]')
        lines.append(f'{indent}b += _U32.pack(len(_s) + 1); b += _s; b += b"\\0"')
    elif kind == 'struct':
        lines.append(f'{indent}{serializers(spec[1])}(b, {expr})')
    elif kind in ('seq', 'arr'):
        elem, bound = spec[1], spec[2]
        var = f'_q{len(lines)}'
        lines.append(f'{indent}{var} = {expr}')
        if kind == 'seq':
            if bound is not None:
                lines.append(f'{indent}if len({var}) > {bound}:')
                lines.append(f'{indent}    raise _err("sequence longer than {bound}")')
            lines.append(f'{indent}b += _Z[(4 - len(b)) & 3]; b += _U32.pack(len({var}))')
        else:
            lines.append(f'{indent}if len({var}) != {bound}:')
            lines.append(f'{indent}    raise _err("array length must be {bound}")')
        if elem[0] == 'prim':
            code, size = elem[1], elem[2]
            lines.append(f'{indent}if {var}:')
            _align_ser(lines, indent + '    ', size)
            if code == 'B':
                lines.append(f'{indent}    b += bytes({var})')
            else:
                lines.append(f'{indent}    b += _pack("<%d{code}" % len({var}), *{var})')
        else:
            lines.append(f'{indent}for _e in {var}:')
            _ser_leaf(g, lines, indent + '    ', '_e', elem, serializers)
    else:
        raise TypeError(f'unsupported spec {spec!r}')


def _de_leaf(g, lines, indent, target, spec, deserializers):
    # Never a primitive, as in _ser_leaf.
    kind = spec[0]
    if kind == 'str':
        lines.append(f'{indent}o = (o + 3) & -4; _n, = _U32.unpack_from(d, o); o += 4')
        lines.append(f'{indent}if o + _n > len(d): raise _err("string runs past the end")')
        lines.append(f'{indent}{target} = str(d[o:o + _n - 1], "utf-8") if _n else ""; o += _n')
    elif kind == 'struct':
        lines.append(f'{indent}{target}, o = {deserializers(spec[1])}(d, o)')
    elif kind in ('seq', 'arr'):
        elem = spec[1]
        if kind == 'seq':
            lines.append(f'{indent}o = (o + 3) & -4; _n, = _U32.unpack_from(d, o); o += 4')
        else:
            lines.append(f'{indent}_n = {spec[2]}')
        if elem[0] == 'prim':
            code, size = elem[1], elem[2]
            lines.append(f'{indent}if _n:')
            _align_de(lines, indent + '    ', size)
            lines.append(f'{indent}    if o + _n * {size} > len(d):')
            lines.append(f'{indent}        raise _err("sequence runs past the end")')
            if code == 'B':
                lines.append(f'{indent}    {target} = bytes(d[o:o + _n])')
            else:
                lines.append(f'{indent}    {target} = list(_unpack("<%d{code}" % _n, d, o))')
            lines.append(f'{indent}    o += _n * {size}')
            empty = 'b""' if code == 'B' else '[]'
            lines.append(f'{indent}else:')
            lines.append(f'{indent}    {target} = {empty}')
        else:
            lines.append(f'{indent}{target} = []')
            lines.append(f'{indent}for _i in range(_n):')
            _de_leaf(g, lines, indent + '    ', '_x', elem, deserializers)
            lines.append(f'{indent}    {target}.append(_x)')
    else:
        raise TypeError(f'unsupported spec {spec!r}')


def _constructor_expr(g, cls, names):
    """Nested constructor call consuming leaf variable names in wire order."""
    args = []
    for _, spec in _fields(cls):
        if spec[0] == 'struct':
            args.append(_constructor_expr(g, spec[1], names))
        else:
            args.append(next(names))
    return f'{g.const(cls, "_C")}({", ".join(args)})'


class _Codec:
    def __init__(self):
        self.g = _Gen()
        self.ser_names = {}
        self.de_names = {}

    def serializer(self, cls):
        if cls not in self.ser_names:
            name = f'_ser_{cls.__name__}'
            self.ser_names[cls] = name
            lines = [f'def {name}(b, v):']
            for run in _prim_groups(_flatten(cls, 'v')):
                if run[0] == 'prims':
                    _, align, members = run
                    s = self.g.const(struct.Struct(_prim_format(members)))
                    _align_ser(lines, '    ', align)
                    lines.append(f'    b += {s}.pack({", ".join(m[0] for m in members)})')
                else:
                    _ser_leaf(self.g, lines, '    ', run[1], run[2], self.serializer)
            exec('\n'.join(lines), self.g.ns)  # noqa: S102 -- generated from our own types
        return self.ser_names[cls]

    def deserializer(self, cls):
        if cls not in self.de_names:
            name = f'_de_{cls.__name__}'
            self.de_names[cls] = name
            lines = [f'def {name}(d, o):']
            leaf_vars = []
            for run in _prim_groups(_flatten(cls, 'v')):
                if run[0] == 'prims':
                    _, align, members = run
                    fmt = struct.Struct(_prim_format(members))
                    s = self.g.const(fmt)
                    targets = [f'_f{len(leaf_vars) + i}' for i in range(len(members))]
                    leaf_vars.extend(targets)
                    _align_de(lines, '    ', align)
                    lines.append(f'    {", ".join(targets)}, = {s}.unpack_from(d, o)')
                    lines.append(f'    o += {fmt.size}')
                else:
                    target = f'_f{len(leaf_vars)}'
                    leaf_vars.append(target)
                    _de_leaf(self.g, lines, '    ', target, run[2], self.deserializer)
            lines.append(f'    return {_constructor_expr(self.g, cls, iter(leaf_vars))}, o')
            exec('\n'.join(lines), self.g.ns)  # noqa: S102 -- generated from our own types
        return self.de_names[cls]


_CODEC = _Codec()
_ENCODERS = {}
_DECODERS = {}


def encode(msg) -> bytes:
    """CDR bytes of ``msg`` (header ``00 01 00 00``, no trailing padding)."""
    cls = type(msg)
    fn = _ENCODERS.get(cls)
    if fn is None:
        fn = _ENCODERS[cls] = _CODEC.g.ns[_CODEC.serializer(cls)]
    b = bytearray(CDR_LE_HEADER)
    try:
        fn(b, msg)
    except (struct.error, _CdrError, AttributeError, TypeError, UnicodeError) as exc:
        raise TypeError(f'cannot serialize {cls.__name__}: {exc}') from None
    return bytes(b)


def decode(cls, data):
    """Message of class ``cls`` from CDR bytes (header included, padding ignored)."""
    data = bytes(data)
    if len(data) < 4 or data[0] != 0:
        raise ValueError(f'{cls.__name__}: not a CDR payload (header {data[:4].hex()})')
    if data[1] != 1:
        # Big-endian or XCDR2: rare on the wire here; let the binding handle it.
        return cls.deserialize(data)
    fn = _DECODERS.get(cls)
    if fn is None:
        fn = _DECODERS[cls] = _CODEC.g.ns[_CODEC.deserializer(cls)]
    try:
        msg, _ = fn(memoryview(data)[4:], 0)
    except (struct.error, _CdrError, UnicodeError) as exc:
        raise ValueError(f'{cls.__name__}: malformed CDR payload ({exc})') from None
    return msg
