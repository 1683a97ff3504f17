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
    ("agent", "evidence_margin", -2.0, "evidence_margin"),  # -1: the agent's own
    ("agent", "epistemic_pool", -2.0, "epistemic_pool"),
])
def test_invalid_parameters_stop_the_node_with_one_clear_line(stack, exe, param, value,
                                                              reason) -> None:
    proc = stack.start(exe, **{param: value})
    assert proc.wait(30.0) == 2
    log = proc.log()
    assert reason in log and "Traceback" not in log, log


def test_a_huge_cmd_vel_is_scaled_to_the_speed_limit_and_the_disc_stays_in_the_maze(
        stack) -> None:
    from maze_sim.geometry import distance_to_free_space
    from maze_sim.world_params import WorldParams

    node = stack.probe.node
    positions: list[np.ndarray] = []
    node.create_subscription(PointStamped, c.POSITION.name,
                             lambda m: positions.append(conv.point_xy(m)),
                             c.POSITION.qos.profile())
    for topic in (c.COLOUR, c.RANGE):
        node.create_subscription(topic.msg_class, topic.name, lambda _m: None, topic.qos.profile())
    pub = node.create_publisher(Twist, c.CMD_VEL.name, c.CMD_VEL.qos.profile())
    sim = stack.start("maze_sim", exp=2, wait_for_subscribers=1, resend_period=60.0)
    stack.spin_until(lambda: len(positions) == 1 and pub.get_subscription_count() == 1, 30.0,
                     "step 0")
    limit = WorldParams(exp=2).speed_limit * WorldParams(exp=2).interval_s
    for k, command in enumerate([(1e12, 1e12), (-1e300, 0.0), (0.0, 1e30)]):
        pub.publish(conv.twist_msg(command))
        stack.spin_until(lambda n=k + 2: len(positions) == n, 30.0, f"step {k + 1}")
        step = float(np.hypot(*(positions[-1] - positions[-2])))
        assert step <= limit + 0.05, (command, step)  # + the position noise
        assert distance_to_free_space(*positions[-1]) <= 0.05, positions[-1]
    assert "over the speed limit" in sim.log() and sim.proc.poll() is None


@pytest.mark.parametrize("topic,payload,reason", [
    ("range", (math.nan, 1.0, 1.0, 1.0), "ignored range scan: non-finite beams"),
    ("range", (1.0, 1.0), "ignored range scan: range scan has 2 beams"),
    ("colour", (math.nan, 0.0, 0.0), "ignored non-finite colour"),
    ("position", (math.nan, 1.5), "ignored non-finite position"),
])
def test_the_agent_ignores_observations_it_cannot_use(stack, topic, payload, reason) -> None:
    from sensor_msgs.msg import LaserScan
    from std_msgs.msg import ColorRGBA

    kinds = {"range": (LaserScan, c.RANGE), "colour": (ColorRGBA, c.COLOUR),
             "position": (PointStamped, c.POSITION)}
    msg_type, spec = kinds[topic]
    pub = stack.probe.node.create_publisher(msg_type, spec.name, spec.qos.profile())
    agent = stack.start("agent", exp=3, policy="teacher")
    stack.spin_until(lambda: pub.get_subscription_count() == 1, 30.0, "the agent")
    if topic == "range":
        msg = conv.range_msg(0, (1.0, 1.0, 1.0, 1.0), 0.2)
        msg.ranges = [float(x) for x in payload]
    elif topic == "colour":
        msg = conv.colour_msg(payload)
    else:
        msg = conv.point_msg(0, payload)
    pub.publish(msg)
    stack.spin_until(lambda: reason in agent.log(), 30.0, f"the agent to log {reason!r}")
    assert agent.proc.poll() is None and "Traceback" not in agent.log()


def test_a_params_file_with_an_unknown_key_is_named_in_one_warning(stack, tmp_path) -> None:
    params = tmp_path / "params.yaml"
    params.write_text("controller:\n  ros__parameters:\n    kp: 0.5\n    kp_typo: 2.0\n")
    from ros_harness import NodeProcess

    proc = NodeProcess("controller", {}, stack.domain_id, tmp_path,
                       extra_args=["--params-file", str(params)])
    stack.procs.append(proc)
    stack.spin_until(lambda: "ignoring unknown parameters" in proc.log(), 30.0, "the warning")
    assert "kp_typo" in proc.log() and proc.proc.poll() is None


@pytest.mark.parametrize("param,value,reason", [
    ("exp", "two", "exp"),  # wrong type: rclpy's own type check, reported in the one line
    ("max_step", math.nan, "max_step out of range"),
])
def test_a_parameter_of_the_wrong_type_or_value_stops_the_node(stack, param, value,
                                                               reason) -> None:
    proc = stack.start("controller", **{param: value})
    assert proc.wait(30.0) == 2
    log = proc.log()
    assert "controller: invalid parameters" in log and reason in log, log
    assert "Traceback" not in log


def test_a_run_time_parameter_change_out_of_range_is_refused_with_the_reason(stack) -> None:
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    stack.start("controller")
    client = stack.probe.node.create_client(SetParameters, "/controller/set_parameters")
    value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=-1.0)
    answer = stack.call_idempotent(client, SetParameters.Request(
        parameters=[Parameter(name="kp", value=value)]), "/controller/set_parameters")
    result = answer.results[0]
    assert not result.successful and "kp" in result.reason, result
