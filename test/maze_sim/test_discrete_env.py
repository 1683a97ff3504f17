"""Exp. 1's discrete T-maze (`maze_sim.discrete_env`): policies, transitions, observations."""

from __future__ import annotations

import numpy as np
import pytest

from maze_sim.discrete_env import (
    BOTTOM,
    CENTRE,
    LEFT,
    RIGHT,
    DiscreteTMaze,
    is_preferred,
    observation_vector,
    policy_observations,
    state_colour,
    valid_policies,
)


def test_ten_valid_policies_two_preferred():
    """Preferred = the CS at step 2, then red at step 3: one policy per goal side."""
    policies = valid_policies()
    assert len(policies) == 10 == len(set(policies))
    assert all(p[0] == CENTRE and len(p) == 3 for p in policies)
    assert (CENTRE, BOTTOM, LEFT) in policies and (CENTRE, BOTTOM, CENTRE) in policies
    assert (CENTRE, LEFT, CENTRE) not in policies and (CENTRE, RIGHT, LEFT) not in policies
    for goal, end in (("left", LEFT), ("right", RIGHT)):
        preferred = [p for p in policies if is_preferred(p, state_colour(p[-1], goal))]
        assert preferred == [(CENTRE, BOTTOM, end)]
    assert not is_preferred((CENTRE, LEFT, LEFT), "red")  # red, but the CS never checked
    assert not is_preferred((CENTRE, BOTTOM, LEFT), "white")  # CS, then the wrong end
    with pytest.raises(ValueError, match="final_colour"):
        is_preferred((CENTRE, BOTTOM, LEFT), "pink")


def test_transitions():
    env = DiscreteTMaze(horizon=10)
    for first in (CENTRE, BOTTOM, LEFT, RIGHT):  # centre reaches everything
        env.reset(seed=0)
        env.step(first)
    for second in (CENTRE, BOTTOM, LEFT, RIGHT):  # so does the bottom
        env.reset(seed=0)
        env.step(BOTTOM)
        env.step(second)
    for end in (LEFT, RIGHT):  # the side ends are absorbing
        env.reset(seed=0)
        env.step(end)
        env.step(end)
        for other in {CENTRE, BOTTOM, LEFT, RIGHT} - {end}:
            with pytest.raises(ValueError, match="cannot move"):
                env.step(other)
            assert env.state == end and len(env.history) == 3
    with pytest.raises(ValueError):
        env.step(7)


@pytest.mark.parametrize(("goal", "cs", "left_colour", "right_colour"),
                         [("left", 0, 2, 3), ("right", 1, 3, 2)])
def test_observation_vectors(goal, cs, left_colour, right_colour):
    def expected(state, colour, reached):
        vec = np.zeros(10)
        vec[state] = vec[4 + colour] = 1.0
        vec[8 if reached else 9] = 1.0
        return vec

    np.testing.assert_array_equal(observation_vector(CENTRE, goal), expected(0, 3, False))
    np.testing.assert_array_equal(observation_vector(BOTTOM, goal), expected(1, cs, False))
    np.testing.assert_array_equal(observation_vector(LEFT, goal),
                                  expected(2, left_colour, left_colour == 2))
    np.testing.assert_array_equal(observation_vector(RIGHT, goal),
                                  expected(3, right_colour, right_colour == 2))


def test_a_trial_steps_through_a_policy():
    env = DiscreteTMaze()
    first = env.reset(seed=0, goal_side="right")
    np.testing.assert_array_equal(first, observation_vector(CENTRE, "right"))
    env.step(BOTTOM)
    assert env.colour == "green" and not env.goal_reached
    last = env.step(RIGHT)
    assert env.goal_reached and env.done and last[8] == 1.0
    np.testing.assert_array_equal(policy_observations((0, 1, 3), "right")[-1], last)
    with pytest.raises(RuntimeError, match="done"):
        env.step(RIGHT)


def test_reset_is_seeded_and_fair():
    env = DiscreteTMaze()
    sides = []
    for seed in range(40):
        env.reset(seed=seed)
        sides.append(env.goal_side)
    assert set(sides) == {"left", "right"}
    assert sides == [(env.reset(seed=s), env.goal_side)[1] for s in range(40)]
    with pytest.raises(ValueError):
        env.reset(seed=0, goal_side="up")


def test_training_set_has_twenty_sequences():
    data = np.stack([policy_observations(p, goal) for goal in ("left", "right")
                     for p in valid_policies()])
    assert data.shape == (20, 3, 10)
    assert np.all(data[:, :, :4].sum(-1) == 1) and np.all(data[:, :, 4:8].sum(-1) == 1)
    assert np.all(data[:, :, 8:].sum(-1) == 1)
