"""The physical world of the continuous T-maze: the pymunk space with its walls and disc.

`build_space` lays the static boxes (the blocks beside the stem, a frame around the bounds,
the obstacle if any) and the disc at the maze's start, with the contact tuning (slop, bias, no
friction, no elasticity) that keeps the disc out of the walls; `wall_rects` lists the wall
boxes. The trial logic that moves the disc through this space is `maze_sim.world`.
"""

from __future__ import annotations

import math

import pymunk

from maze_sim import geometry as g

WALL_THICKNESS = 0.25  # m, frame boxes around the bounds (≫ one substep's travel)
COLLISION_SLOP = 1e-4  # m, overlap the solver tolerates (pymunk default 0.1 is huge here)
COLLISION_BIAS = 0.0  # fraction of overlap left after 1 s: 0 = push out fully each step
DISC_MASS = 1.0  # kg; irrelevant to the kinematics (velocity is commanded) but must be > 0
WALL_CATEGORY = 0b01  # pymunk shape-filter bit of the walls and the obstacle
DISC_CATEGORY = 0b10  # ... and of the disc, which the range beams must not see


def build_space(obstacle: g.Rect | None = None, maze: g.Maze = g.PAPER_MAZE
                ) -> tuple[pymunk.Space, pymunk.Body, pymunk.Circle]:
    """The whole physical world: walls (+ obstacle) as static boxes and the disc at the start.

    Walls are thick solid boxes rather than segments so that no substep can carry the disc
    through one. The disc has infinite moment (it never spins), no friction (it slides along
    walls instead of sticking) and no elasticity (it stops at a wall instead of bouncing).
    """
    space = pymunk.Space()
    space.gravity = (0.0, 0.0)
    space.collision_slop = COLLISION_SLOP
    space.collision_bias = COLLISION_BIAS
    rects = wall_rects(maze) + (() if obstacle is None else (obstacle,))
    for rect in rects:
        box = pymunk.Poly.create_box_bb(space.static_body, pymunk.BB(*rect.as_tuple()))
        box.friction = 0.0
        box.elasticity = 0.0
        box.filter = pymunk.ShapeFilter(categories=WALL_CATEGORY)
        space.add(box)
    body = pymunk.Body(DISC_MASS, math.inf)
    body.position = maze.start
    disc = pymunk.Circle(body, g.DISC_RADIUS)
    disc.friction = 0.0
    disc.elasticity = 0.0
    disc.filter = pymunk.ShapeFilter(categories=DISC_CATEGORY)
    space.add(body, disc)
    return space, body, disc


def wall_rects(maze: g.Maze = g.PAPER_MAZE) -> tuple[g.Rect, ...]:
    """The static walls: the blocks beside the stem, then a frame around the bounds."""
    t, w, h = WALL_THICKNESS, g.MAZE_WIDTH, maze.height
    return (
        *maze.blocks,
        g.Rect(-t, -t, w + t, 0.0),  # bottom
        g.Rect(-t, h, w + t, h + t),  # top
        g.Rect(-t, 0.0, 0.0, h),  # left
        g.Rect(w, 0.0, w + t, h),  # right
    )
