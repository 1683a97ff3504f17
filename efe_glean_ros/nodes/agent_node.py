"""The agent node: observations in, one decision per step out.

Policies: `teacher` (the scripted teacher of the training data) or a planner on the world
model — `efe-glean`, `habituation`, `t-glean` (`efe_glean_ros.planning.agent`). A planner
loads its checkpoint at start-up (default: the shipped model of `exp`); a missing or
mismatched file ends the node with one error line and status 2. Trial i of a run resets the
planner's noise generator with `agent_seed(seed, i)`, as the in-process trial does, so the
same seeds give the same waypoints on both paths.

Subscribes `/maze/position`, `/maze/range`, `/maze/colour` and `/maze/trial`; for each new
step it asks its policy for a decision and publishes `/agent/waypoint` (stamped with the
observation it answers), `/agent/plan`, `/agent/candidates` and `/agent/status`. Which step
is answered, and what the policy sees first, is `control.trial_follower` (ROS-free): never the
observation that ends a trial, a re-sent step from the cache, in realtime not a long plan's
backlog. The node only translates messages and waits for the waypoint's listeners by its
matched event. Its callbacks queue their work for one planning thread (`SerialWorker`), which
alone touches the trial follower and the policy, in arrival order; the executor meanwhile
answers parameter services.
"""

from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Path
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from sensor_msgs.msg import LaserScan
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import MarkerArray

from efe_glean_ros.common.settings import Setting
from efe_glean_ros.control.decision import Decision, TrialInfo
from efe_glean_ros.control.teacher_policy import TEACHER_PATTERNS, TeacherPolicy
from efe_glean_ros.control.trial_follower import TrialFollower
from efe_glean_ros.nodes.agent_views import decision_views
from efe_glean_ros.nodes.diagnostics import OK, WARN, Diagnostics
from efe_glean_ros.nodes.node_params import declare_params
from efe_glean_ros.nodes.serial_worker import SerialWorker
from efe_glean_ros.nodes.spin import ACK_TIMEOUT_S, run_node
from efe_glean_ros.planning.planner_settings import PLANNER_SETTINGS
from msg_defs import contract as c
from msg_defs import conversions as conv

PLANNERS = ("efe-glean", "habituation", "t-glean", "t-glean-sampled")  # = AGENT_TYPES (a test
# checks), spelled out so that a teacher-only node does not import torch
PARAMS = (
    Setting("exp", 2, "experiment the policy plays", low=2, high=3, read_only=True),
    Setting("policy", "efe-glean", "agent type: a planner on the world model, or the scripted "
            "teacher", choices=(*PLANNERS, "teacher"), read_only=True),
    Setting("pattern", "cs-goal", "teacher: trajectory pattern (goal/cs-goal use the trial's "
            "goal side)", choices=TEACHER_PATTERNS),
    *PLANNER_SETTINGS,
    Setting("seed", 0, "planner: noise seed; trial i uses agent_seed(seed, i)", low=0,
            high=2**31 - 1, read_only=True),
    Setting("wait_for_subscribers", 1, "matched subscriptions of /agent/waypoint before the "
            "first answer of a trial", low=0, high=100),
)


class AgentNode(Node):
    def __init__(self) -> None:
        super().__init__("agent")
        self.p = declare_params(self, PARAMS, self._on_params)
        policy = make_policy(self.p)
        if self.p["policy"] != "teacher":
            cfg = policy.config
            self.get_logger().info(
                f"{cfg.agent} ({cfg.variant} variant) on "
                f"{self.p['model'] or 'the shipped Exp. ' + str(cfg.exp)} "
                f"model: N {cfg.samples}, {cfg.er_iterations} iterations, selection "
                f"{cfg.selection_rule}, evidence margin {cfg.evidence_margin_in_force:g} nats, "
                f"epistemic pool {cfg.epistemic_pool_in_force:g} steps, risk {cfg.risk_in_force}, "
                f"device {cfg.device}; tick loops: {cfg.tick_loops()}")
        self.follower = TrialFollower(policy, self.p["seed"], self.p["policy"] == "teacher")
        self.last_step = {"planning_ms": 0.0, "period_ms": 0.0, "overrun": False}
        self.overruns = 0
        self.tick_loops = policy.config.tick_loops() if self.p["policy"] != "teacher" else "-"
        self.diagnostics = Diagnostics(self, self._report)
        # Observations, trial events and the waypoint's matches are handled on the planning
        # thread, in arrival order; a fault there ends the node from the executor's thread.
        self.worker_error: BaseException | None = None
        self.worker_failed = self.create_guard_condition(self._raise_worker_error)
        self.worker = SerialWorker("planning", self._on_worker_error)
        self.pub_waypoint = self.create_publisher(
            PointStamped, c.WAYPOINT.ros_name, c.WAYPOINT.qos.profile(),
            event_callbacks=PublisherEventCallbacks(
                matched=lambda _s: self.worker.submit(self._try_answer)))
        self.pub_plan = self.create_publisher(Path, c.PLAN.ros_name, c.PLAN.qos.profile())
        self.pub_candidates = self.create_publisher(MarkerArray, c.CANDIDATES.ros_name,
                                                    c.CANDIDATES.qos.profile())
        self.pub_status = self.create_publisher(DiagnosticStatus, c.STATUS.ros_name,
                                                c.STATUS.qos.profile())
        for msg_type, topic, callback in ((PointStamped, c.POSITION, self._on_position),
                                          (LaserScan, c.RANGE, self._on_range),
                                          (ColorRGBA, c.COLOUR, self._on_colour),
                                          (DiagnosticStatus, c.TRIAL, self._on_trial)):
            self.create_subscription(
                msg_type, topic.ros_name,
                lambda msg, info, cb=callback, t=topic: self.worker.submit(
                    lambda: cb(msg, info), t.name, t.qos.depth),
                topic.qos.profile())

    @property
    def trial(self) -> TrialInfo | None:
        return self.follower.trial

    def close(self) -> None:
        """Stop the planning thread: no further step is answered; a plan under way may
        finish (bounded wait)."""
        self.worker.stop(timeout_s=ACK_TIMEOUT_S)

    def _on_worker_error(self, exc: BaseException) -> None:
        self.worker_error = exc
        self.worker_failed.trigger()

    def _raise_worker_error(self) -> None:
        if self.worker_error is not None:
            raise self.worker_error

    def _on_params(self, changes: dict) -> None:
        self.p.update(changes)
        if "pattern" in changes and self.p["policy"] == "teacher":
            self.worker.submit(self._new_teacher)

    def _new_teacher(self) -> None:
        """The teacher of the new `pattern`, on the running trial (planning thread)."""
        self.follower.policy = TeacherPolicy(self.p["exp"], self.p["pattern"])
        if self.trial is not None:
            self.follower.policy.reset(self.trial.goal_side, self.trial.world)

    def _report(self) -> tuple[int, str, dict]:
        """The agent's /diagnostics: its last step's time against the control period."""
        step = self.last_step
        message = (f"last step {step['planning_ms']:.0f} ms"
                   + (f" of a {step['period_ms']:.0f} ms period" if step["period_ms"] else ""))
        return WARN if step["overrun"] else OK, message, {
            **step, "overruns": self.overruns, "policy": self.p["policy"],
            "model": self.p["model"] or f"shipped Exp. {self.p['exp']}",
            "tick loops": self.tick_loops}

    # ----------------------------------------------------------------- inputs
    def _on_trial(self, msg: DiagnosticStatus, msg_info: dict) -> None:
        values = conv.status_values(msg)
        if values.get("event") != "start":
            return
        info = TrialInfo(
            trial=int(values["trial"]), exp=int(values["exp"]), goal_side=values["goal_side"],
            start_time_ns=int(values["start_time_ns"]), interval_s=float(values["interval"]),
            trial_steps=int(values["trial_steps"]),
            stop_after_red=int(values.get("stop_after_red", 3)),
            step_mode=values.get("step_mode", "lockstep"),
            wall_period_s=float(values.get("wall_period", values["interval"])),
            run=values.get("run", ""), world=values.get("world", "paper"),
        )
        if info.exp != self.p["exp"]:
            self.get_logger().error(f"simulator runs Exp. {info.exp}, this agent plays Exp. "
                                    f"{self.p['exp']}: ignoring the trial")
            return
        note = self.follower.start(info, int(msg_info["source_timestamp"]))
        if note is None:
            return  # the latched start event of the trial already running
        self.get_logger().info(f"{note}; policy {self.p['policy']}")
        self._try_answer()

    def _on_position(self, msg: PointStamped, info: dict) -> None:
        stamp = conv.stamp_ns(msg.header.stamp)
        xy = conv.point_xy(msg)
        if not np.all(np.isfinite(xy)):
            self.get_logger().error(f"ignored non-finite position {xy.tolist()}",
                                    throttle_duration_sec=1.0)
            return
        cached = self.follower.cached_answer(stamp)
        if cached is not None:
            self._publish_waypoint(stamp, cached)  # a re-sent step: same answer
            return
        self.follower.assembler.add_position(stamp, int(info["source_timestamp"]), xy)
        self._try_answer()

    def _on_range(self, msg: LaserScan, info: dict) -> None:
        try:
            ranges = conv.scan_ranges(msg)
            if not np.all(np.isfinite(ranges)):
                raise ValueError(f"non-finite beams {ranges.tolist()}")
        except ValueError as exc:
            self.get_logger().error(f"ignored range scan: {exc}", throttle_duration_sec=1.0)
            return
        self.follower.assembler.add_range(conv.stamp_ns(msg.header.stamp),
                                          int(info["source_timestamp"]), ranges)
        self._try_answer()

    def _on_colour(self, msg: ColorRGBA, info: dict) -> None:
        rgb = conv.colour_rgb(msg)
        if not np.all(np.isfinite(rgb)):
            self.get_logger().error(f"ignored non-finite colour {rgb.tolist()}",
                                    throttle_duration_sec=1.0)
            return
        self.follower.assembler.add_colour(int(info["source_timestamp"]), rgb)
        self._try_answer()

    # ----------------------------------------------------------------- deciding
    def _try_answer(self) -> None:
        if self.follower.pending() is None:
            return
        if self.pub_waypoint.get_subscription_count() < self.p["wait_for_subscribers"]:
            return  # answered when the waypoint's listeners match (its matched event)
        answer = self.follower.next_step()
        if answer is None:
            return
        if answer.note:
            self.get_logger().warning(answer.note)
        if answer.decision is None:
            self.get_logger().info(f"step {answer.step} ends the trial; no command due")
            return
        self._publish_waypoint(answer.stamp, answer.decision)
        self._publish_views(answer.stamp, answer.step, answer.position, answer.decision)

    def _publish_waypoint(self, stamp: int, decision: Decision) -> None:
        self.pub_waypoint.publish(conv.point_msg(stamp, decision.waypoint))

    def _publish_views(self, stamp: int, step: int, xy: np.ndarray, decision: Decision) -> None:
        realtime = self.trial is not None and self.trial.step_mode == "realtime"
        period_ms = self.trial.wall_period_s * 1e3 if self.trial else 0.0
        overrun = realtime and decision.planning_ms > period_ms
        self.last_step = {"planning_ms": round(decision.planning_ms, 1),
                          "period_ms": round(period_ms, 1), "overrun": overrun}
        self.overruns += int(overrun)
        self.diagnostics.count("steps planned")
        if overrun:
            self.get_logger().warning(
                f"step {step} planned for {decision.planning_ms:.0f} ms, longer than the "
                f"{period_ms:.0f} ms control period (profile {self.p['profile']}); the "
                "controller keeps driving to the last waypoint", throttle_duration_sec=5.0)
        policy = self.follower.policy
        settings = policy.record() if self.p["policy"] != "teacher" else None
        plan, candidates, status = decision_views(stamp, step, xy, decision, self.p["policy"],
                                                  self.trial.trial if self.trial else -1,
                                                  period_ms, overrun, settings)
        self.pub_plan.publish(plan)
        self.pub_candidates.publish(candidates)
        self.pub_status.publish(status)


def make_policy(p: dict):
    """The node's policy from its parameters; ValueError (one line) for a bad model file."""
    if p["policy"] == "teacher":
        return TeacherPolicy(p["exp"], p["pattern"])
    from efe_glean_ros.planning.loading import load_agent  # torch: only for planners
    from efe_glean_ros.planning.planner_settings import agent_config_fields

    return load_agent(p["exp"], p["policy"], p["model"] or None, seed=p["seed"],
                      **agent_config_fields(p, p["exp"]))


def main(args: list[str] | None = None) -> None:
    run_node("agent", AgentNode, args)


if __name__ == "__main__":
    main()
