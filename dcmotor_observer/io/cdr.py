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

"""Fixed-layout CDR for std_msgs/Float64 and sensor_msgs/JointState, many messages at once.

ROS 2 messages in a bag are CDR (XCDR1, little endian: the 4-byte encapsulation header
``00 01 00 00``, then the fields, each aligned to its size counted from the end of the
header). Float64 is always 12 bytes. A JointState's length depends only on its frame_id,
its joint names and the lengths of its three arrays; when those stay the same from message
to message (the usual case: one robot, one driver) every message has the same layout, so
many messages are one ``(n, size)`` array of bytes that numpy encodes or decodes with
strided views, without a Python call per message. The bytes are those mcap-ros2-support's
and rosbag2's serializers write (padding zero; alignment only before a non-empty array).

:func:`joint_state_layout` gives the layout of a name list and array lengths (to write),
:func:`parse_joint_state` the layout of a message read (None for one this module does not
handle: another endianness, encapsulation or malformed bytes); :func:`conforming` tells
which rows of a batch share a layout's constant bytes (names, frame_id, lengths).
"""

from dataclasses import dataclass
import operator
import struct
from typing import Optional, Sequence, Tuple

import numpy as np

FLOAT64 = 'std_msgs/msg/Float64'
JOINT_STATE = 'sensor_msgs/msg/JointState'
ENCAPSULATION = b'\x00\x01\x00\x00'  # CDR, little endian
FLOAT64_SIZE = 12
FLOAT64_DATA = 4  # where std_msgs/Float64's data starts, after the encapsulation
NS = 1_000_000_000
_U32 = struct.Struct('<I')


def float64_rows(values) -> np.ndarray:
    """Return std_msgs/Float64 messages for ``values`` as an (n, 12) uint8 array."""
    v = np.ascontiguousarray(values, dtype='<f8').reshape(-1)
    out = np.zeros((len(v), FLOAT64_SIZE), dtype=np.uint8)
    out[:, :4] = np.frombuffer(ENCAPSULATION, dtype=np.uint8)
    out[:, 4:] = v.view(np.uint8).reshape(-1, 8)
    return out


def float64_values(rows: np.ndarray) -> np.ndarray:
    """Return the ``data`` of (n, 12) Float64 message rows (float64)."""
    at = FLOAT64_DATA
    return np.ascontiguousarray(rows[:, at:at + 8]).view('<f8').reshape(-1).astype(np.float64)


@dataclass(frozen=True)
class JointStateLayout:
    """Where a JointState's fields are, for one frame_id, name list and array lengths.

    Offsets are bytes from the start of the message (the encapsulation header included);
    ``size`` is the message's length; ``template`` a message with zero stamp and values;
    ``constant`` the byte positions every message of this layout has equal to the
    template's (encapsulation kind, lengths, strings).
    """

    frame_id: str
    names: Tuple[str, ...]
    counts: Tuple[int, int, int]  # len(position), len(velocity), len(effort)
    offsets: Tuple[int, int, int]  # of the first float64 of each array
    size: int
    template: np.ndarray
    constant: np.ndarray

    @property
    def key(self) -> tuple:
        """Return what identifies the layout: (names, frame_id, counts)."""
        return (self.names, self.frame_id, self.counts)


def _layout(frame_id: str, names: Sequence[str], counts: Sequence[int]) -> JointStateLayout:
    buf = bytearray(ENCAPSULATION)
    constant = [0, 1]

    def pos():  # offset in the payload (alignment counts from there)
        return len(buf) - 4

    def pad(n):
        buf.extend(b'\x00' * (-pos() % n))

    def u32(v):
        pad(4)
        constant.extend(range(len(buf), len(buf) + 4))
        buf.extend(_U32.pack(v))

    def string(s):
        raw = s.encode('utf-8') + b'\x00'
        u32(len(raw))
        constant.extend(range(len(buf), len(buf) + len(raw)))
        buf.extend(raw)

    buf.extend(b'\x00' * 8)  # stamp: int32 sec, uint32 nanosec
    string(frame_id)
    u32(len(names))
    for n in names:
        string(n)
    offsets = []
    for c in counts:
        u32(c)
        if c:
            pad(8)
        offsets.append(len(buf))
        buf.extend(b'\x00' * (8 * c))
    return JointStateLayout(frame_id, tuple(names), tuple(int(c) for c in counts),
                            tuple(offsets), len(buf), np.frombuffer(bytes(buf), np.uint8),
                            np.array(constant, dtype=np.intp))


def joint_state_layout(names: Sequence[str], n_position: int, n_velocity: int,
                       n_effort: int, frame_id: str = '') -> JointStateLayout:
    """Return the layout of JointStates with these names and array lengths."""
    return _layout(frame_id, list(names), (n_position, n_velocity, n_effort))


def parse_joint_state(data: bytes, max_trailing: Optional[int] = 8
                      ) -> Optional[JointStateLayout]:
    """Return the layout of one JointState message, or None if it is not plain CDR_LE.

    ``max_trailing``: bytes allowed after the last array (None: any; rclpy's own
    serializer leaves up to 8 of garbage, a bag's message of another type more).
    """
    try:
        if bytes(data[:2]) != ENCAPSULATION[:2]:
            return None
        p = 12  # after the header and the stamp

        def u32():
            nonlocal p
            p += -(p - 4) % 4
            (v,) = _U32.unpack_from(data, p)
            p += 4
            return v

        def string():
            nonlocal p
            n = u32()
            if n == 0 or p + n > len(data) or data[p + n - 1] != 0:
                raise ValueError('bad string')
            s = bytes(data[p:p + n - 1]).decode('utf-8')
            p += n
            return s

        frame_id = string()
        count = u32()
        if count > len(data):
            return None
        names = [string() for _ in range(count)]
        counts = []
        for _ in range(3):
            c = u32()
            if c:
                p += -(p - 4) % 8
            if p + 8 * c > len(data):
                return None
            p += 8 * c
            counts.append(c)
    except (struct.error, ValueError, UnicodeDecodeError, IndexError):
        return None
    layout = _layout(frame_id, names, counts)
    # trailing bytes (a serializer's padding to 4 or 8) are allowed, not anything longer
    if len(data) < layout.size or (max_trailing is not None and
                                   len(data) >= layout.size + max_trailing):
        return None
    return layout


def conforming(layout: JointStateLayout, rows: np.ndarray) -> np.ndarray:
    """Return a bool per row: True where its constant bytes equal the layout's."""
    if rows.shape[1] < layout.size:
        return np.zeros(len(rows), dtype=bool)
    c = layout.constant
    return np.all(rows[:, c] == layout.template[c], axis=1)


def stamps(stamp_ns) -> Tuple[np.ndarray, np.ndarray]:
    """Split stamps [ns] into (sec int32, nanosec uint32) as std_msgs/Header holds them.

    Raises ValueError for a stamp outside builtin_interfaces/Time's range.
    """
    ns = np.asarray(stamp_ns, dtype=np.int64).reshape(-1)
    sec, nsec = np.divmod(ns, NS)
    if len(sec) and (sec.min() < -2 ** 31 or sec.max() >= 2 ** 31):
        raise ValueError('stamp outside builtin_interfaces/Time (int32 seconds)')
    return sec.astype('<i4'), nsec.astype('<u4')


def joint_state_rows(layout: JointStateLayout, stamp_ns, position, velocity,
                     effort) -> np.ndarray:
    """Return JointState messages as an (n, layout.size) uint8 array.

    ``stamp_ns`` (n,) int [ns]; ``position``, ``velocity``, ``effort`` (n, k) float arrays
    with k as in the layout.
    """
    sec, nsec = stamps(stamp_ns)
    n = len(sec)
    out = np.empty((n, layout.size), dtype=np.uint8)
    out[:] = layout.template
    out[:, 4:8] = sec.view(np.uint8).reshape(n, 4)
    out[:, 8:12] = nsec.view(np.uint8).reshape(n, 4)
    for values, k, at in zip((position, velocity, effort), layout.counts, layout.offsets):
        if k:
            v = np.ascontiguousarray(values, dtype='<f8').reshape(n, k)
            out[:, at:at + 8 * k] = v.view(np.uint8).reshape(n, 8 * k)
    return out


def joint_state_columns(layout: JointStateLayout, rows: np.ndarray) -> dict:
    """Decode (n, >= size) JointState rows of one layout: stamp_ns, position, velocity, effort.

    The arrays are (n, k) float64 with k from the layout (k = 0: an (n, 0) array).
    """
    n = len(rows)
    sec = np.ascontiguousarray(rows[:, 4:8]).view('<i4').reshape(n).astype(np.int64)
    nsec = np.ascontiguousarray(rows[:, 8:12]).view('<u4').reshape(n).astype(np.int64)
    out = {'stamp_ns': sec * NS + nsec}
    for name, k, at in zip(('position', 'velocity', 'effort'), layout.counts, layout.offsets):
        if k:
            out[name] = np.ascontiguousarray(rows[:, at:at + 8 * k]).view('<f8').reshape(
                n, k).astype(np.float64)
        else:
            out[name] = np.zeros((n, 0))
    return out


# ----------------------------------------------------------------- one message at a time
_STAMP = struct.Struct('<iI')
_F64 = struct.Struct('<d')


def _fields(layout: JointStateLayout) -> Tuple[str, list]:
    """Return one struct format that reads the whole of a layout's message, and its fields.

    Fields, in order: ('c', bytes) a run of constant bytes ('s'), ('t',) the stamp
    ('iI'), ('d', j) array j's float64s; the other bytes (padding, the encapsulation
    options) are skipped ('x').
    """
    kind = ['x'] * layout.size
    for b in layout.constant.tolist():
        kind[b] = 'c'
    kind[4:12] = ['t'] * 8
    for j, (k, off) in enumerate(zip(layout.counts, layout.offsets)):
        kind[off:off + 8 * k] = [j] * (8 * k)
    tpl = layout.template.tobytes()
    fmt, fields, start = ['<'], [], 0
    for end in range(1, layout.size + 1):
        if end < layout.size and kind[end] == kind[start]:
            continue
        what, n = kind[start], end - start
        if what == 'x':
            fmt.append(f'{n}x')
        elif what == 'c':
            fmt.append(f'{n}s')
            fields.append(('c', tpl[start:end]))
        elif what == 't':
            fmt.append('iI')
            fields.append(('t',))
        else:
            fmt.append(f'{n // 8}d')
            fields += [('d', what)] * (n // 8)
        start = end
    return ''.join(fmt), fields


class JointStateReader:
    """Decode single JointState messages (the live node's serialized subscription).

    The layout of the last message is kept as one struct over the whole message: a
    message with the same constant bytes (encapsulation, frame_id, names, lengths; not
    the padding, which serializers leave uninitialised) is decoded by one unpack and one
    comparison, with no Python message object. :meth:`read` returns None for bytes this
    module does not handle (another encapsulation, malformed), which the caller then
    hands to rclpy's own deserializer.
    """

    def __init__(self):
        """Start with no layout."""
        self._layout: Optional[JointStateLayout] = None

    def _learn(self, data) -> Optional[JointStateLayout]:
        layout = parse_joint_state(data, max_trailing=None)
        if layout is None:
            return None
        fmt, fields = _fields(layout)
        self._struct = struct.Struct(fmt)
        at = [0]  # each field's place in the unpacked tuple (the stamp takes two)
        for f in fields:
            at.append(at[-1] + (2 if f[0] == 't' else 1))
        constant = [at[i] for i, f in enumerate(fields) if f[0] == 'c']
        self._constant = operator.itemgetter(*constant, *constant[:1])  # always a tuple
        self._expected = self._constant(self._struct.unpack_from(layout.template.tobytes()))
        self._sec = at[[f[0] for f in fields].index('t')]
        arrays = []
        for j in range(3):
            idx = [at[i] for i, f in enumerate(fields) if f == ('d', j)]
            arrays.append(slice(idx[0], idx[-1] + 1) if idx else slice(0, 0))
        self._arrays = tuple(arrays)
        self._layout = layout
        return layout

    def read(self, data) -> Optional[Tuple[int, Tuple[str, ...], tuple, tuple, tuple]]:
        """Return (stamp [ns], names, position, velocity, effort) of one message, or None."""
        if self._layout is not None and len(data) >= self._struct.size:
            v = self._struct.unpack_from(data)
            if self._constant(v) != self._expected:
                v = None
        else:
            v = None
        if v is None:
            if self._learn(data) is None:
                return None
            v = self._struct.unpack_from(data)
        k = self._sec
        p, q, e = self._arrays
        return v[k] * NS + v[k + 1], self._layout.names, v[p], v[q], v[e]


class JointStateWriter:
    """Encode single JointState messages of one name list and array lengths."""

    def __init__(self, names: Sequence[str], n_position: int, n_velocity: int,
                 n_effort: int, frame_id: str = ''):
        """Fix the layout (see :func:`joint_state_layout`) as one struct of the message."""
        self.layout = joint_state_layout(names, n_position, n_velocity, n_effort, frame_id)
        tpl, (kp, kv, ke), (op, ov, oe) = (self.layout.template.tobytes(),
                                           self.layout.counts, self.layout.offsets)
        # constant, stamp, constant, position, constant, velocity, constant, effort,
        # constant (the padding written as the template's zeros; a run may be empty)
        self._runs = (tpl[:4], tpl[12:op], tpl[op + 8 * kp:ov], tpl[ov + 8 * kv:oe],
                      tpl[oe + 8 * ke:])
        self._struct = struct.Struct('<4siI{}s{}d{}s{}d{}s{}d{}s'.format(
            len(self._runs[1]), kp, len(self._runs[2]), kv, len(self._runs[3]), ke,
            len(self._runs[4])))

    def write(self, stamp_ns: int, position: Sequence[float], velocity: Sequence[float],
              effort: Sequence[float]) -> bytes:
        """Return the serialized message (stamp [ns]; arrays of the layout's lengths)."""
        sec, nsec = divmod(stamp_ns, NS)
        if not -2 ** 31 <= sec < 2 ** 31:
            raise ValueError('stamp outside builtin_interfaces/Time (int32 seconds)')
        c0, c1, c2, c3, c4 = self._runs
        return self._struct.pack(c0, sec, nsec, c1, *position, c2, *velocity, c3, *effort, c4)


def float64_message(value: float) -> bytes:
    """Return one serialized std_msgs/Float64."""
    return ENCAPSULATION + _F64.pack(value)


def float64_value(data) -> Optional[float]:
    """Return the data of one serialized std_msgs/Float64 (None: not plain CDR_LE)."""
    if len(data) < FLOAT64_SIZE or data[:2] != ENCAPSULATION[:2]:
        return None
    return _F64.unpack_from(data, FLOAT64_DATA)[0]
