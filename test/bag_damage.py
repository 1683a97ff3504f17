"""Ways to damage a bag's MCAP file, shared by the replay and report tests."""

from __future__ import annotations

from pathlib import Path

DAMAGES = ["truncated", "zero-length", "garbage", "wrong-magic", "unknown-type", "missing"]


def damage_mcap(mcap: Path, damage: str) -> None:
    """Damage a bag's MCAP file in one of the ways of DAMAGES."""
    data = mcap.read_bytes()
    if damage == "truncated":
        mcap.write_bytes(data[: len(data) // 2])
    elif damage == "zero-length":
        mcap.write_bytes(b"")
    elif damage == "garbage":
        mcap.write_bytes(data[:200] + bytes(range(256)) * 8 + data[200:])
    elif damage == "wrong-magic":
        mcap.write_bytes(b"\x89NOTMCAP" + data[8:])
    elif damage == "unknown-type":  # same length, so every record still parses
        mcap.write_bytes(data.replace(b"geometry_msgs/msg/PointStamped",
                                      b"geometry_msgs/msg/PointStampeX"))
    else:
        mcap.unlink()
