"""The observation row the agent builds from a percept, in data units: the sensed channels
and the goal block ĝ; the floor colours in their one-hot order, and reading a colour back
from predicted channels.

Its own module because the agent core may not import the simulator (maze_sim) or the
interface contract (msg_defs): these mirror both, and a test checks that they agree.
"""

from __future__ import annotations

import numpy as np

from efe_glean_ros.control.decision import Percept

# The floor colours, in the one-hot order of the observation vector. These mirror
# maze_sim.geometry (COLOUR_NAMES, COLOUR_RGB), which the agent core may not import; a test
# checks that they agree.
COLOUR_NAMES = ("blue", "green", "red", "white")
COLOUR_RGB = np.array([(0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (1.0, 1.0, 1.0)])
PREFERRED_COLOUR = "red"  # the goal ĝ: the final sensation is red


def colour_one_hot(rgb: np.ndarray) -> np.ndarray:
    """(4,) one-hot of the floor colour nearest to `rgb` (3,), in COLOUR_NAMES order."""
    distance = ((COLOUR_RGB - np.asarray(rgb, dtype=float)) ** 2).sum(-1)
    out = np.zeros(len(COLOUR_NAMES))
    out[int(np.argmin(distance))] = 1.0
    return out


def colour_indices(colour: np.ndarray, exp: int) -> np.ndarray:
    """(...) COLOUR_NAMES indices of predicted colour channels (..., C) in data units: the
    largest of Exp. 2's one-hot, the floor colour nearest to Exp. 3's RGB."""
    colour = np.asarray(colour, dtype=float)
    if exp == 2:
        return colour.argmax(-1)
    return ((COLOUR_RGB - colour[..., None, :]) ** 2).sum(-1).argmin(-1)


def preferred_goal(exp: int) -> np.ndarray:
    """ĝ in data units: one-hot red (4,) in Exp. 2, RGB red (3,) in Exp. 3."""
    index = COLOUR_NAMES.index(PREFERRED_COLOUR)
    if exp == 2:
        return np.eye(len(COLOUR_NAMES))[index]
    if exp == 3:
        return COLOUR_RGB[index].copy()
    raise ValueError(f"continuous experiments are 2 and 3, got {exp}")


def observation_row(exp: int, percept: Percept) -> np.ndarray:
    """One observation row in data units, goal block = ĝ: (10,) Exp. 2, (12,) Exp. 3.

    Channel order is msg_defs.observation's (sensed_vector + goal_vector), which a test
    checks.
    """
    position = np.asarray(percept.position, dtype=float)
    if exp == 2:
        sensed = np.concatenate([position, colour_one_hot(percept.rgb)])
    elif exp == 3:
        sensed = np.concatenate([position, np.asarray(percept.rgb, float),
                                 np.asarray(percept.ranges, float)])
    else:
        raise ValueError(f"continuous experiments are 2 and 3, got {exp}")
    return np.concatenate([sensed, preferred_goal(exp)])
