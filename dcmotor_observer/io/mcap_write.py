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

"""The MCAP file of a bag, written record by record as mcap's Writer writes it.

:class:`_McapFile` writes a chunked, indexed MCAP file with its summary (schemas,
channels, statistics, chunk and metadata indexes); the records are mcap's own record
classes, the chunks and their message indexes are assembled here so that whole batches of
messages (numpy arrays of CDR rows, :meth:`_McapFile.batches`) go in without a Python
call per message. :func:`_column_rows` checks the arrays of
:meth:`.bag.BagWriter.write_columns` and turns them into those rows. The bag folder
around the file (metadata.yaml, topics, QoS) is :class:`.bag.BagWriter`'s.
"""

import struct
from typing import Dict, List, Optional, Tuple
import zlib

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, ChunkIndex, DataEnd, Footer, Header, Metadata, MetadataIndex,
                          Schema, Statistics, SummaryOffset)
import numpy as np
import zstandard

from . import cdr
from .mcap_records import _CHUNK_HEAD, _HDR, _MAGIC, _MSG, _MSG_HEAD, _REC

FLOAT64 = cdr.FLOAT64
JOINT_STATE = cdr.JOINT_STATE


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


def _column_rows(topic: str, msgtype: str, log_time_ns, data=None, stamp_ns=None, names=(),
                 position=None, velocity=None, effort=None,
                 frame_id: str = '') -> Tuple[np.ndarray, np.ndarray]:
    """Return (log times int64 (n,) [ns], CDR rows (n, size) uint8) of write_columns' arrays.

    A ValueError says what is wrong with an array (:meth:`.bag.BagWriter.write_columns`).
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
        return lt, cdr.float64_rows(_column('data', topic, data, n))
    if msgtype != JOINT_STATE:
        raise ValueError(f'bag: write_columns({topic}): {msgtype} has no fixed layout; '
                         f'write_columns takes {FLOAT64} and {JOINT_STATE}, use write()')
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
        return lt, cdr.joint_state_rows(layout, st, *arrays)
    except ValueError as e:
        raise ValueError(f'bag: write_columns({topic}): stamp_ns: {e}') from None
