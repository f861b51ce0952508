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

"""Record CDR messages into a rosbag2-compatible MCAP file (ROS 2 Jazzy conventions).

``BagWriter`` takes topics and serialized CDR bytes, so it works with any transport
(rclpy, the cyclonedds binding, or a simulator writing directly). The file is what
``ros2 bag record -s mcap`` would make: profile ``ros2``, ``ros2msg`` schemas with all
dependencies, ``cdr`` channels carrying ``offered_qos_profiles`` and
``topic_type_hash``, and at close a ``rosbag2`` metadata record (version 9) and the
summary. With ``bag_dir=True`` it makes a bag directory with ``metadata.yaml``.

Crash safety: messages are gathered into chunks, and a chunk is written out when it
reaches ``chunk_size`` or, from a background thread, when its first message is
``flush_interval_s`` old, so a ``kill -9`` loses at most that much. Each chunk goes out
in one ``write`` so a cut file ends on a whole chunk (or is cut inside the last one,
which the reader tolerates); ``fsync`` runs at most every ``fsync_interval_s``, off the
writing thread, to bound what a power loss takes without stalling the hot path.

The CDR encoders of the tracking types are re-exported here from ``cdr``.
"""

from dataclasses import dataclass
import os
from pathlib import Path
import struct
import threading
import time
import zlib

import yaml

from . import qos as qosmod
from ._mcap import (
    CHUNK_FIELDS, CHUNK_INDEX_FIELDS, MAGIC, MESSAGE_HEAD, OP_CHANNEL, OP_CHUNK, OP_CHUNK_INDEX,
    OP_DATA_END, OP_FOOTER, OP_HEADER, OP_MESSAGE_INDEX, OP_METADATA, OP_METADATA_INDEX, OP_SCHEMA,
    OP_STATISTICS, OP_SUMMARY_OFFSET, pack_bytes32, pack_map, pack_str, record, STATISTICS_FIELDS,
    U16, U32, U64
)
from .cdr import (
    encode_float64, encode_float64_multiarray, encode_marker_array, encode_path,
    encode_point_stamped, encode_rss, encode_string, encode_twist, encode_twist_vectors
)
from .errors import BagError
from .msgdefs import known_types, msgdef, TYPE_HASHES


__all__ = ['BagWriter', 'COMPRESSIONS', 'LIBRARY', 'encode_float64',
           'encode_float64_multiarray', 'encode_marker_array', 'encode_path',
           'encode_point_stamped', 'encode_rss', 'encode_string', 'encode_twist',
           'encode_twist_vectors']

LIBRARY = 'uav_rl_ros.bag 0.1 (rosbag2 Jazzy MCAP conventions)'
METADATA_VERSION = 9
ROS_DISTRO = 'jazzy'
COMPRESSIONS = ('zstd', 'lz4', 'none')
_UNSET_START = 9223372036854775807  # rosbag2's starting_time of a bag without messages


def _compressor(name):
    if name == 'zstd':
        import zstandard
        ctx = zstandard.ZstdCompressor(level=1)
        return 'zstd', ctx.compress
    if name == 'lz4':
        import lz4.frame
        return 'lz4', lz4.frame.compress
    if name == 'none':
        return '', None
    raise ValueError(f'unknown compression {name!r}; expected one of {", ".join(COMPRESSIONS)}')


@dataclass(slots=True, eq=False)
class _Topic:
    name: str
    ros_type: str
    channel_id: int
    qos: list
    type_hash: str
    count: int = 0


class BagWriter:
    """Write a rosbag2-compatible MCAP bag from CDR bytes.

    ``path`` is the ``.mcap`` file, or with ``bag_dir=True`` the bag directory (which
    must not exist yet; it gets ``<name>_0.mcap`` and, at close, ``metadata.yaml``).
    An existing file is refused unless ``overwrite``. ``compression`` is ``zstd``,
    ``lz4`` or ``none``; ``flush_interval_s=None`` turns the time-based flush off
    (batch conversion); ``custom_data`` goes into the bag metadata.

    Thread-safe: callbacks of several threads may ``write`` at once.
    """

    def __init__(self, path, *, bag_dir: bool = False, compression: str = 'zstd',
                 chunk_size: int = 1 << 20, flush_interval_s=0.5, fsync_interval_s=2.0,
                 overwrite: bool = False, custom_data=None):
        path = Path(path)
        self.bag_dir = path if bag_dir else None
        if bag_dir:
            if path.exists():
                raise BagError(f'{path}: bag directory exists already')
            try:
                path.mkdir(parents=True)
            except OSError as err:
                raise BagError(f'{path}: cannot create bag directory: {err.strerror}') from None
            self.path = path / f'{path.name}_0.mcap'
        else:
            self.path = path
        self._compression, self._compress = _compressor(compression)
        self._chunk_size = int(chunk_size)
        self._flush_interval = flush_interval_s
        self._fsync_interval = fsync_interval_s
        self._custom_data = dict(custom_data or {})
        flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if overwrite else os.O_EXCL)
        try:
            self._fd = os.open(self.path, flags, 0o644)
        except FileExistsError:
            raise BagError(f'{self.path}: file exists already (pass overwrite=True)') from None
        except OSError as err:
            raise BagError(f'{self.path}: cannot create: {err.strerror}') from None

        self._lock = threading.Lock()
        self._closed = False
        self._pos = 0
        self._crc = 0
        self._topics = {}
        self._schemas = {}          # ros_type -> (schema id, record content)
        self._channel_records = []  # record contents, for the summary
        self._chunk_indexes = []
        self._metadata_indexes = []
        self._metadata_count = 0
        self._message_count = 0
        self._yaml_count = 0         # messages counted in the last metadata.yaml written
        self._start = None
        self._end = None
        self._new_chunk()
        self._dirty_since_fsync = False
        self._last_fsync = time.monotonic()
        self._write_out(MAGIC + record(OP_HEADER, pack_str('ros2') + pack_str(LIBRARY)))

        self._stop = threading.Event()
        self._thread = None
        if flush_interval_s:
            self._thread = threading.Thread(target=self._flush_loop, daemon=True,
                                            name=f'bag-flush {self.path.name}')
            self._thread.start()

    # -- public API

    def add_topic(self, name: str, ros_type: str, qos_profile='reliable', *,
                  msgdef_text=None, type_hash=None) -> None:
        """Declare topic ``name`` of ``ros_type`` (``pkg/msg/Type``) before writing to it.

        ``qos_profile`` is ``reliable``, ``sensor``, ``latched``, a QoS dict, or a list
        of QoS dicts (one per publisher). Types outside the tracking set need
        ``msgdef_text`` (full ros2msg schema text) and may give ``type_hash`` (RIHS01).
        """
        if name in self._topics:
            topic = self._topics[name]
            if topic.ros_type != ros_type:
                raise BagError(f'{self.path}: topic {name} was added as {topic.ros_type}, '
                               f'not {ros_type}')
            return
        if msgdef_text is None:
            if ros_type not in known_types():
                raise BagError(f'{self.path}: no message definition for {ros_type!r} '
                               f'(pass msgdef_text)')
            msgdef_text = msgdef(ros_type)
        if type_hash is None:
            type_hash = TYPE_HASHES.get(ros_type, '')
        try:
            specs = qos_profile if isinstance(qos_profile, list) else [qos_profile]
            profiles = [qosmod.profile(spec) for spec in specs]
        except ValueError as err:
            raise BagError(f'{self.path}: topic {name}: {err}') from None
        qos_text = qosmod.dump(profiles)
        with self._lock:
            self._check_open()
            out = []
            if ros_type not in self._schemas:
                schema_id = len(self._schemas) + 1
                content = (U16.pack(schema_id) + pack_str(ros_type) + pack_str('ros2msg')
                           + pack_bytes32(msgdef_text.encode('utf-8')))
                self._schemas[ros_type] = (schema_id, content)
                out.append(record(OP_SCHEMA, content))
            channel_id = len(self._topics) + 1
            content = (U16.pack(channel_id) + U16.pack(self._schemas[ros_type][0])
                       + pack_str(name) + pack_str('cdr')
                       + pack_map({'offered_qos_profiles': qos_text,
                                   'topic_type_hash': type_hash}))
            self._channel_records.append(content)
            out.append(record(OP_CHANNEL, content))
            # Schema and channel go before any chunk using them, so a cut file stays
            # readable from the front.
            self._write_out(b''.join(out))
            self._topics[name] = _Topic(name, ros_type, channel_id, profiles, type_hash)

    def write(self, topic: str, cdr_bytes, log_time_ns: int, publish_time_ns=None) -> None:
        """Record one message of ``topic``.

        ``log_time_ns`` is the receive time, ``publish_time_ns`` the send time (by default
        the receive time); a recorder should pass the DDS source timestamp there.
        """
        t = self._topics.get(topic)
        if t is None:
            raise BagError(f'{self.path}: topic {topic} was not added')
        n = len(cdr_bytes)
        pub = log_time_ns if publish_time_ns is None else publish_time_ns
        cid = t.channel_id
        try:
            head = MESSAGE_HEAD.pack(0x05, 22 + n, cid, 0, log_time_ns, pub)
        except struct.error:
            raise BagError(f'{self.path}: times must be integer nanoseconds in [0, 2**64), '
                           f'got {log_time_ns!r}, {pub!r}') from None
        with self._lock:
            if self._closed:
                raise BagError(f'{self.path}: bag is closed')
            offset = self._chunk_len
            parts = self._chunk_parts
            parts.append(head)
            parts.append(cdr_bytes)
            self._chunk_len = offset + 31 + n
            index = self._chunk_index.get(cid)
            if index is None:
                index = self._chunk_index[cid] = []
            index.append(log_time_ns)
            index.append(offset)
            t.count += 1
            if offset == 0:
                self._chunk_start = self._chunk_end = log_time_ns
                self._chunk_opened = time.monotonic()
            elif log_time_ns < self._chunk_start:
                self._chunk_start = log_time_ns
            elif log_time_ns > self._chunk_end:
                self._chunk_end = log_time_ns
            if self._chunk_len >= self._chunk_size:
                self._flush_chunk()

    def add_metadata(self, name: str, data: dict) -> None:
        """Add an MCAP metadata record ``name`` of string keys and string values."""
        if not all(isinstance(k, str) and isinstance(v, str) for k, v in data.items()):
            raise BagError(f'{self.path}: metadata {name!r} must map str to str')
        content = pack_str(name) + pack_map(data)
        with self._lock:
            self._check_open()
            self._add_metadata_locked(name, content)

    def flush(self) -> None:
        """Write out the chunk in progress now."""
        with self._lock:
            self._check_open()
            self._flush_chunk()

    @property
    def topics(self) -> dict:
        """Topic name -> (ros_type, messages written so far)."""
        return {name: (t.ros_type, t.count) for name, t in self._topics.items()}

    def close(self) -> None:
        """Finish the file: metadata record, summary, footer; and ``metadata.yaml``.

        Idempotent; the bag directory's ``metadata.yaml`` is written last, atomically.
        """
        if self._thread is not None:
            self._stop.set()
            self._thread.join()
            self._thread = None
        with self._lock:
            if self._closed:
                return
            try:
                self._flush_chunk()
                self._finish()
            finally:
                self._closed = True
                os.close(self._fd)
        if self.bag_dir is not None:
            self._write_bag_yaml(_dump_yaml({'rosbag2_bagfile_information':
                                             self._bag_metadata()}))

    def _write_bag_yaml(self, text: str) -> None:
        tmp = self.bag_dir / 'metadata.yaml.tmp'
        tmp.write_text(text, encoding='utf-8')
        tmp.replace(self.bag_dir / 'metadata.yaml')

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- internals (called with the lock held)

    def _check_open(self):
        if self._closed:
            raise BagError(f'{self.path}: bag is closed')

    def _new_chunk(self):
        self._chunk_parts = []
        self._chunk_len = 0
        self._chunk_index = {}
        self._chunk_start = 0
        self._chunk_end = 0
        self._chunk_opened = 0.0

    def _write_out(self, data):
        view = memoryview(data)
        while view:
            try:
                done = os.write(self._fd, view)
            except OSError as err:
                raise BagError(f'{self.path}: write failed: {err.strerror}') from None
            view = view[done:]
        self._crc = zlib.crc32(data, self._crc)
        self._pos += len(data)
        self._dirty_since_fsync = True

    def _add_metadata_locked(self, name, content):
        offset = self._pos
        rec = record(OP_METADATA, content)
        self._write_out(rec)
        self._metadata_indexes.append(U64.pack(offset) + U64.pack(len(rec)) + pack_str(name))
        self._metadata_count += 1

    def _flush_chunk(self):
        if not self._chunk_len:
            return
        raw = b''.join(self._chunk_parts)
        compressed = self._compress(raw) if self._compress else raw
        name = self._compression
        if len(compressed) >= len(raw):
            compressed, name = raw, ''
        content = (CHUNK_FIELDS.pack(self._chunk_start, self._chunk_end, len(raw),
                                     zlib.crc32(raw))
                   + pack_str(name) + U64.pack(len(compressed)) + compressed)
        chunk_offset = self._pos
        block = [record(OP_CHUNK, content)]
        chunk_length = 9 + len(content)
        index_offsets = []
        at = chunk_offset + chunk_length
        for cid, entries in self._chunk_index.items():
            body = (U16.pack(cid) + U32.pack(8 * len(entries))
                    + struct.pack(f'<{len(entries)}Q', *entries))
            rec = record(OP_MESSAGE_INDEX, body)
            index_offsets.append(U16.pack(cid) + U64.pack(at))
            at += len(rec)
            block.append(rec)
        index_length = at - chunk_offset - chunk_length
        self._write_out(b''.join(block))
        offsets = b''.join(index_offsets)
        self._chunk_indexes.append(
            CHUNK_INDEX_FIELDS.pack(self._chunk_start, self._chunk_end, chunk_offset,
                                    chunk_length)
            + U32.pack(len(offsets)) + offsets + U64.pack(index_length) + pack_str(name)
            + U64.pack(len(compressed)) + U64.pack(len(raw)))
        self._message_count += sum(len(e) for e in self._chunk_index.values()) // 2
        if self._start is None or self._chunk_start < self._start:
            self._start = self._chunk_start
        if self._end is None or self._chunk_end > self._end:
            self._end = self._chunk_end
        self._new_chunk()

    def _flush_loop(self):
        interval = float(self._flush_interval)
        tick = min(interval / 4, 0.1)
        while not self._stop.wait(tick):
            fd = None
            yaml_text = None
            with self._lock:
                if self._closed:
                    return
                if self._chunk_len and time.monotonic() - self._chunk_opened >= interval:
                    try:
                        self._flush_chunk()
                    except BagError:
                        return
                if self.bag_dir is not None and self._message_count != self._yaml_count:
                    # What is on disk now (flushed by this timer or by a full chunk), so that
                    # after a kill -9 `ros2 bag info` and `ros2 bag play` find the directory's
                    # metadata (rosbag2 writes it only at the end; its fix is `ros2 bag
                    # reindex`).
                    self._yaml_count = self._message_count
                    try:
                        yaml_text = _dump_yaml({'rosbag2_bagfile_information':
                                                self._bag_metadata()})
                    except Exception:      # never the end of the timed flushes; close() tells
                        yaml_text = None
                if (self._fsync_interval is not None and self._dirty_since_fsync
                        and time.monotonic() - self._last_fsync >= self._fsync_interval):
                    fd = self._fd
                    self._dirty_since_fsync = False
                    self._last_fsync = time.monotonic()
                    # The fd stays open: close() joins this thread first.
            if yaml_text is not None:
                try:
                    self._write_bag_yaml(yaml_text)
                except OSError:
                    self._yaml_count = -1   # try again at the next tick; close() writes the last
            if fd is not None:
                try:
                    os.fsync(fd)
                except OSError:
                    pass

    def _bag_metadata(self):
        duration = (self._end - self._start) if self._message_count else 0
        start = self._start if self._message_count else _UNSET_START
        topics = []
        for t in self._topics.values():
            topics.append({
                'topic_metadata': {
                    'name': t.name, 'type': t.ros_type, 'serialization_format': 'cdr',
                    'offered_qos_profiles': t.qos, 'type_description_hash': t.type_hash,
                },
                'message_count': t.count,
            })
        meta = {
            'version': METADATA_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': self._message_count,
            'topics_with_message_count': topics,
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [self.path.name],
            'files': [{'path': self.path.name,
                       'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration},
                       'message_count': self._message_count}],
            'custom_data': self._custom_data or None,
            'ros_distro': ROS_DISTRO,
        }
        return meta

    def _finish(self):
        self._add_metadata_locked(
            'rosbag2', pack_str('rosbag2') + pack_map(
                {'serialized_metadata': _dump_yaml(self._bag_metadata())}))
        self._write_out(record(OP_DATA_END, U32.pack(self._crc)))

        summary_start = self._pos
        groups = []
        parts = []
        at = summary_start

        def group(opcode, contents):
            nonlocal at
            if not contents:
                return
            recs = b''.join(record(opcode, c) for c in contents)
            groups.append((opcode, at, len(recs)))
            parts.append(recs)
            at += len(recs)

        group(OP_SCHEMA, [content for _, content in self._schemas.values()])
        group(OP_CHANNEL, self._channel_records)
        counts = b''.join(U16.pack(t.channel_id) + U64.pack(t.count)
                          for t in self._topics.values())
        stats = (STATISTICS_FIELDS.pack(
            self._message_count, len(self._schemas), len(self._topics), 0,
            self._metadata_count, len(self._chunk_indexes),
            self._start or 0, self._end or 0)
            + U32.pack(len(counts)) + counts)
        group(OP_STATISTICS, [stats])
        group(OP_CHUNK_INDEX, self._chunk_indexes)
        group(OP_METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = at
        for opcode, start, length in groups:
            parts.append(record(OP_SUMMARY_OFFSET, bytes([opcode]) + U64.pack(start)
                                + U64.pack(length)))
        summary = b''.join(parts)
        footer_head = bytes([OP_FOOTER]) + U64.pack(20) + U64.pack(summary_start) \
            + U64.pack(summary_offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._write_out(summary + footer_head + U32.pack(crc) + MAGIC)
        os.fsync(self._fd)


def _dump_yaml(value) -> str:
    """Block-style YAML in the bag's key order, as rosbag2 (yaml-cpp) writes it.

    Lines are not folded, so a QoS string stays one quoted scalar per line.
    """
    return yaml.safe_dump(value, sort_keys=False, default_flow_style=False,
                          allow_unicode=True, width=float('inf'))
