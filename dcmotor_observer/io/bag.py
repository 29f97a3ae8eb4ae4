# Copyright 2026 The dcmotor_observer authors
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

"""rosbag2-compatible MCAP bags: write them as rosbag2 does, read any of them robustly.

Writing (:class:`BagWriter`) produces what ``ros2 bag record -s mcap`` produces on Jazzy:
a folder with ``metadata.yaml`` (rosbag2 format version 9) and ``<name>_0.mcap`` with
profile ``ros2``, schemas in ``ros2msg`` encoding, CDR messages, each channel's
metadata holding ``offered_qos_profiles`` (the YAML string rosbag2 stores there, with
Jazzy's policy names and infinite durations ``{sec: 9223372036, nsec: 854775807}``), and a
``rosbag2`` metadata record carrying the serialized bag metadata. Messages are written one
by one (:meth:`BagWriter.write`) or, for std_msgs/Float64 and sensor_msgs/JointState, as
whole arrays (:meth:`BagWriter.write_columns`: numpy builds the records and each chunk is
compressed once). The MCAP records are mcap's own record classes; chunks and message
indexes are assembled here so that whole batches can go in at once.

Reading (:class:`BagReader`) takes a bag folder or a lone ``.mcap`` file (written by
rosbag2, by the ``rosbags`` library, or by this module; also rosbag2's zstd file and
message compression), yields messages in log-time order with bounded memory, and never
raises on a damaged file: a truncated or corrupt file yields what could be read and a
warning. :meth:`BagReader.columns` reads Float64 and JointState topics as numpy blocks,
decoding whole chunks at once.
"""

from collections import deque
from dataclasses import dataclass, field
import heapq
import io
import os
import shutil
import struct
import tempfile
from typing import Callable, Dict, Iterator, List, Optional, Tuple
import weakref
import zlib

import lz4.frame
from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import (Channel, ChunkIndex, DataEnd, Footer, Header, Metadata, MetadataIndex,
                          Schema, Statistics, SummaryOffset)
from mcap.summary import Summary
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import yaml
import zstandard

from . import cdr
from .folder import bag_info, compressed_error, copy_sqlite3

_TIME = 'int32 sec\nuint32 nanosec\n'
_HEADER = 'builtin_interfaces/Time stamp\nstring frame_id\n'
_SEP = '=' * 80 + '\n'
FLOAT64 = cdr.FLOAT64
JOINT_STATE = cdr.JOINT_STATE
# the summary's metadata key of the parameter file a recording was made with
CONFIG_KEY = 'dcmotor_observer.params_file'

# ros2msg definitions as rosbag2 stores them: the type, then each dependency.
MSGDEFS = {
    FLOAT64: 'float64 data\n',
    JOINT_STATE: (
        'std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n'
        'float64[] effort\n' + _SEP + 'MSG: std_msgs/Header\n' + _HEADER + _SEP +
        'MSG: builtin_interfaces/Time\n' + _TIME),
    'rosgraph_msgs/msg/Clock': ('builtin_interfaces/Time clock\n' + _SEP +
                                'MSG: builtin_interfaces/Time\n' + _TIME),
}

# RMW_DURATION_INFINITE as Jazzy's rosbag2 writes it (rmw_time_t {sec, nsec}); the old
# {2147483647, 4294967295} is Fast DDS's Foxy value, which rosbag2 only translates on reading.
_INF = {'sec': 9223372036, 'nsec': 854775807}
# The QoS the nodes offer: best effort, volatile, keep last (rosbag2's v9 policy names).
SENSOR_QOS_PROFILE = {
    'history': 'keep_last', 'depth': 1000, 'reliability': 'best_effort',
    'durability': 'volatile', 'deadline': dict(_INF), 'lifespan': dict(_INF),
    'liveliness': 'automatic', 'liveliness_lease_duration': dict(_INF),
    'avoid_ros_namespace_conventions': False,
}

_MAGIC = b'\x89MCAP0\r\n'
_ZSTD_MAGIC = b'\x28\xb5\x2f\xfd'
_REC = struct.Struct('<BQ')  # opcode, length
_MSG = struct.Struct('<BQHIQQ')  # opcode, length, channel, sequence, log time, publish time
_MSG_HEAD = _MSG.size  # 31: the bytes before a message's data
_MSG_FIELDS = struct.Struct('<HIQQ')
_CHUNK_HEAD = struct.Struct('<QQQI')  # start, end, uncompressed size, uncompressed crc
_FOOTER = struct.Struct('<BQQQI')
_FOOTER_SIZE = _FOOTER.size  # 29
# a message record's header as a numpy record (packed, 31 bytes)
_HDR = np.dtype([('op', 'u1'), ('len', '<u8'), ('ch', '<u2'), ('seq', '<u4'), ('lt', '<u8'),
                 ('pt', '<u8')])
_KNOWN_OPS = {int(op) for op in Opcode}
REORDER_WINDOW = 4096  # messages held to sort a file without index into log-time order
REORDER_BYTES = 64 * 2 ** 20  # ... and at most this many bytes of them
COLUMN_BUFFER_BYTES = 16 * 2 ** 20  # write_columns data held before it is merged into chunks


class _PlainDumper(yaml.SafeDumper):
    """YAML without anchors and aliases, as rosbag2 writes it."""

    def ignore_aliases(self, data):
        """Never write an alias."""
        return True


def _dump(data) -> str:
    return yaml.dump(data, Dumper=_PlainDumper, sort_keys=False)


def _qos_yaml(profile: dict) -> str:
    """Return a QoS profile as the YAML list rosbag2 (format 9) puts in channel metadata."""
    return _dump([dict(profile)])


def header(stamp_ns: int, frame_id: str = '') -> dict:
    """Return a std_msgs/Header as the dict the encoders take."""
    return {'stamp': {'sec': stamp_ns // 1_000_000_000, 'nanosec': stamp_ns % 1_000_000_000},
            'frame_id': frame_id}


def joint_state(stamp_ns: int, name, position=(), velocity=(), effort=()) -> dict:
    """Return a sensor_msgs/JointState dict: one joint (a name) or several (a list)."""
    names = [name] if isinstance(name, str) else list(name)
    return {'header': header(stamp_ns), 'name': names, 'position': list(position),
            'velocity': list(velocity), 'effort': list(effort)}


def _serializer(msgtype: str) -> Callable[[dict], bytes]:
    """Return a function dict -> CDR bytes for a type of MSGDEFS.

    The one use of a private API: mcap-ros2-support serialises from a msgdef only inside its
    own ``mcap_ros2.writer.Writer.write_message``, which writes its own MCAP file (without the
    QoS metadata rosbag2 needs); there is no public serializer to call. Float64 and
    JointState in bulk go through :mod:`dcmotor_observer.io.cdr` instead (same bytes, tested).
    """
    from mcap_ros2._dynamic import serialize_dynamic
    if msgtype not in MSGDEFS:
        raise ValueError(f'bag: no message definition for type {msgtype!r}; this writer knows '
                         f'{", ".join(sorted(MSGDEFS))}')
    return serialize_dynamic(msgtype, MSGDEFS[msgtype])[msgtype]


# ----------------------------------------------------------------------------- writing


def _message_dtype(size: int) -> np.dtype:
    return np.dtype(_HDR.descr + [('data', 'u1', (size,))])


def _put_rows(out: np.ndarray, starts: np.ndarray, rows: np.ndarray) -> None:
    """Copy (n, w) rows into the flat uint8 ``out`` at byte offsets ``starts``."""
    n, w = rows.shape
    if n == 1 or (n > 1 and np.all(np.diff(starts) == starts[1] - starts[0])
                  and starts[1] - starts[0] >= w):
        step = int(starts[1] - starts[0]) if n > 1 else w
        view = np.lib.stride_tricks.as_strided(out[int(starts[0]):], shape=(n, w),
                                               strides=(step, 1))
        view[:] = rows
    else:
        out[starts[:, None] + np.arange(w)] = rows


class _McapFile:
    """An MCAP file written as mcap's Writer writes it (chunked, indexed, with summary).

    Messages go in one by one (:meth:`message`) or as whole batches (:meth:`batches`);
    the records of a chunk are collected in a bytearray and compressed once (zstd).
    """

    def __init__(self, f, chunk_size: int, profile: str = 'ros2',
                 library: str = 'dcmotor_observer'):
        self._f = f
        self.chunk_size = chunk_size
        self._zstd = zstandard.ZstdCompressor()
        self._schemas: Dict[int, Schema] = {}
        self._channels: Dict[int, Channel] = {}
        self._chunk_indexes: List[ChunkIndex] = []
        self._metadata_indexes: List[MetadataIndex] = []
        self._counts: Dict[int, int] = {}
        self._t0: Optional[int] = None
        self._t1: Optional[int] = None
        self._n_chunks = 0
        f.write(_MAGIC)
        self._record(Header(profile, library))
        self._new_chunk()

    def _record(self, record) -> int:
        rb = RecordBuilder()
        record.write(rb)
        data = rb.end()
        self._f.write(data)
        return len(data)

    def _new_chunk(self) -> None:
        self._buf = bytearray()
        self._index1: Dict[int, list] = {}  # channel -> [(log time, offset)] (one by one)
        self._index: Dict[int, List[np.ndarray]] = {}  # channel -> (n, 2) arrays (batches)
        self._n = 0
        self._c0: Optional[int] = None
        self._c1: Optional[int] = None

    def _in_chunk(self, record) -> None:
        rb = RecordBuilder()
        record.write(rb)
        self._buf += rb.end()

    def schema(self, name: str, encoding: str, data: bytes) -> int:
        """Add a schema record (into the current chunk); return its id."""
        sid = len(self._schemas) + 1
        self._schemas[sid] = Schema(id=sid, data=data, encoding=encoding, name=name)
        self._in_chunk(self._schemas[sid])
        return sid

    def channel(self, topic: str, encoding: str, schema_id: int, metadata: dict) -> int:
        """Add a channel record (into the current chunk); return its id."""
        cid = len(self._channels) + 1
        self._channels[cid] = Channel(id=cid, topic=topic, message_encoding=encoding,
                                      metadata=metadata, schema_id=schema_id)
        self._counts[cid] = 0
        self._in_chunk(self._channels[cid])
        return cid

    def _times(self, t0: int, t1: int) -> None:
        self._c0 = t0 if self._c0 is None else min(self._c0, t0)
        self._c1 = t1 if self._c1 is None else max(self._c1, t1)
        self._t0 = t0 if self._t0 is None else min(self._t0, t0)
        self._t1 = t1 if self._t1 is None else max(self._t1, t1)

    def message(self, cid: int, log_time: int, publish_time: int, sequence: int,
                data: bytes) -> None:
        """Add one message to the current chunk."""
        off = len(self._buf)
        self._buf += _MSG.pack(Opcode.MESSAGE, 22 + len(data), cid, sequence & 0xFFFFFFFF,
                               log_time, publish_time)
        self._buf += data
        self._index1.setdefault(cid, []).append((log_time, off))
        self._counts[cid] += 1
        self._n += 1
        self._times(log_time, log_time)
        if len(self._buf) >= self.chunk_size:
            self._finish_chunk()

    def batches(self, batches: List[tuple]) -> None:
        """Add batches ``(channel, log_time (n,), sequence (n,), rows (n, size) uint8)``.

        All their messages are merged by log time (a stable sort: equal times keep the
        batches' order, then each batch's order) and cut into chunks of ``chunk_size``;
        the records are built with numpy (no Python call per message).
        """
        batches = [b for b in batches if len(b[1])]
        if not batches:
            return
        lt = np.concatenate([b[1] for b in batches]).astype(np.uint64)
        gid = np.concatenate([np.full(len(b[1]), g, np.intp) for g, b in enumerate(batches)])
        row = np.concatenate([np.arange(len(b[1])) for b in batches])
        order = np.argsort(lt, kind='stable')
        width = np.array([_MSG_HEAD + b[3].shape[1] for b in batches], dtype=np.int64)
        size = width[gid[order]]
        end = np.cumsum(size)
        pos = 0
        while pos < len(order):
            base = int(end[pos - 1]) if pos else 0
            room = max(self.chunk_size - len(self._buf), 1)
            stop = max(int(np.searchsorted(end, base + room, 'right')), pos + 1)
            piece = order[pos:stop]
            self._piece(batches, gid[piece], row[piece], end[pos:stop] - size[pos:stop] - base,
                        int(end[stop - 1]) - base)
            pos = stop
            if len(self._buf) >= self.chunk_size:
                self._finish_chunk()

    def _piece(self, batches, gid, row, starts, total) -> None:
        out = np.empty(total, dtype=np.uint8)
        base = len(self._buf)
        t0, t1 = None, None
        for g in np.unique(gid):
            m = gid == g
            rows, at = row[m], starts[m]
            cid, lt, seq, data = batches[g]
            rec = np.empty(len(rows), _message_dtype(data.shape[1]))
            rec['op'] = Opcode.MESSAGE
            rec['len'] = 22 + data.shape[1]
            rec['ch'] = cid
            rec['seq'] = np.asarray(seq)[rows] & 0xFFFFFFFF
            rec['lt'] = rec['pt'] = np.asarray(lt)[rows]
            rec['data'] = data[rows]
            _put_rows(out, at, rec.view(np.uint8).reshape(len(rows), -1))
            idx = np.empty((len(rows), 2), dtype='<u8')
            idx[:, 0] = rec['lt']
            idx[:, 1] = base + at
            self._index.setdefault(cid, []).append(idx)
            self._counts[cid] += len(rows)
            lo, hi = int(idx[:, 0].min()), int(idx[:, 0].max())
            t0 = lo if t0 is None else min(t0, lo)
            t1 = hi if t1 is None else max(t1, hi)
        self._buf += memoryview(out)
        self._n += len(gid)
        self._times(t0, t1)

    def _finish_chunk(self) -> None:
        if self._n == 0:
            return
        data = bytes(self._buf)
        packed = self._zstd.compress(data)
        start = self._f.tell()
        head = _CHUNK_HEAD.pack(self._c0, self._c1, len(data), zlib.crc32(data))
        body_len = len(head) + 4 + 4 + 8 + len(packed)
        self._f.write(_REC.pack(Opcode.CHUNK, body_len) + head + struct.pack('<I', 4) + b'zstd' +
                      struct.pack('<Q', len(packed)))
        self._f.write(packed)
        length = 9 + body_len
        offsets, parts = {}, []
        pos = start + length
        for cid in list(dict.fromkeys(list(self._index1) + list(self._index))):
            arrs = list(self._index.get(cid, []))
            if cid in self._index1:
                arrs.append(np.array(self._index1[cid], dtype='<u8').reshape(-1, 2))
            idx = np.concatenate(arrs)
            idx = idx[np.argsort(idx[:, 1], kind='stable')]  # in file order, as mcap writes it
            rec = _REC.pack(Opcode.MESSAGE_INDEX, 6 + idx.nbytes) + \
                struct.pack('<HI', cid, idx.nbytes) + idx.tobytes()
            offsets[cid] = pos
            pos += len(rec)
            parts.append(rec)
        self._f.write(b''.join(parts))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=self._c0, message_end_time=self._c1, chunk_start_offset=start,
            chunk_length=length, message_index_offsets=offsets,
            message_index_length=pos - start - length, compression='zstd',
            compressed_size=len(packed), uncompressed_size=len(data)))
        self._n_chunks += 1
        self._new_chunk()

    def metadata(self, name: str, data: Dict[str, str]) -> None:
        """Write a metadata record (after the chunk in progress)."""
        self._finish_chunk()
        offset = self._f.tell()
        length = self._record(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))

    def finish(self) -> None:
        """Write the last chunk, the summary (schemas, channels, statistics, indexes)."""
        self._finish_chunk()
        self._record(DataEnd(0))
        summary_start = self._f.tell()
        rb = RecordBuilder()
        offsets = []
        groups = [(Opcode.SCHEMA, list(self._schemas.values())),
                  (Opcode.CHANNEL, list(self._channels.values())),
                  (Opcode.STATISTICS, [Statistics(
                      attachment_count=0, channel_count=len(self._channels),
                      channel_message_counts=dict(self._counts), chunk_count=self._n_chunks,
                      message_count=sum(self._counts.values()),
                      message_end_time=self._t1 or 0, message_start_time=self._t0 or 0,
                      metadata_count=len(self._metadata_indexes),
                      schema_count=len(self._schemas))]),
                  (Opcode.CHUNK_INDEX, self._chunk_indexes),
                  (Opcode.METADATA_INDEX, self._metadata_indexes)]
        for opcode, records in groups:
            start = rb.count
            for r in records:
                r.write(rb)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                         group_length=rb.count - start))
        offset_start = summary_start + rb.count
        for o in offsets:
            o.write(rb)
        summary = rb.end()
        crc = zlib.crc32(struct.pack('<BQQQ', Opcode.FOOTER, 20, summary_start, offset_start),
                         zlib.crc32(summary))
        self._f.write(summary)
        self._record(Footer(summary_start=summary_start, summary_offset_start=offset_start,
                            summary_crc=crc))
        self._f.write(_MAGIC)


def _column(name: str, topic: str, values, n: int, ndim: int = 1) -> np.ndarray:
    a = np.asarray(values, dtype=np.float64)
    if ndim == 2:
        if a.ndim == 1:
            a = a.reshape(-1, 1)
        if a.ndim != 2:
            raise ValueError(f'bag: write_columns({topic}): {name} must be an (n, joints) '
                             f'array, not of shape {a.shape}')
    if len(a) != n:
        raise ValueError(f'bag: write_columns({topic}): {name} has {len(a)} rows but '
                         f'log_time_ns has {n}; give one row per message')
    return a


class BagWriter:
    """Write a rosbag2 bag folder (metadata.yaml + one MCAP file); a context manager.

    ``write(topic, msgtype, message_dict, log_time_ns)``; topics are registered on
    first use with the QoS profile given (default: the nodes' sensor QoS).
    ``write_columns(topic, msgtype, log_time_ns, ...)`` writes a whole array of Float64 or
    JointState messages at once. ``custom_data`` (str -> str) goes into metadata.yaml's
    custom_data. ``chunk_size`` [bytes]: the uncompressed size of a chunk (small chunks:
    a damaged or truncated file loses little; rosbag2 uses 768 KiB).
    """

    def __init__(self, folder: str, custom_data: Optional[Dict[str, str]] = None,
                 chunk_size: int = 128 * 1024):
        """Create the folder (it must not exist, as with ``ros2 bag record -o``)."""
        if os.path.exists(folder):
            raise ValueError(f'bag: {folder} exists already; choose a new folder')
        os.makedirs(folder)
        self.folder = folder
        self.file = os.path.basename(os.path.normpath(folder)) + '_0.mcap'
        self._f = open(os.path.join(folder, self.file), 'wb')
        self._w = _McapFile(self._f, chunk_size)
        self._schemas: Dict[str, int] = {}
        self._encoders: Dict[str, Callable] = {}
        self._channels: Dict[str, int] = {}
        self._types: Dict[str, str] = {}
        self._qos: Dict[str, dict] = {}
        self._counts: Dict[str, int] = {}
        self._t0: Optional[int] = None
        self._t1: Optional[int] = None
        self._pending: List[tuple] = []
        self._pending_bytes = 0
        self._closed = False
        self.custom_data = dict(custom_data or {})

    @property
    def topics(self) -> List[str]:
        """Return the topics written so far."""
        return list(self._counts)

    def _channel(self, topic: str, msgtype: str, qos: dict) -> int:
        if topic in self._channels:
            if self._types[topic] != msgtype:
                raise ValueError(f'bag: topic {topic} is {self._types[topic]}, not {msgtype}')
            return self._channels[topic]
        if msgtype not in self._schemas:
            encoder = _serializer(msgtype)
            self._schemas[msgtype] = self._w.schema(msgtype, 'ros2msg', MSGDEFS[msgtype].encode())
            self._encoders[msgtype] = encoder
        cid = self._w.channel(topic, 'cdr', self._schemas[msgtype],
                              {'offered_qos_profiles': _qos_yaml(qos)})
        self._channels[topic], self._types[topic], self._counts[topic] = cid, msgtype, 0
        self._qos[topic] = dict(qos)
        return cid

    def _times(self, t0: int, t1: int) -> None:
        self._t0 = t0 if self._t0 is None else min(self._t0, t0)
        self._t1 = t1 if self._t1 is None else max(self._t1, t1)

    def write(self, topic: str, msgtype: str, message: dict, log_time_ns: int,
              qos: dict = SENSOR_QOS_PROFILE) -> None:
        """Serialise one message (a dict of fields) to CDR and write it."""
        cid = self._channel(topic, msgtype, qos)
        if self._pending:
            self.flush()
        data = self._encoders[msgtype](message)
        ns = int(log_time_ns)
        self._w.message(cid, ns, ns, self._counts[topic], data)
        self._counts[topic] += 1
        self._times(ns, ns)

    def write_raw(self, topic: str, msgtype: str, data: bytes, log_time_ns: int,
                  qos: dict = SENSOR_QOS_PROFILE) -> None:
        """Write one message already serialised to CDR (e.g. copied from another bag)."""
        cid = self._channel(topic, msgtype, qos)
        if self._pending:
            self.flush()
        ns = int(log_time_ns)
        self._w.message(cid, ns, ns, self._counts[topic], bytes(data))
        self._counts[topic] += 1
        self._times(ns, ns)

    def write_columns(self, topic: str, msgtype: str, log_time_ns, *, data=None,
                      stamp_ns=None, names=(), position=None, velocity=None, effort=None,
                      frame_id: str = '', qos: dict = SENSOR_QOS_PROFILE) -> int:
        """Write n messages of one topic from arrays, without a Python call per message.

        ``log_time_ns`` (n,) int [ns]. std_msgs/msg/Float64: ``data`` (n,) float.
        sensor_msgs/msg/JointState: ``names`` (the joint names, the same in every message),
        ``stamp_ns`` (n,) [ns] (default: the log times), ``position``, ``velocity``,
        ``effort``: (n, len(names)) arrays -- any length per array, a 1-D array being one
        joint, None an empty array. The messages are exactly those :meth:`write` writes
        for the same fields. They are held (up to COLUMN_BUFFER_BYTES) and merged with the
        other topics' columns by log time when chunks are written: at the next
        :meth:`write`, :meth:`flush` or :meth:`close`, so write every topic of a stretch
        of time before flushing to get the messages interleaved as write() would (equal
        log times keep the order of the calls). Returns n.
        """
        lt = np.asarray(log_time_ns)
        if lt.ndim != 1 or not np.issubdtype(lt.dtype, np.integer):
            raise ValueError(f'bag: write_columns({topic}): log_time_ns must be a 1-D integer '
                             f'array [ns], not {lt.dtype} of shape {lt.shape}')
        lt = lt.astype(np.int64)
        n = len(lt)
        if n and lt.min() < 0:
            raise ValueError(f'bag: write_columns({topic}): log_time_ns has negative times; '
                             'MCAP log times are unsigned ns')
        if msgtype == FLOAT64:
            if data is None:
                raise ValueError(f'bag: write_columns({topic}): Float64 needs data=')
            rows = cdr.float64_rows(_column('data', topic, data, n))
        elif msgtype == JOINT_STATE:
            if isinstance(names, str):
                names = [names]
            arrays = [np.zeros((n, 0)) if v is None else _column(f, topic, v, n, 2)
                      for f, v in (('position', position), ('velocity', velocity),
                                   ('effort', effort))]
            st = lt if stamp_ns is None else np.asarray(stamp_ns).astype(np.int64)
            if st.shape != (n,):
                raise ValueError(f'bag: write_columns({topic}): stamp_ns has shape {st.shape}, '
                                 f'expected ({n},)')
            layout = cdr.joint_state_layout(list(names), *(a.shape[1] for a in arrays),
                                            frame_id=frame_id)
            try:
                rows = cdr.joint_state_rows(layout, st, *arrays)
            except ValueError as e:
                raise ValueError(f'bag: write_columns({topic}): stamp_ns: {e}') from None
        else:
            raise ValueError(f'bag: write_columns({topic}): {msgtype} has no fixed layout; '
                             f'write_columns takes {FLOAT64} and {JOINT_STATE}, use write()')
        cid = self._channel(topic, msgtype, qos)
        if not n:
            return 0
        seq = self._counts[topic] + np.arange(n, dtype=np.int64)
        self._pending.append((cid, lt, seq, rows))
        self._pending_bytes += rows.nbytes
        self._counts[topic] += n
        self._times(int(lt.min()), int(lt.max()))
        if self._pending_bytes > COLUMN_BUFFER_BYTES:
            self.flush()
        return n

    def flush(self) -> None:
        """Merge the columns written so far by log time into chunks."""
        self._w.batches(self._pending)
        self._pending, self._pending_bytes = [], 0

    def metadata(self) -> dict:
        """Return what metadata.yaml holds: rosbag2 bag information, format version 9."""
        start = self._t0 or 0
        duration = (self._t1 or 0) - start
        count = sum(self._counts.values())
        return {
            'version': 9, 'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': count,
            'topics_with_message_count': [
                {'topic_metadata': {'name': t, 'type': self._types[t],
                                    'serialization_format': 'cdr',
                                    'offered_qos_profiles': [dict(self._qos[t])],
                                    'type_description_hash': ''},
                 'message_count': n} for t, n in self._counts.items()],
            'compression_format': '', 'compression_mode': '',
            'relative_file_paths': [self.file],
            'files': [{'path': self.file, 'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration}, 'message_count': count}],
            'custom_data': self.custom_data or None,
            'ros_distro': 'jazzy',
        }

    def close(self) -> None:
        """Finish the MCAP file and write metadata.yaml (a second close does nothing)."""
        if self._closed:
            return
        self._closed = True
        self.flush()
        meta = self.metadata()
        self._w.metadata('rosbag2', {'serialized_metadata': _dump(meta)})
        if self.custom_data:  # also inside the .mcap, so a lone file keeps it
            self._w.metadata('dcmotor_observer', self.custom_data)
        self._w.finish()
        self._f.close()
        with open(os.path.join(self.folder, 'metadata.yaml'), 'w', encoding='utf-8') as f:
            f.write(_dump({'rosbag2_bagfile_information': meta}))

    def __enter__(self):
        """Return the writer."""
        return self

    def __exit__(self, *exc):
        """Close the bag (also on an exception, so what was written stays readable)."""
        self.close()


# ----------------------------------------------------------------------------- reading


@dataclass
class BagMessage:
    """One message: topic, ROS type, log time [ns], CDR bytes (unzipped), and its decoder."""

    topic: str
    msgtype: str
    log_time: int
    data: bytes
    _decode: Callable = field(repr=False, default=None)

    def decode(self):
        """Return the decoded message (attribute access: msg.header.stamp.sec, ...)."""
        return self._decode(self.data)


@dataclass
class ReadReport:
    """What reading found: messages per topic, warnings (damage, disorder), types.

    ``backwards``: messages stored after a message with a later log time (out of
    log-time order in the file; they were reordered). ``late``: messages a file without
    index delivered later than the reorder buffer allowed (yielded out of order).
    ``methods``: per file, how it was read ('index' or 'stream: <why>').
    ``undecodable``: per topic, the messages :meth:`BagReader.columns` left out because they
    do not decode (since the reader was made).
    ``fast_path``/``fallbacks``: of the last :meth:`BagReader.columns` call, whether every
    message was decoded in bulk, and why not. ``bytes_read``/``messages_read``: since the
    reader was made. ``compression``: rosbag2's compression ('file zstd', 'message zstd').
    ``storage``: 'mcap', or how a sqlite3 bag was read.
    """

    counts: Dict[str, int] = field(default_factory=dict)
    types: Dict[str, str] = field(default_factory=dict)
    warnings: List[str] = field(default_factory=list)
    backwards: int = 0
    custom_data: Dict[str, str] = field(default_factory=dict)
    start_ns: Optional[int] = None
    end_ns: Optional[int] = None
    late: int = 0
    methods: Dict[str, str] = field(default_factory=dict)
    fast_path: Optional[bool] = None
    fallbacks: List[str] = field(default_factory=list)
    bytes_read: int = 0
    messages_read: int = 0
    compression: str = ''
    undecodable: Dict[str, int] = field(default_factory=dict)
    storage: str = 'mcap'


@dataclass
class TopicColumns:
    """One topic's messages in a :class:`ColumnBlock`: one array row per message.

    ``log_time`` int64 [ns]; ``seq`` int64: the message's position in the log-time order
    of all topics asked (what :meth:`BagReader.messages` yields for them), so blocks of
    several topics interleave exactly. Float64: ``data`` float64. JointState: ``stamp_ns``
    int64 [ns], ``names`` (tuple), ``frame_id``, ``position``/``velocity``/``effort``
    float64 (n, k) with k the length of that array in the messages (0 when empty). The
    names, frame_id and the three lengths are the same for every message of a block (a new
    block starts where they change); ``names`` is None when the block holds no message of
    the topic. Also indexable: ``cols['position']``.
    """

    msgtype: str
    log_time: np.ndarray
    seq: np.ndarray
    data: Optional[np.ndarray] = None
    stamp_ns: Optional[np.ndarray] = None
    names: Optional[Tuple[str, ...]] = None
    frame_id: Optional[str] = None
    position: Optional[np.ndarray] = None
    velocity: Optional[np.ndarray] = None
    effort: Optional[np.ndarray] = None

    def __len__(self) -> int:
        """Return the number of messages."""
        return len(self.log_time)

    def __getitem__(self, name: str):
        """Return a field by name."""
        return getattr(self, name)


@dataclass
class ColumnBlock:
    """Messages ``start_seq`` .. ``end_seq - 1`` of the merged log-time order, per topic."""

    start_seq: int
    end_seq: int
    topics: Dict[str, TopicColumns]

    def __getitem__(self, topic: str) -> TopicColumns:
        """Return one topic's columns."""
        return self.topics[topic]

    def __len__(self) -> int:
        """Return the number of messages of the block (all topics)."""
        return self.end_seq - self.start_seq


class _Damage(Exception):
    """A record or chunk that cannot be read."""


def _chunk_records(body) -> bytes:
    """Return the decompressed records of a chunk record's body (without opcode and length)."""
    try:
        t0, t1, usize, crc = _CHUNK_HEAD.unpack_from(body, 0)
        (n,) = struct.unpack_from('<I', body, 28)
        compression = bytes(body[32:32 + n]).decode()
        p = 32 + n
        (length,) = struct.unpack_from('<Q', body, p)
    except (struct.error, UnicodeDecodeError) as e:
        raise _Damage(f'bad chunk header ({e})') from None
    records = body[p + 8:p + 8 + length]
    if len(records) != length:
        raise _Damage('the chunk is cut short')
    try:
        if compression == '':
            data = bytes(records)
        elif compression == 'zstd':
            data = zstandard.ZstdDecompressor().decompress(records, max_output_size=usize)
        elif compression == 'lz4':
            data = lz4.frame.decompress(records)
        else:
            raise _Damage(f'unknown chunk compression {compression!r}')
    except _Damage:
        raise
    except Exception as e:  # zstd / lz4 errors on corrupt data
        raise _Damage(f'{compression} decompression failed ({type(e).__name__}: {e})') from None
    if len(data) != usize:
        raise _Damage(f'decompressed to {len(data)} bytes, not {usize}')
    if crc and zlib.crc32(data) != crc:
        raise _Damage('CRC mismatch')
    return data


def _read_chunk(f, ci: ChunkIndex) -> bytes:
    f.seek(ci.chunk_start_offset)
    raw = f.read(ci.chunk_length)
    if len(raw) != ci.chunk_length or len(raw) < 9:
        raise _Damage('the file ends inside it')
    op, length = _REC.unpack_from(raw, 0)
    if op != Opcode.CHUNK or 9 + length != len(raw):
        raise _Damage('the index points at no chunk record')
    return _chunk_records(memoryview(raw)[9:])


def _parse(cls, body):
    return cls.read(ReadDataStream(io.BytesIO(bytes(body))))


def _parse_or_none(cls, body):
    """Parse a record; None if it is damaged (its framing intact: the reading goes on)."""
    try:
        return _parse(cls, body)
    except (McapError, UnicodeDecodeError, struct.error, ValueError):
        return None


def _read_summary(f, size: int) -> Tuple[Optional[Summary], str]:
    """Return (summary, '') or (None, why there is no usable one)."""
    if size < 8 + _FOOTER_SIZE + 8:
        return None, 'too short for an MCAP file'
    f.seek(size - _FOOTER_SIZE - 8)
    tail = f.read(_FOOTER_SIZE + 8)
    if tail[-8:] != _MAGIC:
        return None, 'no footer (truncated or still being written)'
    op, length, start, offset_start, crc = _FOOTER.unpack_from(tail)
    if op != Opcode.FOOTER or length != 20:
        return None, 'no footer record'
    if start == 0:
        return None, 'written without a summary'
    end = size - _FOOTER_SIZE - 8
    if not 8 <= start <= end:
        return None, 'the footer points outside the file'
    f.seek(start)
    body = f.read(end - start)
    if crc and zlib.crc32(tail[:25], zlib.crc32(body)) != crc:
        return None, 'summary CRC mismatch (damaged)'
    s = Summary()
    p = 0
    try:
        while p < len(body):
            op, length = _REC.unpack_from(body, p)
            rec = body[p + 9:p + 9 + length]
            if op == Opcode.SCHEMA:
                r = _parse(Schema, rec)
                s.schemas[r.id] = r
            elif op == Opcode.CHANNEL:
                r = _parse(Channel, rec)
                s.channels[r.id] = r
            elif op == Opcode.STATISTICS:
                s.statistics = _parse(Statistics, rec)
            elif op == Opcode.CHUNK_INDEX:
                s.chunk_indexes.append(_parse(ChunkIndex, rec))
            elif op == Opcode.METADATA_INDEX:
                s.metadata_indexes.append(_parse(MetadataIndex, rec))
            p += 9 + length
    except Exception as e:  # a malformed summary
        return None, f'unreadable summary ({type(e).__name__}: {e})'
    if not s.chunk_indexes:
        return None, 'no chunk index (messages outside chunks)'
    for ci in s.chunk_indexes:
        if ci.chunk_start_offset + ci.chunk_length > start or \
                not set(ci.message_index_offsets) <= set(s.channels):
            return None, 'a chunk index that does not fit the file'
    return s, ''


def _scan(f, size: int) -> Iterator[Tuple[int, int, bytes]]:
    """Yield (offset, opcode, body) of a file's records in file order; _Damage when lost."""
    if f.read(8) != _MAGIC:
        raise _Damage('no MCAP magic at the start')
    pos = 8
    while True:
        head = f.read(9)
        if len(head) < 9:
            raise _Damage(f'the file ends at byte {pos + len(head)} without a footer')
        op, length = _REC.unpack(head)
        if op not in _KNOWN_OPS and op < 0x80:
            raise _Damage(f'no valid record at byte {pos} (opcode {op:#x})')
        if length > size - pos - 9:
            raise _Damage(f'the record at byte {pos} runs past the end of the file')
        body = f.read(length)
        yield pos, op, body
        pos += 9 + length
        if op == Opcode.FOOTER:
            return


def _inner(data) -> Iterator[Tuple[int, int, int]]:
    """Yield (offset, opcode, length) of the records of a decompressed chunk."""
    p, n = 0, len(data)
    while p + 9 <= n:
        op, length = _REC.unpack_from(data, p)
        if p + 9 + length > n:
            raise _Damage(f'a record at byte {p} of the chunk runs past its end')
        yield p, op, length
        p += 9 + length


class _FileOrder:
    """Count messages stored after a message with a later log time, in file order.

    Units (chunks, or single records) of each file are added as they are decoded, in any
    order; they are counted in file order (files in the bag's order, then by offset).
    """

    def __init__(self):
        self.count = 0
        self._max: Optional[int] = None
        self._cur = 0
        self._files: Dict[int, dict] = {}

    def expect(self, k: int, offsets: List[int]) -> None:
        """File k has these units, in file order (an indexed file)."""
        self._files[k] = {'todo': deque(offsets), 'got': {}, 'done': False}

    def stream(self, k: int) -> None:
        """File k's units arrive in file order (a streamed file)."""
        self._files[k] = {'todo': None, 'got': deque(), 'done': False}

    def add(self, k: int, offset: int, log_times) -> None:
        """Add a unit's log times (in file order)."""
        st = self._files[k]
        if st['todo'] is None:
            st['got'].append(log_times)
        else:
            st['got'][offset] = log_times
        self._drain()

    def done(self, k: int) -> None:
        """File k has no more units."""
        self._files[k]['done'] = True
        self._drain()

    def _drain(self) -> None:
        while self._cur in self._files:
            st = self._files[self._cur]
            if st['todo'] is None:
                while st['got']:
                    self._count(st['got'].popleft())
            else:
                while st['todo'] and st['todo'][0] in st['got']:
                    self._count(st['got'].pop(st['todo'].popleft()))
                if not st['todo']:
                    st['done'] = True
            if not st['done']:
                return
            self._cur += 1

    def _count(self, log_times) -> None:
        if not len(log_times):
            return
        a = np.asarray(log_times, dtype=np.uint64)
        run = np.maximum.accumulate(a)
        if self._max is not None:
            run = np.maximum(run, np.uint64(self._max))
        before = np.empty_like(run)
        before[1:] = run[:-1]
        before[0] = a[0] if self._max is None else self._max
        self.count += int(np.count_nonzero(a < before))
        top = int(run[-1])
        self._max = top if self._max is None else max(self._max, top)


@dataclass
class _File:
    """One MCAP file of a bag, and how to read it."""

    path: str
    plain: str  # the file read (a decompressed copy of a .zstd file)
    size: int
    summary: Optional[Summary]
    why: str  # why there is no usable index ('' when there is)
    schemas: Dict[int, Schema] = field(default_factory=dict)
    channels: Dict[int, Channel] = field(default_factory=dict)
    message_compression: str = ''
    factory: DecoderFactory = field(default_factory=DecoderFactory)
    decoders: Dict[int, Callable] = field(default_factory=dict)
    bulk_ok: Dict[int, bool] = field(default_factory=dict)  # channel: bulk decoding checked


@dataclass
class _Seg:
    """Decoded messages of one topic and one layout, waiting to be put in a block."""

    topic: str
    lt: np.ndarray  # int64 log times
    k2: np.ndarray  # int64 file position (chunk rank << 32 | offset): ties in file order
    key: Optional[tuple]
    cols: Dict[str, np.ndarray]

    def __post_init__(self):
        self.lo = int(self.lt.min()) if len(self.lt) else 0
        self.hi = int(self.lt.max()) if len(self.lt) else 0

    def take(self, rows: np.ndarray) -> '_Seg':
        return _Seg(self.topic, self.lt[rows], self.k2[rows], self.key,
                    {k: v[rows] for k, v in self.cols.items()})


def _rows(u8: np.ndarray, starts: np.ndarray, width: int) -> np.ndarray:
    """Return the (n, width) bytes at ``starts``: a strided view when evenly spaced."""
    n = len(starts)
    if n > 1:
        step = starts[1] - starts[0]
        if step > 0 and np.all(np.diff(starts) == step):
            return np.lib.stride_tricks.as_strided(u8[int(starts[0]):], shape=(n, width),
                                                   strides=(int(step), 1), writeable=False)
    if n == 1:
        s = int(starts[0])
        return u8[s:s + width].reshape(1, width)
    return u8[starts[:, None] + np.arange(width)]


def _empty_columns(msgtype: str) -> TopicColumns:
    e = np.zeros(0, dtype=np.int64)
    if msgtype == FLOAT64:
        return TopicColumns(msgtype, e, e.copy(), data=np.zeros(0))
    z = np.zeros((0, 0))
    return TopicColumns(msgtype, e, e.copy(), stamp_ns=e.copy(), position=z, velocity=z.copy(),
                        effort=z.copy())


def _fields(msgtype: str, msg) -> Tuple[Optional[tuple], dict]:
    """Return (layout key, fields) of a decoded Float64 or JointState message."""
    if msgtype == FLOAT64:
        return None, {'data': float(msg.data)}
    st = msg.header.stamp
    pos, vel, eff = (list(map(float, a)) for a in (msg.position, msg.velocity, msg.effort))
    key = (tuple(msg.name), msg.header.frame_id, (len(pos), len(vel), len(eff)))
    return key, {'stamp_ns': int(st.sec) * cdr.NS + int(st.nanosec), 'position': pos,
                 'velocity': vel, 'effort': eff}


def _segment(topic: str, msgtype: str, key, lt, k2, rows: List[dict]) -> _Seg:
    if msgtype == FLOAT64:
        cols = {'data': np.array([r['data'] for r in rows], dtype=np.float64)}
    else:
        n = len(rows)
        cols = {'stamp_ns': np.array([r['stamp_ns'] for r in rows], dtype=np.int64)}
        for f, k in zip(('position', 'velocity', 'effort'), key[2]):
            cols[f] = np.array([r[f] for r in rows], dtype=np.float64).reshape(n, k)
    return _Seg(topic, _int64(lt), np.asarray(k2, dtype=np.int64), key, cols)


def _int64(values) -> np.ndarray:
    """Return log times as int64, a (damaged) time past 2**63 wrapped as the bulk path does."""
    try:
        return np.asarray(values, dtype=np.int64)
    except OverflowError:
        return np.array([int(v) & 0xFFFFFFFFFFFFFFFF for v in values],
                        dtype=np.uint64).astype(np.int64)


def _to_columns(msgtype: str, key, lt, seq, cols) -> TopicColumns:
    c = TopicColumns(msgtype, lt, seq, **cols)
    if key is not None:
        c.names, c.frame_id = key[0], key[1]
    return c


class BagReader:
    """Read the messages of a bag in log-time order (bounded memory), reporting damage.

    ``messages(topics)`` yields :class:`BagMessage` for the topics asked (all if None);
    ``columns(topics)`` yields Float64/JointState topics as numpy blocks; ``report`` says
    afterwards what was read and what went wrong. rosbag2's compressed bags are read too:
    file compression (``*.mcap.zstd``: decompressed once into a temporary file, removed
    when the reader is garbage-collected) and message compression (each message's data a
    zstd frame: decompressed as it is read). ``reorder_window`` (messages) and
    ``reorder_bytes`` bound the buffer that sorts a file without index.
    """

    def __init__(self, path: str, reorder_window: int = REORDER_WINDOW,
                 reorder_bytes: int = REORDER_BYTES):
        """Open a bag folder or a lone .mcap file (a ValueError says what is wrong)."""
        self.path = path
        info = bag_info(path)
        self._tmp: Optional[str] = None
        if info.get('storage') == 'sqlite3':
            info = self._from_sqlite3(path, info)
        self.files = info['files']
        self.report = ReadReport(custom_data=info['custom'])
        self.size = sum(os.path.getsize(f) for f in self.files)
        mode, fmt = info['mode'].strip().lower(), info['format'].strip().lower()
        if mode not in ('', 'none'):
            if mode not in ('file', 'message') or fmt != 'zstd':
                raise compressed_error(path, info['mode'], info['format'])
            self.report.compression = f'{mode} {fmt}'
        self._mode = mode
        self.reorder_window = max(1, int(reorder_window))
        self.reorder_bytes = int(reorder_bytes)
        self._infos: Optional[List[_File]] = None
        self._notes: List[str] = []  # warnings of the preparation (decompressing a file)
        self._damage: List[str] = []  # where files broke off, each read-through
        self._zstd = zstandard.ZstdDecompressor()
        if 'note' in info:
            self.report.storage = info['note']

    def _temporary(self) -> str:
        """Return this reader's temporary folder (removed with the reader)."""
        if self._tmp is None:
            self._tmp = tempfile.mkdtemp(prefix='dcmotor_bag_')
            weakref.finalize(self, shutil.rmtree, self._tmp, True)
        return self._tmp

    def _from_sqlite3(self, path: str, info: dict) -> dict:
        """Copy a sqlite3 bag into a temporary MCAP bag (see :func:`folder.copy_sqlite3`)."""
        out = os.path.join(self._temporary(), 'from_sqlite3')
        count = copy_sqlite3(path, out, info['custom'], BagWriter)
        got = bag_info(out)
        got['custom'] = info['custom']
        got['note'] = f'sqlite3: its {count} messages copied into MCAP (rosbags) to be read'
        return got

    # -- preparation: decompress .zstd files, read the summaries

    def _plain(self, path: str) -> str:
        with open(path, 'rb') as f:
            magic = f.read(4)
        if magic != _ZSTD_MAGIC:
            return path
        name = os.path.basename(path)
        name = name[:-5] if name.endswith('.zstd') else name + '.mcap'
        out = os.path.join(self._temporary(), name)
        why = ''
        with open(path, 'rb') as src, open(out, 'wb') as dst:
            dobj = self._zstd.decompressobj()
            partial = False  # a frame begun and not finished
            try:
                while True:
                    data = src.read(1 << 20)
                    if not data:
                        break
                    while data:  # frame after frame
                        dst.write(dobj.decompress(data))
                        partial, data = True, b''
                        if dobj.eof:
                            data, dobj = dobj.unused_data, self._zstd.decompressobj()
                            partial = False
                if partial:
                    why = 'it ends inside a zstd frame'
            except zstandard.ZstdError as e:
                why = str(e)
        if why:
            self._notes.append(f'{name}: the zstd file is damaged or truncated ({why}); what '
                               'decompressed is read')
        if not self.report.compression:
            self.report.compression = 'file zstd'
        return out

    def _files(self) -> List[_File]:
        if self._infos is not None:
            return self._infos
        infos = []
        for path in self.files:
            try:
                plain = self._plain(path)
                size = os.path.getsize(plain)
            except OSError as e:
                raise ValueError(f'bag: cannot read {path} ({e}); check the path and its '
                                 'permissions') from None
            fi = _File(path, plain, size, None, '')
            try:
                with open(plain, 'rb') as f:
                    head = f.read(len(_MAGIC))
                    if head != _MAGIC:
                        raise ValueError(f'bag: {path} is not an MCAP file: ' + (
                            'it is empty' if not head else
                            f'it starts with {head!r}, not the MCAP magic {_MAGIC!r}'))
                    fi.summary, fi.why = _read_summary(f, size)
                    if fi.summary is not None:
                        fi.schemas.update(fi.summary.schemas)
                        fi.channels.update(fi.summary.channels)
                        for mi in fi.summary.metadata_indexes:
                            f.seek(mi.offset)
                            record = _parse_or_none(Metadata, f.read(mi.length)[9:])
                            if record is not None:
                                self._metadata(fi, record)
            except ValueError:
                raise
            except Exception as e:  # unreadable: the stream pass reports the damage
                fi.summary, fi.why = None, f'unreadable summary ({type(e).__name__})'
            if self._mode == 'message':
                fi.message_compression = 'zstd'
            infos.append(fi)
            for ch in fi.channels.values():
                self._type(fi, ch)
        self._infos = infos
        return infos

    def _metadata(self, fi: _File, record: Metadata) -> None:
        if record.name == 'dcmotor_observer':
            self.report.custom_data.update(record.metadata)
        elif record.name == 'rosbag2':
            try:
                meta = yaml.safe_load(record.metadata.get('serialized_metadata', '')) or {}
            except yaml.YAMLError:
                return
            if not isinstance(meta, dict):
                return
            if str(meta.get('compression_mode', '')).lower() == 'message':
                fi.message_compression = str(meta.get('compression_format') or 'zstd')
                if not self.report.compression:
                    self.report.compression = f'message {fi.message_compression}'
            custom = meta.get('custom_data')
            for k, v in (custom.items() if isinstance(custom, dict) else ()):
                self.report.custom_data.setdefault(str(k), str(v))

    def _type(self, fi: _File, ch: Channel) -> str:
        sch = fi.schemas.get(ch.schema_id)
        name = sch.name if sch is not None else '?'
        self.report.types[ch.topic] = name
        return name

    def _definition(self, fi: _File, op: int, body, where: int) -> None:
        """Take a schema or channel record (the summary's copy, or the first one, wins)."""
        kind = Schema if op == Opcode.SCHEMA else Channel
        record = _parse_or_none(kind, body)
        if record is None:
            self._warn(f'{os.path.basename(fi.path)}: a damaged {kind.__name__.lower()} record '
                       f'(at byte {where}) is skipped')
        elif kind is Schema:
            fi.schemas.setdefault(record.id, record)
        elif record.id not in fi.channels:
            fi.channels[record.id] = record
            self._type(fi, record)

    def _decoder(self, fi: _File, ch: Channel) -> Callable:
        dec = fi.decoders.get(ch.id)
        if dec is None:
            sch = fi.schemas.get(ch.schema_id)
            try:
                dec = fi.factory.decoder_for(ch.message_encoding, sch)
                why = f'no ros2msg schema / cdr encoding (encoding {ch.message_encoding!r})'
            except Exception as e:  # a schema that does not parse
                dec, why = None, f'schema does not parse ({e})'
            if dec is None:
                def dec(data, why=why, topic=ch.topic):
                    raise ValueError(f'{topic}: {why}; cannot decode')
                dec.fails = True
            fi.decoders[ch.id] = dec
        return dec

    def _data(self, raw) -> bytes:
        """Return a message's CDR bytes (a zstd frame of message compression unpacked)."""
        data = bytes(raw)
        if data[:4] == _ZSTD_MAGIC:
            try:
                return self._zstd.decompress(data)
            except zstandard.ZstdError:  # a frame without its content size, or corrupt
                try:
                    return self._zstd.decompressobj().decompress(data)
                except zstandard.ZstdError:
                    return data  # left as is: decoding it fails, and is reported then
        return data

    def _warn(self, text: str) -> None:
        self.report.warnings.append(text)

    def _damaged(self, where: str) -> None:
        """Note where a file breaks off (the warning, and the reason topics() may give)."""
        self._damage.append(where)
        self._warn(f'{where}; the messages before it are used')

    # -- messages

    def messages(self, topics: Optional[List[str]] = None,
                 progress: Optional[Callable[[int, int], None]] = None
                 ) -> Iterator[BagMessage]:
        """Yield messages of the asked topics in log-time order (ties: file order).

        A file with a usable summary (chunk indexes: what rosbag2, rosbags and this module
        write) is read chunk by chunk through the index, merging overlapping chunks by log
        time (memory: the chunks that overlap in time). A file without one (truncated,
        damaged summary, written without index) is streamed record by record through a
        reorder buffer of ``reorder_window`` messages; a message that arrives later than the
        buffer allows is yielded out of order and counted in ``report.late``, with a
        warning. Files of a split bag are merged by log time. A damaged chunk is skipped
        (indexed) or the rest of the file is lost (streamed, when the record framing is
        lost), each with a warning, never an exception. ``report.backwards`` counts the
        messages the file held out of log-time order (those that were reordered).
        """
        wanted = None if topics is None else set(topics)
        files = self._files()
        self.report.warnings.extend(self._notes)
        order = _FileOrder()
        done = [0] * len(files)
        total = sum(fi.size for fi in files) or 1
        gens = []
        for k, fi in enumerate(files):
            if fi.summary is not None:
                self.report.methods[os.path.basename(fi.path)] = 'index'
                gens.append(self._indexed(k, fi, wanted, order, done))
            else:
                self.report.methods[os.path.basename(fi.path)] = f'stream: {fi.why}'
                gens.append(self._streamed(k, fi, wanted, order, done))
        it = gens[0] if len(gens) == 1 else heapq.merge(*gens)
        r = self.report
        n = 0
        try:
            for lt, _, _, _, topic, data, dec in it:
                r.counts[topic] = r.counts.get(topic, 0) + 1
                r.start_ns = lt if r.start_ns is None else min(r.start_ns, lt)
                r.end_ns = lt if r.end_ns is None else max(r.end_ns, lt)
                r.messages_read += 1
                n += 1
                if progress is not None and n % 4096 == 0:
                    progress(int(sum(done) * self.size / total), self.size)
                yield BagMessage(topic, r.types.get(topic, '?'), lt, data, dec)
        finally:
            for g in gens:
                g.close()
            self._disorder(order.count)
        if progress is not None:
            progress(self.size, self.size)

    def _disorder(self, count: int) -> None:
        self.report.backwards += count
        if count:
            self._warn(f'{count} messages are stored after a message with a later log time '
                       '(log time before the previous one: an unsorted bag, as rosbag2 '
                       'writes messages as they arrive); they are yielded in log-time order')

    def _indexed(self, k: int, fi: _File, wanted, order: _FileOrder, done: list):
        ids = {cid for cid, ch in fi.channels.items() if wanted is None or ch.topic in wanted}
        chunks = sorted((ci for ci in fi.summary.chunk_indexes
                         if not ci.message_index_offsets or ids & ci.message_index_offsets.keys()),
                        key=lambda c: c.chunk_start_offset)
        order.expect(k, [c.chunk_start_offset for c in chunks])
        heap = [(c.message_start_time, c.chunk_start_offset, -1, c) for c in chunks]
        heapq.heapify(heap)
        n = 0
        try:
            for item in self._merge_chunks(k, fi, wanted, order, done, heap):
                n += 1
                yield item
        except Exception as e:  # not foreseen: never raise on a bad file
            self._damaged(f'{os.path.basename(fi.path)}: unreadable after {n} messages '
                          f'({type(e).__name__}: {e})')
        order.done(k)

    def _merge_chunks(self, k: int, fi: _File, wanted, order: _FileOrder, done: list,
                      heap: list):
        with open(fi.plain, 'rb') as f:
            while heap:
                lt, co, ro, item = heap[0]
                if ro < 0:
                    heapq.heappop(heap)
                    msgs = self._chunk_messages(f, fi, item, wanted)
                    order.add(k, co, [m[0] for m in msgs])
                    done[k] += item.chunk_length
                    self.report.bytes_read += item.chunk_length
                    msgs.sort(key=lambda m: (m[0], m[1]))
                    if msgs:
                        heapq.heappush(heap, (msgs[0][0], co, msgs[0][1], (msgs, 0)))
                    continue
                msgs, i = item
                m = msgs[i]
                if i + 1 < len(msgs):
                    nxt = msgs[i + 1]
                    heapq.heapreplace(heap, (nxt[0], co, nxt[1], (msgs, i + 1)))
                else:
                    heapq.heappop(heap)
                yield m[0], k, co, m[1], m[2], m[3], m[4]

    def _chunk_messages(self, f, fi: _File, ci: ChunkIndex, wanted) -> list:
        """Return a chunk's wanted messages (log time, offset, topic, data, decoder)."""
        try:
            data = _read_chunk(f, ci)
        except _Damage as e:
            self._warn(f'{os.path.basename(fi.path)}: damaged chunk at byte '
                       f'{ci.chunk_start_offset} (log times {ci.message_start_time} .. '
                       f'{ci.message_end_time} ns): {e}; its messages are skipped')
            return []
        return self._unpack(fi, data, wanted, ci.chunk_start_offset)

    def _unpack(self, fi: _File, data: bytes, wanted, where: int) -> list:
        out = []
        try:
            for p, op, length in _inner(data):
                if op == Opcode.MESSAGE:
                    cid, _, lt, _ = _MSG_FIELDS.unpack_from(data, p + 9)
                    ch = fi.channels.get(cid)
                    if ch is None or (wanted is not None and ch.topic not in wanted):
                        continue
                    out.append((lt, p, ch.topic, self._data(data[p + _MSG_HEAD:p + 9 + length]),
                                self._decoder(fi, ch)))
                elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
                    self._definition(fi, op, data[p + 9:p + 9 + length], where)
        except (_Damage, struct.error, McapError, UnicodeDecodeError) as e:
            self._warn(f'{os.path.basename(fi.path)}: chunk at byte {where} is damaged inside '
                       f'({e}); the {len(out)} messages before the damage are used')
        return out

    def _streamed(self, k: int, fi: _File, wanted, order: _FileOrder, done: list):
        name = os.path.basename(fi.path)
        order.stream(k)
        heap: list = []
        held = [0]
        last = [None]
        late = [0]
        n = [0]

        def pop():
            e = heapq.heappop(heap)
            held[0] -= len(e[5])
            key = e[:4]
            if last[0] is not None and key < last[0]:
                late[0] += 1
            else:
                last[0] = key
            n[0] += 1
            return e

        try:
            with open(fi.plain, 'rb') as f:
                for off, op, body in _scan(f, fi.size):
                    entries = []
                    if op == Opcode.MESSAGE:
                        cid, _, lt, _ = _MSG_FIELDS.unpack_from(body, 0)
                        ch = fi.channels.get(cid)
                        if ch is not None and (wanted is None or ch.topic in wanted):
                            entries = [(lt, k, off, 0, ch.topic, self._data(body[22:]),
                                        self._decoder(fi, ch))]
                    elif op == Opcode.CHUNK:
                        try:
                            data = _chunk_records(memoryview(body))
                        except _Damage as e:
                            self._warn(f'{name}: damaged chunk at byte {off}: {e}; its messages '
                                       'are skipped')
                            data = b''
                        entries = [(m[0], k, off, m[1], m[2], m[3], m[4])
                                   for m in self._unpack(fi, data, wanted, off)]
                    elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
                        self._definition(fi, op, body, off)
                    elif op == Opcode.METADATA:
                        record = _parse_or_none(Metadata, body)
                        if record is not None:
                            self._metadata(fi, record)
                    if entries:
                        order.add(k, off, [e[0] for e in entries])
                    for e in entries:
                        heapq.heappush(heap, e)
                        held[0] += len(e[5])
                    self.report.bytes_read += 9 + len(body)
                    done[k] = f.tell()
                    while len(heap) > self.reorder_window or \
                            (held[0] > self.reorder_bytes and len(heap) > 1):
                        yield pop()
        except _Damage as e:
            self._damaged(f'{name}: damaged or truncated after {n[0] + len(heap)} messages '
                          f'({e})')
        except Exception as e:  # any other decoding failure of a corrupt file
            self._damaged(f'{name}: unreadable after {n[0] + len(heap)} messages '
                          f'({type(e).__name__}: {e})')
        while heap:
            yield pop()
        if late[0]:
            self.report.late += late[0]
            self._warn(f'{name}: {late[0]} messages arrived later than the reorder buffer '
                       f'({self.reorder_window} messages) allowed (the file has no index); '
                       'they were yielded out of log-time order')
        order.done(k)

    def topics(self) -> Dict[str, str]:
        """Return {topic: type} from the files' summaries (a damaged file: by reading it).

        The read-through of a damaged file leaves the report's warnings and counts as they
        were (the real pass warns).
        """
        files = self._files()
        if any(fi.summary is None for fi in files):
            r = self.report
            saved = (list(r.warnings), r.backwards, r.late, dict(r.methods))
            self._damage = []
            for _ in self.messages(topics=[]):
                pass
            r.warnings, r.backwards, r.late, r.methods = saved[0], saved[1], saved[2], saved[3]
            if not self.report.types:  # nothing readable: say why, not "no topic"
                why = self._damage or [f'{os.path.basename(fi.path)}: {fi.why}'
                                       for fi in files if fi.why]
                raise ValueError(f'bag: {self.path} is damaged, no topic could be read: ' +
                                 '; '.join(why))
        return dict(self.report.types)

    # -- columns

    def columns(self, topics: Dict[str, str], block_messages: int = 100_000,
                progress: Optional[Callable[[int, int], None]] = None
                ) -> Iterator[ColumnBlock]:
        """Return an iterator of the asked topics as :class:`ColumnBlock` s, in log-time order.

        ``topics`` maps a topic to its type, std_msgs/msg/Float64 or
        sensor_msgs/msg/JointState. A block holds at most ``block_messages`` messages (all
        topics together), so memory stays bounded by it (plus the chunks that overlap in
        time). The messages and their order are those of ``messages(list(topics))`` with
        decode(); ``seq`` numbers them in that order (an undecodable message is left out,
        with a warning, and not numbered).

        Fast path (every file indexed, no message compression): each chunk is read and
        decompressed once, its messages found through the chunk's message indexes (or a
        scan of its records when it has none) and decoded per channel with numpy
        (:mod:`dcmotor_observer.io.cdr`); messages whose layout differs from the others' are
        decoded one by one. Otherwise the whole read goes through :meth:`messages`.
        ``report.fast_path`` says whether every message took the bulk path,
        ``report.fallbacks`` why not. The topics and types are checked at once (ValueError).
        One difference on damaged files: in a chunk damaged inside (no CRC to reject it),
        the message index can recover the messages after the damage, which messages()
        (reading the chunk's records in sequence) loses.
        """
        if not isinstance(topics, dict) or not topics:
            raise ValueError('bag: columns() needs a dict {topic: type}')
        if int(block_messages) < 1:
            raise ValueError(f'bag: columns(block_messages={block_messages}) must be >= 1')
        for t, ty in topics.items():
            if ty not in (FLOAT64, JOINT_STATE):
                raise ValueError(f'bag: columns() reads {FLOAT64} and {JOINT_STATE}; topic {t} '
                                 f'is asked as {ty}: read it with messages()')
        types = self.topics()
        for t, ty in topics.items():
            if t not in types:
                raise ValueError(f'bag: {self.path} has no topic {t}; it has '
                                 f'{", ".join(sorted(types)) or "no topics"}')
            if types[t] != ty:
                raise ValueError(f'bag: topic {t} of {self.path} is {types[t]}, not {ty}')
        return self._columns(dict(topics), int(block_messages), progress)

    def _columns(self, topics: Dict[str, str], block: int, progress) -> Iterator[ColumnBlock]:
        self.report.fallbacks = []
        self.report.fast_path = True
        files = self._files()
        why = [f'{os.path.basename(fi.path)}: {fi.why}' for fi in files if fi.summary is None]
        why += [f'{os.path.basename(fi.path)}: message compression ({fi.message_compression})'
                for fi in files if fi.message_compression]
        if why:
            for w in why:
                self._fallback(w + '; read message by message')
            yield from self._columns_slow(topics, block, progress)
        else:
            yield from self._columns_fast(topics, block, files, progress)

    def _columns_slow(self, topics: Dict[str, str], block: int, progress) -> Iterator:
        acc = {t: [] for t in topics}
        keys: Dict[str, Optional[tuple]] = {t: None for t in topics}
        state = {'seq': 0, 'start': 0}
        warned = set()

        def emit():
            out = {}
            for t, ty in topics.items():
                rows = acc[t]
                if not rows:
                    out[t] = _empty_columns(ty)
                    continue
                seg = _segment(t, ty, keys[t], [r[1] for r in rows], [0] * len(rows),
                               [r[2] for r in rows])
                out[t] = _to_columns(ty, keys[t], seg.lt, np.array([r[0] for r in rows],
                                                                   dtype=np.int64), seg.cols)
                acc[t] = []
            b = ColumnBlock(state['start'], state['seq'], out)
            state['start'] = state['seq']
            return b

        for m in self.messages(list(topics), progress=progress):
            ty = topics[m.topic]
            try:
                key, values = _fields(ty, m.decode())
            except Exception as e:  # a corrupt message: counted, never fatal
                self._undecodable(m.topic)
                if m.topic not in warned:
                    warned.add(m.topic)
                    self._warn(f'{m.topic}: undecodable message ({e}); left out')
                continue
            if acc[m.topic] and key != keys[m.topic]:
                yield emit()
            keys[m.topic] = key
            acc[m.topic].append((state['seq'], m.log_time, values))
            state['seq'] += 1
            if state['seq'] - state['start'] >= block:
                yield emit()
        if state['seq'] > state['start']:
            yield emit()

    def _columns_fast(self, topics: Dict[str, str], block: int, files: List[_File],
                      progress) -> Iterator:
        plan = []  # (start time, file, chunk offset, chunk index)
        for k, fi in enumerate(files):
            ids = {cid for cid, ch in fi.channels.items() if ch.topic in topics}
            for ci in fi.summary.chunk_indexes:
                mi = ci.message_index_offsets
                if not mi or ids & mi.keys():
                    plan.append((ci.message_start_time, k, ci.chunk_start_offset, ci))
        file_order = sorted(range(len(plan)), key=lambda i: (plan[i][1], plan[i][2]))
        rank = {i: r for r, i in enumerate(file_order)}
        todo = sorted(range(len(plan)), key=lambda i: (plan[i][0], plan[i][1], plan[i][2]))
        tracker = _FileOrder()
        tracker.expect(0, list(range(len(plan))))
        handles = {}
        pool: List[_Seg] = []
        seq, j = 0, 0
        total = sum(ci.chunk_length for _, _, _, ci in plan) or 1
        done = 0
        try:
            while True:
                wm = plan[todo[j]][0] if j < len(todo) else None
                if wm is not None:
                    ready = sum(len(s.lt) if s.hi < wm else
                                0 if s.lo >= wm else int(np.count_nonzero(s.lt < wm))
                                for s in pool)
                    if ready < block:
                        i = todo[j]
                        j += 1
                        _, k, _, ci = plan[i]
                        if k not in handles:
                            handles[k] = open(files[k].plain, 'rb')
                        try:
                            segs = self._chunk_columns(handles[k], files[k], ci, topics,
                                                       rank[i])
                        except Exception as e:  # not foreseen: skip the chunk, never raise
                            self._warn(f'{os.path.basename(files[k].path)}: chunk at byte '
                                       f'{ci.chunk_start_offset} is unreadable '
                                       f'({type(e).__name__}: {e}); its messages are skipped')
                            segs = []
                        lt = [s.lt for s in segs]
                        k2 = [s.k2 for s in segs]
                        if lt:
                            lt, k2 = np.concatenate(lt), np.concatenate(k2)
                            tracker.add(0, rank[i], lt[np.argsort(k2, kind='stable')])
                        else:
                            tracker.add(0, rank[i], [])
                        pool.extend(s for s in segs if len(s.lt))
                        done += ci.chunk_length
                        if progress is not None:
                            progress(int(done * self.size / total), self.size)
                        continue
                elif not pool:
                    break
                blocks, pool, seq = self._emit(pool, wm, block, seq, topics)
                yield from blocks
        finally:
            for h in handles.values():
                h.close()
            tracker.done(0)
            self._disorder(tracker.count)

    def _emit(self, pool: List[_Seg], wm, limit: int, seq0: int, topics: Dict[str, str]):
        """Cut the first messages (log time < wm) of the pool into blocks."""
        lens = [len(s.lt) for s in pool]
        lt = np.concatenate([s.lt for s in pool])
        k2 = np.concatenate([s.k2 for s in pool])
        sid = np.repeat(np.arange(len(pool)), lens)
        row = np.concatenate([np.arange(n) for n in lens])
        order = np.lexsort((k2, lt))
        ready = len(order) if wm is None else int(np.searchsorted(lt[order], wm, 'left'))
        take = order[:min(limit, ready)]
        seqs = seq0 + np.arange(len(take), dtype=np.int64)
        by_seg = np.argsort(sid[take], kind='stable')
        tsid, trow, tseq = sid[take][by_seg], row[take][by_seg], seqs[by_seg]
        bounds = np.searchsorted(tsid, np.arange(len(pool) + 1))
        parts: Dict[str, list] = {t: [] for t in topics}
        keep = []
        for s_i, s in enumerate(pool):
            a, b = bounds[s_i], bounds[s_i + 1]
            if b > a:
                parts[s.topic].append((s, trow[a:b], tseq[a:b]))
            if b - a < len(s.lt):
                mask = np.ones(len(s.lt), dtype=bool)
                mask[trow[a:b]] = False
                keep.append(s.take(np.flatnonzero(mask)))
        # a new block wherever a topic's layout (joint names, lengths) changes
        cuts = {seq0, seq0 + len(take)}
        for t, ps in parts.items():
            if len({p[0].key for p in ps}) > 1:
                s_all = np.concatenate([p[2] for p in ps])
                ids = {}
                kid = np.concatenate([np.full(len(p[2]), ids.setdefault(p[0].key, len(ids)))
                                      for p in ps])
                o = np.argsort(s_all)
                change = np.flatnonzero(kid[o][1:] != kid[o][:-1]) + 1
                cuts.update(int(x) for x in s_all[o][change])
        edges = sorted(cuts)
        blocks = []
        for a, b in zip(edges[:-1], edges[1:]):
            out = {}
            for t, ty in topics.items():
                pieces = []
                for s, rows, sq in parts[t]:
                    lo, hi = np.searchsorted(sq, [a, b])
                    if hi > lo:
                        pieces.append((s, rows[lo:hi], sq[lo:hi]))
                if not pieces:
                    out[t] = _empty_columns(ty)
                    continue
                sq = np.concatenate([p[2] for p in pieces])
                o = np.argsort(sq, kind='stable')
                lt_t = np.concatenate([p[0].lt[p[1]] for p in pieces])[o]
                cols = {c: np.concatenate([p[0].cols[c][p[1]] for p in pieces])[o]
                        for c in pieces[0][0].cols}
                out[t] = _to_columns(ty, pieces[0][0].key, lt_t, sq[o], cols)
                r = self.report
                r.counts[t] = r.counts.get(t, 0) + len(sq)
                lo, hi = int(lt_t.min()), int(lt_t.max())
                r.start_ns = lo if r.start_ns is None else min(r.start_ns, lo)
                r.end_ns = hi if r.end_ns is None else max(r.end_ns, hi)
            blocks.append(ColumnBlock(a, b, out))
        self.report.messages_read += len(take)
        return blocks, keep, seq0 + len(take)

    def _undecodable(self, topic: str) -> None:
        u = self.report.undecodable
        u[topic] = u.get(topic, 0) + 1

    def _fallback(self, reason: str) -> None:
        self.report.fast_path = False
        if reason not in self.report.fallbacks:
            self.report.fallbacks.append(reason)

    def _message_index(self, f, ci: ChunkIndex, ids) -> Dict[int, np.ndarray]:
        """Return {channel: (n, 2) uint64 (log time, offset)} from a chunk's message indexes."""
        f.seek(ci.chunk_start_offset + ci.chunk_length)
        raw = f.read(ci.message_index_length)
        self.report.bytes_read += len(raw)
        base = ci.chunk_start_offset + ci.chunk_length
        out = {}
        for cid, at in ci.message_index_offsets.items():
            if cid not in ids:
                continue
            p = at - base
            if p < 0 or p + 15 > len(raw):
                raise _Damage('a message index outside the file')
            op, _, ch, nbytes = struct.unpack_from('<BQHI', raw, p)
            if op != Opcode.MESSAGE_INDEX or ch != cid or p + 15 + nbytes > len(raw) or \
                    nbytes % 16:
                raise _Damage('a malformed message index')
            out[cid] = np.frombuffer(raw, dtype='<u8', count=nbytes // 8,
                                     offset=p + 15).reshape(-1, 2)
        return out

    def _scan_index(self, fi: _File, data: bytes, topics, where: int) -> Dict[int, np.ndarray]:
        """Find a chunk's messages by reading its records (what messages() keeps of it)."""
        found: Dict[int, list] = {}
        try:
            for p, op, length in _inner(data):
                if op == Opcode.MESSAGE:
                    cid, _, lt, _ = _MSG_FIELDS.unpack_from(data, p + 9)
                    found.setdefault(cid, []).append((lt, p))
                elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
                    self._definition(fi, op, data[p + 9:p + 9 + length], where)
        except (_Damage, struct.error, McapError, UnicodeDecodeError) as e:
            n = sum(len(v) for cid, v in found.items()
                    if cid in fi.channels and fi.channels[cid].topic in topics)
            self._warn(f'{os.path.basename(fi.path)}: chunk at byte {where} is damaged inside '
                       f'({e}); the {n} messages before the damage are used')
        return {cid: np.array(v, dtype=np.uint64).reshape(-1, 2) for cid, v in found.items()}

    def _chunk_columns(self, f, fi: _File, ci: ChunkIndex, topics: Dict[str, str],
                       rank: int) -> List[_Seg]:
        """Decode one chunk's messages of the asked topics into segments."""
        name = os.path.basename(fi.path)
        try:
            data = _read_chunk(f, ci)
        except _Damage as e:
            self._warn(f'{name}: damaged chunk at byte {ci.chunk_start_offset} (log times '
                       f'{ci.message_start_time} .. {ci.message_end_time} ns): {e}; its '
                       'messages are skipped')
            return []
        self.report.bytes_read += ci.chunk_length
        u8 = np.frombuffer(data, dtype=np.uint8)
        ids = {cid for cid, ch in fi.channels.items() if ch.topic in topics}
        index = None
        if ci.message_index_offsets:
            try:
                index = self._message_index(f, ci, ids)
                heads = {cid: self._check_index(u8, cid, idx) for cid, idx in index.items()}
            except _Damage as e:
                self._fallback(f'{name}: chunk at byte {ci.chunk_start_offset}: {e}; its '
                               'records were scanned')
                index = None
        else:
            self._fallback(f'{name}: chunk at byte {ci.chunk_start_offset} has no message '
                           'index; its records were scanned')
        if index is None:
            try:
                index = self._scan_index(fi, data, topics, ci.chunk_start_offset)
                heads = {cid: self._check_index(u8, cid, idx) for cid, idx in index.items()}
            except _Damage as e:
                self._warn(f'{name}: chunk at byte {ci.chunk_start_offset} is damaged inside '
                           f'({e}); its messages are skipped')
                return []
            ids = {cid for cid, ch in fi.channels.items() if ch.topic in topics}
        segs = []
        for cid, idx in index.items():
            if cid not in ids or not len(idx):
                continue
            ch = fi.channels[cid]
            ty = topics[ch.topic]
            if cid not in fi.bulk_ok:
                fi.bulk_ok[cid] = self._bulk_agrees(fi, ch, ty, u8, idx, heads[cid])
            if not fi.bulk_ok[cid]:
                self._fallback(f'{ch.topic}: the bulk decoding does not agree with the '
                               "channel's schema; decoded one by one")
            segs += self._decode_channel(fi, ch, ty, u8, idx, heads[cid], rank,
                                         fi.bulk_ok[cid])
        return segs

    def _bulk_agrees(self, fi: _File, ch: Channel, msgtype: str, u8: np.ndarray,
                     idx: np.ndarray, hdr: np.ndarray) -> bool:
        """Check the bulk decoding against the schema's decoder on a few messages.

        The bulk path does not read the schema; a channel whose schema decodes differently
        (or not at all: a damaged schema) goes message by message, as messages() would.
        """
        dec = self._decoder(fi, ch)
        if getattr(dec, 'fails', False):
            return False
        agreed = False
        for i in sorted({0, len(idx) // 2, len(idx) - 1}):
            s = int(idx[i, 1]) + _MSG_HEAD
            try:
                key, ref = _fields(msgtype, dec(self._data(u8[s:s + int(hdr['len'][i]) - 22])))
            except Exception:  # this message does not decode: try another
                continue
            segs = self._decode_channel(fi, ch, msgtype, u8, idx[i:i + 1], hdr[i:i + 1], 0)
            seg = segs[0] if segs else None
            if seg is None or seg.key != key or not all(
                    np.array_equal(np.asarray(seg.cols[c][0], dtype=float),
                                   np.asarray(v, dtype=float), equal_nan=True)
                    for c, v in ref.items()):
                return False
            agreed = True
        return agreed

    @staticmethod
    def _check_index(u8: np.ndarray, cid: int, idx: np.ndarray) -> np.ndarray:
        """Return the message headers an index points at; _Damage if they do not fit."""
        off = idx[:, 1].astype(np.int64)
        if len(off) and (off.min() < 0 or off.max() + _MSG_HEAD > len(u8)):
            raise _Damage('a message index points outside the chunk')
        hdr = np.ascontiguousarray(_rows(u8, off, _MSG_HEAD)).view(_HDR).reshape(-1)
        if not (np.all(hdr['op'] == Opcode.MESSAGE) and np.all(hdr['ch'] == cid) and
                np.all(hdr['lt'] == idx[:, 0]) and
                np.all(off + 9 + hdr['len'].astype(np.int64) <= len(u8))):
            raise _Damage('the message index does not match the chunk')
        return hdr

    def _decode_channel(self, fi: _File, ch: Channel, msgtype: str, u8: np.ndarray,
                        idx: np.ndarray, hdr: np.ndarray, rank: int,
                        bulk: bool = True) -> List[_Seg]:
        off = idx[:, 1].astype(np.int64)
        lt = hdr['lt'].astype(np.int64)
        k2 = (np.int64(rank) << 32) | off
        dlen = hdr['len'].astype(np.int64) - 22
        start = off + _MSG_HEAD
        segs: List[_Seg] = []
        slow = np.zeros(len(off), dtype=bool)
        if not bulk:
            slow[:] = True
        elif msgtype == FLOAT64:
            ok = dlen == cdr.FLOAT64_SIZE
            if ok.any():
                rows = _rows(u8, start[ok], cdr.FLOAT64_SIZE)
                good = (rows[:, 0] == 0) & (rows[:, 1] == 1)
                sel = np.flatnonzero(ok)
                if good.any():
                    g = sel[good]
                    segs.append(_Seg(ch.topic, lt[g], k2[g], None,
                                     {'data': cdr.float64_values(rows[good])}))
                slow[sel[~good]] = True
            slow |= ~ok
        else:
            for size in np.unique(dlen):
                todo = np.flatnonzero(dlen == size)
                for _ in range(4):  # a few layouts in bulk (alternating name lists)
                    if not len(todo):
                        break
                    rows = _rows(u8, start[todo], int(size))
                    layout = cdr.parse_joint_state(rows[0].tobytes())
                    if layout is None:
                        break
                    m = cdr.conforming(layout, rows)
                    g = todo[m]
                    segs.append(_Seg(ch.topic, lt[g], k2[g], layout.key,
                                     cdr.joint_state_columns(layout, rows[m])))
                    todo = todo[~m]
                slow[todo] = True
        if slow.any():
            segs += self._decode_slowly(fi, ch, msgtype, u8, start[slow], dlen[slow], lt[slow],
                                        k2[slow])
        return segs

    def _decode_slowly(self, fi: _File, ch: Channel, msgtype: str, u8: np.ndarray, start,
                       dlen, lt, k2) -> List[_Seg]:
        """Decode messages one by one (a layout that changes, another encoding)."""
        dec = self._decoder(fi, ch)
        groups: Dict[tuple, list] = {}
        warned = False
        for s, n, t, q in zip(start.tolist(), dlen.tolist(), lt.tolist(), k2.tolist()):
            try:
                key, values = _fields(msgtype, dec(self._data(u8[s:s + n])))
            except Exception as e:  # a corrupt message: counted, never fatal
                self._undecodable(ch.topic)
                if not warned:
                    warned = True
                    self._warn(f'{ch.topic}: undecodable message ({e}); left out')
                continue
            groups.setdefault(key, []).append((t, q, values))
        why = 'messages whose layout differs (joint names, array lengths, encoding)'
        self._fallback(f'{ch.topic}: {why}; decoded one by one')
        return [_segment(ch.topic, msgtype, key, [r[0] for r in rows], [r[1] for r in rows],
                         [r[2] for r in rows]) for key, rows in groups.items()]
