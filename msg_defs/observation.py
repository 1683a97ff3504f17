"""Observation-vector layouts: the channel order the world models see (plain numpy).

Exp. 1 (10): position one-hot (centre, bottom, left, right) · colour one-hot · goal reached
             one-hot (reached, not reached)
Exp. 2 (10): x, y (m) · colour one-hot (blue, green, red, white) · goal one-hot (4)
Exp. 3 (12): x, y (m) · colour r, g, b · ranges NE, NW, SW, SE (m) · goal r, g, b

The goal block is the colour of the trial's final sensation (red or white) and is constant
over a sequence; `sensed_vector` builds the part before it, `goal_vector` the goal block.
These match the authors' published training sets channel for channel.
"""

from __future__ import annotations

import numpy as np

from maze_sim.geometry import COLOUR_NAMES, COLOUR_RGB

SENSED_DIMS = {2: 6, 3: 9}  # channels before the goal block
GOAL_DIMS = {2: 4, 3: 3}
OBS_DIMS = {1: 10, 2: 10, 3: 12}


def colour_name(rgb: np.ndarray) -> str:
    """The contract colour nearest to an RGB triple (robust to noise and rounding)."""
    rgb = np.asarray(rgb, dtype=float)
    distances = [float(np.sum((rgb - np.asarray(COLOUR_RGB[n])) ** 2)) for n in COLOUR_NAMES]
    return COLOUR_NAMES[int(np.argmin(distances))]


def is_red(rgb: np.ndarray) -> bool:
    return colour_name(rgb) == "red"


def one_hot(name: str) -> np.ndarray:
    """(4,) one-hot of a colour name in COLOUR_NAMES order."""
    vec = np.zeros(len(COLOUR_NAMES))
    vec[COLOUR_NAMES.index(name)] = 1.0
    return vec


def sensed_vector(
    exp: int, position: np.ndarray, rgb: np.ndarray, ranges: np.ndarray
) -> np.ndarray:
    """The sensed channels of one step: (6,) for Exp. 2, (9,) for Exp. 3."""
    position = np.asarray(position, dtype=float)
    if exp == 2:
        return np.concatenate([position, one_hot(colour_name(rgb))])
    if exp == 3:
        return np.concatenate([position, np.asarray(rgb, float), np.asarray(ranges, float)])
    raise ValueError(f"continuous experiments are 2 and 3, got {exp}")


def goal_vector(exp: int, final_colour: str) -> np.ndarray:
    """The goal block: one-hot (4,) in Exp. 2, RGB (3,) in Exp. 3, of the final colour."""
    if exp == 2:
        return one_hot(final_colour)
    if exp == 3:
        return np.asarray(COLOUR_RGB[final_colour], dtype=float)
    raise ValueError(f"continuous experiments are 2 and 3, got {exp}")
