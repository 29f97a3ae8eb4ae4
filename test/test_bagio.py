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

"""Bag input/output: log-time order, damage, rosbag2 compression, QoS, columns, write_columns.

The fixtures in test/data/ were made on a machine with the real ROS 2 Jazzy tools:
two rclpy processes published std_msgs/Float64 on /armature_current and a 2-joint
sensor_msgs/JointState (frame_id 'base', position, velocity, effort) on /joint_states at
400 Hz for 0.8 s, recorded with ``ros2 bag record -s mcap -o ros2_record /armature_current
/joint_states`` (rosbag2 stores messages as they arrive: 10 of its 496 messages are stored
after one with a later log time); then ``ros2 bag convert -i ros2_record -o conv.yaml`` with
two output bags, ``ros2_file_zstd`` (compression_mode: file, compression_format: zstd) and
``ros2_message_zstd`` (compression_mode: message, compression_format: zstd,
compression_queue_size: 0 -- the default queue of 1 drops messages).
"""

import os
from pathlib import Path
import shutil
import subprocess
import sys

from hypothesis import given, settings, strategies as st
from mcap.reader import make_reader
from mcap.writer import IndexType, Writer as McapWriter
import numpy as np
import pytest
import yaml

from conftest import ROOT
from dcmotor_observer.io import bag as bagmod, cdr
from dcmotor_observer.io.bag import BagReader, BagWriter, FLOAT64, JOINT_STATE, joint_state, \
    SENSOR_QOS_PROFILE

DATA = os.path.join(ROOT, 'test', 'data')
REAL = os.path.join(DATA, 'ros2_record')
FILE_ZSTD = os.path.join(DATA, 'ros2_file_zstd')
MESSAGE_ZSTD = os.path.join(DATA, 'ros2_message_zstd')
REAL_TOPICS = {'/armature_current': FLOAT64, '/joint_states': JOINT_STATE}
START = 1_700_000_000_000_000_000
MS = 1_000_000
INF = {'sec': 9223372036, 'nsec': 854775807}


def _raw(path):
    """Return [(topic, log time, data)] of an MCAP file in file order (mcap's reader)."""
    with open(path, 'rb') as f:
        return [(ch.topic, m.log_time, m.data)
                for _, ch, m in make_reader(f).iter_messages(log_time_order=False)]


def _mcap(folder):
    return next(str(p) for p in Path(folder).glob('*.mcap'))


def _read(path, topics=None, **kw):
    r = BagReader(str(path), **kw)
    return r, [(m.topic, m.log_time, m.data) for m in r.messages(topics)]


def _backwards(log_times):
    """Messages with a log time before that of a message stored before them."""
    top, n = None, 0
    for t in log_times:
        if top is not None and t < top:
            n += 1
        top = t if top is None else max(top, t)
    return n


def _sorted(msgs):
    return all(a[1] <= b[1] for a, b in zip(msgs, msgs[1:]))


def _unsorted_bag(path, n=200, chunk_size=2048):
    """A bag whose /late topic is written 3 ms behind the others (as a recorder would)."""
    with BagWriter(str(path), chunk_size=chunk_size) as w:
        for k in range(n):
            ns = START + k * MS
            w.write('/a', FLOAT64, {'data': float(k)}, ns)
            w.write('/b', FLOAT64, {'data': -float(k)}, ns)  # tie with /a: file order
            if k >= 3:
                w.write('/late', JOINT_STATE,
                        joint_state(ns - 3 * MS, 'j', [k * 0.5], [1.0], [2.0]), ns - 3 * MS)
    return str(path)


def _rewrite(src, dst, index_types=IndexType.ALL, chunk_size=4096, use_chunking=True):
    """Copy an MCAP file's schemas, channels and messages (file order) with mcap's writer."""
    with open(src, 'rb') as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        msgs = list(reader.iter_messages(log_time_order=False))
    with open(dst, 'wb') as f:
        w = McapWriter(f, index_types=index_types, chunk_size=chunk_size,
                       use_chunking=use_chunking)
        w.start(profile='ros2', library='test')
        sids = {sid: w.register_schema(s.name, s.encoding, s.data)
                for sid, s in summary.schemas.items()}
        cids = {cid: w.register_channel(c.topic, c.message_encoding, sids[c.schema_id],
                                        c.metadata) for cid, c in summary.channels.items()}
        for _, ch, m in msgs:
            w.add_message(cids[ch.id], m.log_time, m.data, m.publish_time, m.sequence)
        w.finish()
    return str(dst)


# ------------------------------------------------------------------ 1. log-time order


def test_messages_come_in_log_time_order_with_ties_in_file_order(tmp_path):
    path = _unsorted_bag(tmp_path / 'unsorted')
    stored = _raw(_mcap(path))
    assert not _sorted(stored)  # the file holds them as written
    r, msgs = _read(path)
    assert _sorted(msgs)
    assert sorted(msgs, key=lambda m: m[1]) == msgs
    assert len(msgs) == len(stored) and set(msgs) == set(stored)
    # equal log times keep the file order: /a before /b at every step
    ties = [m[0] for m in msgs if m[0] in ('/a', '/b')]
    assert ties == ['/a', '/b'] * 200
    assert r.report.backwards == _backwards([m[1] for m in stored]) > 0
    assert any('log-time order' in w for w in r.report.warnings)
    assert r.report.methods == {'unsorted_0.mcap': 'index'}
    # the topic filter: only /late (it is in order by itself)
    r2, late = _read(path, ['/late'])
    assert [m[0] for m in late] == ['/late'] * 197 and r2.report.backwards == 0


def test_a_real_rosbag2_recording_is_yielded_in_log_time_order():
    stored = _raw(_mcap(REAL))
    assert _backwards([m[1] for m in stored]) == 10  # what ros2 bag record wrote
    r, msgs = _read(REAL)
    assert _sorted(msgs) and sorted(msgs) == sorted(stored)
    assert r.report.backwards == 10 and r.report.counts == {'/armature_current': 291,
                                                            '/joint_states': 205}
    m = next(m for m in BagReader(REAL).messages(['/joint_states']))
    d = m.decode()
    assert list(d.name) == ['motor_joint', 'load_joint'] and d.header.frame_id == 'base'
    assert len(d.effort) == 2


def test_the_files_of_a_split_bag_are_merged_by_log_time(tmp_path):
    split = tmp_path / 'split'
    split.mkdir()
    for i, first in enumerate((0, 150)):  # the second file overlaps the first by 50 ms
        with BagWriter(str(tmp_path / f'part{i}'), chunk_size=1024) as w:
            for k in range(first, first + 200):
                w.write('/a', FLOAT64, {'data': k * 1.0}, START + k * MS)
                w.write('/j', JOINT_STATE, joint_state(START + k * MS, 'm', [k * 1.0]),
                        START + k * MS + 1)
        shutil.copy(_mcap(tmp_path / f'part{i}'), split / f'split_{i}.mcap')
    (split / 'metadata.yaml').write_text(yaml.safe_dump({'rosbag2_bagfile_information': {
        'version': 9, 'storage_identifier': 'mcap',
        'relative_file_paths': ['split_0.mcap', 'split_1.mcap']}}))
    stored = _raw(split / 'split_0.mcap') + _raw(split / 'split_1.mcap')
    r, msgs = _read(split)
    assert len(msgs) == 800 and _sorted(msgs) and sorted(msgs) == sorted(stored)
    assert r.report.backwards == _backwards([m[1] for m in stored]) == 99
    assert r.report.methods == {'split_0.mcap': 'index', 'split_1.mcap': 'index'}
    c = _equal_columns(split, {'/a': FLOAT64, '/j': JOINT_STATE}, 64)
    assert c.report.fast_path and c.report.backwards == 99


@settings(max_examples=80, deadline=None)
@given(times=st.lists(st.integers(0, 40), min_size=1, max_size=80),
       sizes=st.lists(st.integers(1, 9), min_size=1, max_size=9), cut=st.integers(0, 80),
       rnd=st.randoms(use_true_random=False))
def test_the_disorder_count_is_that_of_the_file_order(times, sizes, cut, rnd):
    """Chunks decoded in any order (two files) are counted as stored."""
    units, p, i = [], 0, 0
    while p < len(times):
        units.append(times[p:p + sizes[i % len(sizes)]])
        p += sizes[i % len(sizes)]
        i += 1
    cut = min(cut, len(units))
    files = [units[:cut], units[cut:]]
    o = bagmod._FileOrder()
    o.expect(0, list(range(len(files[0]))))
    o.stream(1)
    todo = [(0, j) for j in range(len(files[0]))]
    rnd.shuffle(todo)
    for j, u in enumerate(files[1]):  # the streamed file: in order, before file 0 is done
        o.add(1, j, u)
    for k, j in todo:
        o.add(k, j, files[k][j])
    o.done(0)
    o.done(1)
    assert o.count == _backwards(times)


def test_a_file_without_index_is_sorted_through_a_bounded_reorder_buffer(tmp_path):
    src = _mcap(_unsorted_bag(tmp_path / 'unsorted'))
    lone = _rewrite(src, tmp_path / 'noindex.mcap', index_types=IndexType.NONE)
    r, msgs = _read(lone)
    assert r.report.methods['noindex.mcap'].startswith('stream')
    assert _sorted(msgs) and len(msgs) == 597 and r.report.late == 0
    assert r.report.backwards == _backwards([m[1] for m in _raw(src)])
    # a buffer smaller than the disorder: late messages come out of order, counted
    r2, msgs2 = _read(lone, reorder_window=2)
    assert sorted(msgs2) == sorted(msgs) and not _sorted(msgs2)
    assert r2.report.late > 0
    assert any(f'{r2.report.late} messages arrived later than the reorder buffer' in w
               for w in r2.report.warnings)


def test_unchunked_file_is_streamed_in_order(tmp_path):
    src = _mcap(_unsorted_bag(tmp_path / 'unsorted'))
    lone = _rewrite(src, tmp_path / 'flat.mcap', use_chunking=False)
    r, msgs = _read(lone)
    assert r.report.methods['flat.mcap'].startswith('stream')
    assert _sorted(msgs) and sorted(msgs) == sorted(_raw(src))


def test_truncated_file_yields_its_readable_part_in_order(tmp_path):
    src = _mcap(_unsorted_bag(tmp_path / 'unsorted', n=400))
    data = open(src, 'rb').read()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:len(data) // 2])
    r, msgs = _read(cut)
    assert 0 < len(msgs) < 1197 and _sorted(msgs)
    assert 'damaged or truncated' in r.report.warnings[0]
    assert set(msgs) <= set(_raw(src))
    assert BagReader(str(cut)).topics() == {'/a': FLOAT64, '/b': FLOAT64, '/late': JOINT_STATE}


def test_a_corrupt_chunk_is_skipped_and_the_rest_of_the_file_read(tmp_path):
    path = _unsorted_bag(tmp_path / 'unsorted', n=400)
    f = _mcap(path)
    with open(f, 'rb') as h:
        chunks = make_reader(h).get_summary().chunk_indexes
    data = bytearray(open(f, 'rb').read())
    bad = chunks[len(chunks) // 2]
    mid = bad.chunk_start_offset + bad.chunk_length // 2
    data[mid:mid + 16] = bytes(16)  # inside the chunk's compressed records
    open(f, 'wb').write(bytes(data))
    r, msgs = _read(path)
    assert r.report.warnings and 'damaged chunk' in r.report.warnings[0]
    assert 0 < len(msgs) < 1197 and _sorted(msgs)
    assert msgs[-1][1] == START + 399 * MS  # the chunks after the damage are read
    # columns() skips the same chunk
    blocks = list(BagReader(path).columns({'/a': FLOAT64, '/late': JOINT_STATE}))
    assert sum(len(b) for b in blocks) == sum(m[0] != '/b' for m in msgs)


def test_a_damaged_schema_copy_in_a_chunk_leaves_the_summarys_in_use(tmp_path):
    dst = tmp_path / 'schema'
    shutil.copytree(REAL, dst)
    f = dst / 'ros2_record_0.mcap'
    data = bytearray(f.read_bytes())
    at = data.index(b'MSG: std_msgs/Header')  # the first copy: inside the (uncompressed) chunk
    assert at < len(data) // 2
    data[at] = 0xff  # no longer UTF-8
    f.write_bytes(bytes(data))
    r = BagReader(str(dst))
    msgs = list(r.messages())
    assert len(msgs) == 496 and all(m.decode() is not None for m in msgs)
    _equal_columns(dst, REAL_TOPICS)
    # a channel record whose topic is no longer UTF-8: skipped, the chunk's messages kept
    at = data.index(b'/joint_states')
    data[at + 1] = 0xff
    f.write_bytes(bytes(data))
    r = BagReader(str(dst))
    assert len(list(r.messages())) == 496
    assert any('damaged channel record' in w for w in r.report.warnings)


def test_random_damage_never_raises(tmp_path):
    path = _unsorted_bag(tmp_path / 'unsorted', n=300)
    f = _mcap(path)
    good = open(f, 'rb').read()
    rng = np.random.default_rng(1)
    for size in [64] * 10 + [8] * 30:
        data = bytearray(good)
        at = int(rng.integers(0, len(data) - size))
        data[at:at + size] = rng.integers(0, 256, size, dtype=np.uint8).tobytes()
        open(f, 'wb').write(bytes(data))
        r = BagReader(path)
        n = sum(1 for m in r.messages(['/a']))
        assert n <= 300
        c = BagReader(path)
        assert sum(len(b) for b in c.columns({'/a': FLOAT64})) == n  # the same chunks lost


# ------------------------------------------------------------------ 2. compressed bags


@pytest.mark.parametrize('bag, compression', [(FILE_ZSTD, 'file zstd'),
                                              (MESSAGE_ZSTD, 'message zstd')])
def test_rosbag2_compressed_bags_read_like_the_original(bag, compression):
    _, original = _read(REAL)
    r, msgs = _read(bag)
    assert r.report.compression == compression
    assert sorted(msgs) == sorted(original) and _sorted(msgs)
    assert r.topics() == REAL_TOPICS
    _equal_columns(bag, REAL_TOPICS, 64)


def test_a_lone_zstd_file_is_read(tmp_path):
    lone = tmp_path / 'x.mcap.zstd'
    shutil.copy(os.path.join(FILE_ZSTD, 'ros2_file_zstd_0.mcap.zstd'), lone)
    r, msgs = _read(lone)
    assert len(msgs) == 496 and r.report.compression == 'file zstd'
    assert not any('damaged' in w for w in r.report.warnings)


def test_a_truncated_zstd_file_gives_what_decompressed(tmp_path):
    import zstandard
    path = str(tmp_path / 'big')
    t_ns = START + np.arange(30000, dtype=np.int64) * MS
    with BagWriter(path) as w:
        w.write_columns('/v', FLOAT64, t_ns, data=np.sin(t_ns * 1e-9))
    z = tmp_path / 'big.mcap.zstd'  # as ros2 bag convert's file compression writes it
    z.write_bytes(zstandard.ZstdCompressor().compress(open(_mcap(path), 'rb').read()))
    r, msgs = _read(z)
    assert len(msgs) == 30000 and not any('damaged' in w for w in r.report.warnings)
    z.write_bytes(z.read_bytes()[:int(z.stat().st_size * 0.6)])
    r, msgs = _read(z)
    assert 0 < len(msgs) < 30000 and _sorted(msgs)
    assert 'zstd file is damaged or truncated' in r.report.warnings[0]
    assert 'damaged or truncated after' in r.report.warnings[1]


@pytest.mark.parametrize('mode, fmt', [('file', 'lz4'), ('storage', 'zstd')])
def test_an_unknown_compression_is_a_clear_error(tmp_path, mode, fmt):
    dst = tmp_path / 'odd'
    shutil.copytree(FILE_ZSTD, dst)
    meta = dst / 'metadata.yaml'
    text = meta.read_text().replace('compression_format: zstd', f'compression_format: {fmt}')
    meta.write_text(text.replace('compression_mode: FILE', f'compression_mode: {mode}'))
    with pytest.raises(ValueError) as e:
        BagReader(str(dst))
    assert f'compressed bag (mode {mode}, format {fmt})' in str(e.value)
    assert 'ros2 bag convert' in str(e.value) and str(dst) in str(e.value)


# ------------------------------------------------------------------ 3. QoS


def _channel_qos(folder):
    with open(_mcap(folder), 'rb') as f:
        s = make_reader(f).get_summary()
    return {c.topic: yaml.safe_load(c.metadata['offered_qos_profiles'])
            for c in s.channels.values()}


def _meta_qos(folder):
    with open(os.path.join(folder, 'metadata.yaml')) as f:
        info = yaml.safe_load(f)['rosbag2_bagfile_information']
    return {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
            for t in info['topics_with_message_count']}


def test_qos_profiles_are_written_as_jazzy_rosbag2_writes_them(tmp_path):
    path = _unsorted_bag(tmp_path / 'ours', n=5)
    real_channel, real_meta = _channel_qos(REAL), _meta_qos(REAL)
    ours_channel, ours_meta = _channel_qos(path), _meta_qos(path)
    real = real_channel['/joint_states'][0]
    for profiles in list(ours_channel.values()) + list(ours_meta.values()):
        (p,) = profiles
        assert list(p) == list(real)  # the same fields in the same order
        for k in ('deadline', 'lifespan', 'liveliness_lease_duration'):
            assert p[k] == real[k] == INF
        for k in ('history', 'reliability', 'durability', 'liveliness'):
            assert isinstance(p[k], str) and isinstance(real[k], str)  # v9 policy names
        assert p['depth'] == 1000 and p['reliability'] == 'best_effort'
    assert real_meta['/joint_states'][0]['deadline'] == INF
    from rosbags.highlevel import AnyReader
    with AnyReader([Path(path)]) as r:
        for c in r.connections:
            q = c.ext.offered_qos_profiles[0]
            assert (q.deadline.sec, q.deadline.nsec) == (INF['sec'], INF['nsec'])
            assert q.depth == 1000 and q.reliability.name == 'BEST_EFFORT'


def test_the_qos_given_per_topic_is_what_metadata_yaml_holds(tmp_path):
    reliable = dict(SENSOR_QOS_PROFILE, reliability='reliable', depth=10)
    with BagWriter(str(tmp_path / 'q')) as w:
        w.write('/x', FLOAT64, {'data': 1.0}, START, qos=reliable)
        w.write('/y', FLOAT64, {'data': 1.0}, START)
    meta, channel = _meta_qos(str(tmp_path / 'q')), _channel_qos(str(tmp_path / 'q'))
    assert meta['/x'] == channel['/x'] == [reliable]
    assert meta['/y'] == channel['/y'] == [SENSOR_QOS_PROFILE]


# ------------------------------------------------------------------ 4. public APIs


def test_private_mcap_apis_are_used_in_one_place_only():
    src = open(bagmod.__file__).read()
    assert src.count('mcap_ros2._dynamic') == 1  # the CDR serializer (no public one)
    assert "__name__ == 'Metadata'" not in src and 'generate_dynamic' not in src
    assert 'from mcap_ros2.decoder import DecoderFactory' in src


# ------------------------------------------------------------------ 5. columns


def _equal_columns(path, topics, block=100_000, **kw):
    """columns() equals messages() + decode(), value for value and in the same order."""
    ref = {t: [] for t in topics}
    order = []
    r1 = BagReader(str(path), **kw)
    for m in r1.messages(list(topics)):
        ref[m.topic].append((len(order), m.log_time, m.decode()))
        order.append(m.topic)
    r = BagReader(str(path), **kw)
    got = {t: [] for t in topics}
    seen = []
    for b in r.columns(topics, block):
        assert 0 < len(b) <= block
        assert set(b.topics) == set(topics)
        seqs = []
        for t, c in b.topics.items():
            assert c.log_time.dtype == np.int64 and c.seq.dtype == np.int64
            assert np.all((c.seq >= b.start_seq) & (c.seq < b.end_seq))
            seqs.append(c.seq)
            got[t] += [(c, i) for i in range(len(c))]
            if topics[t] == JOINT_STATE and len(c):
                assert c.position.shape == (len(c), c.position.shape[1])
        s = np.sort(np.concatenate(seqs))
        assert np.array_equal(s, np.arange(b.start_seq, b.end_seq))  # blocks are contiguous
        seen.append((b.start_seq, b.end_seq))
    assert [a for a, _ in seen] == [0] + [e for _, e in seen[:-1]]
    for t, ty in topics.items():
        assert len(got[t]) == len(ref[t]), t
        for (seq, lt, d), (c, i) in zip(ref[t], got[t]):
            assert (c.seq[i], c.log_time[i]) == (seq, lt)
            if ty == FLOAT64:
                assert np.array_equal(c.data[i], d.data, equal_nan=True)
            else:
                assert c.names == tuple(d.name) and c.frame_id == d.header.frame_id
                assert c.stamp_ns[i] == d.header.stamp.sec * 10 ** 9 + d.header.stamp.nanosec
                for f in ('position', 'velocity', 'effort'):
                    assert np.array_equal(c[f][i], np.array(getattr(d, f), dtype=float),
                                          equal_nan=True), f
    assert r.report.counts == r1.report.counts
    assert r.report.backwards == r1.report.backwards
    assert r.report.messages_read == sum(len(v) for v in ref.values())
    assert r.report.bytes_read > 0
    return r


@pytest.mark.parametrize('block', [1, 7, 100, 100_000])
def test_columns_equal_messages_on_our_bags(tmp_path, block):
    path = _unsorted_bag(tmp_path / 'unsorted', n=300)
    r = _equal_columns(path, {'/a': FLOAT64, '/b': FLOAT64, '/late': JOINT_STATE}, block)
    assert r.report.fast_path is True and r.report.fallbacks == []
    assert r.report.backwards > 0


def test_columns_equal_messages_on_real_rosbag2_bags():
    r = _equal_columns(REAL, REAL_TOPICS, 50)
    assert r.report.fast_path is True and r.report.backwards == 10
    b = next(BagReader(REAL).columns(REAL_TOPICS))
    js = b['/joint_states']
    assert js.names == ('motor_joint', 'load_joint') and js.frame_id == 'base'
    assert js.effort.shape == (205, 2) and js['velocity'].shape == (205, 2)


def test_columns_equal_messages_on_a_bag_written_by_rosbags(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    ts = get_typestore(Stores.ROS2_JAZZY)
    Float64 = ts.types[FLOAT64]
    JointState = ts.types[JOINT_STATE]
    Header = ts.types['std_msgs/msg/Header']
    Time = ts.types['builtin_interfaces/msg/Time']
    out = tmp_path / 'by_rosbags'
    rng = np.random.default_rng(0)
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cf = w.add_connection('/current', FLOAT64, typestore=ts)
        cj = w.add_connection('/joints', JOINT_STATE, typestore=ts)
        for k in range(3000):
            ns = START + k * MS + int(rng.integers(0, 3 * MS))  # jitter: unsorted
            w.write(cf, ns, ts.serialize_cdr(Float64(data=float(rng.normal())), FLOAT64))
            js = JointState(header=Header(stamp=Time(sec=ns // 10 ** 9, nanosec=ns % 10 ** 9),
                                          frame_id='arm'),
                            name=['shoulder', 'elbow', 'wrist'], position=rng.normal(size=3),
                            velocity=rng.normal(size=3), effort=rng.normal(size=3))
            w.write(cj, ns + 1, ts.serialize_cdr(js, JOINT_STATE))
    r = _equal_columns(out, {'/current': FLOAT64, '/joints': JOINT_STATE}, 1000)
    assert r.report.fast_path is True and r.report.backwards > 0
    b = next(BagReader(str(out)).columns({'/joints': JOINT_STATE}))
    assert b['/joints'].effort.shape[1] == 3 and b['/joints'].frame_id == 'arm'


def test_columns_start_a_block_where_the_joint_names_change(tmp_path):
    path = str(tmp_path / 'names')
    with BagWriter(path, chunk_size=4096) as w:
        for k in range(400):
            ns = START + k * MS
            w.write('/v', FLOAT64, {'data': k * 1.0}, ns)
            if k < 100:
                names, pos = ['a'], [k * 1.0]
            elif k < 200:  # two joints
                names, pos = ['a', 'b'], [k * 1.0, -k * 1.0]
            elif k < 300:  # alternating lists
                names, pos = (['a'] if k % 2 else ['b']), [k * 1.0]
            else:  # a new name in every message
                names, pos = [f'joint{k}'], [k * 1.0]
            w.write('/j', JOINT_STATE, {'header': bagmod.header(ns), 'name': names,
                                        'position': pos, 'velocity': [], 'effort': [k * 0.1]},
                    ns)
    r = _equal_columns(path, {'/v': FLOAT64, '/j': JOINT_STATE}, 1000)
    assert r.report.fast_path is False
    assert any('/j: messages whose layout differs' in f for f in r.report.fallbacks)
    blocks = list(BagReader(path).columns({'/v': FLOAT64, '/j': JOINT_STATE}, 1000))
    assert len(blocks) > 200  # one per name from message 200 on
    assert blocks[0]['/j'].names == ('a',) and blocks[1]['/j'].names == ('a', 'b')
    assert blocks[1]['/j'].position.shape[1] == 2 and blocks[1]['/j'].velocity.shape[1] == 0


def test_columns_of_chunks_without_message_index(tmp_path):
    src = _mcap(_unsorted_bag(tmp_path / 'unsorted', n=300))
    lone = _rewrite(src, tmp_path / 'noindex.mcap', index_types=IndexType.CHUNK)
    with open(lone, 'rb') as f:
        assert not any(c.message_index_offsets for c in make_reader(f).get_summary()
                       .chunk_indexes)
    r = _equal_columns(lone, {'/a': FLOAT64, '/late': JOINT_STATE}, 100)
    assert r.report.fast_path is False
    assert any('has no message index; its records were scanned' in f
               for f in r.report.fallbacks)


def test_columns_of_a_truncated_file_go_message_by_message(tmp_path):
    src = _mcap(_unsorted_bag(tmp_path / 'unsorted', n=400))
    data = open(src, 'rb').read()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:int(len(data) * 0.6)])
    r = _equal_columns(cut, {'/a': FLOAT64, '/late': JOINT_STATE}, 100)
    assert r.report.fast_path is False
    assert any('cut.mcap: no footer' in f and 'message by message' in f
               for f in r.report.fallbacks)
    assert any('damaged or truncated' in w for w in r.report.warnings)


def test_columns_of_a_message_compressed_bag_go_message_by_message():
    r = _equal_columns(MESSAGE_ZSTD, REAL_TOPICS)
    assert r.report.fast_path is False and 'message compression' in r.report.fallbacks[0]


def test_columns_errors_name_the_topic_and_what_to_do(tmp_path):
    r = BagReader(REAL)
    with pytest.raises(ValueError, match='no topic /nope; it has /armature_current'):
        list(r.columns({'/nope': FLOAT64}))
    with pytest.raises(ValueError, match='topic /joint_states .* is sensor_msgs/msg/JointState, '
                                         'not std_msgs/msg/Float64'):
        list(r.columns({'/joint_states': FLOAT64}))
    with pytest.raises(ValueError, match='read it with messages'):
        list(r.columns({'/joint_states': 'std_msgs/msg/String'}))


# ------------------------------------------------------------------ 6. write_columns


def _signals(n, joints=1):
    rng = np.random.default_rng(n)
    t_ns = START + np.arange(n, dtype=np.int64) * MS
    return t_ns, rng.normal(size=n), rng.normal(size=(n, joints)), rng.normal(size=(n, joints))


def _raw_all(folder):
    with open(_mcap(folder), 'rb') as f:
        reader = make_reader(f)
        s = reader.get_summary()
        msgs = [(ch.topic, m.log_time, m.publish_time, m.sequence, m.data)
                for _, ch, m in reader.iter_messages(log_time_order=False)]
    channels = {c.topic: (c.message_encoding, c.metadata, s.schemas[c.schema_id].name,
                          s.schemas[c.schema_id].data) for c in s.channels.values()}
    return msgs, channels, s.statistics


def test_write_columns_writes_what_write_writes(tmp_path):
    n = 5000
    t_ns, v, pos, eff = _signals(n, joints=2)
    names = ['motor_joint', 'load_joint']
    one, cols = str(tmp_path / 'one'), str(tmp_path / 'cols')
    with BagWriter(one, {'k': 'v'}) as w:
        for j in range(n):
            ns = int(t_ns[j])
            w.write('/velocity', FLOAT64, {'data': float(v[j])}, ns)
            w.write('/estimate', JOINT_STATE, {
                'header': bagmod.header(ns + 7, 'base'), 'name': names,
                'position': pos[j].tolist(), 'velocity': [], 'effort': eff[j].tolist()}, ns)
    with BagWriter(cols, {'k': 'v'}) as w:
        for a in range(0, n, 1500):
            b = min(n, a + 1500)
            assert w.write_columns('/velocity', FLOAT64, t_ns[a:b], data=v[a:b]) == b - a
            w.write_columns('/estimate', JOINT_STATE, t_ns[a:b], stamp_ns=t_ns[a:b] + 7,
                            names=names, position=pos[a:b], effort=eff[a:b], frame_id='base')
            w.flush()
    m1, c1, s1 = _raw_all(one)
    m2, c2, s2 = _raw_all(cols)
    assert m1 == m2 and c1 == c2  # same records, in the same order
    assert s1.channel_message_counts == s2.channel_message_counts
    assert (s1.message_start_time, s1.message_end_time) == (s2.message_start_time,
                                                            s2.message_end_time)
    meta = [open(os.path.join(p, 'metadata.yaml')).read().replace('cols', 'one')
            for p in (one, cols)]
    assert meta[0] == meta[1]
    # rosbags reads it, the values are those written
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import get_typestore, Stores
    with AnyReader([Path(cols)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        got = {}
        for c, t, raw in r.messages():
            got.setdefault(c.topic, []).append((t, r.deserialize(raw, c.msgtype)))
    assert [t for t, _ in got['/estimate']] == t_ns.tolist()
    assert np.array_equal([m.data for _, m in got['/velocity']], v)
    assert np.array_equal(np.array([m.position for _, m in got['/estimate']]), pos)
    assert np.array_equal(np.array([m.effort for _, m in got['/estimate']]), eff)
    assert all(len(m.velocity) == 0 and list(m.name) == names for _, m in got['/estimate'])
    assert [m.header.stamp.nanosec for _, m in got['/estimate']][:2] == [7, 1_000_007]


def test_write_columns_interleaves_topics_and_per_message_writes_by_log_time(tmp_path):
    path = str(tmp_path / 'mixed')
    t_ns, v, pos, _ = _signals(100)
    with BagWriter(path, chunk_size=1024) as w:
        w.write_columns('/j', JOINT_STATE, t_ns, names='m', position=pos[:, 0])
        w.write_columns('/v', FLOAT64, t_ns, data=v)
        w.write('/x', FLOAT64, {'data': 1.0}, int(t_ns[-1]) + 1)  # merges the columns first
        w.write_columns('/v', FLOAT64, t_ns + 200 * MS, data=v)
    stored = _raw(_mcap(path))
    assert _sorted(stored)
    assert [m[0] for m in stored[:4]] == ['/j', '/v', '/j', '/v']
    assert [m[0] for m in stored].count('/v') == 200 and stored[200][0] == '/x'
    with BagWriter(str(tmp_path / 'bad')) as w:
        with pytest.raises(ValueError, match=r'write_columns\(/j\): position has 3 rows but '
                                             'log_time_ns has 100'):
            w.write_columns('/j', JOINT_STATE, t_ns, names='m', position=pos[:3])
        with pytest.raises(ValueError, match='Float64 needs data='):
            w.write_columns('/v', FLOAT64, t_ns)
        with pytest.raises(ValueError, match='use write'):
            w.write_columns('/c', 'rosgraph_msgs/msg/Clock', t_ns)
        with pytest.raises(ValueError, match='integer array'):
            w.write_columns('/v', FLOAT64, t_ns * 1.0, data=v)
        with pytest.raises(ValueError, match='no message definition'):
            w.write('/s', 'std_msgs/msg/String', {'data': 'x'}, START)


def test_bags_written_by_columns_are_read_by_columns_in_bulk(tmp_path):
    path = str(tmp_path / 'bulk')
    n = 20000
    t_ns, v, pos, eff = _signals(n)
    with BagWriter(path) as w:
        for a in range(0, n, 4000):
            b = a + 4000
            w.write_columns('/v', FLOAT64, t_ns[a:b], data=v[a:b])
            w.write_columns('/j', JOINT_STATE, t_ns[a:b], names=['m'], position=pos[a:b],
                            velocity=v[a:b], effort=eff[a:b])
    r = BagReader(path)
    blocks = list(r.columns({'/v': FLOAT64, '/j': JOINT_STATE}, 9000))
    assert r.report.fast_path and [len(b) for b in blocks] == [9000, 9000, 9000, 9000, 4000]
    j = np.concatenate([b['/j'].position for b in blocks])
    assert np.array_equal(j, pos) and np.array_equal(
        np.concatenate([b['/v'].data for b in blocks]), v)
    assert np.array_equal(np.concatenate([b['/j'].stamp_ns for b in blocks]), t_ns)


# ------------------------------------------------------------------ cdr


_names = st.lists(st.text('abcxyz_é', min_size=0, max_size=7), max_size=4)
_floats = st.floats(allow_nan=False, width=64)


@settings(max_examples=60, deadline=None)
@given(names=_names, frame=st.text('abc/', max_size=9), counts=st.tuples(
    *[st.integers(0, 3)] * 3), sec=st.integers(-2 ** 31, 2 ** 31 - 1),
    nsec=st.integers(0, 10 ** 9 - 1), value=_floats)
def test_cdr_rows_are_the_bytes_of_mcap_ros2s_serializer(names, frame, counts, sec, nsec,
                                                         value):
    arrays = [[value + i for i in range(c)] for c in counts]
    msg = {'header': {'stamp': {'sec': sec, 'nanosec': nsec}, 'frame_id': frame},
           'name': names, 'position': arrays[0], 'velocity': arrays[1], 'effort': arrays[2]}
    ref = bagmod._serializer(JOINT_STATE)(msg)
    layout = cdr.joint_state_layout(names, *counts, frame_id=frame)
    stamp = sec * 10 ** 9 + nsec
    rows = cdr.joint_state_rows(layout, [stamp], *[np.array([a]).reshape(1, -1)
                                                   for a in arrays])
    assert rows.tobytes() == ref
    parsed = cdr.parse_joint_state(ref)
    assert parsed.key == layout.key and cdr.conforming(parsed, rows).all()
    cols = cdr.joint_state_columns(parsed, rows)
    assert cols['stamp_ns'][0] == stamp
    for a, f in zip(arrays, ('position', 'velocity', 'effort')):
        assert cols[f].tolist() == [a]
    assert cdr.float64_rows([value]).tobytes() == bagmod._serializer(FLOAT64)({'data': value})


def test_cdr_rejects_what_it_does_not_handle():
    msg = bagmod._serializer(JOINT_STATE)({'header': bagmod.header(5), 'name': ['a'],
                                           'position': [1.0], 'velocity': [], 'effort': []})
    assert cdr.parse_joint_state(msg) is not None
    assert cdr.parse_joint_state(b'\x00\x00' + msg[2:]) is None  # big endian
    assert cdr.parse_joint_state(msg[:-3]) is None
    assert cdr.parse_joint_state(msg + bytes(12)) is None
    with pytest.raises(ValueError, match='int32 seconds'):
        cdr.stamps([2 ** 31 * 10 ** 9])


# ------------------------------------------------------------------ 7. benchmark script


def test_the_bagio_benchmark_runs(tmp_path):
    r = subprocess.run([sys.executable, os.path.join(ROOT, 'benchmarks', 'bagio.py'),
                        '--seconds', '0.5', '--json', '--dir', str(tmp_path)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    import json
    out = json.loads(r.stdout)
    assert out['(c) BagReader.columns']['messages'] == 4 * 501
    assert out['(c) BagReader.columns']['fast_path'] is True
    assert out['write estimates']['same messages'] is True
