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

"""Reading Float64 and JointState topics of a bag as numpy blocks, chunk by chunk.

:class:`_ColumnReading` is the columnar part of :class:`.bag.BagReader`
(:meth:`~.bag.BagReader.columns`). Fast path (every file indexed, no message
compression): each chunk is read and decompressed once, its messages found through its
message indexes (or a scan of its records), checked, and decoded per channel in bulk
(:mod:`.columns`); what the bulk decoding does not take is decoded one by one with the
channel's schema. Otherwise the messages of :meth:`~.bag.BagReader.messages` are
gathered into the same blocks.
"""

import os
import struct
from typing import Callable, Dict, Iterator, List, Optional

from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex
import numpy as np

from . import cdr
from .columns import (_bulk_decode, _check_index, _emit, _empty_columns, _fields, _plan,
                      _ready, _Seg, _segment, _to_columns, ColumnBlock)
from .mcap_read import _File, _FileOrder, _MessageReading
from .mcap_records import _Damage, _inner, _MSG_FIELDS, _MSG_HEAD, _read_chunk

FLOAT64 = cdr.FLOAT64
JOINT_STATE = cdr.JOINT_STATE


class _ColumnReading(_MessageReading):
    """The columnar reading of :class:`.bag.BagReader` (the message reading beneath it)."""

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
        plan, rank, todo = _plan(files, topics)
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
                if wm is not None and _ready(pool, wm) < block:
                    i = todo[j]
                    j += 1
                    pool.extend(self._planned_chunk(handles, files, plan[i], topics, rank[i],
                                                    tracker))
                    done += plan[i][3].chunk_length
                    if progress is not None:
                        progress(int(done * self.size / total), self.size)
                    continue
                if wm is None and not pool:
                    break
                blocks, pool, seq = _emit(pool, wm, block, seq, topics, self.report)
                yield from blocks
        finally:
            for h in handles.values():
                h.close()
            tracker.done(0)
            self._disorder(tracker.count)

    def _planned_chunk(self, handles: dict, files: List[_File], item: tuple,
                       topics: Dict[str, str], rank: int, tracker: _FileOrder) -> List[_Seg]:
        """Decode a chunk of the plan into segments (none if it is unreadable), tracked."""
        _, k, _, ci = item
        if k not in handles:
            handles[k] = open(files[k].plain, 'rb')
        try:
            segs = self._chunk_columns(handles[k], files[k], ci, topics, rank)
        except Exception as e:  # not foreseen: skip the chunk, never raise
            self._warn(f'{os.path.basename(files[k].path)}: chunk at byte '
                       f'{ci.chunk_start_offset} is unreadable '
                       f'({type(e).__name__}: {e}); its messages are skipped')
            segs = []
        lt = [s.lt for s in segs]
        k2 = [s.k2 for s in segs]
        if lt:
            lt, k2 = np.concatenate(lt), np.concatenate(k2)
            tracker.add(0, rank, lt[np.argsort(k2, kind='stable')])
        else:
            tracker.add(0, rank, [])
        return [s for s in segs if len(s.lt)]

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
                heads = {cid: _check_index(u8, cid, idx) for cid, idx in index.items()}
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
                heads = {cid: _check_index(u8, cid, idx) for cid, idx in index.items()}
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

    def _decode_channel(self, fi: _File, ch: Channel, msgtype: str, u8: np.ndarray,
                        idx: np.ndarray, hdr: np.ndarray, rank: int,
                        bulk: bool = True) -> List[_Seg]:
        off = idx[:, 1].astype(np.int64)
        lt = hdr['lt'].astype(np.int64)
        k2 = (np.int64(rank) << 32) | off
        dlen = hdr['len'].astype(np.int64) - 22
        start = off + _MSG_HEAD
        if bulk:
            segs, slow = _bulk_decode(ch.topic, msgtype, u8, start, dlen, lt, k2)
        else:
            segs, slow = [], np.ones(len(off), dtype=bool)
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
