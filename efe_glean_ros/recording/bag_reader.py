"""Read rosbag2 MCAP bags, including the truncated ones a killed recorder leaves.

A bag is a directory (its storage files from metadata.yaml, else `*.mcap`) or one .mcap file.
`mcap_scan` reads each file's bytes robustly; this module resolves channels into topics and
ROS types, checks the encodings and metadata.yaml's counts, and collects every problem into
`BagContents.problems` (recover=True) or raises it as `BagError` (recover=False).

`deserialize` turns a message into an rclpy message object (importing rclpy lazily);
`bag_repair.repair_bag` rewrites a crashed bag into a finalised one.
"""

from __future__ import annotations

import dataclasses
import functools
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path, PurePath
from typing import Any

import yaml
from mcap.records import Channel

from msg_defs import contract

from .bag_format import CUSTOM_DATA_RECORD, MESSAGE_ENCODING, METADATA_FILE, ROSBAG2_RECORD
from .mcap_scan import BagError, FileScan, describe, scan_file

_SCHEMA_ENCODINGS = ("ros2msg", "ros2idl")  # what rosbag2 writes (idl when no .msg exists)
_TYPE_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*/(msg|srv|action)/[A-Za-z][A-Za-z0-9_]*$")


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
# Bags: directories and files


def load_metadata(bag_dir: Path, problems: list[str], recover: bool) -> dict[str, Any] | None:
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
        message = f"{path}: unreadable metadata ({describe(err)})"
        if not recover:
            raise BagError(message) from None
        problems.append(message)
        return None
    return info


def storage_files(
    path: Path, problems: list[str], recover: bool
) -> tuple[Path | None, list[Path], dict[str, Any] | None]:
    """(bag directory or None, .mcap files to read, metadata information or None)."""
    if not path.exists():
        raise BagError(f"{path}: no such bag directory or file")
    if path.is_dir():
        info = load_metadata(path, problems, recover)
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


def resolve_topics(
    scans: list[FileScan], problems: list[str], recover: bool
) -> tuple[list[BagMessage], dict[str, TopicInfo]]:
    """Turn channel ids into topics and types, checking encodings; messages in log-time order."""
    messages: list[BagMessage] = []
    topic_info: dict[str, TopicInfo] = {}
    for scan in scans:
        usable: dict[int, tuple[str, str]] = {}
        for channel in scan.channels.values():
            what = channel_problem(scan, channel)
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


def channel_problem(scan: FileScan, channel: Channel) -> str | None:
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


def custom_data(info: dict[str, Any] | None, scans: list[FileScan]) -> dict[str, str]:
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
    bag_dir, files, info = storage_files(path, problems, recover)
    scans = [scan_file(f, recover) for f in files]
    for scan in scans:
        problems.extend(scan.problems)
    messages, topic_info = resolve_topics(scans, problems, recover)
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
        custom_data=custom_data(info, scans),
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
def _message_class(type_name: str) -> type:
    """The rclpy message class of "pkg/msg/Type"; BagError if it is not installed."""
    if not _TYPE_RE.match(type_name):
        raise BagError(f"unknown message type {type_name!r} (want pkg/msg/Type)")
    try:
        return contract.message_class(type_name)
    except (ValueError, ImportError, AttributeError):
        package, kind, name = type_name.split("/")
        raise BagError(
            f"unknown message type {type_name!r}: no Python module {package}.{kind} with "
            f"class {name} (is the interface package installed and sourced?)"
        ) from None


def deserialize(msg: BagMessage) -> Any:
    """Turn a recorded message back into an rclpy message object (imports rclpy lazily)."""
    cls = _message_class(msg.type_name)
    from rclpy.serialization import deserialize_message

    try:
        return deserialize_message(msg.data, cls)
    except Exception as err:  # noqa: BLE001 - the C layer raises assorted types for bad CDR
        raise BagError(
            f"cannot deserialise a {msg.type_name} on {msg.topic} at log time "
            f"{msg.log_time_ns}: {describe(err)}"
        ) from None
