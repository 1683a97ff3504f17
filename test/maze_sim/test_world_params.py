"""Settings of the continuous T-maze (`maze_sim.world_params`): the per-experiment defaults and
derived values, and the ValueError every bad setting or bad `reset` override raises."""

from __future__ import annotations

import dataclasses
import math

import pytest

from maze_sim import geometry as g
from maze_sim.world import TMazeWorld
from maze_sim.world_params import WorldParams


def test_params_defaults_per_experiment():
    p2, p3 = WorldParams(exp=2), WorldParams(exp=3)
    assert (p2.interval_s, p2.steps, p2.obstacle_mode) == (0.5, 25, "off")
    assert (p3.interval_s, p3.steps, p3.obstacle_mode) == (0.2, 60, "on")
    assert dataclasses.replace(p2, exp=3).interval_s == 0.2  # derived, not frozen in
    assert WorldParams(exp=3, interval=0.1, trial_steps=5).steps == 5
    assert p3.speed_limit == pytest.approx(1.5 * 0.2 / 0.2)
    assert WorldParams(max_speed=0.3).speed_limit == 0.3


@pytest.mark.parametrize("kwargs", [
    {"exp": 1}, {"interval": 0.0}, {"interval": -1.0}, {"interval": math.nan},
    {"trial_steps": 0}, {"noise_moving": -0.1}, {"noise_still": math.inf},
    {"range_noise": -1e-3}, {"max_speed": 0.0}, {"substeps": 0}, {"stop_after_red": -1},
    {"goal_side": "up"}, {"obstacle": "maybe"}, {"exp": 2, "obstacle": "on"},
    {"max_speed": 100.0},  # one substep would carry the disc 2.5 m
])
def test_bad_params_raise_value_error(kwargs):
    with pytest.raises(ValueError):
        WorldParams(**kwargs)


def test_bad_reset_overrides_raise_value_error():
    with pytest.raises(ValueError):
        TMazeWorld().reset(seed=0, obstacle=True)  # Exp. 2
    with pytest.raises(ValueError):
        TMazeWorld(WorldParams(exp=3)).reset(seed=0, goal_side="up")
    with pytest.raises(ValueError):
        TMazeWorld(WorldParams(exp=3)).reset(seed=0, obstacle=g.Rect(1.3, 1.3, 1.8, 1.8))
