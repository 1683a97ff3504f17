"""The controller node: `/agent/waypoint` + `/maze/position` → `/cmd_vel` by the P law of
`efe_glean_ros.control.law`.

- lockstep: one command per observation: it answers the position of stamp S once it holds
  the waypoint of stamp S (the agent stamps a waypoint with the observation it answers). A
  duplicate of an answered S (the simulator's re-send) is answered again only after
  `resend_guard` seconds, which heals a lost command without ever sending two answers to one
  step in quick succession.
- realtime: one command per observation too: a position is answered once, with the newest
  waypoint, as soon as a waypoint answers it (or, from an agent that lags, as soon as any
  waypoint arrives after it); the simulator holds the last command between steps. When
  waypoints stop coming for `waypoint_timeout` seconds the disc is stopped (zero command),
  as turtlesim does.

A waypoint that is not finite or lies outside the maze (farther than `maze_tolerance` from
the free space of the T that the trial's start event names: its `world`) is rejected with
the reason in the log, and the disc holds still.

A new trial on `/maze/trial` (or a restarted simulator: a new run id) voids the position and
waypoint published before it: no plan made for the old world drives the disc in the new one,
and in realtime the disc is stopped until a waypoint of the new trial arrives.
"""

from __future__ import annotations

import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from efe_glean_ros.common.settings import Setting
from efe_glean_ros.control.law import KP_REFERENCE, ControlLaw
from efe_glean_ros.nodes.cmd_vel import CMD_VEL_STAMPED
from efe_glean_ros.nodes.diagnostics import OK, Diagnostics
from efe_glean_ros.nodes.node_params import declare_params
from efe_glean_ros.nodes.ros_init import build_or_exit, init_or_exit
from maze_sim.geometry import PAPER_MAZE, Maze, distance_to_free_space
from maze_sim.world_params import WorldParams
from maze_sim.worlds import maze_of
from msg_defs import contract as c
from msg_defs import conversions as conv

PARAMS = (
    Setting("exp", 2, "experiment (sets the interval and the stride cap)", low=2, high=3,
            read_only=True),
    Setting("step_mode", "lockstep", "lockstep or realtime (must match the simulator)",
            choices=("lockstep", "realtime"), read_only=True),
    Setting("kp", KP_REFERENCE, "proportional gain", low=1e-3, high=10.0),
    Setting("max_step", 0.0, "stride cap, m per interval (0: the experiment's, 0.5 or 0.2)",
            low=0.0, high=10.0),
    Setting("interval", 0.0, "seconds per step (0: the experiment's)", low=0.0, high=10.0),
    Setting("maze_tolerance", 0.3, "reject waypoints farther than this from the maze's free "
            "space, m", low=0.0, high=10.0),
    Setting("waypoint_timeout", 1.0, "realtime: stop the disc after this many seconds without "
            "a waypoint", low=0.01, high=3600.0),
    Setting("wait_for_subscribers", 1, "matched subscriptions of /cmd_vel before the first "
            "command", low=0, high=100),
    Setting("resend_guard", 0.5, "lockstep: minimum wall seconds before answering a re-sent "
            "step again", low=0.01, high=3600.0),
    CMD_VEL_STAMPED,
)
TICK_S = 0.02  # wall seconds between checks of the realtime waypoint watchdog


class ControllerNode(Node):
    def __init__(self) -> None:
        super().__init__("controller")
        self.p = declare_params(self, PARAMS, self._on_params)
        self.law = self._law()
        # An answer held back until the simulator listens is retried when it matches.
        cmd_vel = c.cmd_vel_topic(self.p["cmd_vel_stamped"])
        self.pub = self.create_publisher(
            cmd_vel.msg_class, cmd_vel.ros_name, cmd_vel.qos.profile(),
            event_callbacks=PublisherEventCallbacks(matched=lambda _s: self._maybe_answer()))
        self.create_subscription(PointStamped, c.WAYPOINT.ros_name, self._on_waypoint,
                                 c.WAYPOINT.qos.profile())
        self.create_subscription(PointStamped, c.POSITION.ros_name, self._on_position,
                                 c.POSITION.qos.profile())
        self.create_subscription(DiagnosticStatus, c.TRIAL.ros_name, self._on_trial,
                                 c.TRIAL.qos.profile())
        self.trial_key: tuple[str, str] | None = None  # (run id, trial index) now running
        self.maze = PAPER_MAZE  # the running trial's T (`_maze_of`), for the waypoint check
        self.started_ns = 0  # source time of its start event: older inputs are stale
        # (stamp ns, xy, source time ns): the source time tells an old trial's from a new one's
        self.position: tuple[int, np.ndarray, int] | None = None
        self.waypoint: tuple[int, np.ndarray, int] | None = None
        self.waypoint_wall = -float("inf")
        self.answered: tuple[int, float] | None = None  # (stamp, wall time) of the last answer
        self.stopped = True
        self.diagnostics = Diagnostics(self, lambda: (
            OK, "stopped" if self.stopped else "driving",
            {"step_mode": self.p["step_mode"], "kp": self.p["kp"]}))
        if self.p["step_mode"] == "realtime":  # the waypoint watchdog, on the wall clock
            # (sim time stops when the simulator does)
            self.create_timer(TICK_S, self._watchdog,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _law(self) -> ControlLaw:
        world = WorldParams(exp=self.p["exp"], interval=self.p["interval"] or None)
        return ControlLaw(
            kp=self.p["kp"],
            max_step=self.p["max_step"] or world.max_step,
            interval=world.interval_s,
        )

    def _on_params(self, changes: dict) -> None:
        self.p.update(changes)
        self.law = self._law()

    def _on_trial(self, msg: DiagnosticStatus, info: dict) -> None:
        values = conv.status_values(msg)
        key = (values.get("run", ""), values.get("trial", ""))
        if values.get("event") != "start" or key == self.trial_key:
            return
        started = int(info["source_timestamp"])
        stale = [name for name in ("position", "waypoint")
                 if getattr(self, name) is not None and getattr(self, name)[2] < started]
        if self.trial_key is not None:
            self.get_logger().info(f"trial {key[1]} of run {key[0]} started; voiding the "
                                   f"old {' and '.join(stale) or 'nothing'}")
        self.trial_key, self.started_ns = key, started
        self.maze = self._maze_of(values.get("world", "paper"))
        self.answered = None  # the new trial's stamps begin again at 0
        for name in stale:
            setattr(self, name, None)
        if "waypoint" in stale and self.p["step_mode"] == "realtime" and not self.stopped:
            self._send(np.zeros(2))

    def _maze_of(self, world: str) -> Maze:
        """The T of the world the simulator's trial runs in, whose free space waypoints are
        checked against (the simulator names it; a world this controller does not know is
        checked as the paper's maze, and said so)."""
        try:
            return maze_of(world)
        except ValueError as exc:
            self.get_logger().error(f"{exc}: checking waypoints against the paper's maze")
            return PAPER_MAZE

    def _on_waypoint(self, msg: PointStamped, info: dict) -> None:
        if int(info["source_timestamp"]) < self.started_ns:
            return  # sent for an earlier trial, delivered late
        xy = conv.point_xy(msg)
        reason = self._reject_reason(xy, msg.header.frame_id)
        if reason:
            self.get_logger().error(f"rejected waypoint {xy.tolist()}: {reason}; disc holds still",
                                    throttle_duration_sec=1.0)
            self.waypoint = None
            self._send(np.zeros(2))
            return
        self.diagnostics.count(c.WAYPOINT.name)
        self.waypoint = (conv.stamp_ns(msg.header.stamp), xy, int(info["source_timestamp"]))
        self.waypoint_wall = time.monotonic()
        self._maybe_answer(new_waypoint=True)

    def _on_position(self, msg: PointStamped, info: dict) -> None:
        if int(info["source_timestamp"]) < self.started_ns:
            return  # published for an earlier trial, delivered late
        xy = conv.point_xy(msg)
        if not np.all(np.isfinite(xy)):
            self.get_logger().error(f"ignored non-finite position {xy.tolist()}",
                                    throttle_duration_sec=1.0)
            return
        self.position = (conv.stamp_ns(msg.header.stamp), xy, int(info["source_timestamp"]))
        self._maybe_answer()

    def _reject_reason(self, xy: np.ndarray, frame_id: str) -> str | None:
        if frame_id != c.FRAME_ID:
            return f"in frame {frame_id!r}, not the maze's {c.FRAME_ID!r}"
        if not np.all(np.isfinite(xy)):
            return "not finite"
        distance = distance_to_free_space(float(xy[0]), float(xy[1]), self.maze)
        if distance > self.p["maze_tolerance"]:
            return (f"outside the maze ({distance:.3g} m from its free space, "
                    f"tolerance {self.p['maze_tolerance']} m)")
        return None

    def _maybe_answer(self, new_waypoint: bool = False) -> None:
        if self.position is None or self.waypoint is None:
            return
        stamp, position, _ = self.position
        if self.p["step_mode"] == "realtime":
            answered = self.answered is not None and self.answered[0] == stamp
            if not answered and (new_waypoint or self.waypoint[0] == stamp) and self._send(
                    self.law.velocity(position, self.waypoint[1])):
                self.answered = (stamp, time.monotonic())
            return
        if self.waypoint[0] != stamp:
            return  # the waypoint answers another step; wait for the matching pair
        now = time.monotonic()
        if self.answered is not None and self.answered[0] == stamp:
            if now - self.answered[1] < self.p["resend_guard"]:
                return
        if self._send(self.law.velocity(position, self.waypoint[1])):
            self.answered = (stamp, now)

    def _send(self, velocity: np.ndarray) -> bool:
        """Publish a command, unless too few subscribers have matched yet (then False)."""
        if self.pub.get_subscription_count() < self.p["wait_for_subscribers"]:
            return False
        self.stopped = not np.any(velocity)
        if self.p["cmd_vel_stamped"]:  # the position it answers (none yet: the stop of a start)
            stamp = self.position[0] if self.position is not None else 0
            self.pub.publish(conv.twist_stamped_msg(stamp, velocity))
        else:
            self.pub.publish(conv.twist_msg(velocity))
        self.diagnostics.count(c.CMD_VEL.name)
        return True

    def _watchdog(self) -> None:
        if time.monotonic() - self.waypoint_wall > self.p["waypoint_timeout"] and not self.stopped:
            self.get_logger().warning(
                f"no waypoint for {self.p['waypoint_timeout']} s: stopping the disc",
                throttle_duration_sec=1.0)  # repeated while nobody listens to the stop
            self.waypoint = None
            self._send(np.zeros(2))


def main(args: list[str] | None = None) -> None:
    """The standard Jazzy main: the controller holds nothing that a shutdown could lose (a
    command it had no time to send is void once its step is gone)."""
    init_or_exit("controller", args)
    node = build_or_exit("controller", ControllerNode)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
