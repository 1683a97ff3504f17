"""Sensors of the continuous T-maze (`maze_sim.world`): the four range beams at known
positions, with and without the obstacle, their noise and clipping, and the position
noise while still and while moving."""

from __future__ import annotations

import math

import numpy as np
import pytest
from maze_world_helpers import endless

from maze_sim import geometry as g
from maze_sim.world import TMazeWorld
from maze_sim.world_params import WorldParams

ROOT2 = math.sqrt(2.0)


def ranges_at(world: TMazeWorld, x: float, y: float) -> np.ndarray:
    world.body.position = (x, y)  # test-only teleport, to probe the sensor
    return world.true_ranges()


def test_range_sensors_at_known_positions():
    world = TMazeWorld(WorldParams(exp=3, obstacle="off"))
    first = world.reset(seed=0)
    np.testing.assert_allclose(first.ranges, [0.7] * 4)  # walls 0.5·√2 ≈ 0.707 away: clipped
    cases = {  # (x, y): NE, NW, SW, SE
        (1.2, 1.5): (0.7, 0.2 * ROOT2, 0.2 * ROOT2, 0.7),
        (0.3, 2.6): (0.4 * ROOT2, 0.3 * ROOT2, 0.3 * ROOT2, 0.7),
        (1.5, 0.3): (0.7, 0.7, 0.3 * ROOT2, 0.3 * ROOT2),
        (2.75, 2.75): (0.25 * ROOT2, 0.25 * ROOT2, 0.7, 0.25 * ROOT2),
        (1.1, 2.2): (0.7, 0.7, 0.2 * ROOT2, 0.7),  # SW passes the block's corner, hits its top
    }
    for (x, y), expected in cases.items():
        np.testing.assert_allclose(ranges_at(world, x, y), expected, atol=1e-9,
                                   err_msg=str((x, y)))


def test_range_sensors_see_the_obstacle_and_not_the_disc():
    world = TMazeWorld(WorldParams(exp=3))
    world.reset(seed=0, obstacle=g.obstacle_rect(0.9))  # [0.9, 1.4] × [2.5, 3]
    np.testing.assert_allclose(ranges_at(world, 1.5, 2.2), (0.7, 0.3 * ROOT2, 0.7, 0.7),
                               atol=1e-9)
    np.testing.assert_allclose(ranges_at(world, 0.6, 2.3), (0.3 * ROOT2, 0.7, 0.3 * ROOT2,
                                                            0.3 * ROOT2), atol=1e-9)
    world.reset(seed=0, obstacle=False)
    np.testing.assert_allclose(ranges_at(world, 1.5, 2.2), (0.7,) * 4, atol=1e-9)
    np.testing.assert_allclose(ranges_at(world, 0.6, 2.3)[0], 0.7, atol=1e-9)


def test_obstacle_is_never_in_sensor_range_of_the_start():
    world = TMazeWorld(WorldParams(exp=3))
    for seed in range(30):
        obs = world.reset(seed=seed)
        rect = world.obstacle_rect
        assert rect is not None
        assert rect.width == pytest.approx(g.OBSTACLE_SIZE) == rect.height
        assert rect.y1 == g.BAR_Y1 and any(lo <= rect.x0 <= hi
                                              for lo, hi in g.OBSTACLE_X0_RANGES)
        np.testing.assert_array_equal(obs.ranges, [0.7] * 4)


def test_range_noise_is_applied_and_clipped():
    world = TMazeWorld(WorldParams(exp=3, range_noise=0.05))
    readings = np.array([world.reset(seed=s).ranges for s in range(50)])
    assert readings.max() <= g.RANGE_MAX and readings.min() >= 0.0
    assert np.any(readings < g.RANGE_MAX - 1e-3)  # noise pulled some below the clip


def test_position_noise_levels_still_and_moving():
    world = TMazeWorld(endless(2))
    world.reset(seed=0)
    still = np.array([world.step((0.0, 0.0)).position - world.true_position
                      for _ in range(400)])
    moving = []
    for k in range(400):
        obs = world.step((0.0, 0.4 if k % 2 else -0.4))  # 0.2 m up and down
        moving.append(obs.position - obs.true_position)
    assert np.std(still) == pytest.approx(0.005, rel=0.15)
    assert np.std(moving) == pytest.approx(0.01, rel=0.15)
