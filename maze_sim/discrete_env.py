"""Exp. 1: the T-maze as four discrete places (Section 4.1).

States here are 0-based; the paper numbers them 1–4:

    index  paper  place
    0      1      centre (start)
    1      2      bottom end, the conditioning stimulus (CS)
    2      3      left end
    3      4      right end

Transitions follow the authors' training set (`pftmazeds_20_3_10`), whose 10 distinct
length-3 policies need centre → any place and bottom → any place, with the two side ends
absorbing. (The paper's text lets the bottom reach only the centre and itself, which would
give 8 policies, not the 10 it reports and its data hold.)

Observation (10,): position one-hot (4, state order) · floor colour one-hot (4,
`geometry.COLOUR_NAMES` order: blue, green, red, white) · goal reached one-hot (2:
[reached, not reached]; reached = standing on red).
"""

from __future__ import annotations

import itertools

import numpy as np

from maze_sim.geometry import COLOUR_NAMES, CS_COLOURS, GOAL_SIDES

CENTRE, BOTTOM, LEFT, RIGHT = range(4)
STATE_NAMES = ("centre", "bottom", "left", "right")
N_STATES = len(STATE_NAMES)
TRANSITIONS: dict[int, tuple[int, ...]] = {  # state → the states one step can reach
    CENTRE: (CENTRE, BOTTOM, LEFT, RIGHT),
    BOTTOM: (CENTRE, BOTTOM, LEFT, RIGHT),
    LEFT: (LEFT,),
    RIGHT: (RIGHT,),
}
POLICY_LENGTH = 3  # states per trial, the start included (paper: policies of length 3)
OBS_DIMS = N_STATES + len(COLOUR_NAMES) + 2  # 10


def state_colour(state: int, goal_side: str) -> str:
    """Floor colour of a place: the goal end red, the other end white, the CS blue/green."""
    if goal_side not in GOAL_SIDES:
        raise ValueError(f"goal_side must be one of {GOAL_SIDES}, got {goal_side!r}")
    if state == BOTTOM:
        return CS_COLOURS[goal_side]
    if (state, goal_side) in ((LEFT, "left"), (RIGHT, "right")):
        return "red"
    if state in (CENTRE, LEFT, RIGHT):
        return "white"
    raise ValueError(f"state must be 0..{N_STATES - 1}, got {state!r}")


def observation_vector(state: int, goal_side: str) -> np.ndarray:
    """(10,) observation of standing at `state` in a trial with this goal side."""
    colour = state_colour(state, goal_side)
    obs = np.zeros(OBS_DIMS)
    obs[state] = 1.0
    obs[N_STATES + COLOUR_NAMES.index(colour)] = 1.0
    obs[N_STATES + len(COLOUR_NAMES) + (0 if colour == "red" else 1)] = 1.0
    return obs


def is_valid_transition(state: int, next_state: int) -> bool:
    return next_state in TRANSITIONS.get(state, ())


def valid_policies(length: int = POLICY_LENGTH) -> list[tuple[int, ...]]:
    """Every state sequence of `length` that starts at the centre and obeys TRANSITIONS.

    In lexicographic order; 10 for the paper's length 3.
    """
    policies = []
    for tail in itertools.product(range(N_STATES), repeat=length - 1):
        policy = (CENTRE, *tail)
        if all(is_valid_transition(a, b) for a, b in itertools.pairwise(policy)):
            policies.append(policy)
    return policies


def is_preferred(policy: tuple[int, ...], final_colour: str) -> bool:
    """Checks the CS at step 2, then ends on red at step 3 (Table 2).

    `final_colour` is the colour the plan predicts (or the trial sees) at its last step: a
    plan that visits the CS and then a side end it expects to be white is not preferred. Of
    the 20 training sequences 2 qualify (CS, then the red end for each goal side), the 10 %
    the paper's 10.09 % preferred samples sit near.
    """
    if final_colour not in COLOUR_NAMES:
        raise ValueError(f"final_colour must be one of {COLOUR_NAMES}, got {final_colour!r}")
    return (len(policy) == POLICY_LENGTH and policy[1] == BOTTOM and policy[2] in (LEFT, RIGHT)
            and final_colour == "red")


def policy_observations(policy: tuple[int, ...], goal_side: str) -> np.ndarray:
    """(len(policy), 10) observations along a policy: one training sequence."""
    return np.stack([observation_vector(state, goal_side) for state in policy])


class DiscreteTMaze:
    """One Exp. 1 trial: start at the centre, take POLICY_LENGTH − 1 steps."""

    def __init__(self, horizon: int = POLICY_LENGTH) -> None:
        if not (isinstance(horizon, int) and horizon >= 1):
            raise ValueError(f"horizon must be an int >= 1, got {horizon!r}")
        self.horizon = horizon  # states per trial, the start included
        self.goal_side = "left"
        self.history: list[int] = [CENTRE]

    def reset(self, seed: int, goal_side: str | None = None) -> np.ndarray:
        """Start at the centre; the goal side is a fair coin from `seed` unless given.

        The coin is drawn even when `goal_side` is given, so that the seed means the same.
        """
        draw = GOAL_SIDES[int(np.random.default_rng(seed).integers(2))]
        goal = draw if goal_side in (None, "random") else goal_side
        if goal not in GOAL_SIDES:
            raise ValueError(f"goal_side must be one of {GOAL_SIDES} or 'random', got {goal!r}")
        self.goal_side = goal
        self.history = [CENTRE]
        return self.observation()

    @property
    def state(self) -> int:
        return self.history[-1]

    @property
    def done(self) -> bool:
        return len(self.history) >= self.horizon

    @property
    def colour(self) -> str:
        return state_colour(self.state, self.goal_side)

    @property
    def goal_reached(self) -> bool:
        return self.colour == "red"

    def observation(self) -> np.ndarray:
        """(10,) observation of the current state."""
        return observation_vector(self.state, self.goal_side)

    def step(self, next_state: int) -> np.ndarray:
        """Move to `next_state` and observe it; ValueError (state unchanged) if unreachable,
        RuntimeError once the trial's `horizon` states have been visited."""
        if self.done:
            raise RuntimeError(f"the trial is done after {self.horizon} states; reset it")
        if not is_valid_transition(self.state, next_state):
            raise ValueError(
                f"cannot move from {STATE_NAMES[self.state]} ({self.state}) to {next_state!r}; "
                f"allowed: {TRANSITIONS[self.state]}")
        self.history.append(int(next_state))
        return self.observation()
