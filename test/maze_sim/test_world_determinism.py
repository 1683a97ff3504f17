"""The continuous T-maze (`maze_sim.world`) is deterministic: a seed fixes a trial bit for bit,
a reset leaves nothing of the previous trial behind, overrides change nothing else, and
`trial_seed` gives each trial its own stream."""

from __future__ import annotations

import numpy as np
import pytest
from maze_world_helpers import assert_same

from maze_sim import geometry as g
from maze_sim.world import TMazeWorld
from maze_sim.world_params import WorldParams, trial_seed


@pytest.mark.parametrize("exp", [2, 3])
def test_same_seed_gives_identical_observations_every_step(exp):
    commands = np.random.default_rng(123).uniform(-2.0, 2.0, (60, 2))  # m/s, some over max
    worlds = [TMazeWorld(WorldParams(exp=exp, range_noise=0.01, stop_after_red=0))
              for _ in range(2)]
    firsts = [w.reset(seed=7) for w in worlds]
    assert_same(*firsts)
    assert worlds[0].goal_side == worlds[1].goal_side
    assert worlds[0].obstacle_rect == worlds[1].obstacle_rect
    for command in commands[: worlds[0].params.steps]:
        assert_same(worlds[0].step(command), worlds[1].step(command))


def test_reset_after_a_trial_matches_a_fresh_world():
    used = TMazeWorld(WorldParams(exp=3))
    used.reset(seed=1)
    for _ in range(20):
        used.step((1.5, 1.5))  # into the top-right corner: leaves contacts behind
    fresh = TMazeWorld(WorldParams(exp=3))
    assert_same(used.reset(seed=5), fresh.reset(seed=5))
    for _ in range(10):
        assert_same(used.step((0.2, 0.7)), fresh.step((0.2, 0.7)))


def test_different_seeds_give_different_noise():
    a, b = TMazeWorld(), TMazeWorld()
    oa, ob = a.reset(seed=1, goal_side="left"), b.reset(seed=2, goal_side="left")
    np.testing.assert_array_equal(oa.true_position, ob.true_position)
    assert not np.array_equal(oa.position, ob.position)
    assert not np.array_equal(a.step((0.5, 0.5)).position, b.step((0.5, 0.5)).position)


def test_goal_override_keeps_the_rest_of_the_trial():
    """The random draws happen whether or not they are overridden: same noise either way."""
    a, b = TMazeWorld(WorldParams(exp=3)), TMazeWorld(WorldParams(exp=3))
    oa, ob = a.reset(seed=3, goal_side="left"), b.reset(seed=3, goal_side="right")
    np.testing.assert_array_equal(oa.position, ob.position)
    assert a.obstacle_rect == b.obstacle_rect


def test_random_goal_side_and_obstacle_use_both_options():
    world = TMazeWorld(WorldParams(exp=3, obstacle="random"))
    sides, present, obstacle_sides = set(), set(), set()
    for seed in range(40):
        world.reset(seed=seed)
        sides.add(world.goal_side)
        present.add(world.obstacle_rect is not None)
        if world.obstacle_rect is not None:
            obstacle_sides.add(world.obstacle_rect.x0 < g.STEM_X)
    assert sides == {"left", "right"} and present == {True, False}
    assert obstacle_sides == {True, False}


def test_trial_seed_is_deterministic_and_distinct():
    seeds = [trial_seed(11, i) for i in range(100)]
    assert seeds == [trial_seed(11, i) for i in range(100)]
    assert len(set(seeds)) == 100 and trial_seed(12, 0) != trial_seed(11, 0)
    assert all(0 <= s < 2**32 for s in seeds)
