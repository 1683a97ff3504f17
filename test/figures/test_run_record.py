"""The run record's maze drawing reads its extent off the world the simulator published: the
paper's 3 × 3 m, a stem world's 3 × 4 m, and the paper's when a bag holds no world."""

from __future__ import annotations

import pytest

from efe_glean_ros.figures.run_record import maze_extent
from efe_glean_ros.nodes.sim_messages import world_markers
from maze_sim.world import TMazeWorld
from maze_sim.world_params import WorldParams


@pytest.mark.parametrize(("world", "extent"), [("paper", (3.0, 3.0)), ("cue-moved", (3.0, 4.0))])
def test_the_drawn_extent_is_the_published_world_s(world: str, extent: tuple) -> None:
    sim = TMazeWorld(WorldParams(exp=2, world=world))
    sim.reset(0)
    assert maze_extent(world_markers(sim, 0).markers) == pytest.approx(extent)
    assert maze_extent([]) == (3.0, 3.0)
