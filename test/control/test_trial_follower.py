"""The agent node's bookkeeping, without ROS: which step is answered, what the policy sees
before it plans, and what a restarted simulator or a realtime backlog changes."""

from __future__ import annotations

import numpy as np

from efe_glean_ros.control.decision import Decision, TrialInfo
from efe_glean_ros.control.trial_follower import TrialFollower

INTERVAL_NS = 500_000_000
WHITE, RED = np.ones(3), np.array([1.0, 0.0, 0.0])


class Recorder:
    """A policy that records what it is given and plans instantly."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, object]] = []

    def reset(self, seed_or_side, world: str | None = None) -> None:
        self.calls.append(("reset", seed_or_side))

    def observe(self, percept) -> None:
        self.calls.append(("observe", percept.step))

    def resume_at(self, step: int) -> None:
        self.calls.append(("resume_at", step))

    def step(self, percept) -> Decision:
        self.calls.append(("step", percept.step))
        return Decision(waypoint=percept.position + 0.1, plan=np.zeros((1, 2)))


def trial(run: str = "a", mode: str = "lockstep", index: int = 0) -> TrialInfo:
    return TrialInfo(trial=index, exp=2, goal_side="left", start_time_ns=0, interval_s=0.5,
                     trial_steps=25, stop_after_red=3, step_mode=mode, wall_period_s=0.5,
                     run=run)


def publish(follower: TrialFollower, step: int, source_ns: int, rgb=WHITE) -> None:
    """One simulator burst: range, position, then colour, as the simulator sends them."""
    stamp = step * INTERVAL_NS
    follower.assembler.add_range(stamp, source_ns, np.ones(4))
    follower.assembler.add_position(stamp, source_ns + 1, np.array([1.5, 0.1 * step]))
    follower.assembler.add_colour(source_ns + 2, rgb)


def test_each_step_is_answered_once_and_a_resent_step_keeps_its_answer() -> None:
    policy = Recorder()
    follower = TrialFollower(policy, run_seed=7, teacher=False)
    assert follower.start(trial(), 0) == "trial 0 started"
    assert follower.start(trial(), 0) is None  # the latched copy of the same start
    publish(follower, 0, 10)
    answer = follower.next_step()
    assert answer is not None and answer.step == 0 and answer.decision is not None
    assert follower.next_step() is None and follower.pending() is None
    assert follower.cached_answer(0) is answer.decision
    assert policy.calls == [("reset", 7), ("step", 0)]


def test_skipped_steps_reach_the_policy_as_observations_before_it_plans() -> None:
    policy = Recorder()
    follower = TrialFollower(policy, run_seed=0, teacher=False)
    follower.start(trial(), 0)
    for step in range(3):
        publish(follower, step, 10 * (step + 1))
    answer = follower.next_step()
    assert answer is not None and answer.step == 2 and not answer.note
    assert policy.calls[1:] == [("observe", 0), ("observe", 1), ("step", 2)]


def test_a_step_whose_predecessors_are_gone_resumes_the_policy_there() -> None:
    policy = Recorder()
    follower = TrialFollower(policy, run_seed=0, teacher=False)
    follower.start(trial(), 0)
    publish(follower, 5, 10)  # a node started mid-trial: steps 0-4 never arrived
    answer = follower.next_step()
    assert answer is not None and "resumes at step 5" in answer.note
    assert policy.calls[1:] == [("resume_at", 5), ("step", 5)]


def test_the_observation_that_ends_a_trial_gets_no_command() -> None:
    follower = TrialFollower(Recorder(), run_seed=0, teacher=True)
    follower.start(trial(), 0)
    for step in range(3):
        publish(follower, step, 10 * (step + 1), rgb=RED)
        answer = follower.next_step()
        assert answer is not None
    assert answer.decision is None  # the third red in a row (stop_after_red = 3)
    assert follower.policy.calls[0] == ("reset", "left")  # the teacher takes the goal side


def test_nothing_after_a_trials_end_is_answered_before_the_next_trial_starts() -> None:
    """The simulator's first step of the next trial can arrive before its start event: the
    ended trial's policy must not answer it (it would drive toward the old goal)."""
    policy = Recorder()
    follower = TrialFollower(policy, run_seed=0, teacher=True)
    follower.start(trial(), 0)
    for step in range(3):
        publish(follower, step, 10 * (step + 1), rgb=RED)
        follower.next_step()
    publish(follower, 3, 40)  # within trial 0's 25 steps, but after its end
    assert follower.pending() is None and follower.next_step() is None
    follower.start(TrialInfo(**{**vars(trial(index=1)), "start_time_ns": 3 * INTERVAL_NS}), 45)
    answer = follower.next_step()
    assert answer is not None and answer.step == 0 and answer.decision is not None
    assert policy.calls[-2:] == [("reset", "left"), ("step", 0)]


def test_a_restarted_simulator_voids_the_old_runs_observations() -> None:
    follower = TrialFollower(Recorder(), run_seed=0, teacher=False)
    follower.start(trial("a"), 0)
    publish(follower, 3, 10)
    assert follower.next_step().step == 3
    note = follower.start(trial("b"), 100)
    assert note is not None and "restarted" in note
    publish(follower, 2, 20)  # late, from before the restart
    assert follower.pending() is None
    publish(follower, 0, 200)
    assert follower.next_step().step == 0


def test_in_realtime_a_long_plans_backlog_is_skipped() -> None:
    now = [0]
    follower = TrialFollower(Recorder(), run_seed=0, teacher=False, clock=lambda: now[0])
    follower.start(trial(mode="realtime"), 0)
    publish(follower, 0, 0)
    now[0] = 2_000_000_000  # the plan of step 0 ended 2 s after it came out
    assert follower.next_step().step == 0
    publish(follower, 1, 500_000_000)  # came out while that plan ran, 1.5 s ago
    assert follower.next_step() is None
    publish(follower, 4, 2_100_000_000)  # published after the plan ended: answered
    assert follower.next_step().step == 4
