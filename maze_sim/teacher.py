"""The scripted teacher: waypoints along the corridor centre lines (Section 4.2, 4.3).

A pattern is a polyline of centre-line vertices; each step the teacher proposes the point
one stride (at most `max_step`) from the current position toward the current vertex, and
moves on to the next vertex once within `tolerance` of it. At the last vertex, the middle
of a coloured end, it holds: within `HOLD_RADIUS` the waypoint is the position itself, so
the disc stands still (as in the authors' data) instead of chasing its own sensor noise.
The P controller (v = Kp (w − p) / Δt, Kp = 0.85) then moves
the disc 85 % of each stride per interval.

Exp. 3 adds the obstacle hanging from the top wall, which the teacher does not know in
advance. In the top bar it reads the vertical clearance above and below from the diagonal
range beams (a 45° beam of length r rises r / √2), keeps centred between what it sees, and
so dips to the free lower half (y ≈ 2.25 in the paper's maze) when the obstacle comes into
range, at half stride while the obstacle is in sight. Straight overhead the two up beams
can straddle the obstacle and miss it, so on the horizontal legs the teacher climbs back
toward the centre line by at most `CLIMB_STEP` per step: a hidden obstacle comes back into
sight (the beams close in as the clearance shrinks) long before the disc could touch it.
The teacher is a pure function of its inputs and of its vertex index: the same positions
and ranges always give the same waypoints.
"""

from __future__ import annotations

import math

import numpy as np

from maze_sim import geometry as g

PATTERNS = ("left", "right", "cs-left", "cs-right")
# m per interval: the teacher's stride, calibrated so that with the controller's Kp = 0.85 the
# disc advances as in the authors' training sets (median 0.234 m/step in Exp. 2, 0.108 in
# Exp. 3); the controller's cap (0.5 / 0.2 m) is only an upper bound the teacher stays under.
STRIDE = {2: 0.28, 3: 0.13}
TOLERANCE = 0.08  # m: within this of a vertex, head for the next (≫ the 0.01 m noise)
HOLD_RADIUS = 0.03  # m: at the last vertex, closer than this holds still (3 × still noise)
OBSTACLE_MARGIN = 0.05  # m: the up clearance must fall this far below the clear-bar value
BESIDE_OBSTACLE_STRIDE = 0.5  # fraction of max_step while the obstacle is in sight
CLIMB_STEP = 0.05  # m per step: the fastest rise in the bar between the ends (Exp. 3)
_ROOT2 = math.sqrt(2.0)
_CLEAR_REACH = g.RANGE_MAX / _ROOT2  # m, the vertical reach of an unobstructed diagonal beam


def pattern_vertices(pattern: str, maze: g.Maze = g.PAPER_MAZE) -> tuple[np.ndarray, ...]:
    """Centre-line vertices after the start: (2,) points in metres, in the order visited."""
    if pattern not in PATTERNS:
        raise ValueError(f"unknown teacher pattern {pattern!r}; one of {PATTERNS}")
    end = maze.goal_point("left" if pattern.endswith("left") else "right")
    points = [g.CS_POINT] if pattern.startswith("cs-") else []
    points += [maze.junction, end]
    return tuple(np.array(p, dtype=float) for p in points)


def obstacle_in_sight(position: np.ndarray, ranges: np.ndarray,
                      maze: g.Maze = g.PAPER_MAZE) -> bool:
    """True when an up beam is cut short by something other than the top wall.

    Only inside the top bar and outside the coloured ends (the obstacle never reaches
    them, while their end walls cut the up beams too).
    """
    x, y = float(position[0]), float(position[1])
    if y < maze.bar_y0 or g.region(x, y, maze) in ("left", "right"):
        return False
    up = min(ranges[g.NE], ranges[g.NW]) / _ROOT2
    return up < min(maze.bar_y1 - y, _CLEAR_REACH) - OBSTACLE_MARGIN


def centred_y(position: np.ndarray, ranges: np.ndarray, maze: g.Maze = g.PAPER_MAZE) -> float:
    """The height in m midway between what the beams see above and below, inside the bar.

    A beam that reaches beyond the bar (into the stem's mouth, or clipped at RANGE_MAX)
    counts as seeing the bar's own floor or ceiling, so the result stays inside the bar.
    """
    y = float(position[1])
    up = min(min(ranges[g.NE], ranges[g.NW]) / _ROOT2, maze.bar_y1 - y)
    down = min(min(ranges[g.SW], ranges[g.SE]) / _ROOT2, y - maze.bar_y0)
    return y + (up - down) / 2.0


class Teacher:
    """Waypoints of one pattern for one experiment; `reset()` before each trial."""

    def __init__(self, pattern: str, exp: int, max_step: float | None = None,
                 tolerance: float = TOLERANCE, cs_hold: int = 0,
                 maze: g.Maze = g.PAPER_MAZE) -> None:
        if exp not in STRIDE:
            raise ValueError(f"the teacher drives Exp. 2 or 3, got exp={exp!r}")
        self.pattern = pattern
        self.exp = exp
        self.maze = maze
        self.vertices = pattern_vertices(pattern, maze)
        self.max_step = STRIDE[exp] if max_step is None else float(max_step)
        if not (math.isfinite(self.max_step) and self.max_step > 0):
            raise ValueError(f"max_step must be a positive length in m, got {max_step}")
        if not (math.isfinite(tolerance) and tolerance > 0):
            raise ValueError(f"tolerance must be a positive length in m, got {tolerance}")
        self.tolerance = float(tolerance)
        if not (isinstance(cs_hold, int) and cs_hold >= 0):
            raise ValueError(f"cs_hold must be an int >= 0, got {cs_hold!r}")
        self.cs_hold = cs_hold  # steps to stand on the CS before turning back (0: none)
        self.index = 0  # the vertex being approached
        self.held = 0  # steps stood on the CS so far

    def reset(self) -> None:
        self.index = 0
        self.held = 0

    def rejoin(self, position: np.ndarray) -> None:
        """Approach the end of the pattern's leg (from the start on) nearest to `position`: a
        teacher started mid-trial goes on along its path instead of walking back to the
        first corner. Where legs overlap (the stem, walked down to the CS and back up) the
        earlier leg wins, so a CS not yet visited is never skipped."""
        p = np.asarray(position, dtype=float)
        points = (np.array(self.maze.start, dtype=float), *self.vertices)
        best, best_distance = 0, math.inf
        for i in range(len(self.vertices)):  # leg i ends at vertex i
            a, leg = points[i], points[i + 1] - points[i]
            t = float(np.clip(np.dot(p - a, leg) / max(float(np.dot(leg, leg)), 1e-12), 0, 1))
            distance = float(np.hypot(*(a + t * leg - p)))
            if distance < best_distance - 1e-9:
                best, best_distance = i, distance
        self.index = best

    @property
    def at_last_vertex(self) -> bool:
        """True once the teacher is holding at the end of its pattern."""
        return self.index == len(self.vertices) - 1

    def waypoint(self, position: np.ndarray, ranges: np.ndarray | None = None) -> np.ndarray:
        """The next waypoint (2,) in m, from the (noisy) position (2,) and, in Exp. 3, the
        ranges (4,) NE, NW, SW, SE. Without ranges the teacher follows the plain centre line.
        """
        p = np.asarray(position, dtype=float)
        aware = self.exp == 3 and ranges is not None
        r = np.asarray(ranges, dtype=float) if aware else None
        while True:
            target, stride = self._target(p, r)
            if self.at_last_vertex or np.hypot(*(target - p)) > self.tolerance:
                break
            if self._on_cs_vertex() and self.held < self.cs_hold:
                self.held += 1  # stand on the CS a while, as the authors' teacher did
                return p.copy()
            self.index += 1
        if self.at_last_vertex and np.hypot(*(target - p)) <= HOLD_RADIUS:
            return p.copy()
        delta = target - p
        length = float(np.hypot(*delta))
        if length > stride:
            delta *= stride / length
        if aware and self._on_bar_leg(p):
            delta[1] = min(delta[1], CLIMB_STEP)
        return p + delta

    def _on_cs_vertex(self) -> bool:
        return self.pattern.startswith("cs-") and self.index == 0

    def _on_bar_leg(self, p: np.ndarray) -> bool:
        """Heading for an end, inside the top bar, where the obstacle may hang overhead."""
        return (self.at_last_vertex and p[1] >= self.maze.bar_y0
                and g.region(float(p[0]), float(p[1]), self.maze) not in ("left", "right"))

    def _target(self, p: np.ndarray, r: np.ndarray | None) -> tuple[np.ndarray, float]:
        """The current vertex, lowered under a sensed obstacle, and the stride to use."""
        vertex = self.vertices[self.index].copy()
        if r is None or vertex[1] != self.maze.bar_y or not obstacle_in_sight(p, r, self.maze):
            return vertex, self.max_step
        vertex[1] = min(vertex[1], centred_y(p, r, self.maze))
        return vertex, self.max_step * BESIDE_OBSTACLE_STRIDE
