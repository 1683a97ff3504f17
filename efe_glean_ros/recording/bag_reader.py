"""Read rosbag2 MCAP bags, including the truncated ones a killed recorder leaves, and repair them.

Why not just `mcap.reader.make_reader`? Its seeking reader starts from the summary at the end
of the file, which a SIGKILLed recorder never wrote, and both its readers stop with a bare
exception (struct.error, UnicodeDecodeError, EndOfFile, ...) at the first bad byte, without
saying where. Recovery needs more: keep every chunk that is whole, skip a damaged one, find the
next good chunk after garbage, and report the byte offset of each problem. So this module does
its own record framing (opcode + length, bounds-checked against the file) and hands each record
body to the `mcap` library's record parsers (`mcap.records.*.read`) and its chunk decompression
and CRC check (`mcap.stream_reader.get_chunk_data_stream`), reading the file front to back like
the library's stream reader does. The CRCs our writer puts on every chunk and on the data
section make damage detectable; after garbage, reading resumes at the next chunk whose CRC
checks out.

Every problem becomes a `BagError` (recover=False) or an entry in `BagContents.problems`
(recover=True), never another exception type. A file that is not an MCAP at all (missing,
empty, wrong magic) raises `BagError` either way.

`deserialize` turns a message into an rclpy message object (importing rclpy lazily);
`repair_bag` rewrites a crashed bag into a finalised one.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import io
import mmap
import os
import re
import shutil
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path, PurePath
from typing import Any

import yaml
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import get_chunk_data_stream
from mcap.writer import CompressionType, Writer

from .bag_writer import (
    CUSTOM_DATA_RECORD,
    LIBRARY,
    MESSAGE_ENCODING,
    METADATA_FILE,
    PROFILE,
    ROSBAG2_RECORD,
    FileStats,
    TopicStats,
    bagfile_information,
    normalize_qos_profiles,
    qos_profiles_yaml,
    write_metadata_file,
)

MAGIC = b"\x89MCAP0\r\n"
_HEAD = 9  # opcode (1 byte) + record length (8 bytes)
_FOOTER_LENGTH = 20  # summary_start (8) + summary_offset_start (8) + summary_crc (4)
_MAX_CHUNK_BYTES = 1 << 30  # a larger decompressed size is garbage, not a chunk we can hold
_SCHEMA_ENCODINGS = ("ros2msg", "ros2idl")  # what rosbag2 writes (idl when no .msg exists)
_TYPE_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*/(msg|srv|action)/[A-Za-z][A-Za-z0-9_]*$")
_OPCODE_NAMES = {op.value: op.name for op in Opcode}


class BagError(Exception):
    """A bag cannot be read (or repaired); the message names the file and what is wrong."""


@dataclass(frozen=True)
class BagMessage:
    """One recorded message: its topic, ROS type, CDR bytes and times (ns)."""

    topic: str
    type_name: str  # "pkg/msg/Type"
    data: bytes  # CDR, as rmw serialised it
    log_time_ns: int  # when the recorder received it (rosbag2's timestamp)
    publish_time_ns: int


@dataclass(frozen=True)
class TopicInfo:
    """A topic of a bag: type, message count read, QoS and definition as the bag stores them."""

    name: str
    type_name: str
    message_count: int
    offered_qos_profiles: str  # YAML text from the MCAP channel
    type_description_hash: str  # "RIHS01_..." or ""
    definition: str  # the schema text (ros2msg: .msg files concatenated)
    schema_encoding: str


@dataclass
class BagContents:
    """What `read_bag` found: the messages in log-time order and how complete the bag was."""

    path: Path  # the bag directory or .mcap file asked for
    files: list[Path]  # storage files read, in order
    messages: list[BagMessage]
    topic_info: dict[str, TopicInfo]
    truncated: bool = False  # a file ended before its footer (the recorder did not close it)
    error: str | None = None  # the first problem, None when the bag read cleanly
    problems: list[str] = field(default_factory=list)  # every problem found (recover=True)
    profile: str = ""  # MCAP header profile ("ros2")
    library: str = ""  # MCAP header library (the writer)
    custom_data: dict[str, str] = field(default_factory=dict)  # run parameters, seed, ...
    metadata: dict[str, Any] | None = None  # metadata.yaml's rosbag2_bagfile_information
    chunks_read: int = 0
    chunks_skipped: int = 0  # damaged chunks left out

    @property
    def complete(self) -> bool:
        """True when nothing was wrong: no truncation, no damage, counts consistent."""
        return not self.problems

    @property
    def start_ns(self) -> int | None:
        """Log time of the first message, None if there is none."""
        return self.messages[0].log_time_ns if self.messages else None

    @property
    def end_ns(self) -> int | None:
        """Log time of the last message, None if there is none."""
        return self.messages[-1].log_time_ns if self.messages else None

    def topics(self) -> dict[str, tuple[str, int]]:
        """topic -> (type, message count), topics without messages included."""
        return {name: (t.type_name, t.message_count) for name, t in self.topic_info.items()}

    def on_topic(self, topic: str) -> Iterator[BagMessage]:
        """The messages of one topic, in log-time order."""
        return (m for m in self.messages if m.topic == topic)


# --------------------------------------------------------------------------------------------
# Scanning one .mcap file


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


@dataclass
class _RawMessage:
    channel_id: int
    log_time: int
    publish_time: int
    data: bytes


@dataclass
class _FileScan:
    """Everything found in one file, before channels are resolved into topics."""

    path: Path
    recover: bool
    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[_RawMessage] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)  # MCAP metadata records
    statistics: Statistics | None = None
    staged: list[Schema | Channel] = field(default_factory=list)  # from the summary, unchecked
    # Records outside chunks in the data section: no chunk CRC covers them, so they wait for
    # the data-section CRC (or, without one, for the end of a scan that met no damage).
    unverified: list[Schema | Channel | Message | Metadata] = field(default_factory=list)
    chunk_seen: bool = False
    damage_seen: bool = False  # garbage or a damaged record (not just a truncated end)
    truncated: bool = False
    problems: list[str] = field(default_factory=list)
    chunks_read: int = 0
    chunks_skipped: int = 0

    def problem(self, what: str) -> None:
        """Record a problem; in strict mode (recover=False) it is raised at once."""
        message = f"{self.path}: {what}"
        if not self.recover:
            raise BagError(message)
        self.problems.append(message)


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


def _register(scan: _FileScan, record: Schema | Channel, where: str) -> None:
    """Remember a schema or channel; one already known by its id keeps its first definition.

    Definitions from chunks (CRC-checked) are registered as they are read; the summary's
    copies and records outside chunks only later, once they are verified, so they can fill
    in what a damaged chunk lost but never rename the topics of good chunks.
    """
    table: dict[int, Any] = scan.schemas if isinstance(record, Schema) else scan.channels
    known = table.get(record.id)
    if known is None:
        table[record.id] = record
    elif known != record:
        kind = "schema" if isinstance(record, Schema) else "channel"
        scan.problem(f"{kind} {record.id} in {where} differs from its first definition")


def _adopt_summary(scan: _FileScan) -> None:
    """Take the staged summary schemas/channels (their CRC checked out)."""
    for record in scan.staged:
        _register(scan, record, "the summary")
    scan.staged.clear()


def _settle_unverified(scan: _FileScan, verified: bool) -> None:
    """Keep or drop the records outside chunks, once it is known whether to trust them.

    `verified`: the data-section CRC matched. Without a CRC they are kept only if the scan
    met no damage, and messages only in an unchunked file: a chunked writer never puts
    messages outside chunks, so there they are most likely garbage that happened to parse.
    """
    records, scan.unverified = scan.unverified, []
    dropped = 0
    for record in records:
        trusted = verified or (
            not scan.damage_seen and not (isinstance(record, Message) and scan.chunk_seen)
        )
        if not trusted:
            dropped += 1
        elif isinstance(record, Message):
            scan.messages.append(_raw(record))
        elif isinstance(record, Metadata):
            scan.metadata[record.name] = record.metadata  # a later record supersedes
        else:
            _register(scan, record, "the data section")
    if dropped:
        scan.problem(f"{dropped} records outside chunks left out: they cannot be verified")


def _scan_file(path: Path, recover: bool) -> _FileScan:
    """Read one .mcap front to back; see the module docstring for the recovery rules."""
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise BagError(f"{path}: no such file") from None
    except OSError as err:
        raise BagError(f"{path}: cannot read: {err.strerror or err}") from None
    if not path.is_file():
        raise BagError(f"{path}: not a regular file")
    if size == 0:
        raise BagError(
            f"{path}: file is empty (0 bytes), not an MCAP bag (the recorder may have died "
            "before it wrote anything)"
        )
    try:
        with open(path, "rb") as handle, mmap.mmap(
            handle.fileno(), 0, access=mmap.ACCESS_READ
        ) as data:
            return _scan_bytes(path, data, size, recover)
    except OSError as err:
        raise BagError(f"{path}: cannot read: {err.strerror or err}") from None


def _scan_bytes(path: Path, data: Any, size: int, recover: bool) -> _FileScan:
    scan = _FileScan(path, recover)
    head = bytes(data[: len(MAGIC)])
    if head != MAGIC[: len(head)] or (size >= len(MAGIC) and head != MAGIC):
        raise BagError(
            f"{path}: not an MCAP file: it starts with {head!r}, not the MCAP magic {MAGIC!r}"
        )
    if size < len(MAGIC):
        scan.truncated = True
        scan.problem(f"file is truncated inside the MCAP magic ({size} bytes)")
        return scan

    pos = len(MAGIC)
    in_summary = False  # after the DataEnd record
    first = True
    while True:
        if pos == size:
            scan.truncated = True
            scan.problem(
                f"file ends at byte {size} without an MCAP footer: the recording was not closed "
                "(recorder killed?); messages after the last complete chunk are lost"
            )
            break
        opcode = data[pos]
        framing_error = None
        if size - pos < _HEAD:
            framing_error = f"file ends inside a record header at byte {pos} (size {size})"
            length = 0
        else:
            (length,) = struct.unpack_from("<Q", data, pos + 1)
            if opcode == 0 or 0x10 <= opcode < 0x80:
                framing_error = f"garbage at byte {pos}: opcode 0x{opcode:02x} is no MCAP record"
            elif pos + _HEAD + length > size:
                framing_error = (
                    f"{_record_name(opcode)} at byte {pos} declares {length} bytes but only "
                    f"{size - pos - _HEAD} remain (file truncated or length damaged)"
                )
        if framing_error is not None:
            scan.problem(framing_error)
            resumed = _resync(data, pos + 1, size)
            if resumed is None:
                scan.truncated = True  # nothing whole follows: no footer will be reached
                break
            scan.damage_seen = True
            scan.problem(
                f"skipped {resumed - pos} damaged bytes; resumed at the chunk at byte {resumed}"
            )
            pos = resumed
            continue

        end = pos + _HEAD + length
        body = data[pos + _HEAD : end]
        if first and opcode != Opcode.HEADER:
            scan.problem(f"first record at byte {pos} is a {_record_name(opcode)}, not a Header")
        first = False
        try:
            if opcode == Opcode.FOOTER:
                footer = Footer.read(_stream(body))
                if _finish_at_footer(scan, data, size, pos, end, footer):
                    break
                scan.damage_seen = True
                pos += 1  # a "footer" without the closing magic is garbage: look further on
                resumed = _resync(data, pos, size)
                if resumed is None:
                    scan.truncated = True
                    break
                pos = resumed
                continue
            _handle_record(scan, data, pos, opcode, length, body, in_summary)
            if opcode == Opcode.DATA_END:
                in_summary = True
        except BagError:
            raise
        except Exception as err:  # noqa: BLE001 - untrusted bytes meet third-party parsers
            scan.damage_seen = True
            if opcode == Opcode.CHUNK:
                scan.chunks_skipped += 1
                scan.problem(f"damaged chunk at byte {pos} left out: {_describe(err)}")
            else:
                scan.problem(f"damaged {_record_name(opcode)} at byte {pos}: {_describe(err)}")
        pos = end
    if scan.unverified:  # no DataEnd reached (truncated file)
        _settle_unverified(scan, verified=False)
    return scan


def _describe(err: BaseException) -> str:
    text = str(err) or type(err).__name__
    return f"{type(err).__name__}: {text}" if type(err).__name__ not in text else text


def _crc(data: Any, start: int, stop: int) -> int:
    """CRC-32 of data[start:stop], a MiB at a time (no copy of a whole large file)."""
    crc = 0
    for offset in range(start, stop, 1 << 20):
        crc = zlib.crc32(data[offset : min(offset + (1 << 20), stop)], crc)
    return crc


def _raw(record: Message) -> _RawMessage:
    return _RawMessage(record.channel_id, record.log_time, record.publish_time, record.data)


def _handle_record(
    scan: _FileScan, data: Any, pos: int, opcode: int, length: int, body: bytes, in_summary: bool
) -> None:
    """Parse one record (raising on damage) and keep what reading needs."""
    if opcode == Opcode.HEADER:
        if scan.header is not None:
            raise ValueError("a second Header record")
        scan.header = Header.read(_stream(body))
    elif opcode == Opcode.CHUNK:
        scan.chunk_seen = True
        records = _chunk_records(_chunk_data(Chunk.read(_stream(body))))
        for record in records:
            if isinstance(record, Message):
                scan.messages.append(_raw(record))
            else:
                _register(scan, record, "a chunk")
        scan.chunks_read += 1
    elif opcode == Opcode.MESSAGE:  # a message outside chunks (unchunked writers)
        if length < 22:
            raise ValueError(f"message record of {length} bytes is shorter than its header")
        if in_summary:
            raise ValueError("a message in the summary section")
        scan.unverified.append(Message.read(_stream(body), length))
    elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
        parser = Schema if opcode == Opcode.SCHEMA else Channel
        record = parser.read(_stream(body))
        (scan.staged if in_summary else scan.unverified).append(record)
    elif opcode == Opcode.STATISTICS:
        scan.statistics = Statistics.read(_stream(body))
    elif opcode == Opcode.METADATA:
        record = Metadata.read(_stream(body))
        if not in_summary:
            scan.unverified.append(record)
    elif opcode == Opcode.DATA_END:
        record = DataEnd.read(_stream(body))
        if in_summary:
            raise ValueError("a second DataEnd record")
        crc_ok = not record.data_section_crc or _crc(data, 0, pos) == record.data_section_crc
        if not crc_ok:
            scan.damage_seen = True
            scan.problem(f"data section CRC mismatch: bytes before {pos} are damaged")
        _settle_unverified(scan, verified=bool(record.data_section_crc) and crc_ok)
    elif opcode in _VALIDATE_ONLY:
        _VALIDATE_ONLY[opcode](_stream(body))
    # opcodes 0x80-0xff: application records; skipped as the MCAP specification asks


_VALIDATE_ONLY: dict[int, Any] = {
    Opcode.MESSAGE_INDEX: MessageIndex.read,
    Opcode.CHUNK_INDEX: ChunkIndex.read,
    Opcode.ATTACHMENT: Attachment.read,
    Opcode.ATTACHMENT_INDEX: AttachmentIndex.read,
    Opcode.METADATA_INDEX: MetadataIndex.read,
    Opcode.SUMMARY_OFFSET: SummaryOffset.read,
}


def _finish_at_footer(
    scan: _FileScan, data: Any, size: int, pos: int, end: int, footer: Footer
) -> bool:
    """Check the footer, its summary CRC and the closing magic; False if it is no real footer."""
    if end - pos - _HEAD != _FOOTER_LENGTH or bytes(data[end : end + len(MAGIC)]) != MAGIC:
        scan.problem(f"bogus footer at byte {pos}: it is not followed by the closing MCAP magic")
        return False
    summary_ok = True
    if footer.summary_crc:
        start = footer.summary_start or pos
        if not len(MAGIC) <= start <= pos:
            summary_ok = False
            scan.problem(f"footer's summary offset {footer.summary_start} is outside the file")
        elif _crc(data, start, pos + _HEAD + 16) != footer.summary_crc:
            summary_ok = False
            scan.problem(f"summary CRC mismatch: the summary section before byte {pos} is damaged")
    if summary_ok:
        _adopt_summary(scan)
    else:
        scan.staged.clear()
        scan.statistics = None
    if end + len(MAGIC) != size:
        scan.problem(f"{size - end - len(MAGIC)} stray bytes after the closing magic")
    stats = scan.statistics
    if stats is not None and not scan.problems and stats.message_count != len(scan.messages):
        scan.problem(
            f"summary counts {stats.message_count} messages but the chunks hold "
            f"{len(scan.messages)}"
        )
    return True


# --------------------------------------------------------------------------------------------
# Bags: directories and files


def _load_metadata(bag_dir: Path, problems: list[str], recover: bool) -> dict[str, Any] | None:
    """metadata.yaml's `rosbag2_bagfile_information`, or None (missing or unreadable)."""
    path = bag_dir / METADATA_FILE
    if not path.exists():
        return None
    try:
        document = yaml.safe_load(path.read_text(encoding="utf-8"))
        info = document["rosbag2_bagfile_information"]
        if not isinstance(info, dict):
            raise TypeError("rosbag2_bagfile_information is not a mapping")
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError) as err:
        message = f"{path}: unreadable metadata ({_describe(err)})"
        if not recover:
            raise BagError(message) from None
        problems.append(message)
        return None
    return info


def _storage_files(
    path: Path, problems: list[str], recover: bool
) -> tuple[Path | None, list[Path], dict[str, Any] | None]:
    """(bag directory or None, .mcap files to read, metadata information or None)."""
    if not path.exists():
        raise BagError(f"{path}: no such bag directory or file")
    if path.is_dir():
        info = _load_metadata(path, problems, recover)
        files: list[Path] = []
        listed = info.get("relative_file_paths") if info else None
        if isinstance(listed, list) and listed:
            for name in listed:
                candidate = path / PurePath(str(name)).name
                if candidate.is_file():
                    files.append(candidate)
                else:
                    message = f"{candidate}: listed in {METADATA_FILE} but missing"
                    if not recover:
                        raise BagError(message)
                    problems.append(message)
        if not files:
            files = sorted(path.glob("*.mcap"))
        if not files:
            raise BagError(f"{path}: no .mcap file in the bag directory")
        return path, files, info
    return None, [path], None


def _resolve_topics(
    scans: list[_FileScan], problems: list[str], recover: bool
) -> tuple[list[BagMessage], dict[str, TopicInfo]]:
    """Turn channel ids into topics and types, checking encodings; messages in log-time order."""
    messages: list[BagMessage] = []
    topic_info: dict[str, TopicInfo] = {}
    for scan in scans:
        usable: dict[int, tuple[str, str]] = {}
        for channel in scan.channels.values():
            what = _channel_problem(scan, channel)
            if what is not None:
                message = f"{scan.path}: channel {channel.id} ({channel.topic}): {what}"
                if not recover:
                    raise BagError(message)
                problems.append(message)
                continue
            schema = scan.schemas[channel.schema_id]
            usable[channel.id] = (channel.topic, schema.name)
            if channel.topic not in topic_info:
                topic_info[channel.topic] = TopicInfo(
                    name=channel.topic,
                    type_name=schema.name,
                    message_count=0,
                    offered_qos_profiles=channel.metadata.get("offered_qos_profiles", ""),
                    type_description_hash=channel.metadata.get("topic_type_hash", ""),
                    definition=schema.data.decode("utf-8", errors="replace"),
                    schema_encoding=schema.encoding,
                )
        for raw in scan.messages:
            target = usable.get(raw.channel_id)
            if target is not None:
                messages.append(
                    BagMessage(target[0], target[1], raw.data, raw.log_time, raw.publish_time)
                )
        missing = sum(1 for raw in scan.messages if raw.channel_id not in scan.channels)
        if missing:
            message = f"{scan.path}: {missing} messages refer to channels the file never defines"
            if not recover:
                raise BagError(message)
            problems.append(message)
    messages.sort(key=lambda m: m.log_time_ns)  # stable: file order among equal times
    counts: dict[str, int] = {}
    for m in messages:
        counts[m.topic] = counts.get(m.topic, 0) + 1
    for name, info in topic_info.items():
        topic_info[name] = dataclasses.replace(info, message_count=counts.get(name, 0))
    return messages, topic_info


def _channel_problem(scan: _FileScan, channel: Channel) -> str | None:
    """Why a channel's messages cannot be read as ROS 2 messages, or None if they can."""
    if channel.schema_id == 0:
        return "has no schema, so its message type is unknown"
    schema = scan.schemas.get(channel.schema_id)
    if schema is None:
        return f"refers to schema {channel.schema_id}, which the file never defines"
    if schema.encoding not in _SCHEMA_ENCODINGS:
        return f"unknown schema encoding {schema.encoding!r} (want one of {_SCHEMA_ENCODINGS})"
    if channel.message_encoding != MESSAGE_ENCODING:
        return f"unknown message encoding {channel.message_encoding!r} (want 'cdr')"
    if not _TYPE_RE.match(schema.name):
        return f"unknown message type {schema.name!r} (want pkg/msg/Type)"
    return None


def _custom_data(info: dict[str, Any] | None, scans: list[_FileScan]) -> dict[str, str]:
    """custom_data from metadata.yaml, else from the MCAP's own metadata records."""
    if info and isinstance(info.get("custom_data"), dict):
        return {str(k): str(v) for k, v in info["custom_data"].items()}
    for scan in scans:
        if CUSTOM_DATA_RECORD in scan.metadata:
            return dict(scan.metadata[CUSTOM_DATA_RECORD])
        serialized = scan.metadata.get(ROSBAG2_RECORD, {}).get("serialized_metadata")
        if serialized:
            try:
                custom = yaml.safe_load(serialized).get("custom_data")
            except (yaml.YAMLError, AttributeError):
                continue
            if isinstance(custom, dict):
                return {str(k): str(v) for k, v in custom.items()}
    return {}


def read_bag(path: Path | str, *, recover: bool = True) -> BagContents:
    """Read a bag directory (its files from metadata.yaml, else `*.mcap`) or one .mcap file.

    With `recover=True` a truncated or damaged bag yields every message of every whole chunk,
    and `truncated`, `error` and `problems` say what was missing; with `recover=False` the
    first problem raises BagError. Either way a path that holds no MCAP at all raises BagError.
    """
    path = Path(path)
    problems: list[str] = []
    bag_dir, files, info = _storage_files(path, problems, recover)
    scans = [_scan_file(f, recover) for f in files]
    for scan in scans:
        problems.extend(scan.problems)
    messages, topic_info = _resolve_topics(scans, problems, recover)
    if info is not None and not problems:
        _check_metadata_counts(path, info, messages, problems, recover)
    header = next((s.header for s in scans if s.header is not None), None)
    return BagContents(
        path=path,
        files=files,
        messages=messages,
        topic_info=topic_info,
        truncated=any(s.truncated for s in scans),
        error=problems[0] if problems else None,
        problems=problems,
        profile=header.profile if header else "",
        library=header.library if header else "",
        custom_data=_custom_data(info, scans),
        metadata=info,
        chunks_read=sum(s.chunks_read for s in scans),
        chunks_skipped=sum(s.chunks_skipped for s in scans),
    )


def _check_metadata_counts(
    path: Path,
    info: dict[str, Any],
    messages: list[BagMessage],
    problems: list[str],
    recover: bool,
) -> None:
    """A complete bag's metadata.yaml must count what its files hold."""
    declared = info.get("message_count")
    if declared != len(messages):
        message = (
            f"{path / METADATA_FILE}: says {declared} messages but the bag holds {len(messages)}"
        )
        if not recover:
            raise BagError(message)
        problems.append(message)


def topics(source: BagContents | Path | str, *, recover: bool = True) -> dict[str, tuple[str, int]]:
    """topic -> (type, message count) of a bag (read now) or of contents already read."""
    contents = source if isinstance(source, BagContents) else read_bag(source, recover=recover)
    return contents.topics()


# --------------------------------------------------------------------------------------------
# Deserialising


@functools.cache
def message_class(type_name: str) -> type:
    """The rclpy message class of "pkg/msg/Type"; BagError if it is not installed."""
    if not _TYPE_RE.match(type_name):
        raise BagError(f"unknown message type {type_name!r} (want pkg/msg/Type)")
    try:
        from rosidl_runtime_py.utilities import get_message
    except ImportError:  # not among the PyPI wheels: import the generated module directly
        package, kind, name = type_name.split("/")
        try:
            cls = getattr(importlib.import_module(f"{package}.{kind}"), name)
        except (ImportError, AttributeError):
            raise BagError(
                f"unknown message type {type_name!r}: no Python module {package}.{kind} with "
                f"class {name} (is the interface package installed and sourced?)"
            ) from None
        return cls
    try:
        return get_message(type_name)
    except (ImportError, AttributeError, ValueError):
        raise BagError(f"unknown message type {type_name!r}: not installed") from None


def deserialize(msg: BagMessage) -> Any:
    """Turn a recorded message back into an rclpy message object (imports rclpy lazily)."""
    cls = message_class(msg.type_name)
    from rclpy.serialization import deserialize_message

    try:
        return deserialize_message(msg.data, cls)
    except Exception as err:  # noqa: BLE001 - the C layer raises assorted types for bad CDR
        raise BagError(
            f"cannot deserialise a {msg.type_name} on {msg.topic} at log time "
            f"{msg.log_time_ns}: {_describe(err)}"
        ) from None


# --------------------------------------------------------------------------------------------
# Repairing


@dataclass
class RepairReport:
    """What `repair_bag` did."""

    path: Path  # the bag directory or file repaired
    files: list[Path]  # storage files looked at
    rewritten: list[Path]  # files rewritten (finalised with summary and index)
    damaged_copies: list[Path]  # where each rewritten file's original now lies
    metadata_path: Path | None  # the metadata.yaml rewritten, None for a lone .mcap
    message_count: int  # messages in the repaired bag
    message_counts: dict[str, int]  # per topic
    problems: list[str]  # what was wrong before the repair

    @property
    def changed(self) -> bool:
        """Whether any storage file had to be rewritten."""
        return bool(self.rewritten)


def _usable_channels(scan: _FileScan) -> set[int]:
    """Ids of the channels whose messages can be read as ROS 2 messages."""
    return {c.id for c in scan.channels.values() if _channel_problem(scan, c) is None}


def _unique_damaged_path(path: Path) -> Path:
    candidate = path.with_name(path.name + ".damaged")
    number = 1
    while candidate.exists():
        candidate = path.with_name(f"{path.name}.damaged.{number}")
        number += 1
    return candidate


def _rewrite(scan: _FileScan, info_for_record: dict[str, Any], target: Path) -> None:
    """Write `scan`'s readable content as a finalised MCAP at `target`."""
    original = scan.header.library if scan.header else "unknown"
    with open(target, "wb") as out:
        writer = Writer(
            out,
            chunk_size=64 * 1024,
            compression=CompressionType.NONE,
            enable_crcs=True,
            enable_data_crcs=True,
        )
        writer.start(profile=PROFILE, library=f"{LIBRARY} repair_bag; recorded by {original}")
        for name, record in scan.metadata.items():
            if name != ROSBAG2_RECORD:
                writer.add_metadata(name, dict(record))
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        for channel in scan.channels.values():
            if _channel_problem(scan, channel) is not None:
                continue
            schema = scan.schemas[channel.schema_id]
            if schema.id not in schema_ids:
                schema_ids[schema.id] = writer.register_schema(
                    schema.name, schema.encoding, schema.data
                )
            channel_ids[channel.id] = writer.register_channel(
                channel.topic,
                channel.message_encoding,
                schema_ids[schema.id],
                dict(channel.metadata),
            )
        for raw in sorted(scan.messages, key=lambda m: m.log_time):
            if raw.channel_id in channel_ids:
                writer.add_message(
                    channel_ids[raw.channel_id], raw.log_time, raw.data, raw.publish_time
                )
        serialized = yaml.safe_dump(info_for_record, sort_keys=False)
        writer.add_metadata(ROSBAG2_RECORD, {"serialized_metadata": serialized})
        writer.finish()
        out.flush()
        os.fsync(out.fileno())


def _topic_stats(
    scans: list[_FileScan], counts: dict[str, int], old: dict[str, Any] | None
) -> list[TopicStats]:
    """Per-topic metadata for the rewritten metadata.yaml: channel data first, old yaml second."""
    old_topics: dict[str, dict[str, Any]] = {}
    for entry in (old or {}).get("topics_with_message_count") or []:
        meta = entry.get("topic_metadata") if isinstance(entry, dict) else None
        if isinstance(meta, dict) and isinstance(meta.get("name"), str):
            old_topics[meta["name"]] = meta
    stats: dict[str, TopicStats] = {}
    for scan in scans:
        for channel in scan.channels.values():
            if channel.topic in stats or _channel_problem(scan, channel) is not None:
                continue
            before = old_topics.get(channel.topic, {})
            qos = channel.metadata.get("offered_qos_profiles", "")
            try:
                qos = qos_profiles_yaml(normalize_qos_profiles(qos))
            except ValueError:
                qos = ""
            type_hash = channel.metadata.get("topic_type_hash") or before.get(
                "type_description_hash", ""
            )
            stats[channel.topic] = TopicStats(
                channel.topic,
                scan.schemas[channel.schema_id].name,
                qos,
                type_hash if isinstance(type_hash, str) else "",
                counts.get(channel.topic, 0),
            )
    return list(stats.values())


def repair_bag(path: Path | str) -> RepairReport:
    """Turn a crashed or damaged bag back into a finalised one, keeping the original.

    Each storage file with a problem is rewritten from what `read_bag` recovers (every whole
    chunk) into a new MCAP with summary and index, which then replaces it atomically; the
    original stays beside it as `<name>.mcap.damaged`. metadata.yaml is rewritten with the
    true counts (custom_data, QoS and hashes kept). A bag without problems keeps its files and
    only gets a fresh metadata.yaml. Raises BagError when there is no MCAP to repair.
    """
    path = Path(path)
    problems: list[str] = []
    bag_dir, files, info = _storage_files(path, problems, recover=True)
    if bag_dir is None and (path.parent / METADATA_FILE).exists():
        # A single-file bag's storage file: keep its metadata.yaml in step. (For a bag split
        # over several files, repair the directory, so metadata.yaml keeps listing them all.)
        parent_info = _load_metadata(path.parent, [], recover=True)
        listed = (parent_info or {}).get("relative_file_paths")
        if not isinstance(listed, list) or [PurePath(str(x)).name for x in listed] == [path.name]:
            bag_dir, info = path.parent, parent_info
    scans = [_scan_file(f, recover=True) for f in files]
    for scan in scans:
        problems.extend(scan.problems)
    resolve_problems: list[str] = []
    messages, topic_info = _resolve_topics(scans, resolve_problems, recover=True)
    problems.extend(resolve_problems)
    counts = {name: t.message_count for name, t in topic_info.items()}
    custom = _custom_data(info, scans)

    file_stats: list[FileStats] = []
    for scan in scans:
        usable = _usable_channels(scan)
        times = [m.log_time for m in scan.messages if m.channel_id in usable]
        file_stats.append(
            FileStats(scan.path.name, min(times, default=0), max(times, default=0), len(times))
        )
    information = bagfile_information(file_stats, _topic_stats(scans, counts, info), custom)

    rewritten: list[Path] = []
    damaged: list[Path] = []
    for scan in scans:
        usable = _usable_channels(scan)
        if not scan.problems and all(m.channel_id in usable for m in scan.messages):
            continue  # whole and fully readable: leave the file as it is
        tmp = scan.path.with_name(scan.path.name + ".repairing")
        try:
            _rewrite(scan, information, tmp)
            check = _scan_file(tmp, recover=True)
            if check.problems:
                raise BagError(f"repaired file does not read cleanly: {check.problems[0]}")
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        keep = _unique_damaged_path(scan.path)
        try:
            os.link(scan.path, keep)  # the original stays reachable under both names ...
        except OSError:
            shutil.copy2(scan.path, keep)
        os.replace(tmp, scan.path)  # ... until the repaired file takes its name atomically
        rewritten.append(scan.path)
        damaged.append(keep)

    metadata_path = None
    if bag_dir is not None:
        metadata_path = write_metadata_file(bag_dir, information, fsync=True)
    return RepairReport(
        path=path,
        files=files,
        rewritten=rewritten,
        damaged_copies=damaged,
        metadata_path=metadata_path,
        message_count=len(messages),
        message_counts=counts,
        problems=problems,
    )
