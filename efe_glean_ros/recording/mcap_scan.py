"""Scan one MCAP file's bytes robustly: every whole chunk, with the offset of each problem.

Why not just `mcap.reader.make_reader`? Its seeking reader starts from the summary at the end
of the file, which a SIGKILLed recorder never wrote, and both its readers stop with a bare
exception (struct.error, UnicodeDecodeError, EndOfFile, ...) at the first bad byte, without
saying where. Recovery needs more: keep every chunk that is whole, skip a damaged one, find the
next good chunk after garbage, and report the byte offset of each problem. So this module does
its own record framing (opcode + length, bounds-checked against the file; the helpers are in
`mcap_records`) and hands each record body to the `mcap` library's record parsers
(`mcap.records.*.read`) and its chunk decompression and CRC check
(`mcap.stream_reader.get_chunk_data_stream`), reading the file front to back like the library's
stream reader does. The CRCs our writer puts on every chunk and on the data section make damage
detectable; after garbage, reading resumes at the next chunk whose CRC checks out.

Every problem becomes a `BagError` (recover=False) or an entry in `FileScan.problems`
(recover=True), never another exception type. A file that is not an MCAP at all (missing,
empty, wrong magic) raises `BagError` either way.

`scan_file` returns the raw records (schemas, channels, messages by channel id, metadata);
`bag_reader` resolves them into topics and `bag_repair` rewrites them. `BagError` lives here,
below both of them, so that all three raise the same type.
"""

from __future__ import annotations

import mmap
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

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

from .mcap_records import (
    _FOOTER_LENGTH,
    _HEAD,
    MAGIC,
    _chunk_data,
    _chunk_records,
    _crc,
    _record_name,
    _resync,
    _stream,
)


class BagError(Exception):
    """A bag cannot be read (or repaired); the message names the file and what is wrong."""


@dataclass
class _RawMessage:
    channel_id: int
    log_time: int
    publish_time: int
    data: bytes


@dataclass
class FileScan:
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


def _register(scan: FileScan, record: Schema | Channel, where: str) -> None:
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


def _adopt_summary(scan: FileScan) -> None:
    """Take the staged summary schemas/channels (their CRC checked out)."""
    for record in scan.staged:
        _register(scan, record, "the summary")
    scan.staged.clear()


def _settle_unverified(scan: FileScan, verified: bool) -> None:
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


def scan_file(path: Path, recover: bool) -> FileScan:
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


def _scan_bytes(path: Path, data: Any, size: int, recover: bool) -> FileScan:
    scan = FileScan(path, recover)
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
                scan.problem(f"damaged chunk at byte {pos} left out: {describe(err)}")
            else:
                scan.problem(f"damaged {_record_name(opcode)} at byte {pos}: {describe(err)}")
        pos = end
    if scan.unverified:  # no DataEnd reached (truncated file)
        _settle_unverified(scan, verified=False)
    return scan


def describe(err: BaseException) -> str:
    text = str(err) or type(err).__name__
    return f"{type(err).__name__}: {text}" if type(err).__name__ not in text else text



def _raw(record: Message) -> _RawMessage:
    return _RawMessage(record.channel_id, record.log_time, record.publish_time, record.data)


def _handle_record(
    scan: FileScan, data: Any, pos: int, opcode: int, length: int, body: bytes, in_summary: bool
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
    scan: FileScan, data: Any, size: int, pos: int, end: int, footer: Footer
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

