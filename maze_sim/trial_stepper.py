"""The simulator's trial state machine, free of ROS: when a trial starts, when a step is
taken, re-sent or held, and when a trial ends. The simulator node feeds it commands, ticks
and resets, and publishes what it hands to its `Outlet`; tests drive it directly.

States: `gated` (a trial is set up; it starts once the node says every listener matched),
`waiting` (lockstep: step k is out, the command that answers it advances the world; without
one, step k and the trial's start are re-sent every `resend_period` wall seconds, same
stamp), `running` (realtime: a step every wall period, with the last command if it is
fresher than `cmd_timeout`, else zero), `ended`. Sim time never runs backwards: a new trial
starts one interval after the previous one ended.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from typing import Protocol

import numpy as np

from maze_sim.world import Observation, TMazeWorld
from maze_sim.world_params import trial_seed


class Outlet(Protocol):
    """Where the stepper's output goes (the node publishes it)."""

    def world(self, world: TMazeWorld, sim_ns: int) -> None: ...
    def event(self, name: str, extra: dict) -> None: ...
    def observation(self, obs: Observation, sim_ns: int) -> None: ...
    def log(self, line: str) -> None: ...


def start_extra(world: TMazeWorld, seed: int) -> dict:
    """What a start event adds: the trial's seed and obstacle rectangle (or None)."""
    rect = world.obstacle_rect
    return {"seed": seed, "obstacle": None if rect is None else list(rect.as_tuple())}


class TrialStepper:
    """One simulator run: its trials one after another, stepped by commands or the clock."""

    def __init__(self, settings: Mapping[str, object], make_world: Callable[[], TMazeWorld],
                 outlet: Outlet, clock: Callable[[], float] = time.monotonic) -> None:
        """settings: the node's live parameters (seed, step_mode, resend_period, cmd_timeout,
        realtime_factor, max_trials); make_world: the world of the next trial, from them."""
        self.p = settings
        self.make_world = make_world
        self.out = outlet
        self.clock = clock
        self.world = make_world()
        self.sim_ns = 0  # sim time of the current step, ns
        self.trial_index = -1
        self.trial_start_ns = 0
        self.obs: Observation | None = None
        self.state = "idle"
        self.last_sent = 0.0  # wall time of the last publication of the current step
        self.cmd = np.zeros(2)
        self.cmd_wall = -math.inf
        self.next_step_wall = 0.0
        self.start_extra: dict = {}

    # ----------------------------------------------------------------- trials
    def start_trial(self) -> None:
        if self.trial_index >= 0:
            self.sim_ns += self._interval_ns()
            self.world = self.make_world()
        self.trial_index += 1
        seed = trial_seed(int(self.p["seed"]), self.trial_index)
        self.obs = self.world.reset(seed=seed)
        self.trial_start_ns = self.sim_ns
        self.out.world(self.world, self.sim_ns)
        self.start_extra = start_extra(self.world, seed) | {
            "step_mode": self.p["step_mode"], "wall_period": self.wall_interval()}
        self.out.event("start", self.start_extra)
        self.state = "gated"
        rect = self.world.obstacle_rect
        self.out.log(f"trial {self.trial_index} seed {seed}: goal {self.world.goal_side}, "
                     f"obstacle {'none' if rect is None else rect.as_tuple()}")

    def reset(self) -> str:
        """A new trial now (the reset service); the running one ends aborted."""
        if self.state not in ("ended", "idle"):
            self.out.event("end", {"aborted": True})
        self.start_trial()
        return f"trial {self.trial_index} started (goal {self.world.goal_side})"

    # ----------------------------------------------------------------- stepping
    def tick(self, listeners_ready: Callable[[], bool]) -> bool:
        """The node's timer: open the gate, re-send a held step, or take a realtime step.
        True when the run has done its `max_trials` and the node should exit."""
        now = self.clock()
        if self.state == "gated" and listeners_ready():
            self._send()
            self.state = "waiting" if self.p["step_mode"] == "lockstep" else "running"
            self.next_step_wall = now + self.wall_interval()
        elif self.state == "waiting" and now - self.last_sent >= float(self.p["resend_period"]):
            # Nobody answered: re-send the step, and the trial's start event with it, in case
            # a late-matched subscriber missed the latched copy (it is ignored if known).
            self.out.event("start", self.start_extra)
            self._send()
        elif self.state == "running" and now >= self.next_step_wall:
            self.next_step_wall += self.wall_interval()
            fresh = now - self.cmd_wall <= float(self.p["cmd_timeout"])
            return self._advance(self.cmd if fresh else np.zeros(2))
        return False

    def command(self, velocity: np.ndarray) -> bool:
        """A velocity command (finite); in lockstep it answers the step that is out. True when
        the run has done its `max_trials`."""
        self.cmd, self.cmd_wall = velocity, self.clock()
        return self._advance(velocity) if self.state == "waiting" else False

    def wall_interval(self) -> float:
        return self.world.params.interval_s / float(self.p["realtime_factor"])

    def _interval_ns(self) -> int:
        return int(round(self.world.params.interval_s * 1e9))

    def _send(self) -> None:
        assert self.obs is not None
        self.out.observation(self.obs, self.sim_ns)
        self.last_sent = self.clock()

    def _advance(self, velocity: np.ndarray) -> bool:
        was_cs = self.world.cs_seen
        self.obs = self.world.step(velocity)
        self.sim_ns += self._interval_ns()
        self._send()
        if self.world.cs_seen and not was_cs:
            self.out.event("cs_seen", {})
        if not self.world.done:
            return False
        if self.world.success:
            self.out.event("goal_reached", {})
        self.state = "ended"
        self.out.event("end", {})
        self.out.log(f"trial {self.trial_index} ended after {self.world.step_index} steps: "
                     f"cs_seen={self.world.cs_seen} success={self.world.success}")
        limit = int(self.p["max_trials"])
        if limit and self.trial_index + 1 >= limit:
            return True
        if limit:
            self.start_trial()
        return False
