"""The simulator's trial state machine without ROS: the start gate, lockstep answers and
re-sends, realtime steps with stale commands zeroed, the end of a run and a reset."""

from __future__ import annotations

import numpy as np

from maze_sim.trial_stepper import TrialStepper
from maze_sim.world import TMazeWorld
from maze_sim.world_params import WorldParams


class Outlet:
    def __init__(self) -> None:
        self.sent: list[tuple] = []

    def world(self, world, sim_ns) -> None:
        self.sent.append(("world", sim_ns))

    def event(self, name, extra) -> None:
        self.sent.append(("event", name, extra.get("aborted", False)))

    def observation(self, obs, sim_ns) -> None:
        self.sent.append(("obs", sim_ns))

    def log(self, line) -> None:
        pass

    def of(self, kind: str) -> list[tuple]:
        return [s for s in self.sent if s[0] == kind]


def stepper(mode: str = "lockstep", max_trials: int = 0, steps: int = 3):
    settings = {"seed": 4, "step_mode": mode, "resend_period": 1.0, "cmd_timeout": 0.5,
                "realtime_factor": 1.0, "max_trials": max_trials}
    now = [0.0]
    out = Outlet()
    s = TrialStepper(settings, lambda: TMazeWorld(WorldParams(exp=2, trial_steps=steps)),
                     out, clock=lambda: now[0])
    s.start_trial()
    return s, out, now


def test_lockstep_waits_at_the_gate_answers_each_step_and_resends_a_held_one() -> None:
    s, out, now = stepper()
    assert s.tick(lambda: False) is False and not out.of("obs")  # nobody listens yet
    s.tick(lambda: True)
    assert out.of("obs") == [("obs", 0)] and s.state == "waiting"
    now[0] = 0.5
    s.tick(lambda: True)
    assert len(out.of("obs")) == 1  # within the re-send period: nothing
    now[0] = 1.2
    s.tick(lambda: True)
    assert out.of("obs")[-1] == ("obs", 0)  # re-sent, same stamp, with the start event
    assert out.of("event")[-1] == ("event", "start", False)
    s.command(np.array([0.0, 0.1]))
    assert out.of("obs")[-1] == ("obs", 500_000_000)


def test_realtime_steps_on_the_clock_and_a_run_ends_after_its_trials() -> None:
    s, out, now = stepper(mode="realtime", max_trials=1)
    s.tick(lambda: True)
    over = False
    for k in range(1, 4):
        now[0] = k * 0.5 + 0.01
        over = s.tick(lambda: True)
    assert [o[1] for o in out.of("obs")] == [0, 500_000_000, 1_000_000_000, 1_500_000_000]
    assert over and s.state == "ended"
    assert ("event", "end", False) in out.sent


def test_a_reset_aborts_the_running_trial_and_time_runs_on() -> None:
    s, out, _now = stepper()
    s.tick(lambda: True)
    message = s.reset()
    assert message.startswith("trial 1 started")
    assert ("event", "end", True) in out.sent
    assert out.of("world")[-1] == ("world", 500_000_000)  # one interval after the last step
