"""The simulator node: the pymunk T-maze world (`maze_sim.world`) behind the topic contract.

Publishes, per step, `/clock`, then `/maze/range`, `/maze/position` and `/maze/colour`, in
that order (ColorRGBA has no stamp, so a receiver pairs a colour with the step whose position
was published just before it: see `efe_glean_ros.control.percept_assembler`), the latched
`/maze/world` and `/maze/trial` events; subscribes `/cmd_vel`; serves `/maze/reset`.

Stepping (parameter `step_mode`):
- `lockstep`: publish step k, wait for the `/cmd_vel` that answers it, integrate one interval,
  publish step k + 1. While waiting, step k is re-sent every `resend_period` seconds of wall
  time (same stamp, so receivers can tell a re-send from a new step), which heals a message
  lost to a subscriber that had not yet matched.
- `realtime`: step on a wall timer; a command older than `cmd_timeout` counts as zero.

When trials start, step, are re-sent and end is `maze_sim.trial_stepper` (ROS-free); the
node publishes what it decides. A trial starts only once every observation publisher has
matched `wait_for_subscribers` subscriptions, so a recorder started with the stack loses
nothing.
"""

from __future__ import annotations

import time
import uuid

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped, Twist, TwistStamped
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan
from std_msgs.msg import ColorRGBA
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from efe_glean_ros.common.settings import Setting
from efe_glean_ros.nodes.cmd_vel import CMD_VEL_STAMPED
from efe_glean_ros.nodes.diagnostics import OK, Diagnostics
from efe_glean_ros.nodes.node_params import declare_params
from efe_glean_ros.nodes.sim_messages import trial_event, world_markers
from efe_glean_ros.nodes.spin import StopNode, run_node
from maze_sim.trial_stepper import TrialStepper
from maze_sim.world import Observation, TMazeWorld
from maze_sim.world_params import (
    COLOUR_SENSING_CHOICES,
    CONTACT_CHOICES,
    OBSTACLE_WORDS,
    WorldParams,
)
from maze_sim.worlds import WORLD_NAMES
from msg_defs import contract as c
from msg_defs import conversions as conv

PARAMS = (
    Setting("exp", 2, "experiment: 2 (one-hot colour) or 3 (RGB, range sensors, obstacle)",
            low=2, high=3, read_only=True),
    Setting("step_mode", "lockstep", "lockstep: wait for each command; realtime: wall-clock timer",
            choices=("lockstep", "realtime"), read_only=True),
    Setting("goal_side", "random", "side of the red goal", choices=("random", "left", "right")),
    Setting("obstacle", "default", "obstacle in the top corridor (default: present in Exp. 3, "
            "absent in Exp. 2)", choices=tuple(OBSTACLE_WORDS)),
    Setting("seed", 0, "run seed; trial i is seeded from (seed, i)", low=0, high=2**31 - 1),
    Setting("interval", 0.0, "seconds of sim time per step (0: the experiment's, 0.5 or 0.2)",
            low=0.0, high=10.0, read_only=True),
    Setting("trial_steps", 0, "steps per trial (0: the world's; 25 / 60 in the paper's maze)",
            low=0, high=100000),
    Setting("noise_moving", 0.01, "position noise sigma while moving, m", low=0.0, high=1.0),
    Setting("noise_still", 0.005, "position noise sigma while stationary, m", low=0.0, high=1.0),
    Setting("range_noise", 0.0, "range sensor noise sigma, m", low=0.0, high=1.0),
    Setting("contact", WorldParams.contact, "stop: a move that would hit a wall ends at its "
            "last collision-free point (the authors' maze); slide: the disc slides along walls",
            choices=CONTACT_CHOICES),
    Setting("colour_sensing", WorldParams.colour_sensing, "overlap: the colour of any coloured "
            "end the disc overlaps (the authors' maze); centre: the floor under its centre",
            choices=COLOUR_SENSING_CHOICES),
    Setting("world", WorldParams.world, "paper: the authors' maze; or a variant nobody tuned "
            "on (maze_sim/worlds.py)", choices=WORLD_NAMES),
    Setting("wait_for_subscribers", 1, "matched subscriptions of each observation topic "
            "(position, colour, range) before a trial starts", low=0, high=100),
    Setting("resend_period", 1.0, "lockstep: re-send the current step after this many wall "
            "seconds without a command", low=0.05, high=3600.0),
    Setting("cmd_timeout", 1.0, "realtime: a command older than this (wall s) counts as zero",
            low=0.01, high=3600.0),
    Setting("realtime_factor", 1.0, "realtime: sim seconds per wall second", low=0.01, high=100.0),
    Setting("max_trials", 0, "0: run one trial, then wait for /maze/reset; N: run N trials back "
            "to back, then exit", low=0, high=10**9),
    CMD_VEL_STAMPED,
)
TICK_S = 0.02  # wall seconds between checks for a lockstep re-send or a realtime step
GATE_LOG_S = 5.0  # wall seconds between the start gate's lines while it waits
GATE_SETTLE_S = 0.25  # wall seconds without a new match before the gate opens


class MazeSimNode(Node):
    """Publishes the trials of a `TrialStepper` (`maze_sim.trial_stepper`) on the contract."""

    def __init__(self) -> None:
        super().__init__("maze_sim")
        self.p = declare_params(self, PARAMS, self._on_params)
        self.counts: dict[str, int] = {t.name: 0 for t in c.TOPICS}
        self.matched_at = -float("inf")  # when a subscription last matched (wall, monotonic)
        self.gate_dirty = True  # the start gate is checked only when this is set: at a trial's
        # start and when a subscription of a burst topic matches or leaves (matched events)
        self.pub_clock = self._publisher(Clock, c.CLOCK)
        self.pub_colour = self._publisher(ColorRGBA, c.COLOUR)
        self.pub_range = self._publisher(LaserScan, c.RANGE)
        self.pub_position = self._publisher(PointStamped, c.POSITION)
        self.pub_world = self._publisher(MarkerArray, c.WORLD)
        self.pub_trial = self._publisher(DiagnosticStatus, c.TRIAL)
        cmd_vel = c.cmd_vel_topic(self.p["cmd_vel_stamped"])
        self.create_subscription(cmd_vel.msg_class, cmd_vel.ros_name, self._on_cmd_vel,
                                 cmd_vel.qos.profile())
        self.create_service(Trigger, c.RESET.ros_name, self._on_reset)
        # Tells this process's trials from a restarted simulator's, whose trial indices and
        # stamps start again from 0 (agent and controller reset on a new run id).
        self.run_id = uuid.uuid4().hex[:12]
        self.stepper = TrialStepper(self.p, self._world, self)
        self.diagnostics = Diagnostics(self, self._report)
        # The wall clock drives the steps, never the ROS clock: with use_sim_time the ROS
        # clock is the /clock this node publishes, and a timer on it would never fire.
        self.create_timer(TICK_S, self._on_tick, clock=RosClock(clock_type=ClockType.STEADY_TIME))
        self.stepper.start_trial()

    # ----------------------------------------------------------------- set-up helpers
    def _publisher(self, msg_type: type, topic: c.Topic):
        return self.create_publisher(msg_type, topic.ros_name, topic.qos.profile(),
                                     event_callbacks=PublisherEventCallbacks(
                                         matched=self._on_matched))

    def _on_matched(self, _status) -> None:
        self.gate_dirty = True
        self.matched_at = time.monotonic()
        self._on_tick()

    def _world(self) -> TMazeWorld:
        p = self.p
        return TMazeWorld(WorldParams(
            exp=p["exp"],
            interval=p["interval"] or None,
            trial_steps=p["trial_steps"] or None,
            noise_moving=p["noise_moving"],
            noise_still=p["noise_still"],
            range_noise=p["range_noise"],
            goal_side=p["goal_side"],
            obstacle=OBSTACLE_WORDS[p["obstacle"]],
            contact=p["contact"],
            colour_sensing=p["colour_sensing"],
            world=p["world"],
        ))

    def _on_params(self, changes: dict) -> None:
        """Run-time changes apply from the next trial on (the running trial keeps its world)."""
        self.p.update(changes)
        self.get_logger().info(f"parameters changed, effective next trial: {changes}")

    # ----------------------------------------------------------------- the stepper's outlet
    def world(self, world: TMazeWorld, sim_ns: int) -> None:
        self._publish(self.pub_world, c.WORLD, world_markers(world, sim_ns))
        self.gate_dirty = True  # a new trial: its gate may be open already

    def event(self, name: str, extra: dict) -> None:
        if name == "end":
            extra = {**extra, "published": dict(self.counts)}
        s = self.stepper
        msg = trial_event(s.world, name, s.trial_index, s.trial_start_ns, run=self.run_id,
                          **extra)
        self._publish(self.pub_trial, c.TRIAL, msg)

    def observation(self, obs: Observation, sim_ns: int) -> None:
        """The burst of one step: clock, range, position, then colour."""
        interval = self.stepper.world.params.interval_s
        self._publish(self.pub_clock, c.CLOCK, conv.clock_msg(sim_ns))
        self._publish(self.pub_range, c.RANGE, conv.range_msg(sim_ns, obs.ranges, interval))
        self._publish(self.pub_position, c.POSITION, conv.point_msg(sim_ns, obs.position))
        self._publish(self.pub_colour, c.COLOUR, conv.colour_msg(obs.rgb))

    def log(self, line: str) -> None:
        self.get_logger().info(line)

    def _publish(self, pub, topic: c.Topic, msg) -> None:
        pub.publish(msg)
        self.counts[topic.name] += 1
        self.diagnostics.count(topic.name)

    def _report(self) -> tuple[int, str, dict]:
        s = self.stepper
        return OK, f"trial {s.trial_index}: {s.state}", {
            "trial": s.trial_index, "state": s.state, "step": s.world.step_index,
            "step_mode": self.p["step_mode"], "run": self.run_id}

    # ----------------------------------------------------------------- inputs
    def _gate_open(self) -> bool:
        """Whether the trial may start: checked after a match or a trial start only, and
        not within GATE_SETTLE_S of a match: a node's subscriptions are discovered one by
        one, so the graph can show a listener's position subscription while its /clock
        subscription is still on its way."""
        if not self.gate_dirty or time.monotonic() - self.matched_at < GATE_SETTLE_S:
            return False
        self.gate_dirty = False
        return self._subscribers_ready()

    def _subscribers_ready(self) -> bool:
        """Each observation publisher has matched `wait_for_subscribers` subscriptions, and
        every publisher of a step's burst (/clock too), of the world and of the trial events
        every subscription the graph shows on its topic, so the listeners of the whole step
        (agent, recorder) get step 0 and this trial's world. (A controller that matches
        later still gets the position: the lockstep re-send.)"""
        need = self.p["wait_for_subscribers"]
        burst = ((self.pub_clock, c.CLOCK), (self.pub_range, c.RANGE),
                 (self.pub_position, c.POSITION), (self.pub_colour, c.COLOUR),
                 (self.pub_world, c.WORLD), (self.pub_trial, c.TRIAL))
        # /clock, /maze/world and /maze/trial: no minimum, but every listener the graph
        # shows must have matched first. The world and the start event are latched with a
        # short history: a recorder whose subscription matched only after the trial had run
        # would get the next trial's world instead of this one's.
        unforced = (c.CLOCK, c.WORLD, c.TRIAL)
        return all(
            pub.get_subscription_count()
            >= max(0 if t in unforced else need, self.count_subscribers(t.ros_name))
            for pub, t in burst
        )

    def _on_tick(self) -> None:
        if self.stepper.tick(self._gate_open):
            self._exit_when_delivered()
        if self.stepper.state == "gated":
            self.get_logger().info(f"trial {self.stepper.trial_index} waits for "
                                   f"{self._missing_listeners()}",
                                   throttle_duration_sec=GATE_LOG_S)

    def _missing_listeners(self) -> str:
        """What the start gate waits for, in words."""
        need = self.p["wait_for_subscribers"]
        missing = [f"{t.name} ({pub.get_subscription_count()} of {need})"
                   for pub, t in ((self.pub_position, c.POSITION), (self.pub_colour, c.COLOUR),
                                  (self.pub_range, c.RANGE))
                   if pub.get_subscription_count() < need]
        return "subscribers of " + ", ".join(missing) if missing else \
            "every subscription the graph shows to match"

    def _on_cmd_vel(self, msg: Twist | TwistStamped) -> None:
        velocity = conv.twist_xy(msg)
        if not np.all(np.isfinite(velocity)):
            self.get_logger().error(
                f"rejected /cmd_vel with non-finite velocity {velocity.tolist()}; disc holds still",
                throttle_duration_sec=1.0,
            )
            return
        speed, limit = float(np.hypot(*velocity)), self.stepper.world.params.speed_limit
        if speed > limit:
            self.get_logger().warning(f"/cmd_vel of {speed:.3g} m/s is over the speed limit "
                                      f"{limit:.3g} m/s: scaled down to it",
                                      throttle_duration_sec=1.0)
        if self.stepper.command(velocity):
            self._exit_when_delivered()

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.message = self.stepper.reset()
        response.success = True
        return response

    def _exit_when_delivered(self) -> None:
        """Last trial done: exit 0 (run_node first waits until subscribers acknowledged)."""
        self.get_logger().info(f"ran max_trials={self.p['max_trials']}; exiting")
        raise StopNode


def main(args: list[str] | None = None) -> None:
    run_node("maze_sim", MazeSimNode, args)


if __name__ == "__main__":
    main()
