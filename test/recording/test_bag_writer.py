"""Writing bags and reading them back three ways: with `rosbags`, `mcap`'s reader and ours.

The independent readers check that the bags are rosbag2-compatible, not just readable by us;
metadata.yaml, QoS text, compression and the writer's chunk flushing are checked too.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import yaml
from bag_samples import EXTRA, QOS, TOPICS, _write_bag
from geometry_msgs.msg import Twist
from mcap.reader import make_reader
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock

from efe_glean_ros.recording.bag_format import METADATA_VERSION
from efe_glean_ros.recording.bag_qos import normalize_qos_profiles
from efe_glean_ros.recording.bag_reader import deserialize, read_bag, topics
from efe_glean_ros.recording.bag_writer import BagWriter
from efe_glean_ros.recording.msg_definitions import full_definition, type_description_hash


def _same(a: object, b: object) -> bool:
    """Field-by-field equality of two ROS messages, float32 rounding allowed for."""
    if hasattr(type(a), "get_fields_and_field_types"):
        return type(a) is type(b) and all(
            _same(getattr(a, name), getattr(b, name)) for name in a.get_fields_and_field_types()
        )
    if isinstance(a, float) or isinstance(b, float):
        return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-6)
    if isinstance(a, (str, bytes, int, bool)):
        return a == b
    a, b = list(a), list(b)  # sequences: list, array.array, numpy array
    return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list]:
    bag_dir = tmp_path_factory.mktemp("bags") / "run_0"
    schedule = _write_bag(bag_dir)
    return bag_dir, schedule


def _expected_counts(schedule: list) -> dict[str, int]:
    counts: dict[str, int] = {}
    for topic, *_ in schedule:
        counts[topic] = counts.get(topic, 0) + 1
    return counts


def test_layout_is_rosbag2s(written: tuple[Path, list]) -> None:
    bag_dir, _ = written
    assert sorted(p.name for p in bag_dir.iterdir()) == ["metadata.yaml", "run_0_0.mcap"]


def test_rosbags_reads_every_topic_and_message(written: tuple[Path, list]) -> None:
    bag_dir, schedule = written
    counts = _expected_counts(schedule)
    with AnyReader([bag_dir]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == TOPICS
        assert {c.topic: c.msgcount for c in reader.connections} == counts
        seen: dict[str, int] = {}
        for connection, timestamp, raw in reader.messages():
            message = reader.deserialize(raw, connection.msgtype)
            seen[connection.topic] = seen.get(connection.topic, 0) + 1
            if connection.topic == "/maze/position":
                assert message.header.frame_id == "maze"
            assert timestamp > 0
        assert seen == counts
        assert reader.message_count == len(schedule)


def test_mcap_reader_sees_ros2_profile_schemas_and_channels(written: tuple[Path, list]) -> None:
    bag_dir, schedule = written
    with open(bag_dir / "run_0_0.mcap", "rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == "ros2"
        assert reader.get_header().library.startswith("efe_glean_ros/")
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == len(schedule)
        assert len(summary.chunk_indexes) > 3  # small chunks: the bag spans several
        for schema in summary.schemas.values():
            assert schema.encoding == "ros2msg"
            assert schema.data.decode() == full_definition(schema.name)
        for channel in summary.channels.values():
            assert channel.message_encoding == "cdr"
            assert channel.metadata["offered_qos_profiles"] == QOS[channel.topic]
            assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
        raw = [(c.topic, m.log_time, m.data) for _, c, m in reader.iter_messages()]
    assert sorted(raw) == sorted((t, ts, d) for t, ts, d, _ in schedule)


def test_read_bag_returns_every_message_in_log_time_order(written: tuple[Path, list]) -> None:
    bag_dir, schedule = written
    contents = read_bag(bag_dir, recover=False)
    assert contents.complete and not contents.truncated and contents.error is None
    assert [m.log_time_ns for m in contents.messages] == sorted(t for _, t, _, _ in schedule)
    by_key = {(topic, t): (data, msg) for topic, t, data, msg in schedule}
    for message in contents.messages:
        data, original = by_key[(message.topic, message.log_time_ns)]
        assert message.data == data
        assert message.type_name == TOPICS[message.topic]
        assert message.publish_time_ns == message.log_time_ns
        assert _same(deserialize(message), original), message.topic
    assert topics(bag_dir) == {t: (TOPICS[t], n) for t, n in _expected_counts(schedule).items()}
    assert contents.custom_data == {
        "seed": "7", "params": json.dumps(EXTRA["params"], sort_keys=True), "note": "test"
    }
    assert contents.profile == "ros2"
    # The .mcap alone reads the same.
    assert len(read_bag(bag_dir / "run_0_0.mcap", recover=False).messages) == len(schedule)


def test_metadata_yaml_has_rosbag2_fields_and_true_counts(written: tuple[Path, list]) -> None:
    bag_dir, schedule = written
    info = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    times = [t for _, t, _, _ in schedule]
    assert info["version"] == METADATA_VERSION == 9
    assert info["storage_identifier"] == "mcap"
    assert info["ros_distro"] == "jazzy"
    assert info["message_count"] == len(schedule)
    assert info["starting_time"]["nanoseconds_since_epoch"] == min(times)
    assert info["duration"]["nanoseconds"] == max(times) - min(times)
    assert info["relative_file_paths"] == ["run_0_0.mcap"]
    assert info["files"][0]["path"] == "run_0_0.mcap"
    assert info["files"][0]["message_count"] == len(schedule)
    assert info["compression_format"] == "" and info["compression_mode"] == ""
    assert all(isinstance(v, str) for v in info["custom_data"].values())
    counts = _expected_counts(schedule)
    by_topic = {e["topic_metadata"]["name"]: e for e in info["topics_with_message_count"]}
    assert {name: e["message_count"] for name, e in by_topic.items()} == counts
    world = by_topic["/maze/world"]["topic_metadata"]
    assert world["type"] == "visualization_msgs/msg/MarkerArray"
    assert world["serialization_format"] == "cdr"
    assert world["offered_qos_profiles"][0]["durability"] == "transient_local"
    assert world["type_description_hash"] == type_description_hash(world["type"])


def test_compressed_chunks_read_everywhere(tmp_path: Path) -> None:
    for compression in ("zstd", "lz4"):
        bag_dir = tmp_path / compression
        schedule = _write_bag(bag_dir, steps=5, compression=compression)
        assert len(read_bag(bag_dir, recover=False).messages) == len(schedule)
        with AnyReader([bag_dir]) as reader:
            assert sum(1 for _ in reader.messages()) == len(schedule)


def test_qos_text_from_older_rosbag2_is_normalised() -> None:
    v8 = (
        "- history: 1\n  depth: 5\n  reliability: 2\n  durability: 1\n"
        "  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n"
        "  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n"
        "  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n"
        "  avoid_ros_namespace_conventions: false"
    )
    (profile,) = normalize_qos_profiles(v8)
    assert profile["reliability"] == "best_effort" and profile["durability"] == "transient_local"
    assert profile["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    assert normalize_qos_profiles("") == []
    with pytest.raises(ValueError):
        normalize_qos_profiles("- history: sometimes")


def test_writer_guards_its_api(tmp_path: Path) -> None:
    occupied = tmp_path / "occupied"
    occupied.mkdir()
    (occupied / "x").write_text("")
    with pytest.raises(FileExistsError):
        BagWriter(occupied)
    with BagWriter(tmp_path / "deep" / "new", background_flush=False) as bag:
        bag.add_topic("/cmd_vel", "geometry_msgs/msg/Twist")
        bag.add_topic("/cmd_vel", "geometry_msgs/msg/Twist")  # idempotent
        with pytest.raises(ValueError, match="added as"):
            bag.add_topic("/cmd_vel", "std_msgs/msg/ColorRGBA")
        with pytest.raises(ValueError, match="NoSuch"):
            bag.add_topic("/x", "std_msgs/msg/NoSuch")
        with pytest.raises(ValueError, match="add_topic"):
            bag.write("/unknown", b"", 1)
        with pytest.raises(ValueError):
            bag.write("/cmd_vel", serialize_message(Twist()), -1)
        bag.write("/cmd_vel", serialize_message(Twist()), 5)
        assert bag.message_counts == {"/cmd_vel": 1}
    bag.close()  # idempotent
    with pytest.raises(RuntimeError):
        bag.write("/cmd_vel", b"", 6)
    assert read_bag(tmp_path / "deep" / "new", recover=False).topics() == {
        "/cmd_vel": ("geometry_msgs/msg/Twist", 1)
    }


def test_a_slow_topic_is_flushed_by_time_and_metadata_follows(tmp_path: Path) -> None:
    now = [0.0]
    bag_dir = tmp_path / "slow"
    bag = BagWriter(bag_dir, flush_period_s=1.0, background_flush=False, clock=lambda: now[0])
    meta = lambda: yaml.safe_load((bag_dir / "metadata.yaml").read_text())[  # noqa: E731
        "rosbag2_bagfile_information"
    ]
    assert meta()["message_count"] == 0  # written at open
    bag.add_topic("/clock", "rosgraph_msgs/msg/Clock")
    bag.write("/clock", serialize_message(Clock()), 10)
    assert bag.pending_messages == 1 and meta()["message_count"] == 0
    assert not bag.flush_if_due()  # not yet due
    now[0] = 1.5  # the period passed with no further message: the timer's call closes it
    assert bag.flush_if_due()
    assert bag.pending_messages == 0 and meta()["message_count"] == 1
    assert len(read_bag(bag_dir).messages) == 1  # readable while still open
    bag.write("/clock", serialize_message(Clock()), 20)
    now[0] = 3.0
    bag.write("/clock", serialize_message(Clock()), 30)  # due: this write closes the chunk
    assert bag.pending_messages == 0 and meta()["message_count"] == 3
    bag.close()
    assert read_bag(bag_dir, recover=False).complete

