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

"""Float64 and JointState topics as numpy columns: the blocks, and how they are made.

:class:`ColumnBlock` holds a stretch of the merged log-time order of the topics asked, one
:class:`TopicColumns` per topic. The pieces here have no reader state: a chunk's messages
checked against their index (:func:`_check_index`), decoded in bulk (:func:`_bulk_decode`,
with :mod:`.cdr`) into segments (:class:`_Seg`: one topic, one layout), and the segments
merged by log time and cut into blocks (:func:`_emit`). The reading that drives them is
:mod:`.column_read`.
"""

from dataclasses import dataclass
from typing import Dict, List, Optional, Tuple

from mcap.opcode import Opcode
import numpy as np

from . import cdr
from .mcap_records import _Damage, _HDR, _MSG_HEAD

FLOAT64 = cdr.FLOAT64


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


def _bulk_decode(topic: str, msgtype: str, u8: np.ndarray, start: np.ndarray,
                 dlen: np.ndarray, lt: np.ndarray, k2: np.ndarray
                 ) -> Tuple[List[_Seg], np.ndarray]:
    """Decode the messages (data at ``start``, ``dlen`` bytes) of a chunk ``u8`` in bulk.

    Returns the segments and a mask of the messages left to decode one by one.
    """
    if msgtype == FLOAT64:
        return _bulk_float64(topic, u8, start, dlen, lt, k2)
    segs: List[_Seg] = []
    slow = np.zeros(len(start), dtype=bool)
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
            segs.append(_Seg(topic, lt[g], k2[g], layout.key,
                             cdr.joint_state_columns(layout, rows[m])))
            todo = todo[~m]
        slow[todo] = True
    return segs, slow


def _bulk_float64(topic: str, u8: np.ndarray, start: np.ndarray, dlen: np.ndarray,
                  lt: np.ndarray, k2: np.ndarray) -> Tuple[List[_Seg], np.ndarray]:
    """:func:`_bulk_decode` of Float64 messages: those of 12 bytes, little endian."""
    segs: List[_Seg] = []
    slow = np.zeros(len(start), dtype=bool)
    ok = dlen == cdr.FLOAT64_SIZE
    if ok.any():
        rows = _rows(u8, start[ok], cdr.FLOAT64_SIZE)
        good = (rows[:, 0] == 0) & (rows[:, 1] == 1)
        sel = np.flatnonzero(ok)
        if good.any():
            g = sel[good]
            segs.append(_Seg(topic, lt[g], k2[g], None,
                             {'data': cdr.float64_values(rows[good])}))
        slow[sel[~good]] = True
    slow |= ~ok
    return segs, slow


def _ready(pool: List[_Seg], wm: int) -> int:
    """Return how many messages of the pool have a log time before ``wm`` [ns]."""
    return sum(len(s.lt) if s.hi < wm else
               0 if s.lo >= wm else int(np.count_nonzero(s.lt < wm))
               for s in pool)


def _emit(pool: List[_Seg], wm, limit: int, seq0: int, topics: Dict[str, str], report):
    """Cut the first messages (log time < wm) of the pool into blocks.

    Returns (the blocks, the segments of what is left, the next seq); the report counts the
    messages, their topics and times.
    """
    parts, keep, n = _take(pool, wm, limit, seq0, topics)
    edges = sorted(_layout_cuts(parts, {seq0, seq0 + n}))
    blocks = []
    for a, b in zip(edges[:-1], edges[1:]):
        blocks.append(ColumnBlock(a, b, {t: _block_columns(t, ty, parts[t], a, b, report)
                                         for t, ty in topics.items()}))
    report.messages_read += n
    return blocks, keep, seq0 + n


def _take(pool: List[_Seg], wm, limit: int, seq0: int, topics: Dict[str, str]):
    """Take the first messages of the pool, numbered in log-time order (ties: file order).

    Returns ({topic: [(segment, rows, seqs)]}, the segments of the rest, how many).
    """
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
    return parts, keep, len(take)


def _layout_cuts(parts: Dict[str, list], cuts: set) -> set:
    """Add to ``cuts`` the seqs where a topic's layout (joint names, lengths) changes."""
    for t, ps in parts.items():
        if len({p[0].key for p in ps}) > 1:
            s_all = np.concatenate([p[2] for p in ps])
            ids = {}
            kid = np.concatenate([np.full(len(p[2]), ids.setdefault(p[0].key, len(ids)))
                                  for p in ps])
            o = np.argsort(s_all)
            change = np.flatnonzero(kid[o][1:] != kid[o][:-1]) + 1
            cuts.update(int(x) for x in s_all[o][change])
    return cuts


def _block_columns(topic: str, msgtype: str, parts: list, a: int, b: int,
                   report) -> TopicColumns:
    """Return a topic's messages ``a`` .. ``b - 1`` (seq) of its parts, counted in the report."""
    pieces = []
    for s, rows, sq in parts:
        lo, hi = np.searchsorted(sq, [a, b])
        if hi > lo:
            pieces.append((s, rows[lo:hi], sq[lo:hi]))
    if not pieces:
        return _empty_columns(msgtype)
    sq = np.concatenate([p[2] for p in pieces])
    o = np.argsort(sq, kind='stable')
    lt_t = np.concatenate([p[0].lt[p[1]] for p in pieces])[o]
    cols = {c: np.concatenate([p[0].cols[c][p[1]] for p in pieces])[o]
            for c in pieces[0][0].cols}
    out = _to_columns(msgtype, pieces[0][0].key, lt_t, sq[o], cols)
    r = report
    r.counts[topic] = r.counts.get(topic, 0) + len(sq)
    lo, hi = int(lt_t.min()), int(lt_t.max())
    r.start_ns = lo if r.start_ns is None else min(r.start_ns, lo)
    r.end_ns = hi if r.end_ns is None else max(r.end_ns, hi)
    return out


def _plan(files, topics: Dict[str, str]):
    """Return the chunks to read for the topics: (plan, rank, todo).

    ``plan``: (start time, file, chunk offset, chunk index) per chunk; ``rank``: a chunk's
    place in file order (files, then offsets); ``todo``: the chunks by start time.
    """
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
    return plan, rank, todo
