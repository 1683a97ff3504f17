"""The `ros2msg` schema text and type hash of message types, as rosbag2 writes them.

`full_definition` must concatenate a type's nested definitions exactly as rosbag2 does, or
other tools reject the bag's schemas; and the recording modules must not need rclpy.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_share_directory
from repo_paths import REPO

from efe_glean_ros.recording.msg_definitions import (
    SEPARATOR,
    full_definition,
    type_description_hash,
)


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
