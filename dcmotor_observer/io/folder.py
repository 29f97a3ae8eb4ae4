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

"""A rosbag2 bag folder: its metadata.yaml, its files, its storage.

:func:`bag_info` says what a folder (or a lone .mcap file) holds; a sqlite3 bag is
copied into MCAP by :func:`copy_sqlite3` (rosbags reads sqlite3, when installed);
:func:`compressed_error` is the error of a compression this package cannot read.
"""

import glob
import os

import yaml


def bag_info(path: str) -> dict:
    """Return a bag's files, custom_data and compression (mode, format) from metadata.yaml."""
    if os.path.isfile(path):
        return {'files': [path], 'custom': {}, 'mode': '', 'format': ''}
    if not os.path.isdir(path):
        raise ValueError(f'bag: {path} is neither a bag folder nor an .mcap file')
    meta = os.path.join(path, 'metadata.yaml')
    info: dict = {}
    if os.path.exists(meta):
        try:
            with open(meta, encoding='utf-8') as f:
                info = (yaml.safe_load(f) or {}).get('rosbag2_bagfile_information', {}) or {}
        except (yaml.YAMLError, AttributeError):
            info = {}  # a damaged metadata.yaml: fall back to the files themselves
        if not isinstance(info, dict):
            info = {}
        storage = info.get('storage_identifier', 'mcap')
        if storage not in ('mcap', 'sqlite3'):
            raise ValueError(f'bag: {path} uses storage {storage!r}; mcap and sqlite3 are '
                             'read (convert it with `ros2 bag convert -i BAG -o out.yaml`, '
                             'out.yaml holding "output_bags: [{uri: BAG_mcap, storage_id: '
                             'mcap, all_topics: true}]")')
    out = {'custom': dict(info.get('custom_data') or {}),
           'mode': str(info.get('compression_mode') or ''),
           'format': str(info.get('compression_format') or ''),
           'storage': info.get('storage_identifier', 'mcap')}
    if out['storage'] == 'sqlite3':
        out['files'] = []
        return out
    files = [os.path.join(path, p) for p in info.get('relative_file_paths') or []]
    existing = [p for p in files if os.path.exists(p)]
    if not existing:
        existing = sorted(glob.glob(os.path.join(path, '*.mcap')) +
                          glob.glob(os.path.join(path, '*.mcap.zstd')))
    if not existing:
        raise ValueError(f'bag: {path} holds no .mcap file')
    out['files'] = existing
    return out


def compressed_error(path: str, mode: str, fmt: str) -> ValueError:
    """Return the error of a compressed bag this reader cannot read, and what to do."""
    return ValueError(
        f'bag: {path} is a compressed bag (mode {mode or "?"}, format {fmt or "?"}) that this '
        'reader cannot read; decompress it with `ros2 bag convert -i BAG -o out.yaml` '
        '(Jazzy has no `ros2 bag decompress`), out.yaml holding "output_bags: [{uri: '
        'BAG_plain, storage_id: mcap, all_topics: true}]" with no compression_mode, and read '
        'BAG_plain')


def copy_sqlite3(path: str, out: str, custom: dict, writer) -> int:
    """Copy a sqlite3 bag's messages into the MCAP bag ``out``; return how many.

    The messages keep their bytes, topics, types and log times, and ``custom`` (the
    parameter file ``record`` stores) goes with them; ``writer`` is the bag writer
    (:class:`.bag.BagWriter`).
    """
    try:
        from rosbags.rosbag2 import Reader
    except ImportError:
        raise ValueError(f'bag: {path} is a sqlite3 bag: reading it needs the rosbags '
                         'package (pip install rosbags), or convert it with `ros2 bag '
                         'convert -i BAG -o out.yaml`, out.yaml holding "output_bags: '
                         '[{uri: BAG_mcap, storage_id: mcap, all_topics: true}]"') from None
    count = 0
    try:
        with Reader(path) as r, writer(out, custom) as w:
            for conn, log_time, raw in r.messages():
                w.write_raw(conn.topic, conn.msgtype, raw, log_time)
                count += 1
    except (OSError, ValueError, KeyError) as e:
        raise ValueError(f'bag: {path}: the sqlite3 bag does not read ({e})') from e
    except Exception as e:  # rosbags' own errors (ReaderError and others)
        raise ValueError(f'bag: {path}: the sqlite3 bag does not read '
                         f'({type(e).__name__}: {e})') from e
    return count
