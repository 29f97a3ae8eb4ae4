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
indexes are assembled in :mod:`.mcap_write` so that whole batches can go in at once.

Reading (:class:`BagReader`) takes a bag folder or a lone ``.mcap`` file (written by
rosbag2, by the ``rosbags`` library, or by this module; also rosbag2's zstd file and
message compression), yields messages in log-time order with bounded memory, and never
raises on a damaged file: a truncated or corrupt file yields what could be read and a
warning. :meth:`BagReader.columns` reads Float64 and JointState topics as numpy blocks,
decoding whole chunks at once.

This module is the public face: the message types, their definitions and QoS, the one
use of mcap-ros2-support (serialising, decoding) and the two classes. Their parts:
:mod:`.mcap_write` (the MCAP file written), :mod:`.mcap_read` (messages in log-time order,
damage), :mod:`.column_read` and :mod:`.columns` (numpy blocks), over
:mod:`.mcap_records` (record layouts, summary, chunks) and :mod:`.folder` (the folder).
"""

import os
import shutil
import tempfile
from typing import Callable, Dict, List, Optional
import weakref

from mcap.records import Channel
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import yaml
import zstandard

from . import cdr
from .column_read import _ColumnReading
from .columns import ColumnBlock, TopicColumns
from .folder import bag_info, compressed_error, copy_sqlite3
# _FileOrder: also bag._FileOrder, as before the split
from .mcap_read import _File, _FileOrder, BagMessage, ReadReport  # noqa: F401
from .mcap_write import _column_rows, _McapFile

__all__ = ['BagMessage', 'BagReader', 'BagWriter', 'COLUMN_BUFFER_BYTES', 'CONFIG_KEY',
           'ColumnBlock', 'FLOAT64', 'JOINT_STATE', 'MSGDEFS', 'REORDER_BYTES',
           'REORDER_WINDOW', 'ReadReport', 'SENSOR_QOS_PROFILE', 'TopicColumns', 'header',
           'joint_state']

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
        lt, rows = _column_rows(topic, msgtype, log_time_ns, data, stamp_ns, names, position,
                                velocity, effort, frame_id)
        n = len(lt)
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


class BagReader(_ColumnReading):
    """Read the messages of a bag in log-time order (bounded memory), reporting damage.

    ``messages(topics)`` yields :class:`BagMessage` for the topics asked (all if None);
    ``columns(topics)`` yields Float64/JointState topics as numpy blocks; ``report`` says
    afterwards what was read and what went wrong. rosbag2's compressed bags are read too:
    file compression (``*.mcap.zstd``: decompressed once into a temporary file, removed
    when the reader is garbage-collected) and message compression (each message's data a
    zstd frame: decompressed as it is read). ``reorder_window`` (messages) and
    ``reorder_bytes`` bound the buffer that sorts a file without index. The reading is
    :class:`~.mcap_read._MessageReading`'s and :class:`~.column_read._ColumnReading`'s.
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

    def _decoder(self, fi: _File, ch: Channel) -> Callable:
        """Return a channel's decoder (mcap_ros2's); one that raises if there is none."""
        dec = fi.decoders.get(ch.id)
        if dec is None:
            sch = fi.schemas.get(ch.schema_id)
            if fi.factory is None:
                fi.factory = DecoderFactory()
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
