"""Which simulator step the agent answers, and what its policy must see first: the agent
node's bookkeeping, free of ROS so that it is unit-tested and the node only translates.

Per trial (`start`): the trial's announcement, a fresh policy seed, the red streak that ends
a trial, the steps the policy has seen. Per new observation (`next_step`): the newest
complete step is answered once (a re-sent step keeps its cached answer); the observation
that ends the trial gets none, and nor does any after it until the next trial starts (the
simulator's first step of the next trial may arrive before its start event, and must not be
answered by the ended trial's policy); in realtime a step that came out while the last plan ran,
more than a control period ago, is skipped (a newer one is on its way); the steps skipped
meanwhile reach the policy as observations before it plans (`_catch_up`), or, where they are
gone (a restarted node), the policy resumes at the new step with a fresh belief.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from efe_glean_ros.control.decision import (
    Decision,
    Percept,
    TrialInfo,
    agent_seed,
    ends_trial,
    is_backlog,
)
from efe_glean_ros.control.percept_assembler import PerceptAssembler
from msg_defs.observation import is_red


@dataclass(frozen=True)
class Answer:
    """What the node publishes for one step: the decision, or None for the trial's end."""

    stamp: int
    step: int
    position: np.ndarray
    decision: Decision | None
    note: str = ""  # a line worth logging (skipped steps the policy could not be given)


class TrialFollower:
    """The agent's view of the running trial, fed by the node's subscriptions."""

    def __init__(self, policy, run_seed: int, teacher: bool,
                 clock: Callable[[], int] = time.time_ns) -> None:
        """clock: wall time in ns, the clock of DDS source stamps (the realtime backlog)."""
        self.policy = policy
        self.clock = clock
        self.run_seed = run_seed
        self.teacher = teacher
        self.assembler = PerceptAssembler()
        self.trial: TrialInfo | None = None
        self.answered_stamp = -1  # newest stamp answered (or skipped as terminal)
        self.cached: tuple[int, Decision] | None = None
        self.red_streak = 0
        self.ended = False  # the running trial's ending step has been seen
        self.steps_seen = 0  # steps of this trial the policy has been given
        self.plan_ended_ns = 0  # wall time (as DDS source stamps) the last plan ended

    def start(self, info: TrialInfo, source_ns: int) -> str | None:
        """Take a trial's start event; None if it is the running trial's latched copy, else
        a line for the log. A new simulator run voids the old run's observations."""
        if self.trial is not None and (info.run, info.trial) == (self.trial.run,
                                                                  self.trial.trial):
            return None
        note = f"trial {info.trial} started"
        if self.trial is not None and info.run != self.trial.run:
            self.assembler.drop_before(source_ns)
            self.answered_stamp = -1
            note = (f"the simulator restarted (run {info.run}); dropping the old run's "
                    f"observations; {note}")
        self.trial = info
        if self.teacher:
            self.policy.reset(info.goal_side, info.world)
        else:
            self.policy.reset(agent_seed(self.run_seed, info.trial))
        self.red_streak = 0
        self.ended = False
        self.cached = None
        self.steps_seen = 0
        return note

    def cached_answer(self, stamp: int) -> Decision | None:
        """The decision already sent for `stamp` (a re-sent step), if any."""
        return self.cached[1] if self.cached is not None and self.cached[0] == stamp else None

    def pending(self) -> int | None:
        """The stamp of the newest complete step not yet answered, or None."""
        latest = self.assembler.latest()
        if latest is None or self.trial is None or self.ended:
            return None
        stamp = latest[0]
        if stamp <= self.answered_stamp or stamp < self.trial.start_time_ns:
            return None
        return stamp

    def next_step(self) -> Answer | None:
        """Answer the pending step (None: nothing due, or a realtime backlog skipped)."""
        stamp = self.pending()
        if stamp is None or self._superseded(stamp):
            return None
        assert self.trial is not None
        _, xy, rgb, ranges = self.assembler.at(stamp)
        self.answered_stamp = stamp
        step = self.trial.step_of(stamp)
        self.red_streak = self.red_streak + 1 if is_red(rgb) else 0
        if ends_trial(step, self.red_streak, self.trial):
            self.ended = True
            return Answer(stamp, step, xy, None)
        note = self._catch_up(step)
        decision = self.policy.step(Percept(step=step, position=xy, rgb=rgb, ranges=ranges))
        self.plan_ended_ns = self.clock()
        self.cached = (stamp, decision)
        return Answer(stamp, step, xy, decision, note)

    def _superseded(self, stamp: int) -> bool:
        """In realtime, whether this step is a long plan's backlog (`is_backlog`): planning
        for it would act on a stale position."""
        if self.trial is None or self.trial.step_mode != "realtime":
            return False
        published = self.assembler.positions[stamp][0]
        return is_backlog(published, self.plan_ended_ns, self.clock(), self.trial.wall_period_s)

    def _catch_up(self, step: int) -> str:
        """Give the policy the steps before `step` it has not seen, from the assembler's
        history; if any is gone, the policy resumes at `step` with what it knew dropped."""
        expected = self.steps_seen
        self.steps_seen = step + 1
        if step <= expected:
            return ""
        assert self.trial is not None
        skipped = [self.assembler.at(self.trial.stamp_of(k)) for k in range(expected, step)]
        if all(p is not None for p in skipped):
            for k, (_, xy, rgb, ranges) in zip(range(expected, step), skipped, strict=True):
                self.policy.observe(Percept(step=k, position=xy, rgb=rgb, ranges=ranges))
            return ""
        self.policy.resume_at(step)
        return (f"trial {self.trial.trial}: no observation of steps {expected}-{step - 1}; "
                f"the policy resumes at step {step} from here on")
