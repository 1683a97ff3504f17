"""The agent node: observations in, one decision per step out.

Policies: `teacher` (the scripted teacher of the training data) or a planner on the world
model — `efe-glean`, `habituation`, `t-glean` (`efe_glean_ros.planning.agent`). A planner
loads its checkpoint at start-up (default: the shipped model of `exp`); a missing or
mismatched file ends the node with one error line and status 2. Trial i of a run resets the
planner's noise generator with `agent_seed(seed, i)`, as the in-process trial does, so the
same seeds give the same waypoints on both paths.

Subscribes `/maze/position`, `/maze/range`, `/maze/colour` (assembled into one percept per
simulator step by `PerceptAssembler`) and `/maze/trial`; for each new step it asks its policy
for a decision and publishes `/agent/waypoint` (stamped with the observation it answers),
`/agent/plan`, `/agent/candidates` and `/agent/status`. It never answers the observation
that ends a trial (no command is due then), and a re-sent step is answered from the cache,
never planned twice. In realtime a step that came out while the last plan ran, more than a
control period ago, is not planned for (a newer one is out: the queue holds a backlog): the
steps it skips reach the planner as observations when it plans for the next (`_catch_up`).
A step published after the last plan ended is always answered, however late it arrives, so
a slow machine whose delivery lags by more than a period still plans.
"""

from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Path
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import LaserScan
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import MarkerArray

from efe_glean_ros.common.settings import Setting
from efe_glean_ros.control.decision import (
    Decision,
    Percept,
    TrialInfo,
    agent_seed,
    ends_trial,
    is_backlog,
)
from efe_glean_ros.control.teacher_policy import TEACHER_PATTERNS, TeacherPolicy
from efe_glean_ros.nodes.agent_views import decision_views
from efe_glean_ros.nodes.node_params import declare_params
from efe_glean_ros.nodes.percept_assembler import PerceptAssembler
from efe_glean_ros.nodes.spin import run_node
from efe_glean_ros.planning.planner_settings import PLANNER_SETTINGS
from msg_defs import contract as c
from msg_defs import conversions as conv
from msg_defs.observation import is_red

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
RETRY_S = 0.02  # wall seconds between retries while the waypoint has too few subscribers


class AgentNode(Node):
    def __init__(self) -> None:
        super().__init__("agent")
        self.p = declare_params(self, PARAMS, self._on_params)
        self.policy = make_policy(self.p)
        if self.p["policy"] != "teacher":
            cfg = self.policy.config
            self.get_logger().info(
                f"{cfg.agent} ({cfg.variant} variant) on "
                f"{self.p['model'] or 'the shipped Exp. ' + str(cfg.exp)} "
                f"model: N {cfg.samples}, {cfg.er_iterations} iterations, selection "
                f"{cfg.selection_rule}, evidence margin {cfg.evidence_margin_in_force:g} nats, "
                f"epistemic pool {cfg.epistemic_pool_in_force:g} m, risk {cfg.risk_in_force}, "
                f"device {cfg.device}")
        self.assembler = PerceptAssembler()
        self.trial: TrialInfo | None = None
        self.answered_stamp = -1  # newest stamp answered (or skipped as terminal)
        self.cached: tuple[int, Decision] | None = None
        self.red_streak = 0
        self.steps_seen = 0
        self.plan_ended_ns = 0  # wall time (as DDS source stamps) the last plan ended
        self.pub_waypoint = self.create_publisher(PointStamped, c.WAYPOINT.name,
                                                  c.WAYPOINT.qos.profile())
        self.pub_plan = self.create_publisher(Path, c.PLAN.name, c.PLAN.qos.profile())
        self.pub_candidates = self.create_publisher(MarkerArray, c.CANDIDATES.name,
                                                    c.CANDIDATES.qos.profile())
        self.pub_status = self.create_publisher(DiagnosticStatus, c.STATUS.name,
                                                c.STATUS.qos.profile())
        self.create_subscription(PointStamped, c.POSITION.name, self._on_position,
                                 c.POSITION.qos.profile())
        self.create_subscription(LaserScan, c.RANGE.name, self._on_range, c.RANGE.qos.profile())
        self.create_subscription(ColorRGBA, c.COLOUR.name, self._on_colour, c.COLOUR.qos.profile())
        self.create_subscription(DiagnosticStatus, c.TRIAL.name, self._on_trial,
                                 c.TRIAL.qos.profile())
        self.create_timer(RETRY_S, self._try_answer, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _on_params(self, changes: dict) -> None:
        self.p.update(changes)
        if "pattern" in changes and self.p["policy"] == "teacher":
            self.policy = TeacherPolicy(self.p["exp"], self.p["pattern"])
            if self.trial is not None:
                self.policy.reset(self.trial.goal_side)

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
            run=values.get("run", ""),
        )
        if self.trial is not None and (info.run, info.trial) == (self.trial.run,
                                                                  self.trial.trial):
            return  # the latched start event of the trial already running
        if info.exp != self.p["exp"]:
            self.get_logger().error(f"simulator runs Exp. {info.exp}, this agent plays Exp. "
                                    f"{self.p['exp']}: ignoring the trial")
            return
        if self.trial is not None and info.run != self.trial.run:
            # a restarted simulator: its stamps start again, the old run's steps are void
            self.get_logger().warning(f"the simulator restarted (run {info.run}); "
                                      "dropping the old run's observations")
            self.assembler.drop_before(int(msg_info["source_timestamp"]))
            self.answered_stamp = -1
        self.trial = info
        if self.p["policy"] == "teacher":
            self.policy.reset(info.goal_side)
        else:
            self.policy.reset(agent_seed(self.p["seed"], info.trial))
        self.red_streak = 0
        self.cached = None
        self.steps_seen = 0  # steps of this trial the policy has been given
        self.get_logger().info(f"trial {info.trial} started; policy {self.p['policy']}")
        self._try_answer()

    def _on_position(self, msg: PointStamped, info: dict) -> None:
        stamp = conv.stamp_ns(msg.header.stamp)
        xy = conv.point_xy(msg)
        if not np.all(np.isfinite(xy)):
            self.get_logger().error(f"ignored non-finite position {xy.tolist()}",
                                    throttle_duration_sec=1.0)
            return
        if self.cached is not None and self.cached[0] == stamp:
            self._publish_waypoint(stamp, self.cached[1])  # a re-sent step: same answer
            return
        self.assembler.add_position(stamp, int(info["source_timestamp"]), xy)
        self._try_answer()

    def _on_range(self, msg: LaserScan, info: dict) -> None:
        try:
            ranges = conv.scan_ranges(msg)
            if not np.all(np.isfinite(ranges)):
                raise ValueError(f"non-finite beams {ranges.tolist()}")
        except ValueError as exc:
            self.get_logger().error(f"ignored range scan: {exc}", throttle_duration_sec=1.0)
            return
        self.assembler.add_range(conv.stamp_ns(msg.header.stamp),
                                 int(info["source_timestamp"]), ranges)
        self._try_answer()

    def _on_colour(self, msg: ColorRGBA, info: dict) -> None:
        rgb = conv.colour_rgb(msg)
        if not np.all(np.isfinite(rgb)):
            self.get_logger().error(f"ignored non-finite colour {rgb.tolist()}",
                                    throttle_duration_sec=1.0)
            return
        self.assembler.add_colour(int(info["source_timestamp"]), rgb)
        self._try_answer()

    # ----------------------------------------------------------------- deciding
    def _try_answer(self) -> None:
        latest = self.assembler.latest()
        if latest is None or self.trial is None:
            return
        stamp, xy, rgb, ranges = latest
        if stamp <= self.answered_stamp or stamp < self.trial.start_time_ns:
            return
        if self.pub_waypoint.get_subscription_count() < self.p["wait_for_subscribers"]:
            return  # retried by the timer until the controller (and recorder) listen
        if self._superseded(stamp):
            return  # a backlog after a long plan: answer the newest step, not this one
        self.answered_stamp = stamp
        step = self.trial.step_of(stamp)
        self.red_streak = self.red_streak + 1 if is_red(rgb) else 0
        if ends_trial(step, self.red_streak, self.trial):
            self.get_logger().info(f"step {step} ends the trial; no command due")
            return
        self._catch_up(step)
        decision = self.policy.step(Percept(step=step, position=xy, rgb=rgb, ranges=ranges))
        self.plan_ended_ns = time.time_ns()
        self.cached = (stamp, decision)
        self._publish_waypoint(stamp, decision)
        self._publish_views(stamp, step, xy, decision)

    def _superseded(self, stamp: int) -> bool:
        """In realtime, whether this step is a long plan's backlog (`is_backlog`; its DDS
        source time is the simulator's wall clock, as ours): planning for it would act on a
        stale position."""
        if self.trial is None or self.trial.step_mode != "realtime":
            return False
        published = self.assembler.positions[stamp][0]
        return is_backlog(published, self.plan_ended_ns, time.time_ns(),
                          self.trial.wall_period_s)

    def _catch_up(self, step: int) -> None:
        """Before planning for `step`, give the policy the steps it has not seen: those
        skipped while the previous step planned (realtime) from the assembler's history;
        if any of them is gone (this node restarted mid-trial, or they were lost), the
        policy resumes at `step` with what it knew dropped."""
        expected = self.steps_seen
        self.steps_seen = step + 1
        if step <= expected:
            return
        assert self.trial is not None
        skipped = [self.assembler.at(self.trial.stamp_of(k)) for k in range(expected, step)]
        if all(p is not None for p in skipped):
            for k, (_, xy, rgb, ranges) in zip(range(expected, step), skipped, strict=True):
                self.policy.observe(Percept(step=k, position=xy, rgb=rgb, ranges=ranges))
            return
        self.get_logger().warning(
            f"trial {self.trial.trial}: no observation of steps {expected}-{step - 1}; "
            f"the policy resumes at step {step} from here on")
        self.policy.resume_at(step)

    def _publish_waypoint(self, stamp: int, decision: Decision) -> None:
        self.pub_waypoint.publish(conv.point_msg(stamp, decision.waypoint))

    def _publish_views(self, stamp: int, step: int, xy: np.ndarray, decision: Decision) -> None:
        realtime = self.trial is not None and self.trial.step_mode == "realtime"
        period_ms = self.trial.wall_period_s * 1e3 if self.trial else 0.0
        overrun = realtime and decision.planning_ms > period_ms
        if overrun:
            self.get_logger().warning(
                f"step {step} planned for {decision.planning_ms:.0f} ms, longer than the "
                f"{period_ms:.0f} ms control period (profile {self.p['profile']}); the "
                "controller keeps driving to the last waypoint", throttle_duration_sec=5.0)
        settings = self.policy.record() if self.p["policy"] != "teacher" else None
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
