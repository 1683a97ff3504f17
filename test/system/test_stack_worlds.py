"""A named world with another stem through the real stack: the simulator builds its T; the
controller checks the waypoints against, and the teacher agent walks, the T that the
trial's start event names, to the red end via the CS; `efe-glean trial --ros` gives the
trial that the in-process path gives."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from repo_paths import REPO

from efe_glean_ros.recording.bag_reader import read_bag
from msg_defs import contract as c
from msg_defs.conversions import status_values

EFE_GLEAN = REPO / ".venv" / "bin" / "efe-glean"


def test_a_teacher_trial_in_the_cue_moved_world(stack) -> None:
    events: list[dict[str, str]] = []
    trial = stack.probe.node.create_subscription(
        DiagnosticStatus, c.TRIAL.name, lambda m: events.append(status_values(m)),
        c.TRIAL.qos.profile())
    world = {"exp": 2, "world": "cue-moved"}
    stack.start("maze_sim", seed=5, goal_side="right", wait_for_subscribers=1, **world)
    stack.start("controller", exp=2)
    stack.await_publisher(trial, "the simulator's trial events")
    stack.start("agent", exp=2, policy="teacher", pattern="cs-goal")
    stack.spin_until(lambda: any(e["event"] == "end" for e in events), 120.0, "the trial's end")
    start = next(e for e in events if e["event"] == "start")
    end = next(e for e in events if e["event"] == "end")
    assert start["world"] == "cue-moved" and start["trial_steps"] == "35"
    assert end["success"] == "true" and end["cs_seen"] == "true", (end, stack.logs())
    assert "outside the maze" not in stack.logs()  # no waypoint was refused


def test_trial_through_the_stack_equals_the_inprocess_trial_in_a_stem_world(
        tmp_path: Path) -> None:
    args = ["trial", "--exp", "2", "--agent", "teacher", "--world", "longer-stem", "--seed",
            "5", "--json"]
    runs = [subprocess.run([str(EFE_GLEAN), *args, *extra], capture_output=True, text=True,
                           timeout=300) for extra in ([], ["--ros", "--bag-dir", str(tmp_path)])]
    inprocess, ros = (json.loads(run.stdout) for run in runs)
    assert inprocess["success"] and inprocess["cs_seen"], runs[0].stderr
    for key in ("success", "cs_seen", "steps", "goal_side"):
        assert ros[key] == inprocess[key], (key, runs[1].stderr)
    np.testing.assert_allclose(ros["waypoints"], inprocess["waypoints"], atol=1e-9)
    setup = json.loads(read_bag(Path(ros["bag"])).custom_data["trial_0"])
    assert setup["world"] == "longer-stem" and setup["trial_steps"] == "30"  # in the bag
