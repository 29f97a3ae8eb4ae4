"""rosbag2-compatible MCAP bags: write them as rosbag2 does, read any of them robustly.

Writing (:class:`BagWriter`) produces what ``ros2 bag record -s mcap`` produces on Jazzy:
a folder with ``metadata.yaml`` (rosbag2 format version 9) and ``<name>_0.mcap`` with
profile ``ros2``, schemas in ``ros2msg`` encoding, CDR messages, each channel's
metadata holding ``offered_qos_profiles`` (the YAML string rosbag2 stores there), and a
``rosbag2`` metadata record carrying the serialized bag metadata. mcap-ros2-support's
own writer leaves the QoS profiles and ``metadata.yaml`` out, so this module uses the
``mcap`` writer with mcap-ros2-support's CDR encoders.

Reading (:class:`BagReader`) takes a bag folder or a lone ``.mcap`` file (written by
rosbag2, by the ``rosbags`` library, or by this module), streams it in file order with
bounded memory, and never raises on a damaged file: a truncated or corrupt file yields
what could be read and a warning; times that go backwards are counted.
"""

from dataclasses import dataclass, field
import glob
import os
from typing import Callable, Dict, Iterator, List, Optional, Tuple

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer as McapWriter
from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic
import yaml

_TIME = 'int32 sec\nuint32 nanosec\n'
_HEADER = 'builtin_interfaces/Time stamp\nstring frame_id\n'
_SEP = '=' * 80 + '\n'

# ros2msg definitions as rosbag2 stores them: the type, then each dependency.
MSGDEFS = {
    'std_msgs/msg/Float64': 'float64 data\n',
    'sensor_msgs/msg/JointState': (
        'std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n'
        'float64[] effort\n' + _SEP + 'MSG: std_msgs/Header\n' + _HEADER + _SEP +
        'MSG: builtin_interfaces/Time\n' + _TIME),
    'rosgraph_msgs/msg/Clock': ('builtin_interfaces/Time clock\n' + _SEP +
                                'MSG: builtin_interfaces/Time\n' + _TIME),
}

# The QoS the nodes offer: best effort, volatile, keep last (rosbag2's v9 field names).
_INF = {'sec': 2147483647, 'nsec': 4294967295}
SENSOR_QOS_PROFILE = {
    'history': 'keep_last', 'depth': 1000, 'reliability': 'best_effort',
    'durability': 'volatile', 'deadline': dict(_INF), 'lifespan': dict(_INF),
    'liveliness': 'automatic', 'liveliness_lease_duration': dict(_INF),
    'avoid_ros_namespace_conventions': False,
}
# rosbag2's v8 encoding of the same profile (enum values), used in MCAP channel metadata
_QOS_ENUMS = {'keep_last': 1, 'best_effort': 2, 'volatile': 2, 'automatic': 1}


class _PlainDumper(yaml.SafeDumper):
    """YAML without anchors and aliases, as rosbag2 writes it."""

    def ignore_aliases(self, data):
        """Never write an alias."""
        return True


def _dump(data) -> str:
    return yaml.dump(data, Dumper=_PlainDumper, sort_keys=False)


def _qos_v8(profile: dict) -> str:
    d = {k: _QOS_ENUMS.get(v, v) if isinstance(v, str) else v for k, v in profile.items()}
    return _dump([d])


def header(stamp_ns: int, frame_id: str = '') -> dict:
    """Return a std_msgs/Header as the dict the encoders take."""
    return {'stamp': {'sec': stamp_ns // 1_000_000_000, 'nanosec': stamp_ns % 1_000_000_000},
            'frame_id': frame_id}


def joint_state(stamp_ns: int, name: str, position=(), velocity=(), effort=()) -> dict:
    """Return a sensor_msgs/JointState dict for one joint."""
    return {'header': header(stamp_ns), 'name': [name], 'position': list(position),
            'velocity': list(velocity), 'effort': list(effort)}


class BagWriter:
    """Write a rosbag2 bag folder (metadata.yaml + one MCAP file); a context manager.

    ``write(topic, msgtype, message_dict, log_time_ns)``; topics are registered on
    first use with the QoS profile given (default: the nodes' sensor QoS).
    ``custom_data`` (str -> str) goes into metadata.yaml's custom_data.
    """

    def __init__(self, folder: str, custom_data: Optional[Dict[str, str]] = None):
        """Create the folder (it must not exist, as with ``ros2 bag record -o``)."""
        if os.path.exists(folder):
            raise ValueError(f'bag: {folder} exists already; choose a new folder')
        os.makedirs(folder)
        self.folder = folder
        self.file = os.path.basename(os.path.normpath(folder)) + '_0.mcap'
        self._f = open(os.path.join(folder, self.file), 'wb')
        # small chunks: a damaged or truncated file loses little (rosbag2 uses 768 KiB)
        self._w = McapWriter(self._f, compression=CompressionType.ZSTD, chunk_size=128 * 1024)
        self._w.start(profile='ros2', library='dcmotor_observer')
        self._schemas: Dict[str, int] = {}
        self._encoders: Dict[str, Callable] = {}
        self._channels: Dict[str, int] = {}
        self._types: Dict[str, str] = {}
        self._counts: Dict[str, int] = {}
        self._t0: Optional[int] = None
        self._t1: Optional[int] = None
        self.custom_data = dict(custom_data or {})

    def _channel(self, topic: str, msgtype: str, qos: dict) -> int:
        if topic in self._channels:
            if self._types[topic] != msgtype:
                raise ValueError(f'bag: topic {topic} is {self._types[topic]}, not {msgtype}')
            return self._channels[topic]
        if msgtype not in self._schemas:
            text = MSGDEFS[msgtype]
            self._schemas[msgtype] = self._w.register_schema(msgtype, 'ros2msg', text.encode())
            self._encoders[msgtype] = serialize_dynamic(msgtype, text)[msgtype]
        cid = self._w.register_channel(topic, 'cdr', self._schemas[msgtype],
                                       metadata={'offered_qos_profiles': _qos_v8(qos)})
        self._channels[topic], self._types[topic], self._counts[topic] = cid, msgtype, 0
        return cid

    def write(self, topic: str, msgtype: str, message: dict, log_time_ns: int,
              qos: dict = SENSOR_QOS_PROFILE) -> None:
        """Serialise one message (a dict of fields) to CDR and write it."""
        cid = self._channel(topic, msgtype, qos)
        data = self._encoders[msgtype](message)
        self._w.add_message(cid, log_time=int(log_time_ns), publish_time=int(log_time_ns),
                            data=data, sequence=self._counts[topic])
        self._counts[topic] += 1
        self._t0 = log_time_ns if self._t0 is None else min(self._t0, log_time_ns)
        self._t1 = log_time_ns if self._t1 is None else max(self._t1, log_time_ns)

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
                                    'offered_qos_profiles': [dict(SENSOR_QOS_PROFILE)],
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
        """Finish the MCAP file and write metadata.yaml."""
        meta = self.metadata()
        self._w.add_metadata('rosbag2', {'serialized_metadata': _dump(meta)})
        if self.custom_data:  # also inside the .mcap, so a lone file keeps it
            self._w.add_metadata('dcmotor_observer', self.custom_data)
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


@dataclass
class BagMessage:
    """One message: topic, ROS type, log time [ns], raw CDR bytes, and its decoder."""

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
    """What reading found: messages per topic, warnings (damage, disorder), types."""

    counts: Dict[str, int] = field(default_factory=dict)
    types: Dict[str, str] = field(default_factory=dict)
    warnings: List[str] = field(default_factory=list)
    backwards: int = 0
    custom_data: Dict[str, str] = field(default_factory=dict)
    start_ns: Optional[int] = None
    end_ns: Optional[int] = None


def bag_layout(path: str) -> Tuple[List[str], Dict[str, str]]:
    """Return a bag's MCAP files and the custom_data of its metadata.yaml.

    The files are those metadata.yaml lists, else every *.mcap of the folder; a lone
    .mcap file is its own bag.
    """
    if os.path.isfile(path):
        return [path], {}
    if not os.path.isdir(path):
        raise ValueError(f'bag: {path} is neither a bag folder nor an .mcap file')
    meta = os.path.join(path, 'metadata.yaml')
    custom: Dict[str, str] = {}
    if os.path.exists(meta):
        try:
            with open(meta, encoding='utf-8') as f:
                info = (yaml.safe_load(f) or {}).get('rosbag2_bagfile_information', {})
        except yaml.YAMLError:
            info = {}  # a damaged metadata.yaml: fall back to the files themselves
        if info.get('storage_identifier', 'mcap') != 'mcap':
            raise ValueError(f'bag: {path} uses storage {info.get("storage_identifier")!r}; '
                             'only mcap is read')
        custom = dict(info.get('custom_data') or {})
        files = [os.path.join(path, p) for p in info.get('relative_file_paths', [])]
        existing = [p for p in files if os.path.exists(p)]
        if existing:
            return existing, custom
    files = sorted(glob.glob(os.path.join(path, '*.mcap')))
    if not files:
        raise ValueError(f'bag: {path} holds no .mcap file')
    return files, custom


class BagReader:
    """Stream the messages of a bag in file order (bounded memory), reporting damage.

    ``messages(topics)`` yields :class:`BagMessage` for the topics asked (all if None);
    ``report`` says afterwards what was read and what went wrong.
    """

    def __init__(self, path: str):
        """Open a bag folder or a lone .mcap file."""
        self.path = path
        self.files, custom = bag_layout(path)
        self.report = ReadReport(custom_data=custom)
        self.size = sum(os.path.getsize(f) for f in self.files)

    def messages(self, topics: Optional[List[str]] = None,
                 progress: Optional[Callable[[int, int], None]] = None
                 ) -> Iterator[BagMessage]:
        """Yield messages of the asked topics; a damaged file ends with a warning."""
        wanted = None if topics is None else set(topics)
        done_bytes = 0
        last = None
        for path in self.files:
            schemas: Dict[int, Schema] = {}
            channels: Dict[int, Channel] = {}
            decoders: Dict[int, Callable] = {}
            n = 0
            try:
                with open(path, 'rb') as f:
                    for record in StreamReader(f, validate_crcs=True).records:
                        if isinstance(record, Schema):
                            schemas[record.id] = record
                        elif isinstance(record, Channel):
                            channels[record.id] = record
                            sch = schemas.get(record.schema_id)
                            if sch is not None:
                                self.report.types[record.topic] = sch.name
                        elif isinstance(record, Message):
                            ch = channels.get(record.channel_id)
                            if ch is None or (wanted is not None and ch.topic not in wanted):
                                continue
                            dec = decoders.get(ch.id)
                            if dec is None:
                                dec = decoders[ch.id] = self._decoder(schemas.get(ch.schema_id))
                            if last is not None and record.log_time < last:
                                self.report.backwards += 1
                            last = record.log_time
                            r = self.report
                            r.counts[ch.topic] = r.counts.get(ch.topic, 0) + 1
                            r.start_ns = record.log_time if r.start_ns is None else \
                                min(r.start_ns, record.log_time)
                            r.end_ns = record.log_time if r.end_ns is None else \
                                max(r.end_ns, record.log_time)
                            n += 1
                            if progress is not None and n % 4096 == 0:
                                progress(done_bytes + f.tell(), self.size)
                            yield BagMessage(ch.topic, self.report.types.get(ch.topic, '?'),
                                             record.log_time, record.data, dec)
                        elif type(record).__name__ == 'Metadata':
                            if record.name == 'dcmotor_observer':
                                self.report.custom_data.update(record.metadata)
            except (McapError, EOFError, ValueError, OSError, KeyError, IndexError) as e:
                self.report.warnings.append(
                    f'{os.path.basename(path)}: damaged or truncated after {n} messages '
                    f'({type(e).__name__}: {e}); the messages before it are used')
            except Exception as e:  # any other decoding failure of a corrupt file
                self.report.warnings.append(
                    f'{os.path.basename(path)}: unreadable after {n} messages '
                    f'({type(e).__name__}: {e}); the messages before it are used')
            done_bytes += os.path.getsize(path)
        if self.report.backwards:
            self.report.warnings.append(
                f'{self.report.backwards} messages have a log time before the previous one '
                '(unsorted bag); they are used in file order')
        if progress is not None:
            progress(self.size, self.size)

    def topics(self) -> Dict[str, str]:
        """Return {topic: type} from the files' summaries (a damaged file: by reading it)."""
        damaged = False
        for path in self.files:
            summary = None
            try:
                with open(path, 'rb') as f:
                    reader = make_reader(f)
                    summary = reader.get_summary()
                    if summary is not None:
                        for ch in summary.channels.values():
                            sch = summary.schemas.get(ch.schema_id)
                            self.report.types[ch.topic] = sch.name if sch else '?'
                        for m in reader.iter_metadata():
                            if m.name == 'dcmotor_observer':
                                self.report.custom_data.update(m.metadata)
            except Exception:  # no usable summary: a truncated or corrupt file
                summary = None
            damaged = damaged or summary is None
        if damaged:  # learn the channels by reading through; the real pass warns
            for _ in self.messages(topics=[]):
                pass
            self.report.warnings.clear()
            self.report.backwards = 0
        return dict(self.report.types)

    @staticmethod
    def _decoder(schema: Optional[Schema]) -> Callable:
        if schema is None or schema.encoding != 'ros2msg':
            def fail(data):
                raise ValueError('no ros2msg schema for this channel')
            return fail
        return generate_dynamic(schema.name, schema.data.decode())[schema.name]
