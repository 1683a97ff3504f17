"""QoS profiles as rosbag2 stores them with every topic (`offered_qos_profiles`).

rosbag2 keeps the publishers' offered QoS as YAML text, in each MCAP channel and in
metadata.yaml. Older rosbag2 versions wrote rmw enum numbers and other "infinite" durations
than Jazzy does, and rosbag2 and rosbags require every key. So the writer and the repair tool
normalise the text here into its metadata version 9 form before they store it.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from typing import Any

import yaml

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
