"""Floor colours of the continuous T-maze (`maze_sim.geometry`, `maze_sim.world`): the ends per
goal side, overlap versus centre sensing, and how the colours seen end a trial (CS then
goal on red, the wrong end, `stop_after_red`)."""

from __future__ import annotations

import numpy as np
import pytest
from maze_world_helpers import drive_to, endless

from maze_sim import geometry as g
from maze_sim.world import TMazeWorld
from maze_sim.world_params import WorldParams


@pytest.mark.parametrize(("goal", "left", "right", "bottom"),
                         [("left", "red", "white", "blue"), ("right", "white", "red", "green")])
def test_floor_colours_per_goal_side(goal, left, right, bottom):
    assert g.floor_colour(0.25, 2.5, goal) == left
    assert g.floor_colour(0.5, 2.0, goal) == left  # boundaries belong to the end
    assert g.floor_colour(2.75, 2.9, goal) == right
    assert g.floor_colour(1.5, 0.25, goal) == bottom
    assert g.floor_colour(1.5, 0.5, goal) == bottom
    for x, y in [g.START, (0.51, 2.5), (2.49, 2.5), (1.5, 0.51), (1.5, 2.5)]:
        assert g.floor_colour(x, y, goal) == "white"
    with pytest.raises(ValueError):
        g.floor_colour(1.5, 1.5, "up")


def test_overlap_sensing_reads_an_end_the_disc_overlaps_centre_sensing_only_under_it():
    assert g.sensed_colour(1.5, 0.59, "left", g.DISC_RADIUS) == "blue"  # rim over the CS
    assert g.sensed_colour(1.5, 0.61, "left", g.DISC_RADIUS) == "white"
    assert g.sensed_colour(0.59, 2.5, "left", g.DISC_RADIUS) == "red"
    assert g.sensed_colour(0.59, 2.5, "left") == "white" == g.floor_colour(0.59, 2.5, "left")
    for x, y in [(0.25, 2.5), (0.5, 2.0), (2.75, 2.9), (1.5, 0.5), g.START, (1.5, 0.51)]:
        for goal in g.GOAL_SIDES:
            assert g.sensed_colour(x, y, goal) == g.floor_colour(x, y, goal)
    worlds = {mode: TMazeWorld(endless(2, colour_sensing=mode)) for mode in ("overlap", "centre")}
    seen = {}
    for mode, world in worlds.items():
        world.reset(seed=0, goal_side="left")
        world.step((0.0, -1.0))  # to (1.5, 1.0)
        world.step((0.0, -0.82))  # to (1.5, 0.59): the disc's rim is over the CS
        seen[mode] = (world.observation.colour, world.cs_seen)
    assert seen == {"overlap": ("blue", True), "centre": ("white", False)}


@pytest.mark.parametrize("goal", ["left", "right"])
def test_cs_then_goal_ends_the_trial_on_red(goal):
    world = TMazeWorld(WorldParams(exp=2))
    first = world.reset(seed=0, goal_side=goal)
    assert first.colour == "white" and not world.cs_seen
    cs = drive_to(world, g.CS_POINT, 6)[-1]
    assert cs.colour == {"left": "blue", "right": "green"}[goal] and world.cs_seen
    np.testing.assert_array_equal(cs.rgb, g.COLOUR_RGB[cs.colour])
    drive_to(world, g.JUNCTION, 6)
    end = g.LEFT_GOAL if goal == "left" else g.RIGHT_GOAL
    seen = drive_to(world, end, 20)
    reds = [o.step for o in seen if o.colour == "red"]
    assert world.done and world.success and world.red_streak == 3
    assert world.step_index == reds[0] + 2 < world.params.steps  # stopped early on red
    with pytest.raises(RuntimeError, match="done"):
        world.step((0.0, 0.0))


def test_wrong_end_runs_to_the_step_limit_without_success():
    world = TMazeWorld(WorldParams(exp=2, trial_steps=12))
    world.reset(seed=0, goal_side="left")
    drive_to(world, g.JUNCTION, 4)
    seen = drive_to(world, g.RIGHT_GOAL, 20)
    assert seen[-1].colour == "white" and seen[-1].step == 12
    assert world.done and not world.success and not world.cs_seen
    assert seen[-1].time == pytest.approx(12 * 0.5)


def test_stop_after_red_zero_never_stops_early():
    world = TMazeWorld(WorldParams(exp=2, stop_after_red=0))
    world.reset(seed=0, goal_side="left")
    drive_to(world, g.JUNCTION, 4)
    drive_to(world, g.LEFT_GOAL, 30)
    assert world.step_index == 25 and world.red_streak > 3 and world.success
