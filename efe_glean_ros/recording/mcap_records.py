"""Bounds-checked framing of MCAP records and decoding of chunks, for the recovering scanner.

`mcap_scan` reads files that may be truncated or damaged, so no length in them can be trusted.
The helpers here frame records by opcode and length, refuse a field that runs past its record
(`_Body`), decompress and CRC-check a chunk and parse the records inside it, and find the next
valid chunk after garbage (`_resync`). They raise on any inconsistency; the scanner turns that
into a problem at a byte offset.
"""

from __future__ import annotations

import io
import struct
import zlib
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import get_chunk_data_stream

MAGIC = b"\x89MCAP0\r\n"
_HEAD = 9  # opcode (1 byte) + record length (8 bytes)
_FOOTER_LENGTH = 20  # summary_start (8) + summary_offset_start (8) + summary_crc (4)
_MAX_CHUNK_BYTES = 1 << 30  # a larger decompressed size is garbage, not a chunk we can hold
_OPCODE_NAMES = {op.value: op.name for op in Opcode}


class _Short(Exception):
    """A record's fields run past the record's declared length."""


class _Body(io.BytesIO):
    """A record body that refuses short reads, so a field can never run into the next record.

    mcap's parsers read through `ReadDataStream`, which silently accepts a short read and
    treats a negative length as "read everything"; damaged lengths must fail here instead.
    """

    def read(self, size: int | None = -1) -> bytes:
        if size is None or size < 0:
            raise _Short(f"negative field length {size}")
        data = super().read(size)
        if len(data) != size:
            raise _Short(f"field of {size} bytes runs past the end of the record")
        return data


def _stream(body: bytes) -> ReadDataStream:
    return ReadDataStream(_Body(body))


def _record_name(opcode: int) -> str:
    return _OPCODE_NAMES.get(opcode, f"unknown record (opcode 0x{opcode:02x})")


def _chunk_data(chunk: Chunk) -> bytes:
    """The decompressed records of a chunk, CRC-checked; raises on any inconsistency."""
    if chunk.compression not in ("", "zstd", "lz4"):
        raise ValueError(f"unknown chunk compression {chunk.compression!r}")
    if chunk.uncompressed_size > _MAX_CHUNK_BYTES:
        raise ValueError(f"implausible uncompressed size {chunk.uncompressed_size}")
    if chunk.compression == "" and chunk.uncompressed_size != len(chunk.data):
        raise ValueError(
            f"uncompressed size {chunk.uncompressed_size} != data length {len(chunk.data)}"
        )
    stream, length = get_chunk_data_stream(chunk, validate_crc=True)  # raises on CRC mismatch
    if length != chunk.uncompressed_size:
        raise ValueError(f"decompressed to {length} bytes, header says {chunk.uncompressed_size}")
    return stream.read(length)


def _chunk_records(data: bytes) -> list[Schema | Channel | Message]:
    """Parse the records inside a chunk, each bounded by its own length."""
    records: list[Schema | Channel | Message] = []
    pos = 0
    while pos < len(data):
        if len(data) - pos < _HEAD:
            raise _Short(f"chunk ends inside a record header at offset {pos}")
        opcode = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        end = pos + _HEAD + length
        if end > len(data):
            raise _Short(f"{_record_name(opcode)} at chunk offset {pos} runs past the chunk end")
        body = data[pos + _HEAD : end]
        if opcode == Opcode.MESSAGE:
            if length < 22:
                raise _Short(f"message record of {length} bytes is shorter than its header")
            records.append(Message.read(_stream(body), length))
        elif opcode == Opcode.SCHEMA:
            records.append(Schema.read(_stream(body)))
        elif opcode == Opcode.CHANNEL:
            records.append(Channel.read(_stream(body)))
        elif opcode == 0 or 0x10 <= opcode < 0x80 or opcode in (Opcode.CHUNK, Opcode.FOOTER):
            raise _Short(f"{_record_name(opcode)} cannot appear inside a chunk")
        pos = end
    return records


_CHUNK_FIXED = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length


def _valid_chunk_at(data: Any, pos: int, size: int) -> bool:
    """Whether a whole, self-consistent chunk record starts at `pos` (for resynchronising).

    The fixed fields are checked first, without copying, so that scanning garbage stays
    cheap. A chunk with a CRC must then match it. One without (rosbag2 writes none by
    default) could be a lucky stretch of other records, so it must parse completely, hold
    messages, and its time range must be exactly that of its messages, as writers set it.
    """
    fixed = _HEAD + _CHUNK_FIXED.size
    if size - pos < fixed + 8 or data[pos] != Opcode.CHUNK:
        return False
    (length,) = struct.unpack_from("<Q", data, pos + 1)
    if pos + _HEAD + length > size:
        return False
    start, end, uncompressed, crc, name_length = _CHUNK_FIXED.unpack_from(data, pos + _HEAD)
    if name_length > 4 or pos + fixed + name_length + 8 > size or start > end:
        return False
    name = bytes(data[pos + fixed : pos + fixed + name_length])
    (records_length,) = struct.unpack_from("<Q", data, pos + fixed + name_length)
    if name not in (b"", b"lz4", b"zstd"):
        return False
    if records_length != length - _CHUNK_FIXED.size - name_length - 8:
        return False
    if name == b"" and uncompressed != records_length:
        return False
    try:
        chunk = Chunk.read(_stream(data[pos + _HEAD : pos + _HEAD + length]))
        records = _chunk_records(_chunk_data(chunk))
    except Exception:  # noqa: BLE001 - any failure just means "no chunk here"
        return False
    if crc != 0:
        return True  # _chunk_data checked it
    times = [r.log_time for r in records if isinstance(r, Message)]
    return bool(times) and min(times) == start and max(times) == end


def _resync(data: Any, start: int, size: int) -> int | None:
    """The offset of the next valid chunk at or after `start`, None if there is none."""
    pos = data.find(bytes([Opcode.CHUNK]), start)
    while pos != -1:
        if _valid_chunk_at(data, pos, size):
            return pos
        pos = data.find(bytes([Opcode.CHUNK]), pos + 1)
    return None


def _crc(data: Any, start: int, stop: int) -> int:
    """CRC-32 of data[start:stop], a MiB at a time (no copy of a whole large file)."""
    crc = 0
    for offset in range(start, stop, 1 << 20):
        crc = zlib.crc32(data[offset : min(offset + (1 << 20), stop)], crc)
    return crc
