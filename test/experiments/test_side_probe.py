"""`efe-glean side-probe`: the teacher drives, the agent plans, the goal-arm share is printed."""

from __future__ import annotations

import subprocess

import pytest
from ros_harness import VENV_BIN


def test_side_probe_prints_one_share_per_step() -> None:
    done = subprocess.run([str(VENV_BIN / "efe-glean"), "side-probe", "--exp", "3",
                           "--samples", "2", "--seeds", "1", "--iterations", "2",
                           "--obstacle-side", "goal", "--explain"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = [[float(x) for x in line.split()] for line in done.stdout.splitlines()[1:]]
    assert [int(r[0]) for r in rows] == list(range(34))
    for _, both, left, right in rows:  # all runs, goal-left runs, goal-right runs
        assert all(0.0 <= s <= 1.0 for s in (both, left, right))
        assert both == pytest.approx((left + right) / 2, abs=0.006)  # printed to 2 places
    # at START both goal sides look the same (same seeds, nothing seen yet): the same plans,
    # so the shares of the left and the right run add up to 1
    assert rows[0][1] == 0.5 and rows[0][2] + rows[0][3] == pytest.approx(1.0)
    assert "goal left, seed 0" in done.stderr and "goal right, seed 0" in done.stderr
    # --explain: from the CS visit on, one line per step with what the belief holds there
    explained = [line for line in done.stderr.splitlines() if "the belief's CS colour" in line]
    assert explained and all("goal block [" in line for line in explained)
    # and from step 0 on, one line per step with the split of rollouts and candidates
    split = [line for line in done.stderr.splitlines() if "rollouts in the goal's arm" in line]
    assert len(split) == 2 * 34, done.stderr[-2000:]
    assert all("candidates in it" in line and "in the other" in line for line in split)


def test_side_probe_refuses_bad_counts() -> None:
    done = subprocess.run([str(VENV_BIN / "efe-glean"), "side-probe", "--seeds", "0"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "--seeds" in done.stderr


def test_obstacle_side_names_an_arm_relative_to_the_goal() -> None:
    from efe_glean_ros.experiments.side_probe import obstacle_for
    from maze_sim import geometry as g

    left, right = (g.obstacle_rect(sum(r) / 2) for r in g.OBSTACLE_X0_RANGES)
    assert obstacle_for("goal", "right") == right and obstacle_for("goal", "left") == left
    assert obstacle_for("other", "right") == left and obstacle_for("other", "left") == right
    assert obstacle_for("left", "right") == left and obstacle_for("right", "left") == right
    assert obstacle_for(True, "left") is True and obstacle_for(False, "left") is False
    # each rectangle lies on its own side of the stem's centre line
    assert (left.x0 + left.x1) / 2 < g.STEM_X < (right.x0 + right.x1) / 2


def test_side_probe_refuses_an_obstacle_in_exp_2() -> None:
    done = subprocess.run([str(VENV_BIN / "efe-glean"), "side-probe", "--exp", "2",
                           "--obstacle-side", "goal", "--explain"], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 2 and "are for Exp. 3" in done.stderr


def test_posterior_reading_refuses_a_cs_step_that_left_the_past_window() -> None:
    """With τ_p = 2, after 4 steps the window starts at step 2: step 0 is no longer held."""
    from efe_glean_ros.experiments.side_probe import posterior_reading
    from efe_glean_ros.planning.loading import load_agent
    from efe_glean_ros.rollout.inprocess import percept_of
    from maze_sim.world import TMazeWorld
    from maze_sim.world_params import WorldParams

    agent = load_agent(3, "efe-glean", samples=2, er_iterations=1, plan_iterations=1,
                       past_window=2)
    agent.reset(0)
    world = TMazeWorld(WorldParams(exp=3))
    obs = world.reset(seed=0)
    for _ in range(4):  # the disc stays at START: the observations are all the model needs
        agent.step(percept_of(obs))
        obs = world.step((0.0, 0.0))
    assert agent.window.start == 2
    colour, goal = posterior_reading(agent, 2)  # still inside: read
    assert colour.shape == (3,) and goal.shape == (3,)
    with pytest.raises(ValueError, match="left the past window"):
        posterior_reading(agent, 1)


def test_side_probe_runs_in_a_named_world() -> None:
    """`--world`: the teacher walks that world's T (here the CS 2.25 m behind the start)."""
    done = subprocess.run([str(VENV_BIN / "efe-glean"), "side-probe", "--exp", "2",
                           "--world", "cue-moved", "--samples", "2", "--seeds", "1",
                           "--iterations", "2"], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    steps = [int(line.split()[0]) for line in done.stdout.splitlines()[1:]]
    # the teacher's CS-then-goal route is 2 m longer than in the paper's maze, where it
    # ends (three steps on red) by step 23: here it runs past the paper's 25 steps
    assert steps == list(range(len(steps))) and 25 < len(steps) <= 34, steps


def test_an_obstacle_side_lies_in_the_world_s_own_range_and_height() -> None:
    from efe_glean_ros.experiments.side_probe import obstacle_for
    from maze_sim.worlds import WORLDS

    variant = WORLDS["obstacle-outside"]
    rect = obstacle_for("left", "left", variant)
    lo, hi = variant.obstacle_x0_ranges[0]
    assert rect.x0 == (lo + hi) / 2 and rect.y0 == variant.maze.obstacle_y0
