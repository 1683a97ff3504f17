"""Bad input gets a clear logged error and no crash: non-finite and out-of-maze waypoints,
non-finite /cmd_vel, invalid parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped, Twist

from msg_defs import contract as c
from msg_defs import conversions as conv


def commands_after(stack, waypoints: list[tuple[float, float]]) -> list[np.ndarray]:
    """Start a controller; give it a position and `waypoints`, one at a time (stamp 0)."""
    got, pub_pos, pub_wp = stack.controller_io(exp=2, resend_guard=0.01)
    pub_pos.publish(conv.point_msg(0, (1.5, 1.5)))
    for i, waypoint in enumerate(waypoints):
        pub_wp.publish(conv.point_msg(0, waypoint))
        stack.spin_until(lambda n=i + 1: len(got) >= n, 30.0, f"answer to waypoint {waypoint}")
    return got


@pytest.mark.parametrize("bad", [(math.nan, 1.5), (math.inf, 2.0), (10.0, 10.0), (0.2, 0.5),
                                 (-1e30, 1.5)])
def test_controller_rejects_bad_waypoints_and_holds_still(stack, bad) -> None:
    got = commands_after(stack, [bad, (1.5, 2.0)])
    np.testing.assert_array_equal(got[0], [0.0, 0.0])  # rejected: the disc holds still
    assert got[1][1] > 0  # and a good waypoint afterwards is followed
    log = stack.procs[0].log()
    assert "rejected waypoint" in log and ("not finite" in log or "outside the maze" in log)


def test_simulator_rejects_non_finite_cmd_vel_and_keeps_stepping(stack) -> None:
    node = stack.probe.node
    positions: list[int] = []
    node.create_subscription(PointStamped, c.POSITION.name,
                             lambda m: positions.append(conv.stamp_ns(m.header.stamp)),
                             c.POSITION.qos.profile())
    for topic in (c.COLOUR, c.RANGE):  # the sim starts once a whole step has a listener
        node.create_subscription(topic.msg_class, topic.name, lambda _m: None, topic.qos.profile())
    pub = node.create_publisher(Twist, c.CMD_VEL.name, c.CMD_VEL.qos.profile())
    sim = stack.start("maze_sim", exp=2, wait_for_subscribers=1, resend_period=60.0)
    stack.spin_until(lambda: len(positions) == 1 and pub.get_subscription_count() == 1, 30.0,
                     "step 0")
    pub.publish(conv.twist_msg((math.nan, 0.0)))
    pub.publish(conv.twist_msg((0.0, 0.5)))
    stack.spin_until(lambda: len(positions) == 2, 30.0, "step 1 after the good command")
    assert positions[1] > positions[0]
    assert "rejected /cmd_vel with non-finite velocity" in sim.log()
    assert sim.proc.poll() is None


@pytest.mark.parametrize("exe,param,value,reason", [
    ("maze_sim", "exp", 7, "exp"),
    ("maze_sim", "goal_side", "up", "goal_side must be one of"),
    ("controller", "kp", -1.0, "kp"),
    ("agent", "policy", "oracle", "policy must be one of"),
])
def test_invalid_parameters_stop_the_node_with_one_clear_line(stack, exe, param, value,
                                                              reason) -> None:
    proc = stack.start(exe, **{param: value})
    assert proc.wait(30.0) == 2
    log = proc.log()
    assert reason in log and "Traceback" not in log, log
