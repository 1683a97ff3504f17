"""Recording I/O: schema text, writing, reading back three ways, crash recovery, damaged input.

Real CDR bytes come from rclpy's serializer for every message type of the interface contract,
so a bag written here is what the recorder node will write. Independent readers (`rosbags`,
`mcap`'s own reader) check that the bags are rosbag2-compatible, not just readable by us.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import random
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml
from ament_index_python.packages import get_package_share_directory
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PointStamped, PoseStamped, Twist
from mcap.reader import make_reader
from nav_msgs.msg import Path as PathMsg
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from efe_glean_ros.recording.bag_fuzz import fuzz_reader, sample_bag
from efe_glean_ros.recording.bag_reader import (
    BagContents,
    BagError,
    BagMessage,
    deserialize,
    read_bag,
    topics,
)
from efe_glean_ros.recording.bag_repair import repair_bag
from efe_glean_ros.recording.bag_writer import (
    METADATA_VERSION,
    BagWriter,
    normalize_qos_profiles,
    qos_profile_yaml,
)
from efe_glean_ros.recording.msg_definitions import (
    SEPARATOR,
    full_definition,
    type_description_hash,
)

REPO = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------------------------
# Sample messages: one of each contract type, with content that exercises arrays and strings


def _header(step: int) -> Header:
    return Header(stamp=Time(sec=step // 2, nanosec=(step % 2) * 500_000_000), frame_id="maze")


def _sample(topic: str, step: int) -> object:
    """A message for `topic` at `step`, different at every step."""
    x = 0.1 * step
    if topic in ("/maze/position", "/agent/waypoint"):
        return PointStamped(header=_header(step), point=Point(x=x, y=2.0 * x, z=0.0))
    if topic == "/maze/colour":
        return ColorRGBA(r=0.5, g=x % 1.0, b=0.25, a=1.0)
    if topic == "/maze/range":
        return LaserScan(
            header=_header(step), angle_min=0.785, angle_increment=1.571, range_max=0.7,
            ranges=[0.1 * i + x for i in range(4)],
        )
    if topic in ("/maze/world", "/agent/candidates"):
        markers = [
            Marker(
                header=_header(step), ns="walls", id=i, type=Marker.LINE_STRIP,
                points=[Point(x=float(i), y=x), Point(x=x, y=float(i))],
                color=ColorRGBA(r=1.0, a=1.0), lifetime=Duration(sec=1), text=f"m{i}",
            )
            for i in range(3)
        ]
        return MarkerArray(markers=markers)
    if topic in ("/agent/status", "/maze/trial"):
        return DiagnosticStatus(
            level=DiagnosticStatus.OK, name="efe", message=f"step {step}", hardware_id="sim",
            values=[KeyValue(key="step", value=str(step)), KeyValue(key="efe", value=f"{x:.3f}")],
        )
    if topic == "/clock":
        return Clock(clock=_header(step).stamp)
    if topic == "/cmd_vel":
        twist = Twist()
        twist.linear.x, twist.angular.z = x, -x
        return twist
    if topic == "/agent/plan":
        poses = [PoseStamped(header=_header(step)) for _ in range(3)]
        for i, pose in enumerate(poses):
            pose.pose.position.x = x + i
        return PathMsg(header=_header(step), poses=poses)
    raise KeyError(topic)


TOPICS = {
    "/maze/position": "geometry_msgs/msg/PointStamped",
    "/maze/colour": "std_msgs/msg/ColorRGBA",
    "/maze/range": "sensor_msgs/msg/LaserScan",
    "/maze/world": "visualization_msgs/msg/MarkerArray",
    "/clock": "rosgraph_msgs/msg/Clock",
    "/agent/waypoint": "geometry_msgs/msg/PointStamped",
    "/agent/plan": "nav_msgs/msg/Path",
    "/agent/status": "diagnostic_msgs/msg/DiagnosticStatus",
    "/cmd_vel": "geometry_msgs/msg/Twist",
}
QOS = {topic: qos_profile_yaml(depth=1 if topic == "/maze/world" else 10,
                               transient_local=topic == "/maze/world") for topic in TOPICS}
EXTRA = {"seed": 7, "params": {"kp": 0.85, "mode": "lockstep"}, "note": "test"}


def _schedule(steps: int) -> list[tuple[str, int, bytes, object]]:
    """(topic, log time ns, CDR bytes, message) for `steps` steps of every topic.

    The world is published once (latched); times interleave topics within a step, and
    /cmd_vel is logged slightly out of order to check that readers sort by log time.
    """
    out = []
    base = 1_700_000_000_000_000_000
    for step in range(steps):
        for k, topic in enumerate(TOPICS):
            if topic == "/maze/world" and step:
                continue
            t = base + step * 500_000_000 + k * 1000
            if topic == "/cmd_vel":
                t -= 5000
            msg = _sample(topic, step)
            out.append((topic, t, serialize_message(msg), msg))
    return out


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


def _write_bag(bag_dir: Path, steps: int = 20, **kwargs) -> list[tuple[str, int, bytes, object]]:
    schedule = _schedule(steps)
    kwargs.setdefault("chunk_size", 2048)
    kwargs.setdefault("background_flush", False)
    with BagWriter(bag_dir, metadata_extra=EXTRA, **kwargs) as bag:
        for topic, type_name in TOPICS.items():
            bag.add_topic(topic, type_name, QOS[topic])
        for topic, t, data, _ in schedule:
            bag.write(topic, data, t)
    return schedule


# --------------------------------------------------------------------------------------------
# msg_definitions


def _msg(package: str, name: str) -> str:
    return (Path(get_package_share_directory(package)) / "msg" / f"{name}.msg").read_text()


def test_full_definition_of_a_flat_type_is_its_msg_file() -> None:
    assert full_definition("std_msgs/msg/ColorRGBA") == (
        "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n"
    )


def test_full_definition_concatenates_nested_types_like_rosbag2() -> None:
    text = full_definition("geometry_msgs/msg/PointStamped")
    # rosbag2 order: depth first, each message's dependencies sorted by name, each type once.
    expected = (
        _msg("geometry_msgs", "PointStamped")
        + f"\n{SEPARATOR}\nMSG: geometry_msgs/Point\n" + _msg("geometry_msgs", "Point")
        + f"\n{SEPARATOR}\nMSG: std_msgs/Header\n" + _msg("std_msgs", "Header")
        + f"\n{SEPARATOR}\nMSG: builtin_interfaces/Time\n" + _msg("builtin_interfaces", "Time")
    )
    assert text == expected
    for name in ("std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Point"):
        assert f"{SEPARATOR}\nMSG: {name}\n" in text
    assert text.count("MSG: ") == 3
    assert full_definition("geometry_msgs/PointStamped") == text  # short form accepted


def _fake_prefix(root: Path, files: dict[str, str]) -> Path:
    """An ament prefix with a package `bagtest_msgs` holding the given .msg files."""
    (root / "share/ament_index/resource_index/packages").mkdir(parents=True)
    (root / "share/ament_index/resource_index/packages/bagtest_msgs").write_text("")
    (root / "share/bagtest_msgs/msg").mkdir(parents=True)
    for name, text in files.items():
        (root / f"share/bagtest_msgs/msg/{name}.msg").write_text(text)
    return root


def test_full_definition_parses_msg_syntax(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    outer = textwrap.dedent("""\
        # comment line with a fake type: Bogus thing
        Header header  # a bare Header is std_msgs/Header
        int32 LIMIT=5
        string<=8 NAME_CONST="a # not a comment"
        Inner[] inners
        Inner[3] fixed
        bagtest_msgs/Inner[<=2] bounded
        string<=16 label
        float64[] values
        """)
    inner = "uint8 x\nbagtest_msgs/msg/Leaf leaf\n"
    leaf = "bool on\n"
    prefix = _fake_prefix(tmp_path, {"Outer": outer, "Inner": inner, "Leaf": leaf})
    search = f"{prefix}{os.pathsep}{os.environ['AMENT_PREFIX_PATH']}"
    monkeypatch.setenv("AMENT_PREFIX_PATH", search)
    expected = (
        outer
        + f"\n{SEPARATOR}\nMSG: bagtest_msgs/Inner\n" + inner
        + f"\n{SEPARATOR}\nMSG: bagtest_msgs/Leaf\n" + leaf
        + f"\n{SEPARATOR}\nMSG: std_msgs/Header\n" + _msg("std_msgs", "Header")
        + f"\n{SEPARATOR}\nMSG: builtin_interfaces/Time\n" + _msg("builtin_interfaces", "Time")
    )
    assert full_definition("bagtest_msgs/msg/Outer") == expected
    assert type_description_hash("bagtest_msgs/msg/Outer") == ""  # no .json: no hash


def test_full_definition_rejects_unknown_types() -> None:
    for bad in ("nosuch_msgs/msg/Foo", "std_msgs/msg/NoSuchType", "PointStamped", "a/srv/B"):
        with pytest.raises(ValueError, match="Foo|NoSuchType|PointStamped|a/srv/B"):
            full_definition(bad)


def test_type_hash_is_the_one_rosidl_installs() -> None:
    assert type_description_hash("geometry_msgs/msg/PointStamped").startswith("RIHS01_")


def test_recording_modules_do_not_import_rclpy() -> None:
    code = (
        "import sys\n"
        "import efe_glean_ros.recording.bag_writer, efe_glean_ros.recording.bag_reader\n"
        "import efe_glean_ros.recording.msg_definitions as m\n"
        "m.full_definition('sensor_msgs/msg/LaserScan')\n"
        "assert 'rclpy' not in sys.modules, 'rclpy imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], cwd=REPO, check=True, timeout=60)


# --------------------------------------------------------------------------------------------
# Writing and reading back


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


# --------------------------------------------------------------------------------------------
# Crash: SIGKILL while recording


CHILD = """
import os, pickle, signal, sys
from pathlib import Path
from efe_glean_ros.recording.bag_writer import BagWriter
bag_dir, data_file = Path(sys.argv[1]), sys.argv[2]
topics, schedule = pickle.load(open(data_file, "rb"))
bag = BagWriter(bag_dir, chunk_size=4096, background_flush=False, metadata_extra={"seed": 1})
for topic, type_name in topics.items():
    bag.add_topic(topic, type_name)
for topic, t, data in schedule:
    bag.write(topic, data, t)
print(bag.message_count, bag.pending_messages, flush=True)
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_sigkill_loses_at_most_the_last_chunk_and_repair_finalises(tmp_path: Path) -> None:
    schedule = _schedule(40)
    data_file = tmp_path / "schedule.pkl"
    data_file.write_bytes(pickle.dumps((TOPICS, [(tp, t, d) for tp, t, d, _ in schedule])))
    bag_dir = tmp_path / "killed"
    child = subprocess.run(
        [sys.executable, "-c", CHILD, str(bag_dir), str(data_file)],
        cwd=REPO, capture_output=True, text=True, timeout=120,
    )
    assert child.returncode == -signal.SIGKILL, child.stderr
    written, pending = map(int, child.stdout.split())
    assert written == len(schedule)
    # The bound from chunk contents: a 4096-byte chunk holds at most this many messages.
    per_chunk = 4096 // min(len(d) + 31 for _, _, d, _ in schedule) + 1
    assert pending <= per_chunk

    with pytest.raises(BagError, match="footer"):
        read_bag(bag_dir, recover=False)
    contents = read_bag(bag_dir)
    assert contents.truncated and contents.error is not None
    recovered = len(contents.messages)
    assert recovered == written - pending  # every chunk handed to the OS survived
    assert recovered >= written - per_chunk
    # What survives is a prefix of what was written, byte for byte.
    file_order = [(tp, t, d) for tp, t, d, _ in schedule][:recovered]
    assert sorted((m.topic, m.log_time_ns, m.data) for m in contents.messages) == sorted(file_order)
    meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert 0 <= recovered - meta["message_count"] <= per_chunk  # at most one flush behind
    assert contents.custom_data == {"seed": "1"}

    report = repair_bag(bag_dir)
    mcap_file = bag_dir / "killed_0.mcap"
    assert report.rewritten == [mcap_file] and report.message_count == recovered
    assert report.damaged_copies == [bag_dir / "killed_0.mcap.damaged"]
    assert report.damaged_copies[0].stat().st_size > 0 and report.problems
    repaired = read_bag(bag_dir, recover=False)
    assert repaired.complete and len(repaired.messages) == recovered
    with open(mcap_file, "rb") as stream:  # finalised: the summary is back
        summary = make_reader(stream).get_summary()
        assert summary is not None and summary.statistics.message_count == recovered
    with AnyReader([bag_dir]) as reader:
        assert reader.message_count == recovered
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
    meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["message_count"] == recovered and meta["custom_data"] == {"seed": "1"}
    assert not repair_bag(bag_dir).changed  # a sound bag is left alone


# --------------------------------------------------------------------------------------------
# Malformed input


@pytest.fixture(scope="module")
def valid_bytes(written: tuple[Path, list]) -> bytes:
    return (written[0] / "run_0_0.mcap").read_bytes()


def _originals(schedule: list) -> set[tuple[str, int, bytes]]:
    return {(topic, t, data) for topic, t, data, _ in schedule}


def _check_damaged(path: Path, originals: set) -> BagContents | None:
    """Strict reading must raise BagError; recovering must return sound messages or BagError."""
    with pytest.raises(BagError) as caught:
        read_bag(path, recover=False)
    assert str(path) in str(caught.value)
    try:
        contents = read_bag(path)
    except BagError:
        return None
    assert contents.error is not None and contents.problems
    assert {(m.topic, m.log_time_ns, m.data) for m in contents.messages} <= originals
    return contents


def test_missing_empty_and_foreign_files_raise(tmp_path: Path, valid_bytes: bytes) -> None:
    with pytest.raises(BagError, match="no such"):
        read_bag(tmp_path / "absent")
    empty_dir = tmp_path / "empty_dir"
    empty_dir.mkdir()
    with pytest.raises(BagError, match="no .mcap"):
        read_bag(empty_dir)
    cases = {
        "zero.mcap": (b"", "empty"),
        "magic.mcap": (b"NOTMCAP!" + valid_bytes[8:], "magic"),
        "text.mcap": (b"hello", "magic"),
    }
    for name, (data, what) in cases.items():
        path = tmp_path / name
        path.write_bytes(data)
        for recover in (False, True):
            with pytest.raises(BagError, match=what) as caught:
                read_bag(path, recover=recover)
            assert str(path) in str(caught.value)


def test_truncated_header_and_garbage_in_the_middle(
    tmp_path: Path, valid_bytes: bytes, written: tuple[Path, list]
) -> None:
    originals = _originals(written[1])
    header_cut = tmp_path / "header.mcap"
    header_cut.write_bytes(valid_bytes[:12])
    contents = _check_damaged(header_cut, originals)
    assert contents is not None and contents.truncated and not contents.messages

    middle = len(valid_bytes) // 2
    overwritten = tmp_path / "overwritten.mcap"
    garbage = random.Random(1).randbytes(300)
    overwritten.write_bytes(valid_bytes[:middle] + garbage[:64] + valid_bytes[middle + 64 :])
    contents = _check_damaged(overwritten, originals)
    assert contents is not None and 0 < len(contents.messages) < len(originals)

    inserted = tmp_path / "inserted.mcap"
    inserted.write_bytes(valid_bytes[:middle] + b"\x06" + garbage + valid_bytes[middle:])
    contents = _check_damaged(inserted, originals)
    assert contents is not None and len(contents.messages) > len(originals) // 2
    assert any("resumed" in p for p in contents.problems)  # reading went on after the garbage


def test_unknown_encodings_and_types(tmp_path: Path) -> None:
    from mcap.writer import Writer

    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as out:
        writer = Writer(out)
        writer.start(profile="ros2", library="test")
        proto = writer.register_schema("pkg.Thing", "protobuf", b"")
        good = writer.register_schema(
            "std_msgs/msg/ColorRGBA", "ros2msg", full_definition("std_msgs/msg/ColorRGBA").encode()
        )
        odd = writer.register_schema("NotAType", "ros2msg", b"")
        writer.add_message(writer.register_channel("/proto", "protobuf", proto), 1, b"x", 1)
        color = writer.register_channel("/colour", "cdr", good)
        writer.add_message(color, 2, serialize_message(ColorRGBA(r=1.0)), 2)
        writer.add_message(writer.register_channel("/odd", "cdr", odd), 3, b"", 3)
        writer.finish()
    with pytest.raises(BagError, match="schema encoding 'protobuf'"):
        read_bag(path, recover=False)
    contents = read_bag(path)
    assert [m.topic for m in contents.messages] == ["/colour"]
    assert any("unknown message type 'NotAType'" in p for p in contents.problems)
    assert deserialize(contents.messages[0]).r == 1.0
    with pytest.raises(BagError, match="unknown message type"):
        deserialize(BagMessage("/x", "nosuch_msgs/msg/Foo", b"", 0, 0))
    with pytest.raises(BagError, match="cannot deserialise"):
        deserialize(BagMessage("/x", "sensor_msgs/msg/LaserScan", b"\x00\x01\x00\x00\x05", 0, 0))


def test_damaged_metadata_yaml_falls_back_to_the_mcap(tmp_path: Path) -> None:
    bag_dir = tmp_path / "meta"
    schedule = _write_bag(bag_dir, steps=3)
    (bag_dir / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed")
    with pytest.raises(BagError, match="metadata"):
        read_bag(bag_dir, recover=False)
    contents = read_bag(bag_dir)
    assert len(contents.messages) == len(schedule)
    assert contents.custom_data["seed"] == "7"  # from the MCAP's own metadata record
    repair_bag(bag_dir)
    assert read_bag(bag_dir, recover=False).complete


def test_fuzzed_bags_give_sound_messages_or_bag_error(
    tmp_path: Path, valid_bytes: bytes, written: tuple[Path, list]
) -> None:
    """300 mutated bags here; `efe-glean bench fuzz` runs thousands."""
    outcomes = fuzz_reader(valid_bytes, _originals(written[1]), bags=300, seed=20240613,
                           path=tmp_path / "fuzz.mcap")
    assert outcomes["read"] and outcomes["bag_error"]
    assert outcomes["seconds"] < 30


def test_the_fuzz_bench_bag_is_valid_and_fuzzing_it_is_sound(tmp_path: Path) -> None:
    valid, originals = sample_bag(tmp_path / "sample")
    assert len(read_bag(tmp_path / "sample", recover=False).messages) == len(originals) == 80
    outcomes = fuzz_reader(valid, originals, bags=50, seed=1, path=tmp_path / "f.mcap")
    assert outcomes["read"] + outcomes["bag_error"] == 100
