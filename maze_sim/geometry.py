"""The T-maze's shape, floor colours and obstacle placement, as pure geometry (no physics).

Frame: x to the right, y up, metres, origin at the lower-left corner of the bounds. The
paper's maze (`PAPER_MAZE`, drawn below; its values are the module's constants) is 3 × 3 m;
a `Maze` may lengthen the stem or move the start, all else stays (`maze_sim.worlds`).

    y=3 +-------------------------------+
        | LEFT_END |      bar      | RIGHT_END |     top bar  x ∈ [0, 3], y ∈ [2, 3]
    y=2 +----------+---+       +---+-----------+
                       | stem  |                    stem     x ∈ [1, 2], y ∈ [0, 2]
                       |       |
    y=0.5              |BOTTOM |                    BOTTOM_END (the CS): y ≤ 0.5
    y=0                +-------+
                      x=1     x=2

Everything here is a function of coordinates (and of the `Maze`) only, so the simulator,
the teacher, the controller (waypoint sanity checks) and the tests share one definition of
the maze.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# ---------------------------------------------------------------------------- the maze
MAZE_WIDTH = 3.0  # m, width of the outer bounds (the top bar's length)
CORRIDOR_WIDTH = 1.0  # m, width of the stem and of the top bar
STEM_X0, STEM_X1 = 1.0, 2.0  # m, the stem's side walls
END_DEPTH = 0.5  # m, depth of each coloured end measured from its end wall
STEM_X = 1.5  # m, the stem's centre line
DISC_RADIUS = 0.1  # m, the agent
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


def _check_goal_side(goal_side: str) -> None:
    if goal_side not in GOAL_SIDES:
        raise ValueError(f"goal_side must be one of {GOAL_SIDES}, got {goal_side!r}")


@dataclass(frozen=True)
class Maze:
    """The T's shape along its stem: the rest (widths, the ends, the CS) is the paper's.

    Why a declaration rather than constants: the named worlds (`maze_sim.worlds`) lengthen
    the stem or move the start, and everything that reads the maze (physics, sensing, the
    teacher, the controller's waypoint check) must see the same shape. The paper's maze is
    `PAPER_MAZE`; its values are also the module's constants below.
    """

    stem_length: float = 2.0  # m, from the bottom wall to the top bar's floor
    start_y: float = 1.5  # m, where every trial starts, on the stem's centre line

    def __post_init__(self) -> None:
        if not (CS_POINT[1] + DISC_RADIUS < self.start_y < self.stem_length):
            raise ValueError(f"the start must lie in the stem above the CS end, got y "
                             f"{self.start_y} in a {self.stem_length} m stem")

    @property
    def height(self) -> float:
        """m, height of the outer bounds: the stem and the top bar above it."""
        return self.stem_length + CORRIDOR_WIDTH

    @property
    def bar_y0(self) -> float:
        return self.stem_length  # m, the top bar's floor (the blocks' tops)

    @property
    def bar_y1(self) -> float:
        return self.height  # m, the top bar's ceiling (the top wall)

    @property
    def bar_y(self) -> float:
        return self.bar_y0 + CORRIDOR_WIDTH / 2  # m, the top bar's centre line

    @property
    def start(self) -> tuple[float, float]:
        return (STEM_X, self.start_y)

    @property
    def junction(self) -> tuple[float, float]:
        return (STEM_X, self.bar_y)  # where the two centre lines cross

    def goal_point(self, side: str) -> tuple[float, float]:
        """m, the middle of the left or right end."""
        _check_goal_side(side)
        return (END_DEPTH / 2 if side == "left" else MAZE_WIDTH - END_DEPTH / 2, self.bar_y)

    @property
    def bounds(self) -> Rect:
        return Rect(0.0, 0.0, MAZE_WIDTH, self.height)

    @property
    def stem(self) -> Rect:
        return Rect(STEM_X0, 0.0, STEM_X1, self.bar_y0)

    @property
    def bar(self) -> Rect:
        return Rect(0.0, self.bar_y0, MAZE_WIDTH, self.bar_y1)

    @property
    def blocks(self) -> tuple[Rect, Rect]:
        """The solid walls left and right of the stem."""
        return (Rect(0.0, 0.0, STEM_X0, self.bar_y0), Rect(STEM_X1, 0.0, MAZE_WIDTH, self.bar_y0))

    @property
    def ends(self) -> dict[str, Rect]:
        """The coloured ends of the top bar, by side."""
        return {"left": Rect(0.0, self.bar_y0, END_DEPTH, self.bar_y1),
                "right": Rect(MAZE_WIDTH - END_DEPTH, self.bar_y0, MAZE_WIDTH, self.bar_y1)}

    @property
    def obstacle_y0(self) -> float:
        return self.bar_y1 - OBSTACLE_SIZE  # m, the obstacle's lower edge: it hangs from the top


PAPER_MAZE = Maze()
BAR_Y0, BAR_Y1, BAR_Y = PAPER_MAZE.bar_y0, PAPER_MAZE.bar_y1, PAPER_MAZE.bar_y
START, JUNCTION = PAPER_MAZE.start, PAPER_MAZE.junction  # m
LEFT_GOAL, RIGHT_GOAL = PAPER_MAZE.goal_point("left"), PAPER_MAZE.goal_point("right")  # m
OBSTACLE_Y0 = PAPER_MAZE.obstacle_y0
BOUNDS, STEM, BAR = PAPER_MAZE.bounds, PAPER_MAZE.stem, PAPER_MAZE.bar
LEFT_BLOCK, RIGHT_BLOCK = PAPER_MAZE.blocks
LEFT_END, RIGHT_END = PAPER_MAZE.ends["left"], PAPER_MAZE.ends["right"]
BOTTOM_END = Rect(STEM_X0, 0.0, STEM_X1, END_DEPTH)  # the CS end, the same in every maze


def region(x: float, y: float, maze: Maze = PAPER_MAZE) -> str | None:
    """Which coloured end holds the point: 'left', 'right', 'bottom', or None.

    Judged by the disc centre, with closed boundaries (x ≤ 0.5 counts as the left end).
    """
    ends = maze.ends
    if y >= maze.bar_y0 and x <= ends["left"].x1:
        return "left"
    if y >= maze.bar_y0 and x >= ends["right"].x0:
        return "right"
    if y <= BOTTOM_END.y1:
        return "bottom"
    return None


def floor_colour(x: float, y: float, goal_side: str, cue_side: str | None = None,
                 maze: Maze = PAPER_MAZE) -> str:
    """Colour name of the floor under a disc centred at (x, y) in a trial with this goal.

    The goal end is red, the other end white, the bottom end blue (goal left) or green
    (goal right), everything else white. cue_side: the side the bottom end's colour names
    (None: the goal's; `worlds.WorldVariant.cue_side`).
    """
    _check_goal_side(goal_side)
    where = region(x, y, maze)
    if where == "bottom":
        return CS_COLOURS[cue_side or goal_side]
    if where == goal_side:
        return "red"
    return "white"


def sensed_colour(x: float, y: float, goal_side: str, reach: float = 0.0,
                  cue_side: str | None = None, maze: Maze = PAPER_MAZE) -> str:
    """What the colour sensor of a disc centred at (x, y) reads: the colour of a coloured end
    within `reach` m of the centre, white elsewhere. reach = the disc's radius reads any end
    the disc overlaps (the authors' maze); reach 0 the floor under the centre, as
    `floor_colour`."""
    for rect, colour in floor_regions(goal_side, cue_side, maze):
        if colour != "white" and rect.signed_distance(x, y) <= reach:
            return colour
    return "white"


def floor_regions(goal_side: str, cue_side: str | None = None,
                  maze: Maze = PAPER_MAZE) -> list[tuple[Rect, str]]:
    """The three coloured ends with their colours for this goal (and cue, `floor_colour`)."""
    _check_goal_side(goal_side)
    other = "right" if goal_side == "left" else "left"
    ends = maze.ends
    return [(ends[goal_side], "red"), (ends[other], "white"),
            (BOTTOM_END, CS_COLOURS[cue_side or goal_side])]


def wall_clearance(x: float, y: float, obstacle: Rect | None = None,
                   maze: Maze = PAPER_MAZE) -> float:
    """Distance from the point to the nearest wall (or obstacle); negative inside one.

    The walls are the two solid blocks beside the stem, the outside of the bounds and,
    when given, the obstacle. A disc of radius r centred here touches nothing iff the
    clearance is ≥ r.
    """
    left, right = maze.blocks
    clearance = min(x, MAZE_WIDTH - x, y, maze.height - y,
                    left.signed_distance(x, y), right.signed_distance(x, y))
    if obstacle is not None:
        clearance = min(clearance, obstacle.signed_distance(x, y))
    return clearance


def in_free_space(x: float, y: float, margin: float = 0.0,
                  obstacle: Rect | None = None, maze: Maze = PAPER_MAZE) -> bool:
    """True if (x, y) lies in the T shrunk by `margin` and outside `obstacle` grown by it.

    Shrinking the union (not each corridor) matters at the junction: a point just above the
    stem's mouth is free although it is outside the stem rectangle shrunk by the margin.
    With margin = DISC_RADIUS this says whether the disc fits there without overlap.
    """
    return wall_clearance(x, y, obstacle, maze) >= margin


def distance_to_free_space(x: float, y: float, maze: Maze = PAPER_MAZE) -> float:
    """Distance in metres from the point to the T (0 inside it), ignoring the obstacle."""
    return max(0.0, min(maze.stem.signed_distance(x, y), maze.bar.signed_distance(x, y)))


def obstacle_rect(x0: float, maze: Maze = PAPER_MAZE) -> Rect:
    """The obstacle whose lower-left corner is at (x0, the maze's obstacle_y0), against the
    top wall."""
    y0 = maze.obstacle_y0
    return Rect(x0, y0, x0 + OBSTACLE_SIZE, y0 + OBSTACLE_SIZE)


def sample_obstacle(rng: np.random.Generator,
                    x0_ranges: tuple[tuple[float, float], ...] = OBSTACLE_X0_RANGES,
                    maze: Maze = PAPER_MAZE) -> Rect:
    """A random obstacle: side uniform (one of `x0_ranges`), then x0 uniform there.

    Always two draws from `rng`, in this order, so streams stay aligned across calls.
    """
    side = int(rng.integers(len(x0_ranges)))
    lo, hi = x0_ranges[side]
    return obstacle_rect(float(rng.uniform(lo, hi)), maze)
