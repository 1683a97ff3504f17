"""Command validation of the continuous T-maze (`maze_sim.world`): a non-finite or mis-shaped
velocity, or a step before `reset`, raises and leaves the world as it was."""

from __future__ import annotations

import math

import numpy as np
import pytest
from maze_world_helpers import assert_same

from maze_sim.world import TMazeWorld


@pytest.mark.parametrize("bad", [(math.nan, 0.0), (0.0, math.inf), (-math.inf, 1.0)])
def test_non_finite_velocity_raises_and_leaves_the_world_unchanged(bad):
    world, twin = TMazeWorld(), TMazeWorld()
    world.reset(seed=9)
    twin.reset(seed=9)
    world.step((0.4, 0.4))
    twin.step((0.4, 0.4))
    before = (world.step_index, world.true_position.copy(), world.red_streak, world.cs_seen)
    with pytest.raises(ValueError, match="finite"):
        world.step(bad)
    assert (world.step_index, world.red_streak, world.cs_seen) == (before[0], *before[2:])
    np.testing.assert_array_equal(world.true_position, before[1])
    assert_same(world.step((0.1, 0.2)), twin.step((0.1, 0.2)))  # noise stream untouched


def test_malformed_velocity_and_misuse_raise():
    world = TMazeWorld()
    with pytest.raises(RuntimeError, match="reset"):
        world.step((0.0, 0.0))
    world.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        world.step((1.0, 2.0, 3.0))
