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

"""Reading a bag's MCAP files message by message, in log-time order, whatever their damage.

:class:`_MessageReading` is the part of :class:`.bag.BagReader` that prepares the files
(a ``.mcap.zstd`` file decompressed, the summaries read, the damage noted) and yields
:class:`BagMessage` s: a file with an index chunk by chunk, merging overlapping chunks by
log time; a file without one record by record through a bounded reorder buffer
(:class:`_Reorder`). :class:`_FileOrder` counts the messages a file stores out of
log-time order; :class:`ReadReport` is what reading found. The records themselves are
read by :mod:`.mcap_records`; the columnar reading is :mod:`.column_read`'s.
"""

from collections import deque
from dataclasses import dataclass, field
import heapq
import os
import struct
from typing import Callable, Dict, Iterator, List, Optional

from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex, Metadata, Schema
from mcap.summary import Summary
import numpy as np
import yaml
import zstandard

from .mcap_records import (_chunk_records, _Damage, _inner, _MAGIC, _MSG_FIELDS, _MSG_HEAD,
                           _parse_or_none, _read_chunk, _read_summary, _scan, _ZSTD_MAGIC)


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
    factory: Optional[object] = None  # the decoder factory of its schemas (made on first use)
    decoders: Dict[int, Callable] = field(default_factory=dict)
    bulk_ok: Dict[int, bool] = field(default_factory=dict)  # channel: bulk decoding checked


class _Reorder:
    """The reorder buffer of a streamed file: a heap of message entries, in log-time order.

    An entry is (log time, file, record offset, offset in the chunk, topic, data, decoder);
    the reader bounds the buffer (messages, bytes of data) and pops what overflows.
    """

    def __init__(self):
        self.heap: list = []
        self.held = 0  # bytes of message data in the heap
        self.last: Optional[tuple] = None  # the key of the last entry yielded in order
        self.late = 0  # entries popped after an entry with a later key
        self.n = 0  # entries popped

    def push(self, entry: tuple) -> None:
        """Hold an entry."""
        heapq.heappush(self.heap, entry)
        self.held += len(entry[5])

    def pop(self) -> tuple:
        """Return the earliest entry held, counting it when it comes too late."""
        e = heapq.heappop(self.heap)
        self.held -= len(e[5])
        key = e[:4]
        if self.last is not None and key < self.last:
            self.late += 1
        else:
            self.last = key
        self.n += 1
        return e


class _MessageReading:
    """The message reading of :class:`.bag.BagReader` (which makes the state it uses).

    The reader has ``path``, ``files``, ``size`` [bytes], ``report``, ``reorder_window``,
    ``reorder_bytes``, ``_mode`` (rosbag2's compression mode), ``_infos``, ``_notes``,
    ``_damage``, ``_zstd`` (a zstd decompressor), ``_temporary()`` and ``_decoder()``.
    """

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
        """Return the decoder of a channel's messages (:meth:`.bag.BagReader._decoder`)."""
        raise NotImplementedError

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
        buf = _Reorder()
        try:
            with open(fi.plain, 'rb') as f:
                for off, op, body in _scan(f, fi.size):
                    entries = self._record_entries(k, fi, wanted, off, op, body)
                    if entries:
                        order.add(k, off, [e[0] for e in entries])
                    for e in entries:
                        buf.push(e)
                    self.report.bytes_read += 9 + len(body)
                    done[k] = f.tell()
                    while len(buf.heap) > self.reorder_window or \
                            (buf.held > self.reorder_bytes and len(buf.heap) > 1):
                        yield buf.pop()
        except _Damage as e:
            self._damaged(f'{name}: damaged or truncated after {buf.n + len(buf.heap)} '
                          f'messages ({e})')
        except Exception as e:  # any other decoding failure of a corrupt file
            self._damaged(f'{name}: unreadable after {buf.n + len(buf.heap)} messages '
                          f'({type(e).__name__}: {e})')
        while buf.heap:
            yield buf.pop()
        if buf.late:
            self.report.late += buf.late
            self._warn(f'{name}: {buf.late} messages arrived later than the reorder buffer '
                       f'({self.reorder_window} messages) allowed (the file has no index); '
                       'they were yielded out of log-time order')
        order.done(k)

    def _record_entries(self, k: int, fi: _File, wanted, off: int, op: int, body) -> list:
        """Return the wanted messages of one record of a streamed file, as heap entries.

        A schema, channel or metadata record is taken in; a damaged chunk is skipped with
        a warning.
        """
        if op == Opcode.MESSAGE:
            cid, _, lt, _ = _MSG_FIELDS.unpack_from(body, 0)
            ch = fi.channels.get(cid)
            if ch is not None and (wanted is None or ch.topic in wanted):
                return [(lt, k, off, 0, ch.topic, self._data(body[22:]),
                         self._decoder(fi, ch))]
        elif op == Opcode.CHUNK:
            try:
                data = _chunk_records(memoryview(body))
            except _Damage as e:
                self._warn(f'{os.path.basename(fi.path)}: damaged chunk at byte {off}: {e}; '
                           'its messages are skipped')
                data = b''
            return [(m[0], k, off, m[1], m[2], m[3], m[4])
                    for m in self._unpack(fi, data, wanted, off)]
        elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
            self._definition(fi, op, body, off)
        elif op == Opcode.METADATA:
            record = _parse_or_none(Metadata, body)
            if record is not None:
                self._metadata(fi, record)
        return []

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
