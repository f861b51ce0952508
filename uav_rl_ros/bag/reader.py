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

"""Open rosbag2 MCAP bags (ours and other tools'), including ones cut short by a crash.

``open_bag`` takes a ``.mcap`` file or a bag directory and returns a ``Bag`` with the
topics, the MCAP metadata records and the messages as CDR bytes. A complete file is
read through its summary; a file without footer or summary (the recorder was killed,
the disk filled) is read front to back up to the cut, ``Bag.truncated`` is set and one
warning line is logged. Anything unreadable raises ``BagError`` with one line naming the
file and the problem.

Two ways to get messages: ``Bag.messages()`` yields ``(topic, log_time_ns, cdr_bytes)``
in file order; ``Bag.read_topics()`` returns whole topics as numpy arrays at once (using
the chunk message indexes where the file has them), for bulk loading.

The CDR decoders of the tracking types are re-exported here from ``cdr``.
"""

from collections import namedtuple
import logging
import mmap
import re
from pathlib import Path
import struct
import zlib

import numpy as np
import yaml

from . import qos as qosmod
from ._mcap import (
    CHUNK_FIELDS, CHUNK_INDEX_FIELDS, Cursor, FOOTER, FOOTER_SIZE, MAGIC, MESSAGE_HEAD, OP_CHANNEL,
    OP_CHUNK, OP_CHUNK_INDEX, OP_DATA_END, OP_FOOTER, OP_HEADER, OP_MESSAGE, OP_METADATA,
    OP_METADATA_INDEX, OP_SCHEMA, OP_STATISTICS, STATISTICS_FIELDS, U64
)
from .cdr import decode_float64
from .cdr import (
    decode_float64_multiarray, decode_float64_multiarray_rows, decode_float64_rows,
    decode_marker_array, decode_move, decode_path, decode_point_stamped, decode_point_stamped_rows,
    decode_rss, decode_string, decode_twist, decode_twist_rows, payload_matrix
)
from .errors import BagError


__all__ = ['Bag', 'BagError', 'MetadataRecord', 'TopicData', 'TopicInfo', 'decode_float64',
           'decode_float64_multiarray', 'decode_float64_multiarray_rows', 'decode_float64_rows',
           'decode_marker_array', 'decode_move', 'decode_path', 'decode_point_stamped',
           'decode_point_stamped_rows', 'decode_rss', 'decode_string', 'decode_twist',
           'decode_twist_rows', 'open_bag', 'payload_matrix']

log = logging.getLogger('uav_rl_ros.bag')

TopicInfo = namedtuple('TopicInfo', 'name type count qos type_hash msgdef schema_encoding '
                                    'message_encoding')
TopicInfo.__doc__ = """A topic of a bag: ``qos`` is a list of QoS dicts (string enums)."""
MetadataRecord = namedtuple('MetadataRecord', 'name data')
TopicData = namedtuple('TopicData', 'topic log_time publish_time order payloads')
TopicData.__doc__ = """One topic read whole: int64 arrays ``log_time``, ``publish_time`` and
``order`` (a key that sorts messages of all topics into file order), and ``payloads``,
an (n, L) uint8 array when every payload has length L, else a list of bytes."""

SCHEMA_ENCODINGS = ('ros2msg', 'ros2idl', '')
# What malformed bytes raise deep inside parsing; reported as BagError.
_MALFORMED = (ValueError, IndexError, UnicodeDecodeError, struct.error, OverflowError)
_MAX_CHUNK = 1 << 32  # larger "uncompressed sizes" are corruption, not data
_SQLITE = b'SQLite format 3\x00'


class _Fallback(Exception):
    """The message indexes cannot be trusted; read the file front to back instead."""


class _Schema:
    __slots__ = ('id', 'name', 'encoding', 'data')

    def __init__(self, sid, name, encoding, data):
        self.id, self.name, self.encoding, self.data = sid, name, encoding, data


class _Channel:
    __slots__ = ('id', 'schema_id', 'topic', 'message_encoding', 'metadata')

    def __init__(self, cid, schema_id, topic, message_encoding, metadata):
        self.id, self.schema_id, self.topic = cid, schema_id, topic
        self.message_encoding, self.metadata = message_encoding, metadata


class _ChunkIndex:
    __slots__ = ('start', 'end', 'offset', 'length', 'index_offsets', 'index_length',
                 'compression', 'compressed_size', 'uncompressed_size')


def _decompressor(name):
    if name == 'zstd':
        import zstandard
        ctx = zstandard.ZstdDecompressor()
        return lambda data, size: ctx.decompress(data, max_output_size=size)
    if name == 'lz4':
        import lz4.frame
        return lambda data, size: lz4.frame.decompress(data)
    return None


class _McapFile:
    """One MCAP file of a bag, memory-mapped."""

    def __init__(self, path: Path):
        self.path = path
        try:
            size = path.stat().st_size
        except FileNotFoundError:
            raise BagError(f'{path}: no such file') from None
        except OSError as err:
            raise BagError(f'{path}: cannot open: {err.strerror}') from None
        if size == 0:
            raise BagError(f'{path}: zero-length file')
        try:
            with open(path, 'rb') as fh:
                self.buf = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
        except OSError as err:
            raise BagError(f'{path}: cannot open: {err.strerror or err}') from None
        self.size = size
        self.schemas = {}
        self.channels = {}
        self.counts = {}
        self.chunk_indexes = []
        self.metadata_offsets = None
        self.metadata = None
        self.statistics = None
        self.truncated = False
        self.cut_at = None
        self.message_count = 0
        self.start_time = None
        self.end_time = None
        self._decompressors = {}
        try:
            self._open()
        except BagError:
            self.close()
            raise
        except _MALFORMED as err:
            self.close()
            raise BagError(f'{path}: corrupt MCAP file ({type(err).__name__}: {err})') from None

    def close(self):
        if self.buf is not None:
            try:
                self.buf.close()
            except BufferError:  # a caller still holds a view; the GC closes it later
                pass
            self.buf = None

    # -- opening

    def _fail(self, problem):
        raise BagError(f'{self.path}: {problem}')

    def _open(self):
        buf, size = self.buf, self.size
        head = buf[:16]
        if head[:8] != MAGIC:
            if size < 8 and MAGIC.startswith(head):
                self._fail('truncated before any readable message (cut inside the MCAP magic)')
            if head == _SQLITE:
                self._fail('not an MCAP file (an SQLite database, perhaps a .db3 bag)')
            self._fail('not an MCAP file (no MCAP magic at the start)')
        if size < 17:
            self._fail('truncated before any readable message (cut inside the header)')
        if buf[8] != OP_HEADER:
            self._fail('corrupt MCAP file (no header record after the magic)')
        length = U64.unpack_from(buf, 9)[0]
        if 17 + length > size:
            self._fail('truncated before any readable message (cut inside the header)')
        cur = Cursor(buf, 17, 17 + length)
        self.profile = cur.string()
        self.library = cur.string()
        if self.profile != 'ros2':
            self._fail(f"profile {self.profile!r} is not 'ros2' (not a ROS 2 bag)")
        self.data_start = 17 + length
        self.data_limit = size

        summary_start = None
        footer_at = size - FOOTER_SIZE
        if footer_at >= self.data_start and buf[size - 8:] == MAGIC:
            op, flen, summary_start, _, _ = FOOTER.unpack_from(buf, footer_at)
            if op != OP_FOOTER or flen != 20:
                summary_start = None
        if summary_start is None:
            self.truncated = True
            self._scan_meta()
        else:
            self.data_limit = summary_start or footer_at
            if summary_start and self._read_summary(summary_start, footer_at):
                self._finish_counts()
            else:
                self._scan_meta()
        for schema in self.schemas.values():
            if schema.encoding not in SCHEMA_ENCODINGS:
                self._fail(f'unknown schema encoding {schema.encoding!r} of {schema.name} '
                           f'(expected ros2msg or ros2idl)')
        if self.truncated and self.message_count == 0:
            # Messages sit in chunks: one cut short yields none of its messages, even those
            # that lie before the cut.
            self._fail(f'truncated before any readable message (cut at byte {self.cut_at} '
                       f'of {size}, before the end of the first chunk of messages: the '
                       'recording was stopped without closing the file)')

    def _read_summary(self, start, stop):
        """Read the summary section; False when it lacks what the topics need."""
        if not self.data_start <= start <= stop:
            self._fail(f'corrupt MCAP footer (summary offset {start} out of range)')
        buf = self.buf
        pos = start
        metadata_offsets = []
        has_metadata_index = False
        while pos < stop:
            if pos + 9 > stop:
                self._fail('corrupt MCAP summary (record cut short)')
            op = buf[pos]
            length = U64.unpack_from(buf, pos + 1)[0]
            end = pos + 9 + length
            if end > stop:
                self._fail('corrupt MCAP summary (record runs past the footer)')
            cur = Cursor(buf, pos + 9, end)
            if op == OP_SCHEMA:
                self._add_schema(cur)
            elif op == OP_CHANNEL:
                self._add_channel(cur)
            elif op == OP_STATISTICS:
                fields = cur.fields(STATISTICS_FIELDS)
                self.statistics = fields
                self.counts = cur.id_map()
            elif op == OP_CHUNK_INDEX:
                ci = _ChunkIndex()
                ci.start, ci.end, ci.offset, ci.length = cur.fields(CHUNK_INDEX_FIELDS)
                ci.index_offsets = cur.id_map()
                ci.index_length = cur.u64()
                ci.compression = cur.string()
                ci.compressed_size = cur.u64()
                ci.uncompressed_size = cur.u64()
                self.chunk_indexes.append(ci)
            elif op == OP_METADATA_INDEX:
                has_metadata_index = True
                offset = cur.u64()
                cur.u64()
                metadata_offsets.append((offset, cur.string()))
            pos = end
        if self.statistics is None or (self.statistics[2] and not self.channels):
            return False
        if has_metadata_index or self.statistics[4] == 0:
            self.metadata_offsets = metadata_offsets
        return True

    def _finish_counts(self):
        stats = self.statistics
        self.message_count = stats[0]
        if self.message_count:
            self.start_time, self.end_time = stats[6], stats[7]

    def _add_schema(self, cur):
        sid = cur.u16()
        name = cur.string()
        encoding = cur.string()
        data = cur.bytes32()
        self.schemas[sid] = _Schema(sid, name, encoding, data)

    def _add_channel(self, cur):
        cid = cur.u16()
        schema_id = cur.u16()
        topic = cur.string()
        encoding = cur.string()
        metadata = cur.str_map()
        self.channels[cid] = _Channel(cid, schema_id, topic, encoding, metadata)

    def _scan_meta(self):
        """Learn topics, counts and metadata by reading the data section through."""
        counts = {}
        start = end = None
        self.metadata = []
        for cid, log_time, _, _, _ in self.iter_messages(None, collect_metadata=True):
            counts[cid] = counts.get(cid, 0) + 1
            if start is None or log_time < start:
                start = log_time
            if end is None or log_time > end:
                end = log_time
        self.counts = counts
        self.message_count = sum(counts.values())
        self.start_time, self.end_time = start, end

    # -- reading

    def _decompress(self, name, data, size, at):
        if name == '':
            return data
        fn = self._decompressors.get(name)
        if fn is None:
            fn = _decompressor(name)
            if fn is None:
                self._fail(f'chunk at byte {at} has unsupported compression {name!r}')
            self._decompressors[name] = fn
        try:
            return fn(data, size)
        except Exception as err:  # zstandard/lz4 raise their own error types
            self._fail(f'chunk at byte {at} cannot be decompressed ({name}: {err})')

    def _chunk_records(self, pos, end):
        """Decompress and check the chunk record whose content spans [pos, end)."""
        cur = Cursor(self.buf, pos, end)
        _, _, size, crc = cur.fields(CHUNK_FIELDS)
        name = cur.string()
        n = cur.u64()
        data = cur.raw(n)
        if size > _MAX_CHUNK or (name == '' and size != n):
            self._fail(f'chunk at byte {pos - 9} claims {size} uncompressed bytes')
        raw = self._decompress(name, data, size, pos - 9)
        if len(raw) != size:
            self._fail(f'chunk at byte {pos - 9} holds {len(raw)} bytes, not {size}')
        if crc and zlib.crc32(raw) != crc:
            self._fail(f'chunk at byte {pos - 9} fails its CRC check')
        return raw

    def iter_messages(self, want, collect_metadata=False):
        """Yield ``(channel_id, log_time, publish_time, data, order)`` in file order.

        ``want``: a set of channel ids, or None for all. Stops at a cut and records it.
        """
        try:
            yield from self._iter_messages(want, collect_metadata)
        except _MALFORMED as err:
            self._fail(f'corrupt MCAP data ({type(err).__name__}: {err})')

    def _iter_messages(self, want, collect_metadata):
        buf = self.buf
        limit = self.data_limit
        pos = self.data_start
        unit = 0
        head = MESSAGE_HEAD
        while True:
            if pos + 9 > limit:
                if pos < limit or self.truncated:
                    self._cut(pos)
                return
            op = buf[pos]
            length = U64.unpack_from(buf, pos + 1)[0]
            body = pos + 9
            nxt = body + length
            if nxt > limit:
                self._cut(pos)
                return
            unit += 1
            if op == OP_CHUNK:
                if want is None or want:
                    raw = self._chunk_records(body, nxt)
                    base = unit << 32
                    p = 0
                    n = len(raw)
                    while p < n:
                        if p + 9 > n:
                            self._fail(f'chunk at byte {pos} has a record cut short')
                        rop = raw[p]
                        if rop == OP_MESSAGE:
                            if p + 31 > n:
                                self._fail(f'chunk at byte {pos} has a message cut short')
                            _, rlen, cid, _, log_time, pub = head.unpack_from(raw, p)
                            q = p + 9 + rlen
                            if q > n or rlen < 22:
                                self._fail(f'chunk at byte {pos} has a message cut short')
                            if want is None or cid in want:
                                yield cid, log_time, pub, raw[p + 31:q], base + p
                            p = q
                            continue
                        rlen = U64.unpack_from(raw, p + 1)[0]
                        q = p + 9 + rlen
                        if q > n:
                            self._fail(f'chunk at byte {pos} has a record cut short')
                        if rop == OP_SCHEMA:
                            self._add_schema(Cursor(raw, p + 9, q))
                        elif rop == OP_CHANNEL:
                            self._add_channel(Cursor(raw, p + 9, q))
                        p = q
            elif op == OP_MESSAGE:
                if length < 22:
                    self._fail(f'message record at byte {pos} is too short')
                _, _, cid, _, log_time, pub = head.unpack_from(buf, pos)
                if want is None or cid in want:
                    yield cid, log_time, pub, buf[pos + 31:nxt], unit << 32
            elif op == OP_SCHEMA:
                self._add_schema(Cursor(buf, body, nxt))
            elif op == OP_CHANNEL:
                self._add_channel(Cursor(buf, body, nxt))
            elif op == OP_METADATA:
                if collect_metadata:
                    cur = Cursor(buf, body, nxt)
                    name = cur.string()
                    self.metadata.append(MetadataRecord(name, cur.str_map()))
            elif op in (OP_DATA_END, OP_FOOTER):
                return
            elif op == OP_HEADER:
                self._fail(f'corrupt MCAP file (second header at byte {pos})')
            pos = nxt

    def _cut(self, pos):
        self.truncated = True
        if self.cut_at is None:
            self.cut_at = pos

    def load_metadata(self):
        try:
            return self._load_metadata()
        except _MALFORMED as err:
            self._fail(f'corrupt MCAP metadata ({type(err).__name__}: {err})')

    def _load_metadata(self):
        if self.metadata is not None:
            return self.metadata
        if self.metadata_offsets is None:
            self.metadata = []
            for _ in self.iter_messages(set(), collect_metadata=True):
                pass
            return self.metadata
        out = []
        for offset, _ in self.metadata_offsets:
            buf = self.buf
            if offset + 9 > self.size or buf[offset] != OP_METADATA:
                self._fail(f'corrupt MCAP summary (no metadata record at byte {offset})')
            length = U64.unpack_from(buf, offset + 1)[0]
            cur = Cursor(buf, offset + 9, min(offset + 9 + length, self.size))
            name = cur.string()
            out.append(MetadataRecord(name, cur.str_map()))
        self.metadata = out
        return out

    def rosbag2_metadata(self):
        """Parse the bag metadata of the last ``rosbag2`` metadata record; None without."""
        if self.metadata is not None:
            records = [m for m in self.metadata if m.name == 'rosbag2']
        elif self.metadata_offsets is not None:
            offsets = [off for off, name in self.metadata_offsets if name == 'rosbag2']
            records = []
            if offsets and offsets[-1] + 9 <= self.size and self.buf[offsets[-1]] == OP_METADATA:
                length = U64.unpack_from(self.buf, offsets[-1] + 1)[0]
                cur = Cursor(self.buf, offsets[-1] + 9, min(offsets[-1] + 9 + length, self.size))
                records = [MetadataRecord(cur.string(), cur.str_map())]
        else:
            return None
        if not records:
            return None
        try:
            loaded = yaml.safe_load(records[-1].data.get('serialized_metadata', ''))
        except yaml.YAMLError:
            return None
        return loaded if isinstance(loaded, dict) else None

    # -- bulk reading through the message indexes

    def indexed(self):
        """Tell whether the chunk message indexes account for every message."""
        if self.truncated or self.statistics is None or not self.chunk_indexes:
            return False
        total = 0
        buf = self.buf
        for ci in self.chunk_indexes:
            for off in ci.index_offsets.values():
                if off + 15 > self.size or buf[off] != 0x07:
                    return False
                total += (U64.unpack_from(buf, off + 1)[0] - 6) // 16
        return total == self.message_count

    def read_indexed(self, want):
        """Read channels ``want`` via the message indexes -> {cid: [parts]}."""
        buf = self.buf
        out = {cid: [] for cid in want}
        ordered = sorted(self.chunk_indexes, key=lambda c: c.offset)
        for unit, ci in enumerate(ordered, start=1):
            cids = [cid for cid in ci.index_offsets if cid in want]
            if not cids:
                continue
            if ci.offset + 9 > self.size or buf[ci.offset] != OP_CHUNK:
                raise _Fallback()
            length = U64.unpack_from(buf, ci.offset + 1)[0]
            raw = self._chunk_records(ci.offset + 9, ci.offset + 9 + length)
            arr = np.frombuffer(raw, dtype=np.uint8)
            for cid in cids:
                off = ci.index_offsets[cid]
                if buf[off] != 0x07 or int.from_bytes(buf[off + 9:off + 11], 'little') != cid:
                    raise _Fallback()
                nbytes = int.from_bytes(buf[off + 11:off + 15], 'little')
                # A copy, not a view: views would keep the mmap from closing.
                entries = np.frombuffer(buf[off + 15:off + 15 + nbytes // 16 * 16],
                                        dtype='<u8').reshape(-1, 2)
                offsets = np.sort(entries[:, 1].astype(np.int64))
                if len(offsets) == 0:
                    continue
                if offsets[-1] + 31 > len(raw) or not (arr[offsets] == OP_MESSAGE).all():
                    raise _Fallback()
                rlen = _gather_u64(arr, offsets + 1)
                ids = _gather(arr, offsets + 9, 2).view('<u2')[:, 0]
                if (ids != cid).any() or (rlen < 22).any() \
                        or (offsets + 9 + rlen > len(raw)).any():
                    raise _Fallback()
                log_time = _gather_u64(arr, offsets + 15)
                pub = _gather_u64(arr, offsets + 23)
                sizes = rlen - 22
                if (sizes == sizes[0]).all():
                    payloads = _gather(arr, offsets + 31, int(sizes[0]))
                else:
                    payloads = [raw[o + 31:o + 31 + s]
                                for o, s in zip(offsets.tolist(), sizes.tolist())]
                out[cid].append((log_time, pub, (unit << 32) + offsets, payloads))
        return out

    def read_scanned(self, want):
        out = {cid: ([], [], [], []) for cid in want}
        for cid, log_time, pub, data, order in self.iter_messages(set(want)):
            lists = out[cid]
            lists[0].append(log_time)
            lists[1].append(pub)
            lists[2].append(order)
            lists[3].append(data)
        result = {}
        for cid, (logs, pubs, orders, datas) in out.items():
            if not logs:
                result[cid] = []
                continue
            mat = payload_matrix(datas)
            result[cid] = [(np.array(logs, dtype=np.int64), np.array(pubs, dtype=np.int64),
                            np.array(orders, dtype=np.int64),
                            mat if mat is not None else datas)]
        return result


def _gather(arr, starts, width):
    """Rows ``arr[s:s + width]`` for each start, as one (n, width) array."""
    if width == 0:
        return np.zeros((len(starts), 0), dtype=np.uint8)
    # Taking whole rows of a window view copies row by row, far faster than
    # element-wise fancy indexing.
    return np.lib.stride_tricks.sliding_window_view(arr, width)[starts]


def _gather_u64(arr, starts):
    return _gather(arr, starts, 8).view('<u8')[:, 0].astype(np.int64)


def _split_order(f: Path):
    """Sort key of a bag file: its name with the trailing split number read as a number."""
    m = re.match(r'^(.*?)(\d+)$', f.stem)
    return (m.group(1), int(m.group(2)), f.name) if m else (f.stem, -1, f.name)


def _resolve_dir(path: Path):
    """Return the .mcap files of a bag directory and its metadata.yaml content (or None)."""
    meta_path = path / 'metadata.yaml'
    if not meta_path.exists():
        # rosbag2 names a split run <dir>_0.mcap, <dir>_1.mcap, ...: _10 comes after _9
        files = sorted(path.glob('*.mcap'), key=_split_order)
        if not files:
            raise BagError(f'{path}: bag directory has neither metadata.yaml nor a .mcap file')
        return files, None
    try:
        loaded = yaml.safe_load(meta_path.read_text(encoding='utf-8'))
        info = loaded['rosbag2_bagfile_information']
        storage = info.get('storage_identifier', '')
        names = info['relative_file_paths']
        if not isinstance(info, dict):
            raise TypeError('rosbag2_bagfile_information is not a mapping')
        if not (isinstance(names, list) and names and all(isinstance(n, str) for n in names)):
            raise TypeError('relative_file_paths is not a list of file names')
        if not isinstance(storage, str):
            raise TypeError('storage_identifier is not a string')
    except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError, IndexError, ValueError,
            UnicodeDecodeError, RecursionError) as err:
        raise BagError(f'{meta_path}: unreadable bag metadata ({type(err).__name__}: '
                       f'{str(err).splitlines()[0] if str(err) else ""})') from None
    if storage != 'mcap':
        raise BagError(f'{path}: storage {storage!r} is not MCAP')
    if info.get('compression_mode', '') not in ('', None):
        raise BagError(f'{path}: {info["compression_mode"]}-compressed bags are not supported '
                       f'(decompress with ros2 bag convert)')
    files = [path / name for name in names]
    missing = [f.name for f in files if not f.exists()]
    if missing:
        raise BagError(f'{path}: metadata.yaml lists missing file {missing[0]}')
    return files, info


class Bag:
    """An open bag (see open_bag).

    Attributes: ``path``; ``files`` (the .mcap files); ``topics`` {name: TopicInfo};
    ``metadata`` (list of MetadataRecord, read on first use); ``truncated`` (a file had
    no footer/summary, messages were read up to the cut); ``message_count``;
    ``start_time_ns``/``end_time_ns``; ``profile``/``library`` (MCAP header);
    ``bag_metadata`` (rosbag2 bag metadata from metadata.yaml or the ``rosbag2``
    record, or None).
    """

    def __init__(self, path):
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f'{self.path}: no such file or directory')
        if self.path.is_dir():
            files, self.bag_metadata = _resolve_dir(self.path)
        else:
            files, self.bag_metadata = [self.path], None
        self._files = []
        try:
            for f in files:
                self._files.append(_McapFile(f))
        except BagError:
            self.close()
            raise
        first = self._files[0]
        if self.bag_metadata is None:
            try:
                self.bag_metadata = first.rosbag2_metadata()
            except _MALFORMED:
                self.bag_metadata = None
        self.profile = first.profile
        self.library = first.library
        self.truncated = any(f.truncated for f in self._files)
        self.message_count = sum(f.message_count for f in self._files)
        starts = [f.start_time for f in self._files if f.start_time is not None]
        ends = [f.end_time for f in self._files if f.end_time is not None]
        self.start_time_ns = min(starts) if starts else None
        self.end_time_ns = max(ends) if ends else None
        self.topics = self._topics()
        if self.truncated:
            for f in self._files:
                if f.truncated:
                    log.warning('%s: truncated at byte %s of %s (no footer/summary); '
                                'read %d messages up to the cut', f.path,
                                f.size if f.cut_at is None else f.cut_at, f.size,
                                f.message_count)

    @property
    def files(self) -> list:
        """List the .mcap files, in order."""
        return [f.path for f in self._files]

    def _topics(self):
        yaml_topics = {}
        meta_info = self.bag_metadata if isinstance(self.bag_metadata, dict) else {}
        items = meta_info.get('topics_with_message_count') or []
        # metadata.yaml is advisory (only type hashes come from it): skip malformed entries.
        for item in items if isinstance(items, list) else []:
            meta = item.get('topic_metadata') if isinstance(item, dict) else None
            if isinstance(meta, dict) and isinstance(meta.get('name'), str):
                yaml_topics[meta['name']] = meta
        topics = {}
        for f in self._files:
            for cid, ch in f.channels.items():
                schema = f.schemas.get(ch.schema_id)
                count = f.counts.get(cid, 0)
                old = topics.get(ch.topic)
                if old is not None:
                    topics[ch.topic] = old._replace(count=old.count + count)
                    continue
                qos_text = ch.metadata.get('offered_qos_profiles', '')
                qos = qosmod.parse(qos_text)
                type_hash = ch.metadata.get('topic_type_hash', '')
                if not type_hash:
                    type_hash = yaml_topics.get(ch.topic, {}).get('type_description_hash', '')
                    type_hash = type_hash if isinstance(type_hash, str) else ''
                topics[ch.topic] = TopicInfo(
                    ch.topic, schema.name if schema else '', count, qos, type_hash or '',
                    schema.data.decode('utf-8', 'replace') if schema else '',
                    schema.encoding if schema else '', ch.message_encoding)
        return topics

    @property
    def metadata(self) -> list:
        """Every MCAP metadata record, as ``MetadataRecord(name, data: dict)``, in order."""
        out = []
        for f in self._files:
            out.extend(f.load_metadata())
        return out

    def _want(self, topics):
        if topics is None:
            names = list(self.topics)
        else:
            names = [topics] if isinstance(topics, str) else list(topics)
            unknown = [t for t in names if t not in self.topics]
            if unknown:
                raise BagError(f'{self.path}: no topic {unknown[0]} (topics: '
                               f'{", ".join(sorted(self.topics)) or "none"})')
        return names

    def messages(self, topics=None):
        """Yield ``(topic, log_time_ns, cdr_bytes)`` in file order (``topics``: names)."""
        names = set(self._want(topics))
        for f in self._files:
            cid_topic = {cid: ch.topic for cid, ch in f.channels.items() if ch.topic in names}
            want = None if topics is None else set(cid_topic)
            for cid, log_time, _, data, _ in f.iter_messages(want):
                topic = cid_topic.get(cid)
                if topic is None:   # a channel first defined inside a later chunk
                    ch = f.channels.get(cid)
                    if ch is None or ch.topic not in names:
                        continue
                    topic = cid_topic[cid] = ch.topic
                yield topic, log_time, data

    def read_topics(self, topics=None) -> dict:
        """Read whole topics at once -> ``{topic: TopicData}`` (``topics``: names)."""
        names = self._want(topics)
        parts = {name: [] for name in names}
        for index, f in enumerate(self._files):
            want = {cid: ch.topic for cid, ch in f.channels.items() if ch.topic in parts}
            if not want:
                continue
            got = None
            if f.indexed():
                try:
                    got = f.read_indexed(want)
                except (_Fallback, *_MALFORMED):
                    got = None  # the index is damaged; the data may still be fine
            if got is None:
                got = f.read_scanned(want)
            for cid, pieces in got.items():
                for log_time, pub, order, payloads in pieces:
                    parts[want[cid]].append((log_time, pub, order + (index << 56), payloads))
        return {name: _join(name, pieces) for name, pieces in parts.items()}

    def close(self):
        """Release the files."""
        for f in self._files:
            f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self):
        return (f'<Bag {self.path} {len(self.topics)} topics, {self.message_count} messages'
                f'{", truncated" if self.truncated else ""}>')


def _join(name, pieces):
    if not pieces:
        empty = np.zeros(0, dtype=np.int64)
        return TopicData(name, empty, empty.copy(), empty.copy(), [])
    log_time = np.concatenate([p[0] for p in pieces])
    pub = np.concatenate([p[1] for p in pieces])
    order = np.concatenate([p[2] for p in pieces])
    mats = [p[3] for p in pieces]
    if all(isinstance(m, np.ndarray) for m in mats) and len({m.shape[1] for m in mats}) == 1:
        payloads = np.concatenate(mats) if len(mats) > 1 else mats[0]
    else:
        payloads = []
        for m in mats:
            payloads.extend([row.tobytes() for row in m] if isinstance(m, np.ndarray) else m)
    if (np.diff(order) < 0).any():
        sort = np.argsort(order, kind='stable')
        log_time, pub, order = log_time[sort], pub[sort], order[sort]
        payloads = payloads[sort] if isinstance(payloads, np.ndarray) \
            else [payloads[i] for i in sort.tolist()]
    return TopicData(name, log_time, pub, order, payloads)


def open_bag(path) -> Bag:
    """Open a rosbag2 MCAP bag: a ``.mcap`` file or a bag directory. Raises BagError."""
    return Bag(path)
