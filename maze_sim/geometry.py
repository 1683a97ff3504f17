"""The T-maze's shape, floor colours and obstacle placement, as pure geometry (no physics).

Frame: x to the right, y up, metres, origin at the lower-left corner of the 3 × 3 bounds.

    y=3 +-------------------------------+
        | LEFT_END |      bar      | RIGHT_END |     top bar  x ∈ [0, 3], y ∈ [2, 3]
    y=2 +----------+---+       +---+-----------+
                       | stem  |                    stem     x ∈ [1, 2], y ∈ [0, 2]
                       |       |
    y=0.5              |BOTTOM |                    BOTTOM_END (the CS): y ≤ 0.5
    y=0                +-------+
                      x=1     x=2

Everything here is a function of coordinates only, so the simulator, the teacher, the
controller (waypoint sanity checks) and the tests share one definition of the maze.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# ---------------------------------------------------------------------------- the maze
MAZE_SIZE = 3.0  # m, side of the square outer bounds
CORRIDOR_WIDTH = 1.0  # m, width of the stem and of the top bar
STEM_X0, STEM_X1 = 1.0, 2.0  # m, the stem's side walls
BAR_Y0, BAR_Y1 = 2.0, 3.0  # m, the top bar's floor (the blocks' tops) and ceiling (top wall)
END_DEPTH = 0.5  # m, depth of each coloured end measured from its end wall
STEM_X = 1.5  # m, the stem's centre line
BAR_Y = 2.5  # m, the top bar's centre line

DISC_RADIUS = 0.1  # m, the agent
START = (1.5, 1.5)  # m, where every trial starts
JUNCTION = (STEM_X, BAR_Y)  # m, where the two centre lines cross
LEFT_GOAL = (0.25, BAR_Y)  # m, middle of the left end
RIGHT_GOAL = (MAZE_SIZE - 0.25, BAR_Y)  # m, middle of the right end
CS_POINT = (STEM_X, 0.25)  # m, middle of the bottom end (the conditioning stimulus)

GOAL_SIDES = ("left", "right")

# ---------------------------------------------------------------------------- colours
COLOUR_NAMES = ("blue", "green", "red", "white")  # the one-hot order used everywhere
COLOUR_RGB: dict[str, tuple[float, float, float]] = {  # r, g, b in [0, 1]
    "blue": (0.0, 0.0, 1.0),
    "green": (0.0, 1.0, 0.0),
    "red": (1.0, 0.0, 0.0),
    "white": (1.0, 1.0, 1.0),
}
CS_COLOURS = {"left": "blue", "right": "green"}  # the CS colour announces the goal side

# ---------------------------------------------------------------------------- obstacle
OBSTACLE_SIZE = 0.5  # m, side of the square obstacle (Exp. 3)
OBSTACLE_Y0 = BAR_Y1 - OBSTACLE_SIZE  # m, its lower edge: it hangs from the top wall
OBSTACLE_X0_RANGES = ((0.6, 0.9), (1.6, 1.9))  # m, where its lower-left corner may be

# ---------------------------------------------------------------------------- sensors
RANGE_MAX = 0.7  # m, range-sensor reach, measured from the disc centre
RANGE_ANGLES = tuple(math.pi / 4 + k * math.pi / 2 for k in range(4))  # rad: NE, NW, SW, SE
NE, NW, SW, SE = range(4)  # beam indices (the LaserScan order: angle_min π/4, step π/2)


@dataclass(frozen=True)
class Rect:
    """An axis-aligned rectangle [x0, x1] × [y0, y1] in metres (x0 ≤ x1, y0 ≤ y1)."""

    x0: float
    y0: float
    x1: float
    y1: float

    def __post_init__(self) -> None:
        if not (self.x0 <= self.x1 and self.y0 <= self.y1):
            raise ValueError(f"Rect needs x0 <= x1 and y0 <= y1, got {self.as_tuple()}")

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def height(self) -> float:
        return self.y1 - self.y0

    @property
    def centre(self) -> tuple[float, float]:
        return ((self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2)

    def as_tuple(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1): the order of pymunk's `BB(left, bottom, right, top)`."""
        return (self.x0, self.y0, self.x1, self.y1)

    def contains(self, x: float, y: float) -> bool:
        """True for points inside or on the boundary."""
        return self.x0 <= x <= self.x1 and self.y0 <= y <= self.y1

    def signed_distance(self, x: float, y: float) -> float:
        """Euclidean distance from the point to the rectangle; minus the depth when inside."""
        dx = max(self.x0 - x, x - self.x1)
        dy = max(self.y0 - y, y - self.y1)
        if dx <= 0.0 and dy <= 0.0:
            return max(dx, dy)
        return math.hypot(max(dx, 0.0), max(dy, 0.0))


BOUNDS = Rect(0.0, 0.0, MAZE_SIZE, MAZE_SIZE)
STEM = Rect(STEM_X0, 0.0, STEM_X1, BAR_Y0)
BAR = Rect(0.0, BAR_Y0, MAZE_SIZE, BAR_Y1)
LEFT_BLOCK = Rect(0.0, 0.0, STEM_X0, BAR_Y0)  # solid: the wall left of the stem
RIGHT_BLOCK = Rect(STEM_X1, 0.0, MAZE_SIZE, BAR_Y0)  # solid: the wall right of the stem
LEFT_END = Rect(0.0, BAR_Y0, END_DEPTH, BAR_Y1)
RIGHT_END = Rect(MAZE_SIZE - END_DEPTH, BAR_Y0, MAZE_SIZE, BAR_Y1)
BOTTOM_END = Rect(STEM_X0, 0.0, STEM_X1, END_DEPTH)


def region(x: float, y: float) -> str | None:
    """Which coloured end holds the point: 'left', 'right', 'bottom', or None.

    Judged by the disc centre, with closed boundaries (x ≤ 0.5 counts as the left end).
    """
    if y >= BAR_Y0 and x <= LEFT_END.x1:
        return "left"
    if y >= BAR_Y0 and x >= RIGHT_END.x0:
        return "right"
    if y <= BOTTOM_END.y1:
        return "bottom"
    return None


def _check_goal_side(goal_side: str) -> None:
    if goal_side not in GOAL_SIDES:
        raise ValueError(f"goal_side must be one of {GOAL_SIDES}, got {goal_side!r}")


def floor_colour(x: float, y: float, goal_side: str, cue_side: str | None = None) -> str:
    """Colour name of the floor under a disc centred at (x, y) in a trial with this goal.

    The goal end is red, the other end white, the bottom end blue (goal left) or green
    (goal right), everything else white. cue_side: the side the bottom end's colour names
    (None: the goal's; `worlds.WorldVariant.cue_side`).
    """
    _check_goal_side(goal_side)
    where = region(x, y)
    if where == "bottom":
        return CS_COLOURS[cue_side or goal_side]
    if where == goal_side:
        return "red"
    return "white"


def sensed_colour(x: float, y: float, goal_side: str, reach: float = 0.0,
                  cue_side: str | None = None) -> str:
    """What the colour sensor of a disc centred at (x, y) reads: the colour of a coloured end
    within `reach` m of the centre, white elsewhere. reach = the disc's radius reads any end
    the disc overlaps (the authors' maze); reach 0 the floor under the centre, as
    `floor_colour`."""
    for rect, colour in floor_regions(goal_side, cue_side):
        if colour != "white" and rect.signed_distance(x, y) <= reach:
            return colour
    return "white"


def floor_regions(goal_side: str, cue_side: str | None = None) -> list[tuple[Rect, str]]:
    """The three coloured ends with their colours for this goal (and cue, `floor_colour`)."""
    _check_goal_side(goal_side)
    other = "right" if goal_side == "left" else "left"
    ends = {"left": LEFT_END, "right": RIGHT_END}
    return [(ends[goal_side], "red"), (ends[other], "white"),
            (BOTTOM_END, CS_COLOURS[cue_side or goal_side])]


def wall_clearance(x: float, y: float, obstacle: Rect | None = None) -> float:
    """Distance from the point to the nearest wall (or obstacle); negative inside one.

    The walls are the two solid blocks beside the stem, the outside of the 3 × 3 bounds and,
    when given, the obstacle. A disc of radius r centred here touches nothing iff the
    clearance is ≥ r.
    """
    clearance = min(x, MAZE_SIZE - x, y, MAZE_SIZE - y,
                    LEFT_BLOCK.signed_distance(x, y), RIGHT_BLOCK.signed_distance(x, y))
    if obstacle is not None:
        clearance = min(clearance, obstacle.signed_distance(x, y))
    return clearance


def in_free_space(x: float, y: float, margin: float = 0.0,
                  obstacle: Rect | None = None) -> bool:
    """True if (x, y) lies in the T shrunk by `margin` and outside `obstacle` grown by it.

    Shrinking the union (not each corridor) matters at the junction: a point just above the
    stem's mouth is free although it is outside the stem rectangle shrunk by the margin.
    With margin = DISC_RADIUS this says whether the disc fits there without overlap.
    """
    return wall_clearance(x, y, obstacle) >= margin


def distance_to_free_space(x: float, y: float) -> float:
    """Distance in metres from the point to the T (0 inside it), ignoring the obstacle."""
    return max(0.0, min(STEM.signed_distance(x, y), BAR.signed_distance(x, y)))


def obstacle_rect(x0: float) -> Rect:
    """The obstacle whose lower-left corner is at (x0, OBSTACLE_Y0), against the top wall."""
    return Rect(x0, OBSTACLE_Y0, x0 + OBSTACLE_SIZE, OBSTACLE_Y0 + OBSTACLE_SIZE)


def sample_obstacle(rng: np.random.Generator,
                    x0_ranges: tuple[tuple[float, float], ...] = OBSTACLE_X0_RANGES) -> Rect:
    """A random obstacle: side uniform (one of `x0_ranges`), then x0 uniform there.

    Always two draws from `rng`, in this order, so streams stay aligned across calls.
    """
    side = int(rng.integers(len(x0_ranges)))
    lo, hi = x0_ranges[side]
    return obstacle_rect(float(rng.uniform(lo, hi)))
