"""The scripted teacher as a policy (the `teacher` agent type).

It wraps `maze_sim.teacher.Teacher`, which knows the maze's centre lines; this module is
therefore not part of the ROS-free agent core (which never imports maze_sim) but of the
layer that drives trials. Patterns `goal` and `cs-goal` resolve to the trial's goal side,
which only a teacher is allowed to know.
"""

from __future__ import annotations

import time

import numpy as np

from efe_glean_ros.control.decision import Decision, Percept
from maze_sim.teacher import PATTERNS, Teacher
from maze_sim.worlds import maze_of

TEACHER_PATTERNS = (*PATTERNS, "goal", "cs-goal")


def resolve_pattern(pattern: str, goal_side: str) -> str:
    """A concrete teacher pattern: `goal` → `left`/`right`, `cs-goal` → `cs-left`/`cs-right`."""
    if pattern not in TEACHER_PATTERNS:
        raise ValueError(f"unknown teacher pattern {pattern!r}; one of {TEACHER_PATTERNS}")
    if pattern == "goal":
        return goal_side
    if pattern == "cs-goal":
        return f"cs-{goal_side}"
    return pattern


class TeacherPolicy:
    """Follows one trajectory pattern; plan = the next waypoint only."""

    def __init__(self, exp: int, pattern: str = "cs-goal") -> None:
        resolve_pattern(pattern, "left")  # validate early
        self.exp = exp
        self.pattern = pattern
        self.teacher: Teacher | None = None
        self.rejoin = False

    def reset(self, goal_side: str, world: str = "paper") -> None:
        """A new trial with this goal in this named world (whose T the teacher walks)."""
        self.teacher = Teacher(resolve_pattern(self.pattern, goal_side), self.exp,
                               maze=maze_of(world))
        self.rejoin = False

    def resume_at(self, step: int) -> None:
        """Go on mid-trial: the next step rejoins the pattern at the leg nearest to the disc."""
        self.rejoin = True

    def observe(self, percept: Percept) -> None:
        """Nothing to do: a skipped step leaves the teacher's state as it was."""

    def step(self, percept: Percept) -> Decision:
        if self.teacher is None:
            raise RuntimeError("TeacherPolicy.step before reset")
        t0 = time.perf_counter()
        if self.rejoin:
            self.teacher.rejoin(percept.position)
            self.rejoin = False
        ranges = percept.ranges if self.exp == 3 else None
        waypoint = np.asarray(self.teacher.waypoint(percept.position, ranges), dtype=float)
        return Decision(waypoint=waypoint, plan=waypoint[None, :],
                        timings_ms={"teacher": (time.perf_counter() - t0) * 1e3})
