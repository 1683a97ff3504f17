"""The `ros2msg` schema text (and type hash) of a ROS 2 message type, as rosbag2 writes it.

An MCAP reader that does not know our types (Foxglove, `rosbags`, a later analysis script) can
only decode a channel if the schema carries the type's complete definition: its own `.msg` text
followed by the text of every nested type. rosbag2's MCAP plugin builds that text from the
`.msg` files in each package's share directory (`message_definition_cache.cpp`); we do the
same, byte for byte, so that our bags and `ros2 bag record`'s bags carry identical schemas:

    <root .msg text>
    \\n================================================================================\\n
    MSG: pkg/Type\\n<that type's .msg text>
    ...

Each nested type appears once, depth first. Within one message rosbag2 visits the dependencies
in sorted order of their `pkg/Type` names (it keeps them in a `std::set`), not in order of first
use, and so do we. The `MSG:` line names the type without its `/msg/` part, as rosbag2 does.

Only the `.msg` files are read (found through `ament_index_python`, which needs
`AMENT_PREFIX_PATH`); no message class is imported, so this works in processes that never load
rclpy.
"""

from __future__ import annotations

import functools
import json
import re
from pathlib import Path

SEPARATOR = "=" * 80  # rosbag2's delimiter line between concatenated definitions

# Built-in field types: everything else in a .msg field is a nested message type. `wstring` is
# a builtin too (rosbag2's list forgets it and would look for a `pkg/wstring.msg`).
PRIMITIVE_TYPES = frozenset(
    {
        "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
        "int32", "uint32", "int64", "uint64", "string", "wstring",
    }
)

_NAME = r"[A-Za-z][A-Za-z0-9_]*"
# "pkg/msg/Type" or "pkg/Type" (a whole type name handed to us).
_TYPE_NAME_RE = re.compile(rf"^({_NAME})/(?:(msg)/)?({_NAME})$")
# The type token of a field or constant: base type, optional string bound, optional array
# suffix ([], [N], [<=N]); e.g. "float64[36]", "string<=256", "geometry_msgs/Point[]".
_FIELD_TYPE_RE = re.compile(
    rf"^(?P<base>{_NAME}(?:/(?:msg/)?{_NAME})?)(?:<=\d+)?(?:\[(?:<=)?\d*\])?$"
)


def split_type_name(type_name: str) -> tuple[str, str]:
    """Split "pkg/msg/Type" (or "pkg/Type") into (package, Type).

    Raises ValueError for anything else (services and actions have no single `.msg`).
    """
    match = _TYPE_NAME_RE.match(type_name)
    if match is None:
        raise ValueError(
            f"not a ROS 2 message type name (want pkg/msg/Type): {type_name!r}"
        )
    return match.group(1), match.group(3)


def _share_file(package: str, relative: str, type_name: str) -> Path:
    """The path of `relative` inside `package`'s share directory, or ValueError if unknown."""
    from ament_index_python.packages import (
        PackageNotFoundError,
        get_package_share_directory,
    )

    try:
        share = get_package_share_directory(package)
    except PackageNotFoundError:
        raise ValueError(
            f"cannot find message type {type_name!r}: package {package!r} is not in the ament "
            "index (is AMENT_PREFIX_PATH set to the ROS 2 prefix / the virtual environment?)"
        ) from None
    except OSError as err:  # AMENT_PREFIX_PATH unset: ament_index_python raises EnvironmentError
        raise ValueError(f"cannot find message type {type_name!r}: {err}") from None
    return Path(share) / relative


@functools.cache
def msg_text(type_name: str) -> str:
    """The verbatim text of the type's `.msg` file (cached: a recorder asks once per topic)."""
    package, name = split_type_name(type_name)
    path = _share_file(package, f"msg/{name}.msg", type_name)
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ValueError(
            f"cannot find message type {type_name!r}: no file {path}"
        ) from None


def field_types(text: str, package: str) -> list[str]:
    """The nested message types a `.msg` text uses, as "pkg/Type", each once, in order of use.

    `package` resolves unqualified names ("Point" in geometry_msgs means geometry_msgs/Point);
    a bare `Header` is std_msgs/Header (the rosidl convention kept from ROS 1). Comments,
    constants (`TYPE NAME=VALUE`), defaults, array and string bounds are understood; builtin
    types are left out.
    """
    used: list[str] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()  # a '#' cannot occur in a type token
        if not line:
            continue
        token = line.split(None, 1)[0]
        match = _FIELD_TYPE_RE.match(token)
        if match is None:
            raise ValueError(
                f"cannot parse field type {token!r} in line {number} of a {package} .msg: {raw!r}"
            )
        base = match.group("base")
        if base in PRIMITIVE_TYPES:
            continue
        if "/" in base:
            dep_package, dep_name = split_type_name(base)
        elif base == "Header":
            dep_package, dep_name = "std_msgs", "Header"
        else:
            dep_package, dep_name = package, base
        dep = f"{dep_package}/{dep_name}"
        if dep not in used:
            used.append(dep)
    return used


@functools.cache
def full_definition(type_name: str) -> str:
    """The rosbag2 `ros2msg` schema text of `type_name` ("geometry_msgs/msg/PointStamped").

    Raises ValueError, naming the missing piece, if the type or any nested type cannot be
    found. The result is cached per type name.
    """
    root_package, root_name = split_type_name(type_name)
    seen: set[str] = set()

    def append_recursive(package: str, name: str, depth: int) -> str:
        if depth <= 0:  # rosbag2's guard too: definitions cannot really be this deep
            raise ValueError(f"message definition of {type_name!r} nests deeper than 50 levels")
        text = msg_text(f"{package}/msg/{name}")
        result = text
        for dep in sorted(field_types(text, package)):  # rosbag2 iterates a std::set
            if dep in seen:
                continue
            seen.add(dep)
            dep_package, dep_name = dep.split("/")
            result += f"\n{SEPARATOR}\nMSG: {dep}\n"
            result += append_recursive(dep_package, dep_name, depth - 1)
        return result

    return append_recursive(root_package, root_name, 50)


@functools.cache
def type_description_hash(type_name: str) -> str:
    """The type's RIHS01 hash ("RIHS01_<hex>"), or "" when the package ships none.

    Jazzy's rosidl installs `msg/<Type>.json` next to each `.msg` with the hash that
    publishers advertise; rosbag2 stores it as the topic's `type_description_hash`, and readers
    such as `rosbags` check it against the definition. An empty string is valid (pre-Iron
    bags have none) and makes readers skip the check.
    """
    package, name = split_type_name(type_name)
    try:
        path = _share_file(package, f"msg/{name}.json", type_name)
        description = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, OSError):
        return ""
    canonical = f"{package}/msg/{name}"
    for entry in description.get("type_hashes", []):
        if isinstance(entry, dict) and entry.get("type_name") == canonical:
            hash_string = entry.get("hash_string", "")
            return hash_string if isinstance(hash_string, str) else ""
    return ""
