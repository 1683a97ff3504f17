"""What a maze trajectory is: its decoded colours, its pattern (the path and the final
colour), and the shares of the patterns in a set of trajectories.

Why its own module: the model check (`inspect_model`) classifies both what the prior
generates and the training data the same way, from data-unit rows (S, T, D) alone, with no
model in sight.

The maze's landmarks are restated here (the agent core does not import the simulator);
they are the values of `maze_sim.geometry`.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

COLOURS = ("blue", "green", "red", "white")  # the one-hot order of the colour channels
COLOUR_RGB = np.array([[0, 0, 1], [0, 1, 0], [1, 0, 0], [1, 1, 1]], dtype=float)  # (4, 3)
CS_Y = 0.5  # m: the CS end is y ≤ 0.5
LEFT_X, RIGHT_X = 1.0, 2.0  # m: beyond the stem's walls the disc is in the left / right arm
BAR_Y = 2.0  # m: the top bar's floor
DIP_Y = 2.38  # m: lower than this in the bar, beside the ends, = passing under an obstacle
DIP_X = ((0.55, 1.3), (1.7, 2.45))  # m: where an obstacle can hang (both sides of the stem)
EXP1_STATES = ("centre", "bottom", "left", "right")


def decode_colours(exp: int, rows: np.ndarray) -> np.ndarray:
    """(…) colour indices (COLOURS order) of (…, D) rows in data units."""
    if exp == 1:
        return np.argmax(rows[..., 4:8], axis=-1)
    if exp == 2:
        return np.argmax(rows[..., 2:6], axis=-1)
    dist = ((rows[..., None, 2:5] - COLOUR_RGB) ** 2).sum(-1)  # (…, 4)
    return np.argmin(dist, axis=-1)


def classify(exp: int, rows: np.ndarray) -> dict[str, np.ndarray]:
    """Per trajectory (S, T, D in data units): cs, red, dip (S,) bool; side, label (S,) str.

    label: Exp. 2/3 '{cs-}{left|right|none}/{red|white|…}' (the path and the final colour);
    Exp. 1 the policy of argmax positions, e.g. 'centre-bottom-left'.
    """
    colour = decode_colours(exp, rows)  # (S, T)
    red = colour[:, -1] == COLOURS.index("red")
    if exp == 1:
        states = np.argmax(rows[..., 0:4], axis=-1)  # (S, T)
        cs = (states == EXP1_STATES.index("bottom")).any(axis=1)
        labels = np.array(["-".join(EXP1_STATES[s] for s in row) for row in states])
        return {"cs": cs, "red": red, "label": labels, "dip": np.zeros(len(rows), bool),
                "side": np.array([EXP1_STATES[s] for s in states[:, -1]])}
    x, y = rows[..., 0], rows[..., 1]  # (S, T) m
    cs = (y < CS_Y).any(axis=1)
    side = np.where(x[:, -1] < LEFT_X, "left", np.where(x[:, -1] > RIGHT_X, "right", "none"))
    final = np.array(COLOURS)[colour[:, -1]]
    labels = np.array([("cs-" if c else "") + s + "/" + f
                       for c, s, f in zip(cs, side, final, strict=True)])
    beside = np.zeros_like(x, dtype=bool)
    for lo, hi in DIP_X:
        beside |= (x > lo) & (x < hi)
    dip = (beside & (y > BAR_Y) & (y < DIP_Y)).any(axis=1)
    return {"cs": cs, "red": red, "label": labels, "dip": dip, "side": side}


def expected_patterns(exp: int) -> list[str]:
    """The patterns the teacher's data hold (what a good prior should generate)."""
    if exp == 1:
        return []  # every valid policy; compared against the data's own labels instead
    paths = ("left", "right", "cs-left", "cs-right")
    if exp == 2:
        return list(paths)
    return [f"{p}/{c}" for p in paths for c in ("red", "white")]


def pattern_of(exp: int, label: str) -> str:
    """The label at the granularity of `expected_patterns` (Exp. 2: the path only)."""
    return label.split("/")[0] if exp == 2 else label


def pattern_shares(exp: int, rows: np.ndarray) -> dict[str, float]:
    """Share of each pattern (at `expected_patterns`' granularity) among (S, T, D) rows."""
    counts = Counter(pattern_of(exp, k) for k in classify(exp, rows)["label"].tolist())
    return {k: v / len(rows) for k, v in counts.items()}


def cs_consistency(exp: int, rows: np.ndarray, c: dict[str, np.ndarray]) -> float | None:
    """Among trajectories that saw the CS colour, the share whose ending agrees with it.

    Blue announces the goal on the left, green on the right: going to the announced side
    must end on red, going to the other side on white. None if no trajectory saw the CS.
    """
    colours = decode_colours(exp, rows)  # (N, T)
    blue = (colours == COLOURS.index("blue")).any(1)
    green = (colours == COLOURS.index("green")).any(1)
    saw = blue ^ green
    if not saw.any():
        return None
    announced_left = blue
    went_left = c["side"] == "left"
    went_right = c["side"] == "right"
    agrees = np.where(announced_left, (went_left & c["red"]) | (went_right & ~c["red"]),
                      (went_right & c["red"]) | (went_left & ~c["red"]))
    return float(agrees[saw].mean())


def data_shares(exp: int, data: np.ndarray) -> dict:
    """The same shares computed on the training data (what the prior should match)."""
    c = classify(exp, data)
    out = {"data_cs_share": float(c["cs"].mean()), "data_red_share": float(c["red"].mean())}
    if exp == 3:
        out["data_dip_share"] = float(c["dip"].mean())
    return out
