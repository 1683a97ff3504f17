"""End to end: simulator, controller, teacher agent and recorder as separate processes on a
private domain run Exp. 2 and Exp. 3 trials (both goal sides, obstacle in Exp. 3); the graph
shows the contract; the bag reads back with an independent reader (rosbags)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rosbags.highlevel import AnyReader
from std_srvs.srv import Trigger

from efe_glean_ros.recording.bag_reader import read_bag
from msg_defs import contract as c
from msg_defs.conversions import status_values

TRIAL_TIMEOUT_S = 120.0  # a teacher trial in lockstep takes a few seconds; generous for CI


def call(stack, client, request, what: str):
    stack.probe.spin_until(lambda: client.service_is_ready(), 30.0, f"service {what}")
    future = client.call_async(request)
    stack.probe.spin_until(future.done, 30.0, f"answer of {what}", stack.logs)
    return future.result()


def set_goal_side(stack, side: str) -> None:
    client = stack.probe.node.create_client(SetParameters, "/maze_sim/set_parameters")
    value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=side)
    result = stack.call_idempotent(client, SetParameters.Request(
        parameters=[Parameter(name="goal_side", value=value)]), "set_parameters")
    assert result.results[0].successful, result.results[0].reason


@pytest.mark.parametrize("exp", [2, 3])
def test_teacher_trials_through_the_stack(stack, tmp_path: Path, exp: int) -> None:
    events: list[dict[str, str]] = []
    stack.probe.node.create_subscription(
        DiagnosticStatus, c.TRIAL.name, lambda m: events.append(status_values(m)),
        c.TRIAL.qos.profile())
    ends = lambda: [e for e in events if e["event"] == "end"]  # noqa: E731

    stack.start("recorder", bag_dir=str(tmp_path / "bags"), bag_name="trial")
    stack.spin_until(lambda: stack.probe.node.count_subscribers(c.CMD_VEL.name) == 1, 30.0,
                     "the recorder's subscriptions")
    stack.start("maze_sim", exp=exp, seed=11, goal_side="left", wait_for_subscribers=2,
                obstacle="present" if exp == 3 else "absent")
    stack.start("controller", exp=exp, wait_for_subscribers=2)
    stack.start("agent", exp=exp, policy="teacher", pattern="cs-goal", wait_for_subscribers=2)

    stack.spin_until(lambda: len(ends()) == 1, TRIAL_TIMEOUT_S, "first trial")
    set_goal_side(stack, "right")
    reset = call(stack, stack.probe.node.create_client(Trigger, c.RESET.name),
                 Trigger.Request(), "/maze/reset")
    assert reset.success, reset.message
    stack.spin_until(lambda: len(ends()) == 2, TRIAL_TIMEOUT_S, "second trial")

    # The graph, as `ros2 topic list -t` would show it.
    def contract_visible() -> bool:
        seen = dict(stack.probe.node.get_topic_names_and_types())
        return all(seen.get(t.name) == [t.type_name] for t in c.TOPICS)

    stack.probe.spin_until(contract_visible, 30.0, "every contract topic with its type",
                           lambda: str(stack.probe.node.get_topic_names_and_types()))
    for topic in c.TOPICS:  # and with the contract's QoS, as `ros2 topic info -v` shows it
        for info in stack.probe.node.get_publishers_info_by_topic(topic.name):
            want = topic.qos.profile()
            assert info.qos_profile.reliability == want.reliability, topic.name
            assert info.qos_profile.durability == want.durability, topic.name
    services = dict(stack.probe.node.get_service_names_and_types())
    assert services.get(c.RESET.name) == [c.RESET.type_name]

    starts = list({e["trial"]: e for e in events if e["event"] == "start"}.values())  # re-sends
    assert [s["goal_side"] for s in starts] == ["left", "right"]
    for end in ends():
        assert end["success"] == "true", (end, stack.logs())
        assert end["cs_seen"] == "true", end
    if exp == 3:
        assert all(json.loads(s["obstacle"]) is not None for s in starts)
    published = json.loads(ends()[-1]["published"])
    stack.stop()

    bag = tmp_path / "bags" / "trial"
    assert (bag / "metadata.yaml").is_file() and (bag / "trial_0.mcap").is_file()
    custom = read_bag(bag).custom_data
    first = json.loads(custom["trial_0"])
    assert first["seed"] == starts[0]["seed"] and first["goal_side"] == "left"
    counts: dict[str, int] = {}
    stamps: set[int] = set()
    with AnyReader([bag]) as reader:
        types = {conn.topic: conn.msgtype for conn in reader.connections}
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)  # every message decodes
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == c.WAYPOINT.name:
                stamps.add(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
    assert types == {t.name: t.type_name for t in c.TOPICS}
    # Everything the simulator published is in the bag (its last end event is counted in
    # `published` before it is sent, hence the +1).
    for topic in (c.POSITION, c.COLOUR, c.RANGE, c.CLOCK, c.WORLD):
        assert counts[topic.name] == published[topic.name], topic.name
    assert counts[c.TRIAL.name] == published[c.TRIAL.name] + 1
    steps = sum(int(e["step"]) for e in ends())
    assert len(stamps) == steps  # one waypoint per step taken: every command was answered
    assert counts[c.CMD_VEL.name] >= steps
