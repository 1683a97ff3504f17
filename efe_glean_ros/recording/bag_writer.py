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

import functools
import json
import os
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import yaml
from mcap.exceptions import UnsupportedCompressionError
from mcap.writer import CompressionType, Writer

from .msg_definitions import full_definition, split_type_name, type_description_hash


def _version(distribution: str) -> str:
    try:
        return version(distribution)
    except PackageNotFoundError:  # e.g. running from a source tree that was never installed
        return "unknown"


_MCAP_VERSION = _version("mcap")
_OWN_VERSION = _version("efe_glean_ros")

PROFILE = "ros2"  # MCAP profile: message encoding cdr, schema encoding ros2msg
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
STORAGE_IDENTIFIER = "mcap"
# rosbag2 metadata version. Jazzy writes 9 (QoS as names, e.g. "reliable", and as a YAML list
# in metadata.yaml); rosbags 0.11 reads versions up to 9, and rosbag2 Jazzy reads 9.
METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
LIBRARY = f"efe_glean_ros/{_OWN_VERSION} (mcap-python/{_MCAP_VERSION})"
METADATA_FILE = "metadata.yaml"
# MCAP metadata record with the caller's custom data, written right after the header so the
# .mcap alone still says which run it is when metadata.yaml is lost.
CUSTOM_DATA_RECORD = "efe_glean_ros"
# rosbag2 writes its bag metadata into the MCAP as a metadata record of this name at close,
# which `ros2 bag info file.mcap` reads when it is given the file without metadata.yaml.
ROSBAG2_RECORD = "rosbag2"

_COMPRESSION = {
    "none": CompressionType.NONE,
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
}

# RMW_DURATION_INFINITE as rosbag2 Jazzy writes it; and the "infinite" values older RMWs gave
# (rosbag2's qos.cpp maps them to the same thing when it reads a bag).
_INFINITE = {"sec": 9223372036, "nsec": 854775807}
_FOXY_INFINITES = {(2147483647, 4294967295), (2147483647, 2147483647), (9223372036, 854775807)}

# rmw enum values (as v8 metadata writes them) -> the names v9 writes.
_HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
_RELIABILITY = {
    0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown", 4: "best_available",
}
_DURABILITY = {
    0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown", 4: "best_available",
}
_LIVELINESS = {
    0: "system_default", 1: "automatic", 2: "manual_by_node", 3: "manual_by_topic",
    4: "unknown", 5: "best_available",
}
_POLICIES = {
    "history": _HISTORY,
    "reliability": _RELIABILITY,
    "durability": _DURABILITY,
    "liveliness": _LIVELINESS,
}
# What a profile that leaves a policy out gets: the rclcpp default publisher QoS.
_DEFAULT_PROFILE: dict[str, Any] = {
    "history": "keep_last",
    "depth": 10,
    "reliability": "reliable",
    "durability": "volatile",
    "deadline": dict(_INFINITE),
    "lifespan": dict(_INFINITE),
    "liveliness": "automatic",
    "liveliness_lease_duration": dict(_INFINITE),
    "avoid_ros_namespace_conventions": False,
}


# --------------------------------------------------------------------------------------------
# QoS profiles: rosbag2 stores the publishers' offered QoS with every topic.


def _policy_name(key: str, value: Any) -> str:
    names = _POLICIES[key]
    if isinstance(value, bool):
        raise ValueError(f"QoS {key} must be a name or an rmw enum number, not {value!r}")
    if isinstance(value, int):
        if value not in names:
            raise ValueError(f"unknown QoS {key} value {value}")
        return names[value]
    if isinstance(value, str) and value.lower() in names.values():
        return value.lower()
    raise ValueError(f"unknown QoS {key} {value!r} (want one of {sorted(names.values())})")


def _duration(key: str, value: Any) -> dict[str, int]:
    if not isinstance(value, Mapping) or not {"sec", "nsec"} <= set(value):
        raise ValueError(f"QoS {key} must be a mapping with sec and nsec, not {value!r}")
    sec, nsec = value["sec"], value["nsec"]
    if not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in (sec, nsec)):
        raise ValueError(f"QoS {key} sec/nsec must be non-negative integers, not {value!r}")
    if (sec, nsec) in _FOXY_INFINITES or sec * 1_000_000_000 + nsec >= 2**63 - 1:
        return dict(_INFINITE)
    return {"sec": sec, "nsec": nsec}


@functools.cache  # metadata.yaml is rewritten after every chunk: parse each QoS text once
def normalize_qos_profiles(text: str) -> list[dict[str, Any]]:
    """Parse an `offered_qos_profiles` YAML text into v9 form (policy names, Jazzy infinity).

    Accepts what rosbag2 wrote in any version: v9 names ("reliable") or v4-v8 rmw enum numbers
    (1), and the "infinite" durations of older RMWs. A policy left out gets rclcpp's default, so
    the result always has every key that rosbag2 and rosbags require. "" means no profile.
    Raises ValueError for text that is not a list of QoS mappings.
    """
    if not text.strip():
        return []
    try:
        items = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ValueError(f"offered_qos_profiles is not YAML: {err}") from None
    if items is None:
        return []
    if not isinstance(items, list) or not all(isinstance(x, Mapping) for x in items):
        raise ValueError(f"offered_qos_profiles must be a YAML list of mappings, got {items!r}")
    profiles: list[dict[str, Any]] = []
    for item in items:
        merged = {**_DEFAULT_PROFILE, **item}
        depth = merged["depth"]
        if not isinstance(depth, int) or isinstance(depth, bool) or depth < 0:
            raise ValueError(f"QoS depth must be a non-negative integer, not {depth!r}")
        profiles.append(
            {
                "history": _policy_name("history", merged["history"]),
                "depth": depth,
                "reliability": _policy_name("reliability", merged["reliability"]),
                "durability": _policy_name("durability", merged["durability"]),
                "deadline": _duration("deadline", merged["deadline"]),
                "lifespan": _duration("lifespan", merged["lifespan"]),
                "liveliness": _policy_name("liveliness", merged["liveliness"]),
                "liveliness_lease_duration": _duration(
                    "liveliness_lease_duration", merged["liveliness_lease_duration"]
                ),
                "avoid_ros_namespace_conventions": bool(merged["avoid_ros_namespace_conventions"]),
            }
        )
    return profiles


def qos_profiles_yaml(profiles: Sequence[Mapping[str, Any]]) -> str:
    """The YAML text rosbag2 Jazzy puts in a channel's `offered_qos_profiles` ("" if none)."""
    if not profiles:
        return ""
    return yaml.safe_dump(
        [dict(p) for p in profiles], sort_keys=False, default_flow_style=False
    ).rstrip("\n")


def qos_profile_yaml(
    *, depth: int = 10, reliable: bool = True, transient_local: bool = False
) -> str:
    """The `offered_qos_profiles` text of one keep-last publisher, for `BagWriter.add_topic`."""
    profile = dict(_DEFAULT_PROFILE)
    profile.update(
        depth=depth,
        reliability="reliable" if reliable else "best_effort",
        durability="transient_local" if transient_local else "volatile",
    )
    return qos_profiles_yaml(normalize_qos_profiles(qos_profiles_yaml([profile])))


# --------------------------------------------------------------------------------------------
# metadata.yaml


@dataclass
class TopicStats:
    """One topic as metadata.yaml describes it: its type, QoS, hash and message count."""

    name: str
    type_name: str  # "pkg/msg/Type"
    offered_qos_profiles: str = ""  # YAML text as in the MCAP channel (v9 form)
    type_description_hash: str = ""  # "RIHS01_..." or "" (readers then skip the hash check)
    message_count: int = 0


@dataclass
class FileStats:
    """One storage file of a bag: its name relative to the bag directory, times and count."""

    path: str
    start_ns: int = 0  # earliest log time; 0 when the file has no message
    end_ns: int = 0  # latest log time
    message_count: int = 0


def custom_data_strings(extra: Mapping[str, Any] | None) -> dict[str, str]:
    """Make `custom_data` a str -> str map, as rosbag2 requires: non-strings become JSON."""
    out: dict[str, str] = {}
    for key, value in (extra or {}).items():
        if not isinstance(key, str):
            raise ValueError(f"custom_data keys must be strings, not {key!r}")
        out[key] = value if isinstance(value, str) else json.dumps(value, sort_keys=True)
    return out


def bagfile_information(
    files: Sequence[FileStats],
    topics: Sequence[TopicStats],
    custom_data: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """The `rosbag2_bagfile_information` mapping (metadata version 9) of a bag.

    Field order and content follow rosbag2's YAML encoder. `compression_format/mode` stay
    empty: they describe rosbag2's file/message compression, which MCAP chunk compression
    is not.
    """
    counted = [f for f in files if f.message_count]
    start = min((f.start_ns for f in counted), default=0)
    end = max((f.end_ns for f in counted), default=0)
    return {
        "version": METADATA_VERSION,
        "storage_identifier": STORAGE_IDENTIFIER,
        "duration": {"nanoseconds": end - start},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(f.message_count for f in files),
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.type_name,
                    "serialization_format": MESSAGE_ENCODING,
                    "offered_qos_profiles": normalize_qos_profiles(t.offered_qos_profiles),
                    "type_description_hash": t.type_description_hash,
                },
                "message_count": t.message_count,
            }
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f.path for f in files],
        "files": [
            {
                "path": f.path,
                "starting_time": {"nanoseconds_since_epoch": f.start_ns},
                "duration": {"nanoseconds": f.end_ns - f.start_ns},
                "message_count": f.message_count,
            }
            for f in files
        ],
        "custom_data": dict(custom_data or {}),
        "ros_distro": ROS_DISTRO,
    }


# libyaml's emitter when PyYAML has it: metadata.yaml is rewritten after every chunk, and the
# pure-Python emitter costs ~15 ms per rewrite.
_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


def dump_metadata(info: Mapping[str, Any]) -> str:
    """metadata.yaml text: the information under its `rosbag2_bagfile_information` key."""
    return yaml.dump(
        {"rosbag2_bagfile_information": dict(info)}, Dumper=_DUMPER, sort_keys=False,
        default_flow_style=False,
    )


def write_metadata_file(bag_dir: Path, info: Mapping[str, Any], *, fsync: bool = False) -> Path:
    """Replace `bag_dir/metadata.yaml` atomically: a reader sees the old file or the new one.

    `fsync` also forces the new text to disk before the rename (for power cuts; a killed
    process does not need it).
    """
    path = bag_dir / METADATA_FILE
    tmp = bag_dir / f".{METADATA_FILE}.tmp"
    with open(tmp, "w", encoding="utf-8") as out:
        out.write(dump_metadata(info))
        if fsync:
            out.flush()
            os.fsync(out.fileno())
    os.replace(tmp, path)
    return path


# --------------------------------------------------------------------------------------------
# The writer


class _CountingFile:
    """A write-only file that knows its position without asking the OS.

    The mcap Writer writes to the stream only when it finishes a chunk (or a record outside
    chunks), so a changed position after `add_message` tells us that it just closed a full
    chunk, which must then be handed to the OS. Counting here saves an lseek per message.
    """

    def __init__(self, raw: IO[bytes]) -> None:
        self.raw = raw
        self.position = 0

    def write(self, data: bytes) -> int:
        written = self.raw.write(data)
        self.position += len(data)
        return written if written is not None else len(data)

    def tell(self) -> int:
        return self.position

    def flush(self) -> None:
        self.raw.flush()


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
        self._file = _CountingFile(self._raw)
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
