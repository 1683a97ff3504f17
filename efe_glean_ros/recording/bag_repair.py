"""Repair a crashed or damaged rosbag2 MCAP bag into a finalised one, keeping the original.

What `bag_reader.read_bag` recovers (every whole chunk, see `mcap_scan`) is written into a new
MCAP with summary and index, and metadata.yaml gets the true counts.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path, PurePath
from typing import Any

import yaml
from mcap.writer import CompressionType, Writer

from .bag_format import LIBRARY, METADATA_FILE, PROFILE, ROSBAG2_RECORD
from .bag_metadata import FileStats, TopicStats, bagfile_information, write_metadata_file
from .bag_qos import normalize_qos_profiles, qos_profiles_yaml
from .bag_reader import channel_problem, custom_data, load_metadata, resolve_topics, storage_files
from .mcap_scan import BagError, FileScan, scan_file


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


def _usable_channels(scan: FileScan) -> set[int]:
    """Ids of the channels whose messages can be read as ROS 2 messages."""
    return {c.id for c in scan.channels.values() if channel_problem(scan, c) is None}


def _unique_damaged_path(path: Path) -> Path:
    candidate = path.with_name(path.name + ".damaged")
    number = 1
    while candidate.exists():
        candidate = path.with_name(f"{path.name}.damaged.{number}")
        number += 1
    return candidate


def _rewrite(scan: FileScan, info_for_record: dict[str, Any], target: Path) -> None:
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
            if channel_problem(scan, channel) is not None:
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
    scans: list[FileScan], counts: dict[str, int], old: dict[str, Any] | None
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
            if channel.topic in stats or channel_problem(scan, channel) is not None:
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
    bag_dir, files, info = storage_files(path, problems, recover=True)
    if bag_dir is None and (path.parent / METADATA_FILE).exists():
        # A single-file bag's storage file: keep its metadata.yaml in step. (For a bag split
        # over several files, repair the directory, so metadata.yaml keeps listing them all.)
        parent_info = load_metadata(path.parent, [], recover=True)
        listed = (parent_info or {}).get("relative_file_paths")
        if not isinstance(listed, list) or [PurePath(str(x)).name for x in listed] == [path.name]:
            bag_dir, info = path.parent, parent_info
    scans = [scan_file(f, recover=True) for f in files]
    for scan in scans:
        problems.extend(scan.problems)
    resolve_problems: list[str] = []
    messages, topic_info = resolve_topics(scans, resolve_problems, recover=True)
    problems.extend(resolve_problems)
    counts = {name: t.message_count for name, t in topic_info.items()}
    custom = custom_data(info, scans)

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
            check = scan_file(tmp, recover=True)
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
