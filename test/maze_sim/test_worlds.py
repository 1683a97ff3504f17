"""The named worlds (`maze_sim.worlds`): each changes only what it declares. The paper's
world is the default and keeps its trials' random streams; the mirrored one flips the CS's
meaning, the unreliable cue names the goal's side in 80 % of the trials, the obstacle
outside its trained range stands where no training trial put it; a name that is no world
is refused with the choices. Data collection runs in every world."""

from __future__ import annotations

import math

import numpy as np
import pytest
from maze_world_helpers import drive_to

from efe_glean_ros.rollout.collect import collect, colour_names_of
from maze_sim import geometry as g
from maze_sim.world import TMazeWorld
from maze_sim.world_params import WorldParams
from maze_sim.worlds import WORLD_NAMES, WORLDS


def cs_colour(world: str, seed: int, goal: str) -> str:
    """The colour the disc senses at the bottom end in one trial."""
    maze = TMazeWorld(WorldParams(exp=2, world=world, stop_after_red=0))
    maze.reset(seed, goal_side=goal)
    drive_to(maze, g.CS_POINT, 6)
    return maze.observation.colour


def test_the_paper_world_is_the_default_and_keeps_its_streams() -> None:
    assert WorldParams().world == "paper" and WORLD_NAMES[0] == "paper"
    for world in ("paper", "mirrored", "obstacle-outside"):  # no extra draw: same noise
        maze = TMazeWorld(WorldParams(exp=2, world=world))
        first = maze.reset(11)
        paper = TMazeWorld(WorldParams(exp=2)).reset(11)
        np.testing.assert_array_equal(first.position, paper.position)


@pytest.mark.parametrize("goal", ["left", "right"])
def test_the_mirrored_world_flips_the_cs_and_keeps_the_goal(goal: str) -> None:
    other = "right" if goal == "left" else "left"
    assert cs_colour("paper", 3, goal) == g.CS_COLOURS[goal]
    assert cs_colour("mirrored", 3, goal) == g.CS_COLOURS[other]
    maze = TMazeWorld(WorldParams(exp=2, world="mirrored"))
    maze.reset(3, goal_side=goal)
    drawn = {colour: rect for rect, colour in maze.floor_regions()}  # drawn as sensed
    assert drawn[g.CS_COLOURS[other]] == g.BOTTOM_END


@pytest.mark.parametrize(("world", "reliability"), [("unreliable-cue", 0.8), ("decoy-cue", 0.5)])
def test_a_cue_names_the_goal_as_often_as_its_world_says(world: str, reliability: float) -> None:
    maze = TMazeWorld(WorldParams(exp=2, world=world))
    trials = 400
    agree = 0
    for seed in range(trials):
        maze.reset(seed)
        agree += maze.cue_side == maze.goal_side
    p = WORLDS[world].cue_reliability
    assert p == reliability
    half = 3 * math.sqrt(p * (1 - p) / trials)  # three standard errors
    assert p - half < agree / trials < p + half, agree
    misled = next(s for s in range(trials) if maze.reset(s) and maze.cue_side != maze.goal_side)
    assert cs_colour(world, misled, maze.goal_side) != g.CS_COLOURS[maze.goal_side]


def test_the_obstacle_outside_its_trained_range_never_stands_inside_it() -> None:
    maze = TMazeWorld(WorldParams(exp=3, world="obstacle-outside"))
    for seed in range(60):
        maze.reset(seed)
        x0 = maze.obstacle_rect.x0
        assert any(lo <= x0 <= hi for lo, hi in WORLDS["obstacle-outside"].obstacle_x0_ranges)
        assert not any(lo <= x0 <= hi for lo, hi in g.OBSTACLE_X0_RANGES), x0


def test_a_name_that_is_no_world_is_refused_with_the_choices() -> None:
    with pytest.raises(ValueError, match="world must be one of .*mirrored"):
        WorldParams(world="moon")


def test_data_collection_runs_in_a_variant_and_records_it() -> None:
    """The teacher's set in the mirrored world: the CS colour it shows names the other
    side, and the set records its world."""
    dataset = collect(2, seed=0, world="mirrored")
    assert dataset.world == "mirrored"
    colours = colour_names_of(2, dataset.data)
    for row, side in zip(colours, dataset.goal_sides, strict=True):
        seen = {c for c in row if c in ("blue", "green")}
        other = "right" if side == "left" else "left"
        assert seen <= {g.CS_COLOURS[other]}, (seen, side)
