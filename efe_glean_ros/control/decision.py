"""What an agent sees at one step and what it decides (plain data shared by every policy).

Shapes: H = planned steps ahead, N = candidate plans.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Percept:
    """One step's observation, as the simulator published it."""

    step: int  # index in the trial, 0 = the start position
    position: np.ndarray  # (2,) m, noisy
    rgb: np.ndarray  # (3,) floor colour in [0, 1]
    ranges: np.ndarray  # (4,) m, beams at 45, 135, 225, 315 degrees


@dataclass(frozen=True)
class Decision:
    """A policy's answer to one percept."""

    waypoint: np.ndarray  # (2,) m, the position to reach at the next step
    plan: np.ndarray  # (H, 2) the selected plan's future positions; plan[0] is the waypoint
    candidates: np.ndarray | None = None  # (N, H, 2) every candidate plan, or None
    selected: int = 0  # index of the selected candidate
    efe: float = math.nan  # expected free energy of the selected plan
    extrinsic: float = math.nan
    epistemic: float = math.nan
    preference_variance: float = math.nan
    timings_ms: dict[str, float] = field(default_factory=dict)  # phase → milliseconds

    @property
    def planning_ms(self) -> float:
        return float(sum(self.timings_ms.values()))


@dataclass(frozen=True)
class TrialInfo:
    """What the simulator announces at a trial start (its `/maze/trial` start event)."""

    trial: int
    exp: int
    goal_side: str
    start_time_ns: int
    interval_s: float
    trial_steps: int
    stop_after_red: int
    step_mode: str = "lockstep"  # realtime: the simulator steps on the wall clock
    wall_period_s: float = 0.0  # realtime: wall seconds per step (the control period)
    run: str = ""  # the simulator process's run id: a restarted simulator has a new one
    world: str = "paper"  # the named world (`maze_sim.worlds`): only a teacher may read it

    def step_of(self, stamp_ns: int) -> int:
        """Step index of an observation stamped `stamp_ns` (sim time)."""
        return int(round((stamp_ns - self.start_time_ns) / (self.interval_s * 1e9)))

    def stamp_of(self, step: int) -> int:
        """The sim-time stamp, ns, of the observation of `step` (inverse of `step_of`)."""
        return self.start_time_ns + step * int(round(self.interval_s * 1e9))  # as the sim


def agent_seed(run_seed: int, trial: int) -> int:
    """The planner's noise seed for trial `trial` of a run seeded `run_seed` (31 bits).

    Trial 0 uses the run seed itself, so `efe-glean trial --seed S` and a stack started
    with seed:=S plan with the same noise; later trials of a run each get their own.
    """
    return (int(run_seed) + int(trial)) % 2**31


def ends_trial(step: int, red_streak: int, info: TrialInfo) -> bool:
    """True when the observation of `step` is the trial's last (no command answers it)."""
    return step >= info.trial_steps or (0 < info.stop_after_red <= red_streak)


def is_backlog(published_ns: int, plan_ended_ns: int, now_ns: int, period_s: float) -> bool:
    """In realtime, whether a step published at `published_ns` (wall time, as DDS source
    stamps) should be skipped: it came out while the last plan ran (before `plan_ended_ns`)
    and more than a control period ago, so a newer step is already on its way. Only a plan's
    backlog is skipped: judged on age alone, every step would be stale on a machine whose
    delivery lags by more than a period, and the agent would never plan again."""
    return published_ns < plan_ended_ns and now_ns - published_ns > period_s * 1e9
