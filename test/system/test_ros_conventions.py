"""ROS conventions the stack keeps: REP 117 ranges, waypoints only in the maze's frame, and
params files that load as shipped, with one line for one that cannot be read."""

from __future__ import annotations

import math
import subprocess
import time

import numpy as np
import pytest
import yaml
from repo_paths import REPO
from ros_harness import VENV_BIN, NodeProcess, ros_env

from msg_defs import contract as c
from msg_defs import conversions as conv

ROOT = REPO
CONFIGS = sorted((ROOT / "config").glob("*.yaml"))


def test_a_beam_without_return_is_plus_infinity_and_reads_back_as_out_of_reach() -> None:
    msg = conv.range_msg(0, (0.3, conv.RANGE_MAX, 0.7, 0.5), 0.2)
    assert msg.ranges[0] == pytest.approx(0.3) and msg.ranges[3] == pytest.approx(0.5)
    assert msg.ranges[1] == math.inf and msg.ranges[2] == math.inf
    np.testing.assert_allclose(conv.scan_ranges(msg), [0.3, 0.7, 0.7, 0.5], rtol=1e-6)
    msg.ranges = [math.nan, -math.inf, 0.4, math.inf]
    read = conv.scan_ranges(msg)
    assert math.isnan(read[0]) and read[1] == msg.range_min and read[3] == conv.RANGE_MAX


def test_a_waypoint_in_another_frame_is_refused_and_the_disc_holds_still(stack) -> None:
    got, pub_pos, pub_wp = stack.controller_io(exp=2, resend_guard=0.01)
    pub_pos.publish(conv.point_msg(0, (1.5, 1.5)))
    elsewhere = conv.point_msg(0, (1.5, 2.0))
    elsewhere.header.frame_id = "map"
    pub_wp.publish(elsewhere)
    stack.spin_until(lambda: len(got) >= 1, 30.0, "the answer to the waypoint in 'map'")
    np.testing.assert_array_equal(got[0], [0.0, 0.0])
    pub_wp.publish(conv.point_msg(0, (1.5, 2.0)))
    stack.spin_until(lambda: len(got) >= 2, 30.0, "the answer to the waypoint in 'maze'")
    assert got[1][1] > 0
    assert "in frame 'map', not the maze's 'maze'" in stack.procs[0].log()


@pytest.mark.parametrize("config", CONFIGS, ids=[p.stem for p in CONFIGS])
def test_each_shipped_params_file_loads_into_its_nodes(stack, config, tmp_path) -> None:
    sections = {name for name in yaml.safe_load(config.read_text()) if name != "/**"}
    topics = {"maze_sim": c.CLOCK, "controller": c.WAYPOINT, "agent": c.POSITION}
    graph = stack.probe.node
    for node in sorted(sections):
        proc = NodeProcess(node, {}, stack.domain_id, tmp_path,
                           extra_args=["--params-file", str(config)])
        stack.procs.append(proc)
        topic = topics[node]
        stack.spin_until(lambda t=topic: graph.count_publishers(t.name)
                         + graph.count_subscribers(t.name) >= 1, 60.0, f"{node} with {config}")
        assert "unknown parameter" not in proc.log() and "must be" not in proc.log(), proc.log()


@pytest.mark.parametrize("text, why", [(None, "No such file"),
                                       ("controller:\n  ros__parameters:\n    kp: [unclosed\n",
                                        "not valid YAML (line 4)")])
def test_an_unreadable_params_file_is_one_line_and_status_2(tmp_path, text, why) -> None:
    path = tmp_path / "params.yaml"
    if text is not None:
        path.write_text(text)
    for node in ("controller", "maze_sim"):
        done = subprocess.run([str(VENV_BIN / node), "--ros-args", "--params-file", str(path)],
                              capture_output=True, text=True, timeout=60, env=ros_env(99))
        assert done.returncode == 2, done.stderr
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and str(path) in lines[0] and why in lines[0], done.stderr


def test_the_start_gate_says_what_it_waits_for(stack) -> None:
    sim = stack.start("maze_sim", exp=2, wait_for_subscribers=1)
    stack.spin_until(lambda: "waits for subscribers of /maze/position (0 of 1)" in sim.log(),
                     30.0, "the gate's line")


def test_a_stop_nobody_hears_is_logged_at_most_once_a_second(stack) -> None:
    from geometry_msgs.msg import Twist

    node = stack.probe.node
    commands: list = []
    listener = node.create_subscription(Twist, c.CMD_VEL.name, commands.append,
                                        c.CMD_VEL.qos.profile())
    pub_wp = node.create_publisher(type(conv.point_msg(0, (0, 0))), c.WAYPOINT.name,
                                   c.WAYPOINT.qos.profile())
    pub_pos = node.create_publisher(type(conv.point_msg(0, (0, 0))), c.POSITION.name,
                                    c.POSITION.qos.profile())
    controller = stack.start("controller", exp=2, step_mode="realtime", waypoint_timeout=1.0)
    stack.spin_until(lambda: pub_wp.get_subscription_count() == 1, 30.0, "the controller")
    pub_pos.publish(conv.point_msg(0, (1.5, 1.5)))
    pub_wp.publish(conv.point_msg(0, (1.5, 2.0)))
    stack.spin_until(lambda: commands, 30.0, "a command toward the waypoint")
    node.destroy_subscription(listener)  # nobody hears the stop from now on
    deadline = time.monotonic() + 3.5  # the watchdog fires from 1 s on, 50 times a second
    stack.spin_until(lambda: time.monotonic() > deadline, 10.0, "three seconds")
    assert 1 <= controller.log().count("stopping the disc") <= 5, controller.log()


def test_a_trial_runs_with_use_sim_time_on_every_node(stack) -> None:
    from diagnostic_msgs.msg import DiagnosticStatus

    events: list[dict] = []
    trial = stack.probe.node.create_subscription(
        DiagnosticStatus, c.TRIAL.name, lambda m: events.append(conv.status_values(m)),
        c.TRIAL.qos.profile())
    sim_time = {"use_sim_time": True}
    realtime = {"step_mode": "realtime", **sim_time}  # stepped by the simulator's timer
    # The simulator comes last: in realtime it steps whether or not anyone answers, and an
    # agent that matched the controller's waypoint subscription only after the trial began
    # (a slow start on a loaded machine) would lose it. At 0.5 s a step (factor 1) the
    # teacher reached the goal in 6 of 6 runs with one core taken by another process; at
    # 0.125 s and 0.25 s a step it missed it in 2 of 4 and 2 of 6. The simulator's gate
    # still waits for the probe's trial subscription, which exists before it starts.
    stack.start("controller", exp=2, wait_for_subscribers=1, **realtime)
    stack.start("agent", exp=2, policy="teacher", wait_for_subscribers=1, **sim_time)
    graph = stack.probe.node
    stack.spin_until(lambda: graph.count_publishers(c.WAYPOINT.name) >= 1
                     and graph.count_subscribers(c.WAYPOINT.name) >= 1
                     and graph.count_subscribers(c.COLOUR.name) >= 1, 60.0,
                     "the agent and the controller")
    stack.start("maze_sim", exp=2, seed=5, wait_for_subscribers=1, max_trials=1,
                realtime_factor=1.0, **realtime)
    stack.may_exit.add("maze_sim")
    stack.await_publisher(trial, "the simulator's trial events")
    stack.spin_until(lambda: any(e["event"] == "end" for e in events), 120.0, "the trial's end")
    end = next(e for e in events if e["event"] == "end")
    assert end["success"] == "true", stack.logs()


def test_every_node_reports_on_diagnostics(stack, tmp_path) -> None:
    from diagnostic_msgs.msg import DiagnosticArray

    seen: dict[str, dict] = {}

    def take(msg) -> None:
        for status in msg.status:
            seen[status.name] = conv.status_values(status)

    stack.probe.node.create_subscription(DiagnosticArray, c.DIAGNOSTICS.name, take,
                                         c.DIAGNOSTICS.qos.profile())
    stack.start("recorder", bag_dir=str(tmp_path))
    stack.start("maze_sim", exp=2, seed=3, wait_for_subscribers=1)
    stack.start("controller", exp=2)
    stack.start("agent", exp=2, policy="teacher")
    stack.spin_until(lambda: {"/maze_sim", "/controller", "/agent", "/recorder"} <= set(seen)
                     and "steps planned per s" in seen["/agent"], 60.0, "every node's status")
    assert "/maze/position per s" in seen["/maze_sim"] and "state" in seen["/maze_sim"]
    assert {"planning_ms", "period_ms", "overruns", "tick loops"} <= set(seen["/agent"])
    assert "bag" in seen["/recorder"]


def test_cmd_vel_as_twist_stamped_drives_a_trial_and_is_recorded_so(stack, tmp_path) -> None:
    """`cmd_vel_stamped:=true` on the stack: the controller sends TwistStamped (the stamp of
    the position it answers, frame maze), the simulator steps on it, the bag stores it."""
    from diagnostic_msgs.msg import DiagnosticStatus
    from geometry_msgs.msg import TwistStamped

    from efe_glean_ros.recording.bag_reader import read_bag

    events: list[dict] = []
    commands: list[TwistStamped] = []
    node = stack.probe.node
    trial = node.create_subscription(DiagnosticStatus, c.TRIAL.name,
                                     lambda m: events.append(conv.status_values(m)),
                                     c.TRIAL.qos.profile())
    node.create_subscription(TwistStamped, c.CMD_VEL.name, commands.append,
                             c.CMD_VEL_STAMPED.qos.profile())
    stamped = {"cmd_vel_stamped": True}
    stack.start("recorder", bag_dir=str(tmp_path), bag_name="bag", **stamped)
    stack.start("maze_sim", exp=2, seed=4, wait_for_subscribers=2, max_trials=1, **stamped)
    stack.may_exit.add("maze_sim")
    # no command before the simulator, the recorder and this probe have all matched
    stack.start("controller", exp=2, wait_for_subscribers=3, **stamped)
    stack.await_publisher(trial, "the simulator's trial events")
    stack.start("agent", exp=2, policy="teacher")
    stack.spin_until(lambda: any(e["event"] == "end" for e in events), 120.0, "the trial's end")
    assert next(e for e in events if e["event"] == "end")["success"] == "true", stack.logs()
    assert commands and all(m.header.frame_id == c.FRAME_ID for m in commands)
    assert len({conv.stamp_ns(m.header.stamp) for m in commands}) > 5  # each its step's stamp
    stack.stop()
    assert read_bag(tmp_path / "bag").topic_info[c.CMD_VEL.name].type_name \
        == "geometry_msgs/msg/TwistStamped"
