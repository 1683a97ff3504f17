"""Realtime stepping: the simulator steps on its own timer, the controller follows the newest
waypoint, and stops the disc when waypoints stop coming."""

from __future__ import annotations

import signal

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus

from efe_glean_ros.control.decision import is_backlog
from msg_defs import contract as c
from msg_defs import conversions as conv
from msg_defs.conversions import status_values


def test_teacher_trial_in_realtime_mode(stack) -> None:
    events: list[dict[str, str]] = []
    stack.probe.node.create_subscription(
        DiagnosticStatus, c.TRIAL.name, lambda m: events.append(status_values(m)),
        c.TRIAL.qos.profile())
    # factor 1 (0.5 s a step): a process starved for a second or two on a loaded machine
    # costs the teacher a few of its spare steps, not the trial (16 steps of catch-up)
    stack.start("maze_sim", exp=2, step_mode="realtime", realtime_factor=1.0, seed=3,
                goal_side="right", wait_for_subscribers=1)
    stack.start("controller", exp=2, step_mode="realtime")
    stack.start("agent", exp=2, policy="teacher", pattern="goal", wait_for_subscribers=1)
    stack.spin_until(lambda: any(e["event"] == "end" for e in events), 60.0, "the trial end")
    end = next(e for e in events if e["event"] == "end")
    assert end["success"] == "true", stack.logs()


def test_controller_stops_the_disc_when_waypoints_stop(stack) -> None:
    commands, pub_pos, pub_wp = stack.controller_io(exp=2, step_mode="realtime",
                                                    waypoint_timeout=0.3)
    controller = stack.procs[-1]
    pub_wp.publish(conv.point_msg(0, (1.5, 2.0)))
    pub_pos.publish(conv.point_msg(0, (1.5, 1.5)))
    stack.spin_until(lambda: commands and commands[-1][1] > 0, 30.0, "a command toward it")
    # No more waypoints: within the timeout the controller sends a zero command.
    stack.spin_until(lambda: not np.any(commands[-1]), 5.0, "the stop command")
    assert "no waypoint for 0.3 s: stopping the disc" in controller.log()
    controller.stop(signal.SIGINT)


def test_planner_overrunning_the_wall_period_is_flagged(stack) -> None:
    """In realtime a step that plans for longer than the wall period (interval / factor) is
    a WARN status with overrun true and a warning in the log; the steps it missed are given
    to the planner as observations, and the trial still ends."""
    events: list[dict[str, str]] = []
    status: list[tuple[int, dict[str, str]]] = []
    stack.probe.node.create_subscription(
        DiagnosticStatus, c.TRIAL.name, lambda m: events.append(status_values(m)),
        c.TRIAL.qos.profile())
    status_sub = stack.probe.node.create_subscription(
        DiagnosticStatus, c.STATUS.name,
        lambda m: status.append((m.level[0], status_values(m))), c.STATUS.qos.profile())
    stack.start("controller", exp=2, step_mode="realtime")
    agent = stack.start("agent", exp=2, policy="efe-glean", samples=100, iterations=100,
                        wait_for_subscribers=1)
    # /agent/status is volatile and the agent's first decision comes ~0.3 s after the
    # simulator starts: on a loaded machine (CI) the probe had not matched it yet and missed it.
    stack.spin_until(lambda: status_sub.get_publisher_count() >= 1, 60.0,
                     "the agent's /agent/status publisher")
    stack.start("maze_sim", exp=2, step_mode="realtime", realtime_factor=10.0, seed=1,
                trial_steps=40, wait_for_subscribers=1)
    stack.spin_until(lambda: any(e["event"] == "end" for e in events) and len(status) >= 2,
                     120.0, "the trial end and two decisions")
    start = next(e for e in events if e["event"] == "start")
    assert start["step_mode"] == "realtime" and float(start["wall_period"]) == 0.05
    level, values = status[0]
    assert float(values["period_ms"]) == 50.0 and float(values["planning_ms"]) > 50.0
    assert values["overrun"] == "true" and level == DiagnosticStatus.WARN[0]
    assert "longer than the 50 ms control period" in agent.log()
    # the steps that passed while it planned were observed, not planned, and not fatal
    assert int(status[1][1]["step"]) > int(status[0][1]["step"]) + 1
    assert agent.proc.poll() is None and "Traceback" not in agent.log()


def test_only_a_long_plans_backlog_is_skipped() -> None:
    """A step that came out while the last plan ran and is over a period old is skipped; a
    step published after the plan ended is answered however late it is delivered (CI once
    starved the agent: on a loaded machine every step arrived over 50 ms late)."""
    ms = 1_000_000
    plan_ended, period = 1000 * ms, 0.05
    assert is_backlog(900 * ms, plan_ended, 1010 * ms, period)
    assert not is_backlog(990 * ms, plan_ended, 1010 * ms, period)  # the newest, still fresh
    assert not is_backlog(1001 * ms, plan_ended, 1500 * ms, period)  # late, but no backlog
