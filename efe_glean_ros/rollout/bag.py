"""Record an in-process trial to a bag with the stack's topics, types and messages.

`efe-glean trial --record` passes a `TrialRecorder` to `run_trial`; it writes what the
simulator and agent nodes would have published — `/maze/world` and the trial events, each
step's `/clock`, `/maze/range`, `/maze/position`, `/maze/colour`, the agent's waypoint,
plan, candidates and status, the controller's `/cmd_vel` — serialized with rclpy (no DDS),
so that `efe-glean bag info`, `report` and `replay`, `ros2 bag` and rosbags read it like a
stack recording. Times are sim time (the trial starts at 0); log time = message stamp.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rclpy.serialization import serialize_message

from efe_glean_ros.control.decision import Decision
from efe_glean_ros.nodes.agent_views import decision_views
from efe_glean_ros.nodes.sim_messages import trial_event, world_markers
from efe_glean_ros.recording.bag_writer import BagWriter
from maze_sim.trial_stepper import start_extra
from maze_sim.world import Observation, TMazeWorld
from msg_defs import contract as c
from msg_defs import conversions as conv


class TrialRecorder:
    """One bag for one in-process trial; `run_trial` calls start, observation, decision,
    command and end in the order the stack would publish."""

    def __init__(self, bag: Path, run_args: str, policy: str) -> None:
        self.bag = BagWriter(bag, metadata_extra={"run_args": run_args,
                                                  "recorder": "efe_glean_ros (in-process)"})
        try:
            for topic in c.TOPICS:
                self.bag.add_topic(topic.name, topic.type_name, topic.qos.as_yaml())
        except ValueError:
            self.bag.close()  # a readable (empty) bag, not a torn file
            raise
        self.policy = policy
        self.settings: dict | None = None  # the planner's record() (None: the teacher)
        self.last_ns = -1
        self.start_ns = 0
        self.interval_ns = 0
        self.cs_seen = False
        self.trial = 0

    def note_agent(self, settings: dict) -> None:
        """The planner's record() (variant, settings in force, model sha256): kept in the
        bag's custom_data and sent with every status, as the agent node does."""
        self.settings = settings
        self.bag.update_custom_data({"agent": settings})

    def _write(self, topic: c.Topic, msg, stamp: int) -> None:
        self.last_ns = max(self.last_ns + 1, stamp)  # keeps the publishing order on replay
        self.bag.write(topic.name, serialize_message(msg), self.last_ns)

    def _stamp(self, step: int) -> int:
        return self.start_ns + step * self.interval_ns

    def start(self, world: TMazeWorld, seed: int, trial: int) -> None:
        self.interval_ns = int(round(world.params.interval_s * 1e9))
        self.trial = trial
        self._write(c.WORLD, world_markers(world, 0), 0)
        event = trial_event(world, "start", trial, 0, **start_extra(world, seed))
        self._write(c.TRIAL, event, 0)
        self.bag.update_custom_data(conv.trial_setup(conv.status_values(event)))

    def observation(self, world: TMazeWorld, obs: Observation) -> None:
        """The simulator's burst of one step (same order), and any events it raised."""
        stamp = self._stamp(int(obs.step))
        self._write(c.CLOCK, conv.clock_msg(stamp), stamp)
        self._write(c.RANGE, conv.range_msg(stamp, obs.ranges, world.params.interval_s), stamp)
        self._write(c.POSITION, conv.point_msg(stamp, obs.position), stamp)
        self._write(c.COLOUR, conv.colour_msg(obs.rgb), stamp)
        if world.cs_seen and not self.cs_seen:
            self.cs_seen = True
            self._write(c.TRIAL, trial_event(world, "cs_seen", self.trial, self.start_ns), stamp)

    def decision(self, obs: Observation, decision: Decision) -> None:
        stamp = self._stamp(int(obs.step))
        self._write(c.WAYPOINT, conv.point_msg(stamp, decision.waypoint), stamp)
        views = decision_views(stamp, int(obs.step), np.asarray(obs.position), decision,
                               self.policy, self.trial, self.interval_ns / 1e6,
                               settings=self.settings)
        for topic, msg in zip((c.PLAN, c.CANDIDATES, c.STATUS), views, strict=True):
            self._write(topic, msg, stamp)

    def command(self, obs: Observation, velocity: np.ndarray) -> None:
        self._write(c.CMD_VEL, conv.twist_msg(velocity), self._stamp(int(obs.step)))

    def end(self, world: TMazeWorld) -> None:
        stamp = self._stamp(world.step_index)
        if world.success:
            self._write(c.TRIAL, trial_event(world, "goal_reached", self.trial, self.start_ns),
                        stamp)
        self._write(c.TRIAL, trial_event(world, "end", self.trial, self.start_ns), stamp)
        self.close()

    def close(self) -> None:
        """Finalise the bag (also after an error: what was written is kept)."""
        if not self.bag.closed:
            self.bag.close()
