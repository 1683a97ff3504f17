"""Write a rosbag2-compatible MCAP bag that survives its recorder being killed.

A bag is a directory with `<name>_0.mcap` and `metadata.yaml`, laid out as rosbag2's MCAP
storage plugin lays it out (Jazzy, metadata version 9), so `ros2 bag info/play`, Foxglove and
`rosbags` read it without knowing this project.

Crash safety. MCAP keeps its index (the summary) at the end of the file, so a recorder killed
with SIGKILL leaves a file without one; what a reader can still use is every chunk that reached
the operating system whole. The writer therefore

- hands every finished chunk (and the records before it) to the OS at once (`file.flush()`),
  so a killed process loses at most the chunk it was filling; fsync to the disk is periodic
  (`fsync_period_s`) because it only matters for a power cut, not for a killed process;
- closes the current chunk at least every `flush_period_s` even when it is not full, so a slow
  topic is not held in memory (and lost on a kill) for minutes: on the next `write` that finds
  the period over, and from a small background thread when no write comes at all;
- rewrites `metadata.yaml` atomically (temporary file + `os.replace`) after every chunk and at
  `close()`, so a killed recorder leaves a `metadata.yaml` at most one chunk behind the file;
- writes chunk CRCs and the data-section CRC, so a reader can tell a damaged chunk from a good
  one (rosbag2 switches chunk CRCs off by default; we keep them for recovery).

`bag_reader.read_bag` recovers such a file and `bag_repair.repair_bag` turns it back into a
finalised bag. This module uses only `mcap`, PyYAML and the `.msg` files; no rclpy.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import yaml
from mcap.exceptions import UnsupportedCompressionError
from mcap.writer import CompressionType, Writer

from .bag_format import (
    CUSTOM_DATA_RECORD,
    LIBRARY,
    MESSAGE_ENCODING,
    METADATA_FILE,
    PROFILE,
    ROSBAG2_RECORD,
    SCHEMA_ENCODING,
)
from .bag_metadata import (
    FileStats,
    TopicStats,
    bagfile_information,
    custom_data_strings,
    write_metadata_file,
)
from .bag_qos import normalize_qos_profiles, qos_profiles_yaml
from .counting_file import CountingFile
from .msg_definitions import full_definition, split_type_name, type_description_hash

_COMPRESSION = {
    "none": CompressionType.NONE,
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
}


@dataclass
class _Topic:
    stats: TopicStats
    channel_id: int


class BagWriter:
    """Records serialized (CDR) messages into a new rosbag2 MCAP bag directory.

    Usage:

        with BagWriter(Path("runs/trial_0"), metadata_extra={"seed": 3}) as bag:
            bag.add_topic("/maze/position", "geometry_msgs/msg/PointStamped", qos_yaml)
            bag.write("/maze/position", cdr_bytes, log_time_ns)

    `bag_dir` must not exist or be empty (a recording is never overwritten); its parents are
    created. The storage file is `<name>_0.mcap`, `name` defaulting to the directory's name
    (rosbag2's naming). Thread-safe: one lock guards the MCAP writer, which the background
    flusher shares. Do not call it from a signal handler; let the handler request a shutdown
    and call `close()` from normal code.
    """

    def __init__(
        self,
        bag_dir: Path | str,
        *,
        name: str | None = None,
        chunk_size: int = 64 * 1024,  # bytes; small, so a kill loses little (rosbag2: 768 KiB)
        flush_period_s: float = 1.0,  # a chunk is closed at least this often while data comes
        fsync_period_s: float | None = 5.0,  # fsync at most this often (None: only at close)
        metadata_extra: Mapping[str, Any] | None = None,  # -> custom_data (non-str as JSON)
        compression: str = "none",  # MCAP chunk compression: "none", "zstd" or "lz4"
        background_flush: bool = True,  # thread that closes idle chunks when no write comes
        clock: Callable[[], float] = time.monotonic,  # seconds; injectable for tests
    ) -> None:
        if not isinstance(chunk_size, int) or chunk_size <= 0:
            raise ValueError(f"chunk_size must be a positive number of bytes, not {chunk_size!r}")
        if not flush_period_s > 0:
            raise ValueError(f"flush_period_s must be positive, not {flush_period_s!r}")
        if fsync_period_s is not None and not fsync_period_s >= 0:
            raise ValueError(f"fsync_period_s must be >= 0 or None, not {fsync_period_s!r}")
        if compression not in _COMPRESSION:
            raise ValueError(
                f"compression must be one of {sorted(_COMPRESSION)}, not {compression!r}"
            )
        self._custom_data = custom_data_strings(metadata_extra)

        self.bag_dir = Path(bag_dir)
        stem = self.bag_dir.name if name is None else name
        if not stem or "/" in stem or stem in (".", ".."):
            raise ValueError(f"bag name must be a plain file name, not {stem!r}")
        self.mcap_path = self.bag_dir / f"{stem}_0.mcap"
        self.metadata_path = self.bag_dir / METADATA_FILE
        if self.bag_dir.exists() and not self.bag_dir.is_dir():
            raise FileExistsError(f"bag path {self.bag_dir} exists and is not a directory")
        self.bag_dir.mkdir(parents=True, exist_ok=True)
        if any(self.bag_dir.iterdir()):
            raise FileExistsError(
                f"bag directory {self.bag_dir} exists and is not empty; refusing to overwrite "
                "a recording (choose a new directory)"
            )

        self._flush_period_s = float(flush_period_s)
        self._fsync_period_s = fsync_period_s
        self._clock = clock
        self._lock = threading.RLock()
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}  # type name -> schema id
        self._start_ns: int | None = None
        self._end_ns = 0
        self._count = 0
        self._pending = 0  # messages in the chunk being filled (not yet handed to the OS)
        self._closed = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        now = self._clock()
        self._last_chunk_close = now
        self._last_fsync = now

        self._raw = open(self.mcap_path, "xb")  # noqa: SIM115 - closed in close()
        self._file = CountingFile(self._raw)
        try:
            self._writer = Writer(
                self._file,
                chunk_size=chunk_size,
                compression=_COMPRESSION[compression],
                enable_crcs=True,
                enable_data_crcs=True,
            )
            if not callable(getattr(self._writer, "flush", None)):  # pragma: no cover
                raise RuntimeError("mcap >= 1.3 is needed (Writer.flush closes a chunk early)")
            self._writer.start(profile=PROFILE, library=LIBRARY)
            if self._custom_data:
                self._writer.add_metadata(CUSTOM_DATA_RECORD, dict(self._custom_data))
            # rosbag2's own record, here already at the start: a reader of a bare .mcap that
            # lost its end (`ros2 bag info` scanning a killed recording) learns metadata
            # version 9 from it, and so parses the QoS names. close() writes the full one.
            self._write_rosbag2_record()
            self._file.flush()  # a bag killed now still has its header
            self._write_metadata()
        except BaseException as err:
            self._raw.close()
            if isinstance(err, UnsupportedCompressionError):
                self.mcap_path.unlink()
                raise ValueError(f"compression {compression!r} is unavailable: {err}") from None
            raise

        if background_flush:
            self._thread = threading.Thread(
                target=self._flush_loop, name=f"BagWriter-flush:{stem}", daemon=True
            )
            self._thread.start()

    # ---------------------------------------------------------------------------------- API

    def add_topic(self, topic: str, type_name: str, offered_qos_profiles: str = "") -> None:
        """Declare a topic before writing to it (a second identical call does nothing).

        `type_name` is "pkg/msg/Type"; its full definition becomes the MCAP schema.
        `offered_qos_profiles` is the YAML text rosbag2 stores (any version; stored in v9
        form). Raises ValueError for an unknown type, bad QoS text, or a topic already added
        with another type.
        """
        package, name = split_type_name(type_name)
        canonical = f"{package}/msg/{name}"
        qos_text = qos_profiles_yaml(normalize_qos_profiles(offered_qos_profiles))
        with self._lock:
            self._check_open()
            before = self._file.position
            known = self._topics.get(topic)
            if known is not None:
                if known.stats.type_name != canonical:
                    raise ValueError(
                        f"topic {topic!r} was added as {known.stats.type_name}, not {canonical}"
                    )
                return
            schema_id = self._schemas.get(canonical)
            if schema_id is None:
                definition = full_definition(canonical)
                schema_id = self._writer.register_schema(
                    canonical, SCHEMA_ENCODING, definition.encode("utf-8")
                )
                self._schemas[canonical] = schema_id
            type_hash = type_description_hash(canonical)
            channel_id = self._writer.register_channel(
                topic,
                MESSAGE_ENCODING,
                schema_id,
                {"offered_qos_profiles": qos_text, "topic_type_hash": type_hash},
            )
            self._topics[topic] = _Topic(
                TopicStats(topic, canonical, qos_text, type_hash, 0), channel_id
            )
            if self._file.position != before:  # registering can close a full chunk too
                self._chunk_closed()

    def write(
        self,
        topic: str,
        cdr_bytes: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
    ) -> None:
        """Append one serialized message. `log_time_ns`: receive time, ns (rosbag2's timestamp).

        `publish_time_ns` defaults to the log time. Closes the chunk when it is full or when
        `flush_period_s` has passed since the last one was closed.
        """
        if not isinstance(log_time_ns, int) or not 0 <= log_time_ns < 2**64:
            raise ValueError(f"log_time_ns must be an integer in [0, 2**64), not {log_time_ns!r}")
        publish = log_time_ns if publish_time_ns is None else publish_time_ns
        if not isinstance(publish, int) or not 0 <= publish < 2**64:
            raise ValueError(f"publish_time_ns must be an integer in [0, 2**64), not {publish!r}")
        with self._lock:
            self._check_open()
            entry = self._topics.get(topic)
            if entry is None:
                raise ValueError(f"topic {topic!r} was not added (call add_topic first)")
            before = self._file.position
            self._writer.add_message(entry.channel_id, log_time_ns, bytes(cdr_bytes), publish)
            entry.stats.message_count += 1
            self._count += 1
            self._pending += 1
            if self._start_ns is None or log_time_ns < self._start_ns:
                self._start_ns = log_time_ns
            self._end_ns = max(self._end_ns, log_time_ns)
            if self._file.position != before:  # the mcap writer just closed a full chunk
                self._chunk_closed()
            elif self._clock() - self._last_chunk_close >= self._flush_period_s:
                self._close_chunk()

    def update_custom_data(self, extra: Mapping[str, Any]) -> None:
        """Add run information learnt while recording (e.g. a trial's seed) to `custom_data`:
        it reaches metadata.yaml at the next chunk and the final summary at `close()`."""
        with self._lock:
            self._custom_data.update(custom_data_strings(extra))

    def flush(self) -> None:
        """Close the current chunk now and hand it to the OS (no-op if it is empty)."""
        with self._lock:
            self._check_open()
            self._close_chunk()

    def flush_if_due(self) -> bool:
        """Close the current chunk if it holds messages older than `flush_period_s`.

        The background thread calls this; a caller without it (background_flush=False) can
        call it from its own timer. Returns whether a chunk was closed.
        """
        with self._lock:
            if self._closed or not self._pending:
                return False
            if self._clock() - self._last_chunk_close < self._flush_period_s:
                return False
            self._close_chunk()
            return True

    def close(self) -> None:
        """Finalise the MCAP (summary, indexes, footer) and the final metadata.yaml.

        Idempotent. After close the bag is complete: readers need no recovery.
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._stop.set()
            try:
                info = self._write_rosbag2_record()
                self._writer.finish()
                self._raw.flush()
                os.fsync(self._raw.fileno())
            finally:
                self._raw.close()
            self._pending = 0
            write_metadata_file(self.bag_dir, info, fsync=True)
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # ---------------------------------------------------------------------------- counters

    @property
    def closed(self) -> bool:
        """Whether close() has run."""
        return self._closed

    @property
    def message_count(self) -> int:
        """Messages written so far, all topics."""
        return self._count

    @property
    def message_counts(self) -> dict[str, int]:
        """Messages written so far per topic (topics without messages included)."""
        with self._lock:
            return {name: t.stats.message_count for name, t in self._topics.items()}

    @property
    def pending_messages(self) -> int:
        """Messages in the chunk being filled: what a SIGKILL now would lose."""
        return self._pending

    # ----------------------------------------------------------------------------- helpers

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"bag {self.bag_dir} is closed")

    def _close_chunk(self) -> None:
        """Finish the chunk in progress early (mcap's public Writer.flush) and publish it."""
        if not self._pending:
            self._last_chunk_close = self._clock()
            return
        self._writer.flush()  # finalises the chunk + its message indexes, flushes the stream
        self._chunk_closed()

    def _chunk_closed(self) -> None:
        """A chunk is in the stream: push it to the OS, maybe to disk, and record the counts."""
        self._file.flush()
        now = self._clock()
        if self._fsync_period_s is not None and now - self._last_fsync >= self._fsync_period_s:
            os.fsync(self._raw.fileno())
            self._last_fsync = now
        self._pending = 0
        self._last_chunk_close = now
        self._write_metadata()

    def _information(self) -> dict[str, Any]:
        file_stats = FileStats(
            self.mcap_path.name, self._start_ns or 0, self._end_ns, self._count
        )
        return bagfile_information(
            [file_stats], [t.stats for t in self._topics.values()], self._custom_data
        )

    def _write_rosbag2_record(self) -> dict[str, Any]:
        info = self._information()
        serialized = yaml.safe_dump(info, sort_keys=False)
        self._writer.add_metadata(ROSBAG2_RECORD, {"serialized_metadata": serialized})
        return info

    def _write_metadata(self) -> None:
        write_metadata_file(self.bag_dir, self._information())

    def _flush_loop(self) -> None:
        # Wake twice per period so an idle chunk is closed at most 1.5 periods after its
        # predecessor; the stop event ends the loop at close().
        while not self._stop.wait(self._flush_period_s / 2):
            try:
                self.flush_if_due()
            except Exception:  # noqa: BLE001 - a failing disk must not kill the process
                # The next write() or close() meets the same error and raises it to the owner.
                return
