"""Malformed input: missing, empty, foreign, truncated, overwritten, fuzzed and odd bags.

Reading strictly must raise `BagError`; reading with recovery must give only the bag's own
messages, or `BagError`, and never another exception.
"""

from __future__ import annotations

import random
from pathlib import Path

import pytest
from bag_samples import _write_bag
from rclpy.serialization import serialize_message
from std_msgs.msg import ColorRGBA

from efe_glean_ros.recording.bag_fuzz import fuzz_reader, sample_bag
from efe_glean_ros.recording.bag_reader import (
    BagContents,
    BagError,
    BagMessage,
    deserialize,
    read_bag,
)
from efe_glean_ros.recording.bag_repair import repair_bag
from efe_glean_ros.recording.msg_definitions import full_definition


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list]:
    bag_dir = tmp_path_factory.mktemp("bags") / "run_0"
    schedule = _write_bag(bag_dir)
    return bag_dir, schedule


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
