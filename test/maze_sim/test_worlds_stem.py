"""The worlds whose T has another stem (`longer-stem`, `cue-moved`): the walls, the ends and
the start move with the declared `Maze`, the disc stays out of the new walls, the teacher
walks every pattern to the red end in time, and the training set of such a world is as
long as its trials."""

from __future__ import annotations

import numpy as np
import pytest

from efe_glean_ros.control.teacher_policy import TeacherPolicy
from efe_glean_ros.rollout.collect import collect
from efe_glean_ros.rollout.inprocess import run_trial
from maze_sim import geometry as g
from maze_sim.world import TMazeWorld
from maze_sim.world_params import WorldParams
from maze_sim.worlds import WORLDS

STEM_WORLDS = ("longer-stem", "cue-moved")


def test_the_paper_maze_is_the_authors_3_by_3_t() -> None:
    maze = g.PAPER_MAZE
    assert (maze.height, maze.bar_y0, maze.bar_y, maze.start) == (3.0, 2.0, 2.5, (1.5, 1.5))
    assert maze.blocks == (g.Rect(0.0, 0.0, 1.0, 2.0), g.Rect(2.0, 0.0, 3.0, 2.0))
    assert maze.ends == {"left": g.Rect(0.0, 2.0, 0.5, 3.0), "right": g.Rect(2.5, 2.0, 3.0, 3.0)}
    assert WORLDS["paper"].maze == maze and WORLDS["paper"].trial_steps == {}


@pytest.mark.parametrize("world", STEM_WORLDS)
def test_the_walls_ends_and_start_follow_the_stem(world: str) -> None:
    maze = WORLDS[world].maze
    sim = TMazeWorld(WorldParams(exp=2, world=world))
    first = sim.reset(0)
    np.testing.assert_allclose(first.true_position, maze.start)
    assert maze.bar_y0 == maze.stem_length == 3.0
    top = max(rect.y0 for rect in sim.wall_rects())
    assert top == maze.height == 4.0  # the frame's top wall sits on the bar's ceiling
    ends = {colour: rect for rect, colour in sim.floor_regions()}
    assert ends["red"] == maze.ends[sim.goal_side] and ends["red"].y0 == 3.0
    assert g.sensed_colour(*maze.goal_point(sim.goal_side), sim.goal_side, maze=maze) == "red"
    r = g.DISC_RADIUS
    assert g.in_free_space(0.5, 2.5, r) and not g.in_free_space(0.5, 2.5, r, maze=maze)
    assert g.in_free_space(0.5, 3.5, r, maze=maze) and not g.in_free_space(0.5, 3.5, r)


@pytest.mark.parametrize("world", STEM_WORLDS)
def test_the_disc_stays_out_of_the_new_walls(world: str) -> None:
    sim = TMazeWorld(WorldParams(exp=2, world=world, stop_after_red=0, trial_steps=60))
    sim.reset(1)
    rng = np.random.default_rng(5)
    for _ in range(60):
        sim.step(rng.uniform(-1.5, 1.5, 2))
        x, y = sim.true_position
        assert g.wall_clearance(x, y, maze=sim.maze) >= g.DISC_RADIUS - 1e-3, (x, y)


@pytest.mark.parametrize("world", STEM_WORLDS)
@pytest.mark.parametrize("exp", [2, 3])
@pytest.mark.parametrize("pattern", ["goal", "cs-goal"])
def test_the_teacher_reaches_the_red_end_in_time(world: str, exp: int, pattern: str) -> None:
    params = WorldParams(exp=exp, world=world, goal_side="left")
    assert params.steps == WORLDS[world].trial_steps[exp] > WorldParams(exp=exp).steps
    result = run_trial(exp, "teacher", seed=2, world=params, policy=TeacherPolicy(exp, pattern))
    assert result["success"] and result["cs_seen"] == (pattern == "cs-goal")
    assert result["steps"] < params.steps  # it stood on red before the trial ran out


def test_a_stem_world_s_training_set_is_as_long_as_its_trials() -> None:
    dataset = collect(2, seed=0, world="cue-moved")
    assert dataset.world == "cue-moved"
    assert dataset.shape == (80, WORLDS["cue-moved"].trial_steps[2], 10)
    y_max = float(dataset.data[:, :, 1].max())
    assert 3.3 < y_max < WORLDS["cue-moved"].maze.height  # the ends lie a metre higher


@pytest.mark.parametrize(("stem", "start"), [(3.0, 0.3), (2.0, 2.0), (2.0, 2.5)])
def test_a_maze_whose_start_is_not_in_its_stem_is_refused(stem: float, start: float) -> None:
    with pytest.raises(ValueError, match="the start must lie in the stem above the CS end"):
        g.Maze(stem_length=stem, start_y=start)
