"""The agent node plans on an executor thread of its own: while a long plan is computed, its
parameter services answer at once, its start-up log says which tick loops it runs, and
Ctrl-C in the middle of a plan ends it with status 0 and nothing on stderr but its log."""

from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped
from rcl_interfaces.srv import GetParameters

from msg_defs import contract as c


def test_parameter_services_answer_while_the_agent_plans(stack) -> None:
    node = stack.probe.node
    statuses: list[float] = []
    node.create_subscription(DiagnosticStatus, c.STATUS.name,
                             lambda _m: statuses.append(time.monotonic()), c.STATUS.qos.profile())
    node.create_subscription(PointStamped, c.WAYPOINT.name, lambda _m: None,
                             c.WAYPOINT.qos.profile())
    agent = stack.start("agent", exp=2, samples=100, iterations=1000)  # a plan of seconds
    client = node.create_client(GetParameters, "/agent/get_parameters")
    stack.spin_until(client.service_is_ready, 60.0, "the agent's parameter service")
    stack.start("maze_sim", exp=2, seed=1, wait_for_subscribers=1)
    stack.spin_until(lambda: "trial 0 started" in agent.log(), 60.0, "the agent's trial")
    time.sleep(1.0)  # step 0 arrived with the trial's start: its plan is under way
    assert not statuses, "the first plan ended within a second: nothing left to measure"
    asked = time.monotonic()
    future = client.call_async(GetParameters.Request(names=["samples"]))
    stack.spin_until(future.done, 30.0, "the answer of get_parameters")
    answered = time.monotonic()
    assert future.result().values[0].integer_value == 100
    assert not statuses, (f"the parameter service answered only after the plan "
                          f"({answered - asked:.1f} s)")
    stack.spin_until(lambda: statuses, 300.0, "the first plan's status")
    log = agent.log()
    assert "tick loops: native" in log or "tick loops: torch" in log, log


def test_ctrl_c_while_the_agent_plans_ends_it_quietly(stack) -> None:
    agent = stack.start("agent", exp=2, samples=100, iterations=1000)  # a plan of seconds
    stack.start("maze_sim", exp=2, seed=1, wait_for_subscribers=1)
    stack.spin_until(lambda: "trial 0 started" in agent.log(), 60.0, "the agent's trial")
    time.sleep(1.0)  # its first plan is under way on the planning thread
    status = agent.stop()
    log = agent.log_path.read_text(errors="replace")
    assert status == 0, log
    assert "Traceback" not in log and "never retrieved" not in log, log
