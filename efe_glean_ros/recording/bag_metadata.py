"""metadata.yaml: a bag's topics, files and counts in rosbag2's format (metadata version 9).

rosbag2 describes a bag in `metadata.yaml` beside its storage files; `ros2 bag info/play` and
rosbags read it, and the same mapping goes into the .mcap as the `rosbag2` metadata record. This
module builds that mapping from topic and file counts, dumps it as rosbag2's YAML encoder does,
and replaces the file atomically, so that a reader never sees half a file: the writer rewrites
it after every chunk, the repair tool once.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from .bag_format import (
    MESSAGE_ENCODING,
    METADATA_FILE,
    METADATA_VERSION,
    ROS_DISTRO,
    STORAGE_IDENTIFIER,
)
from .bag_qos import normalize_qos_profiles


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
