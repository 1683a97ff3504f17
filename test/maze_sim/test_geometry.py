"""Layout of the continuous T-maze (`maze_sim.geometry`, `maze_sim.world`): free space is the
shrunk union of the corridors, and the world reports its static boxes and coloured ends."""

from __future__ import annotations

import pytest

from maze_sim import geometry as g
from maze_sim.world import TMazeWorld
from maze_sim.world_params import WorldParams


def test_free_space_shrinks_the_union_not_each_corridor():
    r = g.DISC_RADIUS
    assert g.in_free_space(1.05, 2.05, r - 0.03)  # beside the corner of the stem's mouth
    assert g.in_free_space(*g.START, r) and not g.in_free_space(0.5, 1.0)
    assert not g.in_free_space(0.05, 2.5, r) and not g.in_free_space(3.1, 2.5)
    assert g.in_free_space(1.0, 2.0) and not g.in_free_space(1.0 - 0.01, 2.0 - 0.01)
    rect = g.obstacle_rect(0.6)
    assert not g.in_free_space(0.85, 2.45, r, rect) and g.in_free_space(0.85, 2.45, r)
    assert g.distance_to_free_space(*g.START) == 0.0
    assert g.distance_to_free_space(0.5, 1.0) == pytest.approx(0.5)
    assert g.distance_to_free_space(-1.0, 3.0) == pytest.approx(1.0)


def test_world_reports_its_static_boxes():
    world = TMazeWorld(WorldParams(exp=3))
    world.reset(seed=0)
    walls = world.wall_rects()
    assert g.LEFT_BLOCK in walls and g.RIGHT_BLOCK in walls
    assert world.static_rects() == (*walls, world.obstacle_rect)
    colours = {colour for _, colour in world.floor_regions()}
    assert "red" in colours and "white" in colours
