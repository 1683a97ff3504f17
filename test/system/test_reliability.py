"""The stack's promises under faults, each proved on real node processes.

Killed and restarted nodes, a recorder whose disk fails, two stacks side by side. Every wait
is bounded and event-driven; where a promise is that something does *not* happen (the disc
does not move), the test watches a fixed number of the simulator's own steps.
"""

from __future__ import annotations

import resource
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped, Twist
from repo_paths import REPO
from ros_harness import NodeProcess, Probe, new_domain_id

from efe_glean_ros.recording.bag_reader import read_bag
from msg_defs import contract as c
from msg_defs import conversions as conv
from msg_defs.conversions import status_values

STILL = {"noise_moving": 0.0, "noise_still": 0.0}  # exact positions: "did not move" is exact


def watch(stack) -> tuple[list[dict[str, str]], list[tuple[int, np.ndarray]], list[np.ndarray]]:
    """(trial events, (stamp, xy) positions, cmd_vel commands) as the probe receives them."""
    node = stack.probe.node
    events: list[dict[str, str]] = []
    positions: list[tuple[int, np.ndarray]] = []
    commands: list[np.ndarray] = []
    node.create_subscription(DiagnosticStatus, c.TRIAL.name,
                             lambda m: events.append(status_values(m)), c.TRIAL.qos.profile())
    node.create_subscription(
        PointStamped, c.POSITION.name,
        lambda m: positions.append((conv.stamp_ns(m.header.stamp), conv.point_xy(m))),
        c.POSITION.qos.profile())
    node.create_subscription(Twist, c.CMD_VEL.name,
                             lambda m: commands.append(conv.twist_xy(m)), c.CMD_VEL.qos.profile())
    for topic in (c.COLOUR, c.RANGE):  # a listener of the whole step, so that a simulator
        # started with wait_for_subscribers=2 waits for the probe as well as the agent
        node.create_subscription(topic.msg_class, topic.name, lambda _m: None,
                                 topic.qos.profile())
    return events, positions, commands


def ended(events: list[dict[str, str]], run: str | None = None) -> list[dict[str, str]]:
    return [e for e in events if e["event"] == "end" and run in (None, e.get("run"))]


def run_of(events: list[dict[str, str]]) -> str:
    """The run id of the newest trial start."""
    return [e for e in events if e["event"] == "start"][-1]["run"]


def assert_still(stack, positions, steps: int) -> None:
    """Over the simulator's next `steps` published positions, the disc does not move."""
    have = len(positions)
    stack.spin_until(lambda: len(positions) >= have + steps, 30.0, f"{steps} more steps")
    moved = [p for _, p in positions[have - 1:have + steps]]
    np.testing.assert_array_equal(moved, [moved[0]] * len(moved))


# ------------------------------------------------------------------ 1. agent killed
def test_agent_killed_in_realtime_the_controller_stops_the_disc(stack) -> None:
    events, positions, commands = watch(stack)
    # the probe hears the controller before the trial starts (the simulator also waits for
    # the probe), so it cannot miss the drive on a loaded machine; the teacher heads for the
    # white end, so the trial is still running when the agent is killed
    controller = stack.start("controller", exp=2, step_mode="realtime", waypoint_timeout=0.5)
    stack.spin_until(lambda: stack.probe.node.count_publishers(c.CMD_VEL.name) >= 1, 60.0,
                     "the controller's /cmd_vel publisher")
    stack.start("maze_sim", exp=2, step_mode="realtime", realtime_factor=2.0, seed=1,
                goal_side="left", trial_steps=1000, wait_for_subscribers=2, **STILL)
    agent = stack.start("agent", exp=2, policy="teacher", pattern="right",
                        wait_for_subscribers=1)
    stack.spin_until(lambda: len(commands) >= 3 and any(np.any(v) for v in commands), 60.0,
                     "the disc driven")
    agent.stop(signal.SIGKILL)
    stack.may_exit.add("agent")
    killed_at = len(commands)
    stack.spin_until(lambda: len(commands) > killed_at and not np.any(commands[-1]), 10.0,
                     "the controller's stop command")
    assert "no waypoint for 0.5 s: stopping the disc" in controller.log()
    assert_still(stack, positions, 4)  # the realtime simulator steps on; the disc stays


def test_agent_killed_in_lockstep_the_simulator_holds_and_a_restarted_agent_resumes(
        stack) -> None:
    events, positions, _ = watch(stack)
    sim = stack.start("maze_sim", exp=2, seed=3, resend_period=0.2, wait_for_subscribers=2)
    controller = stack.start("controller", exp=2)
    # tens of ms per step, so that the trial (25 steps) is still running at the kill
    planner = {"exp": 2, "policy": "efe-glean", "samples": 10, "iterations": 20,
               "wait_for_subscribers": 1}
    agent = stack.start("agent", **planner)
    stack.spin_until(lambda: len({s for s, _ in positions}) >= 4, 120.0, "step 3")
    assert not ended(events)
    agent.stop(signal.SIGKILL)
    stack.may_exit.add("agent")
    held = positions[-1][0]
    have = len(positions)
    stack.spin_until(lambda: len(positions) >= have + 3, 30.0, "three re-sends")
    assert {s for s, _ in positions[have:]} <= {held}  # the simulator holds its step
    stack.may_exit.discard("agent")
    stack.procs.remove(agent)
    again = stack.start("agent", **planner)
    stack.spin_until(lambda: ended(events), 180.0, "the trial's end after the restart")
    assert sim.proc.poll() is None and controller.proc.poll() is None  # never restarted
    assert max(s for s, _ in positions) > held  # the trial went on from the held step
    assert "the policy resumes at step" in again.log()
    assert "Traceback" not in again.log()


# ------------------------------------------------------------------ 2. simulator restarted
def test_a_restarted_simulator_resets_the_agent_and_controller(stack) -> None:
    events, positions, _ = watch(stack)
    # realtime, 0.125 s a step: the kill lands mid-trial whatever the machine's load
    sim = {"exp": 2, "step_mode": "realtime", "realtime_factor": 4.0, "wait_for_subscribers": 2}
    # the agent first, and listening to the trial events, before any simulator runs: an
    # agent whose trial subscription matched only after the first simulator died (seen once
    # on a loaded machine) never knew the first run, so it could not notice the restart
    stack.start("controller", exp=2, step_mode="realtime")
    agent = stack.start("agent", exp=2, policy="teacher", pattern="goal",
                        wait_for_subscribers=1)
    stack.spin_until(lambda: stack.probe.node.count_subscribers(c.TRIAL.name) >= 2, 60.0,
                     "the agent's trial subscription")  # the probe's and the agent's
    first = stack.start("maze_sim", seed=4, goal_side="left", **sim)
    stack.spin_until(lambda: len({s for s, _ in positions}) >= 4, 60.0, "step 3")
    stack.spin_until(lambda: "trial 0 started" in agent.log(), 30.0, "the agent's first trial")
    assert not ended(events)
    old_run = run_of(events)
    first.stop(signal.SIGKILL)
    stack.procs.remove(first)
    # the new simulator gates on its own matches, which the agent may learn of seconds
    # later: at 0.5 s a step the teacher still has the time to reach the goal
    stack.start("maze_sim", seed=5, goal_side="right", **(sim | {"realtime_factor": 1.0}))
    stack.spin_until(lambda: run_of(events) != old_run and ended(events, run_of(events)),
                     60.0, "the new simulator's trial to end")
    end = ended(events, run_of(events))[-1]
    assert end["success"] == "true" and end["goal_side"] == "right", stack.logs()
    assert "the simulator restarted" in agent.log(), stack.logs()


def test_the_controller_never_drives_a_new_trial_with_an_old_waypoint(stack) -> None:
    commands, pub_pos, pub_wp = stack.controller_io(exp=2, step_mode="realtime",
                                                    waypoint_timeout=60.0)
    pub_trial = stack.probe.node.create_publisher(DiagnosticStatus, c.TRIAL.name,
                                                  c.TRIAL.qos.profile())
    stack.spin_until(lambda: pub_trial.get_subscription_count() == 1, 30.0, "trial listener")

    def start(run: str) -> None:
        pub_trial.publish(conv.status_msg("maze/trial", "start",
                                          {"event": "start", "trial": 0, "run": run}))

    start("old")
    pub_pos.publish(conv.point_msg(0, (1.5, 1.5)))
    pub_wp.publish(conv.point_msg(0, (1.5, 2.0)))  # the old world's plan: go up
    stack.spin_until(lambda: commands and commands[-1][1] > 0, 30.0, "the old plan driven")
    start("new")  # the simulator restarted: its stamps begin again at 0
    stack.spin_until(lambda: not np.any(commands[-1]), 30.0, "the stop at the new trial")
    stopped = len(commands)
    pub_pos.publish(conv.point_msg(0, (1.5, 1.5)))  # step 0 of the new world ...
    pub_wp.publish(conv.point_msg(0, (1.5, 1.2)))  # ... and the new plan for it: go down
    stack.spin_until(lambda: any(np.any(v) for v in commands[stopped:]), 30.0,
                     "the answer to the new step")
    first = next(v for v in commands[stopped:] if np.any(v))
    assert first[1] < 0, commands[stopped:]  # never the old plan's direction
    assert "voiding the old position and waypoint" in stack.procs[-1].log()


def test_in_realtime_each_step_gets_one_command(stack) -> None:
    """The controller answers a position once, when the waypoint that answers it arrives,
    rather than once for the position (with the old waypoint) and again for the waypoint."""
    commands, pub_pos, pub_wp = stack.controller_io(exp=2, step_mode="realtime",
                                                    waypoint_timeout=60.0)
    for k in range(5):
        stamp = k * 500_000_000
        pub_pos.publish(conv.point_msg(stamp, (1.5, 1.5 + 0.1 * k)))
        pub_wp.publish(conv.point_msg(stamp, (1.5, 1.6 + 0.1 * k)))
        stack.spin_until(lambda k=k: len(commands) > k, 30.0, f"the answer to step {k}")
    settle = time.monotonic() + 1.0  # a second answer to any step would arrive by now
    stack.spin_until(lambda: time.monotonic() > settle, 5.0, "a second")
    assert len(commands) == 5, commands


# ------------------------------------------------------------------ 3/4. recorder faults
def test_a_recorder_that_cannot_create_its_bag_says_why_in_one_line(stack, tmp_path) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    recorder = stack.start("recorder", bag_dir=str(blocker / "bags"))
    assert recorder.wait(30.0) == 2
    log = recorder.log()
    assert f"recorder: cannot record to {blocker / 'bags'}" in log and "Traceback" not in log


def test_a_recorder_whose_disk_fills_exits_non_zero_and_the_stack_runs_on(stack,
                                                                          tmp_path) -> None:
    """The file-size limit (RLIMIT_FSIZE) makes the kernel refuse the bag's writes past
    40 KiB, as a full disk would (EFBIG instead of ENOSPC: the same failed write)."""
    limit = 40 * 1024
    recorder = NodeProcess(
        "recorder", {"bag_dir": str(tmp_path), "bag_name": "full", "chunk_bytes": 4096,
                     "flush_period": 0.05}, stack.domain_id, stack.log_dir,
        preexec=lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit)))
    stack.procs.append(recorder)
    stack.may_exit.add("recorder")
    stack.spin_until(lambda: stack.probe.node.count_subscribers(c.CMD_VEL.name) == 1, 30.0,
                     "the recorder")
    # the simulator waits for the recorder as well as the agent: otherwise its one trial can
    # end before the recorder has matched its topics, and 40 KiB are never reached
    sim = stack.start("maze_sim", exp=3, seed=6, max_trials=1, wait_for_subscribers=2)
    stack.may_exit.add("maze_sim")
    stack.start("controller", exp=3)
    stack.start("agent", exp=3, policy="teacher", wait_for_subscribers=1)
    assert recorder.wait(120.0) == 1
    log = recorder.log()
    assert f"recorder: cannot write to {tmp_path / 'full' / 'full_0.mcap'}: File too large" \
        in log and "Traceback" not in log, log
    assert sim.wait(120.0) == 0  # it exits once its one trial has ended ...
    assert "ended after" in sim.log()  # ... which it ran to the end without the recorder
    assert len(read_bag(tmp_path / "full", recover=True).messages) > 0  # what fitted reads


# ------------------------------------------------------------------ 5. controller restarted
def test_a_restarted_controller_never_moves_the_disc_without_a_fresh_waypoint(stack) -> None:
    _, positions, _ = watch(stack)
    pub_wp = stack.probe.node.create_publisher(PointStamped, c.WAYPOINT.name,
                                               c.WAYPOINT.qos.profile())
    for topic in (c.COLOUR, c.RANGE):  # the probe is the agent: a whole step has a listener
        stack.probe.node.create_subscription(topic.msg_class, topic.name, lambda _m: None,
                                             topic.qos.profile())
    stack.start("maze_sim", exp=2, step_mode="realtime", realtime_factor=4.0, seed=2,
                trial_steps=10000, cmd_timeout=0.3, wait_for_subscribers=1, **STILL)
    controller = stack.start("controller", exp=2, step_mode="realtime")
    stack.spin_until(lambda: pub_wp.get_subscription_count() == 1 and positions, 30.0,
                     "the controller")
    start = positions[-1][1]
    pub_wp.publish(conv.point_msg(0, (start[0], start[1] + 0.4)))
    stack.spin_until(lambda: positions[-1][1][1] > start[1] + 0.1, 30.0, "the disc moving")
    controller.stop(signal.SIGKILL)
    stack.procs.remove(controller)
    stack.spin_until(lambda: len(positions) >= 2 and np.array_equal(positions[-1][1],
                                                                    positions[-2][1]),
                     30.0, "the simulator to stop the disc (stale command)")
    # The killed controller's endpoints linger in the graph until their lease expires, so
    # the new one gets its own node name, and the test waits until that node listens.
    stack.procs.append(NodeProcess("controller", {"exp": 2, "step_mode": "realtime"},
                                   stack.domain_id, stack.log_dir,
                                   extra_args=["-r", "__node:=controller_again"]))

    def listens(topic: c.Topic) -> bool:
        return any(info.node_name == "controller_again" for info in
                   stack.probe.node.get_subscriptions_info_by_topic(topic.name))

    stack.spin_until(lambda: listens(c.POSITION) and listens(c.WAYPOINT), 30.0,
                     "the new controller")
    assert_still(stack, positions, 8)  # a new controller, positions, no waypoint: no motion
    here = positions[-1][1]

    def follows() -> bool:  # a waypoint per spin, as an agent sends one per step
        pub_wp.publish(conv.point_msg(0, (here[0], here[1] + 0.3)))
        return positions[-1][1][1] > here[1] + 0.05

    stack.spin_until(follows, 30.0, "the disc following the fresh waypoint")


# ------------------------------------------------------------------ 7. two stacks
def test_two_stacks_on_two_domains_do_not_hear_each_other(stack, tmp_path: Path) -> None:
    other_domain = new_domain_id()
    other = NodeProcess("maze_sim", {"exp": 2, "seed": 222, "goal_side": "right",
                                     "wait_for_subscribers": 0}, other_domain, tmp_path)
    other_probe = Probe(other_domain, "other_probe")
    try:
        events, _, _ = watch(stack)
        stack.start("maze_sim", exp=2, seed=111, goal_side="left", wait_for_subscribers=0)
        stack.spin_until(lambda: any(e["event"] == "start" for e in events), 30.0, "a start")
        other_events: list[dict[str, str]] = []
        other_probe.node.create_subscription(
            DiagnosticStatus, c.TRIAL.name, lambda m: other_events.append(status_values(m)),
            c.TRIAL.qos.profile())
        other_probe.spin_until(lambda: other_events, 30.0, "the other stack's start")
        assert {e["goal_side"] for e in events} == {"left"}
        assert {e["goal_side"] for e in other_events} == {"right"}
        for probe in (stack.probe, other_probe):
            # node names come with the graph's discovery info, which may lag the data
            probe.spin_until(lambda p=probe: "maze_sim" in p.node.get_node_names(), 30.0,
                             "the simulator's node name")
            names = [n for n in probe.node.get_node_names() if n == "maze_sim"]
            assert names == ["maze_sim"], names  # one simulator per domain, not two
    finally:
        other.stop()
        other_probe.close()


def test_the_scripts_keep_discovery_on_this_host_by_default() -> None:
    env_sh = REPO / "launch_scripts" / "env.sh"
    out = subprocess.run(
        ["bash", "-c", f'EFE_SKIP_SETUP=1 source "{env_sh}"; '
                       'echo "$ROS_AUTOMATIC_DISCOVERY_RANGE $ROS_DOMAIN_ID"'],
        capture_output=True, text=True, timeout=30, check=True,
        env={"PATH": "/usr/bin:/bin", "HOME": str(Path.home())})
    assert out.stdout.split() == ["LOCALHOST", "0"]


# ------------------------------------------------------------------ 6. floods
def test_a_flood_of_positions_and_waypoints_keeps_memory_bounded_and_acts_on_the_latest(
        tmp_path: Path) -> None:
    """A 4 s, 1 kHz flood (`efe-glean bench flood` runs the 30 s one): every node stays up,
    grows by under 50 MB, and the controller's last answer is to the last waypoint."""
    from efe_glean_ros.bench.flood import bench_flood

    result = bench_flood(seconds=4.0, rate=1000.0, domain_id=new_domain_id(),
                         work_dir=tmp_path)
    assert all(result["alive_at_end"].values()), result
    assert all(growth < 50.0 for growth in result["rss_growth_mb"].values()), result
    assert result["latest_answered_after_ms"] < 5000, result
    assert result["achieved_rate_hz"] > 500, result
    assert all(code == 0 for code in result["exit_codes"].values()), result
