"""Replay republishes a bag's messages (bytes unchanged, order kept, recorded timing scaled by
`rate`) once its listeners have matched, to a listener of some topics as to one of all;
damaged bags are refused with a clear line and exit status 2."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest
from bag_damage import DAMAGES, damage_mcap
from geometry_msgs.msg import PointStamped
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock

from efe_glean_ros.recording.bag_writer import BagWriter
from msg_defs import contract as c
from msg_defs import conversions as conv

N = 20
SPACING_NS = 50_000_000  # 50 ms between recorded messages


def write_bag(path: Path) -> list[bytes]:
    sent = []
    with BagWriter(path) as bag:
        bag.add_topic(c.POSITION.name, c.POSITION.type_name, c.POSITION.qos.as_yaml())
        bag.add_topic(c.CLOCK.name, c.CLOCK.type_name, c.CLOCK.qos.as_yaml())
        for i in range(N):
            stamp = i * 500_000_000
            data = serialize_message(conv.point_msg(stamp, (1.5, 1.5 + 0.01 * i)))
            bag.write(c.CLOCK.name, serialize_message(conv.clock_msg(stamp)), i * SPACING_NS)
            bag.write(c.POSITION.name, data, i * SPACING_NS + 1)
            sent.append(data)
    return sent


def test_replay_republishes_every_message_with_its_timing(stack, tmp_path: Path) -> None:
    sent = write_bag(tmp_path / "bag")
    got: list[bytes] = []
    clocks: list[int] = []
    arrivals: list[float] = []
    node = stack.probe.node
    node.create_subscription(PointStamped, c.POSITION.name,
                             lambda raw: (got.append(raw), arrivals.append(time.monotonic())),
                             c.POSITION.qos.profile(), raw=True)
    node.create_subscription(Clock, c.CLOCK.name,
                             lambda m: clocks.append(conv.stamp_ns(m.clock)), c.CLOCK.qos.profile())
    rate = 2.0
    replay = stack.start("replay", bag=str(tmp_path / "bag"), rate=rate, wait_for_subscribers=1)
    stack.may_exit.add("replay")
    stack.spin_until(lambda: len(got) == N and len(clocks) == N, 60.0, "every replayed message")
    assert got == sent  # same bytes, same order
    assert clocks == [i * 500_000_000 for i in range(N)]  # /clock from the bag
    span = arrivals[-1] - arrivals[0]
    assert span >= 0.9 * (N - 1) * SPACING_NS / 1e9 / rate  # never faster than `rate` allows
    assert replay.wait(30.0) == 0


@pytest.mark.parametrize("damage", DAMAGES)
def test_replay_refuses_a_damaged_bag_with_one_clear_line(tmp_path: Path, damage: str) -> None:
    bag = tmp_path / "bag"
    write_bag(bag)
    damage_mcap(bag / "bag_0.mcap", damage)
    result = subprocess.run(
        [str(Path(sys.executable).parent / "efe-glean"), "replay", str(bag)],
        capture_output=True, text=True, timeout=60,
    )
    assert result.returncode == 2, result
    assert "replay: cannot replay" in result.stderr and str(bag) in result.stderr, result.stderr
    assert "Traceback" not in result.stderr


def test_bag_info_names_topics_counts_and_damage(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    write_bag(bag)
    exe = str(Path(sys.executable).parent / "efe-glean")
    out = subprocess.run([exe, "bag", "info", str(bag)], capture_output=True, text=True,
                         timeout=60, check=True).stdout
    assert c.POSITION.name in out and f"{N}" in out and "TRUNCATED" not in out
    mcap = bag / "bag_0.mcap"
    mcap.write_bytes(mcap.read_bytes()[:-300])
    out = subprocess.run([exe, "bag", "info", str(bag)], capture_output=True, text=True,
                         timeout=60, check=True).stdout
    assert "TRUNCATED" in out


def test_replay_of_a_whole_stack_bag_plays_to_a_listener_of_one_topic(stack, tmp_path) -> None:
    """A bag of every contract topic, and a listener of only one of them: playing starts once
    that listener has matched (the default, wait_for_subscribers 1, given here explicitly)
    rather than waiting for subscribers of all eleven topics, and it loses nothing."""
    from bag_samples import _write_bag

    schedule = _write_bag(tmp_path / "whole", steps=10)
    sent = [data for topic, _, data, _ in schedule if topic == c.POSITION.name]
    got: list[bytes] = []
    stack.probe.node.create_subscription(PointStamped, c.POSITION.name, got.append,
                                         c.POSITION.qos.profile(), raw=True)
    replay = stack.start("replay", bag=str(tmp_path / "whole"), rate=20.0,
                         wait_for_subscribers=1)
    stack.may_exit.add("replay")
    stack.spin_until(lambda: len(got) == len(sent), 60.0, "every replayed position")
    assert got == sent
    assert replay.wait(30.0) == 0
