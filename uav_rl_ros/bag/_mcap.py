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

"""MCAP record layout (https://mcap.dev/spec), shared by the bag writer and reader.

Every record is an opcode byte, a uint64 content length and the content; integers are
little endian, strings and byte arrays carry a uint32 (records: uint64) length prefix,
maps a uint32 byte length followed by their entries.
"""

import struct


MAGIC = b'\x89MCAP0\r\n'

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_ATTACHMENT = 0x09
OP_ATTACHMENT_INDEX = 0x0A
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_SUMMARY_OFFSET = 0x0E
OP_DATA_END = 0x0F

RECORD_HEAD = struct.Struct('<BQ')
# A Message record up to its data: opcode, length, channel id, sequence, log/publish time.
MESSAGE_HEAD = struct.Struct('<BQHIQQ')
MESSAGE_FIELDS = struct.Struct('<HIQQ')
CHUNK_FIELDS = struct.Struct('<QQQI')
CHUNK_INDEX_FIELDS = struct.Struct('<QQQQ')
STATISTICS_FIELDS = struct.Struct('<QHIIIIQQ')
FOOTER = struct.Struct('<BQQQI')
FOOTER_SIZE = FOOTER.size + len(MAGIC)
U16 = struct.Struct('<H')
U32 = struct.Struct('<I')
U64 = struct.Struct('<Q')


def pack_str(s: str) -> bytes:
    raw = s.encode('utf-8')
    return U32.pack(len(raw)) + raw


def pack_bytes32(raw: bytes) -> bytes:
    return U32.pack(len(raw)) + raw


def pack_map(mapping: dict) -> bytes:
    body = b''.join(pack_str(k) + pack_str(v) for k, v in mapping.items())
    return U32.pack(len(body)) + body


def record(opcode: int, content: bytes) -> bytes:
    return RECORD_HEAD.pack(opcode, len(content)) + content


class Cursor:
    """Reads the fields of one record's content; raises ValueError past its end."""

    __slots__ = ('buf', 'pos', 'end')

    def __init__(self, buf, pos, end):
        self.buf = buf
        self.pos = pos
        self.end = end

    def _need(self, n):
        if self.pos + n > self.end:
            raise ValueError('record field runs past the record end')

    def u16(self):
        self._need(2)
        v = U16.unpack_from(self.buf, self.pos)[0]
        self.pos += 2
        return v

    def u32(self):
        self._need(4)
        v = U32.unpack_from(self.buf, self.pos)[0]
        self.pos += 4
        return v

    def u64(self):
        self._need(8)
        v = U64.unpack_from(self.buf, self.pos)[0]
        self.pos += 8
        return v

    def fields(self, st):
        self._need(st.size)
        v = st.unpack_from(self.buf, self.pos)
        self.pos += st.size
        return v

    def raw(self, n):
        self._need(n)
        v = bytes(self.buf[self.pos:self.pos + n])
        self.pos += n
        return v

    def string(self):
        return self.raw(self.u32()).decode('utf-8')

    def bytes32(self):
        return self.raw(self.u32())

    def str_map(self):
        n = self.u32()
        self._need(n)
        stop = self.pos + n
        out = {}
        while self.pos < stop:
            key = self.string()
            out[key] = self.string()
        if self.pos != stop:
            raise ValueError('map runs past its length')
        return out

    def id_map(self):
        """Read a map<uint16, uint64>."""
        n = self.u32()
        self._need(n)
        if n % 10:
            raise ValueError('bad map<uint16, uint64> length')
        out = {}
        for cid, value in struct.iter_unpack('<HQ', self.buf[self.pos:self.pos + n]):
            out[cid] = value
        self.pos += n
        return out
