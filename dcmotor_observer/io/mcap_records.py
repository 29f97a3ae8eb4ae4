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

"""MCAP's record layouts, and the reading of records that never trusts the file.

The byte layouts the writer (:mod:`.mcap_write`) and the readers (:mod:`.mcap_read`,
:mod:`.column_read`) share, and the low-level reading: the footer and summary
(:func:`_read_summary`), a chunk through its index (:func:`_read_chunk`), the records of
a file (:func:`_scan`) and of a decompressed chunk (:func:`_inner`). Whatever does not
read raises :class:`_Damage` with what is wrong, or comes back as ``None`` and the reason;
the callers turn that into a warning. The names with an underscore are the io package's
own (the public API is :mod:`.bag`).
"""

import io
import struct
from typing import Iterator, Optional, Tuple
import zlib

import lz4.frame
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex, MetadataIndex, Schema, Statistics
from mcap.summary import Summary
import numpy as np
import zstandard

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


def _summary_bytes(f, size: int) -> Tuple[int, Optional[bytes], str]:
    """Return (summary start, the summary's records, '') as the footer gives them.

    Without a footer that points at a summary with the right CRC: (0, None, why).
    """
    if size < 8 + _FOOTER_SIZE + 8:
        return 0, None, 'too short for an MCAP file'
    f.seek(size - _FOOTER_SIZE - 8)
    tail = f.read(_FOOTER_SIZE + 8)
    if tail[-8:] != _MAGIC:
        return 0, None, 'no footer (truncated or still being written)'
    op, length, start, offset_start, crc = _FOOTER.unpack_from(tail)
    if op != Opcode.FOOTER or length != 20:
        return 0, None, 'no footer record'
    if start == 0:
        return 0, None, 'written without a summary'
    end = size - _FOOTER_SIZE - 8
    if not 8 <= start <= end:
        return 0, None, 'the footer points outside the file'
    f.seek(start)
    body = f.read(end - start)
    if crc and zlib.crc32(tail[:25], zlib.crc32(body)) != crc:
        return 0, None, 'summary CRC mismatch (damaged)'
    return start, body, ''


def _summary_records(body: bytes) -> Summary:
    """Parse the summary section's records (an exception when one is malformed)."""
    s = Summary()
    p = 0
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
    return s


def _read_summary(f, size: int) -> Tuple[Optional[Summary], str]:
    """Return (summary, '') or (None, why there is no usable one)."""
    start, body, why = _summary_bytes(f, size)
    if body is None:
        return None, why
    try:
        s = _summary_records(body)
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
