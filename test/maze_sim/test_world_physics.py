"""Physics of the continuous T-maze (`maze_sim.world`, `maze_sim.world_space`): under attack
the disc never overlaps a wall or the obstacle, fast commands are clamped, free motion is
exact, and a move into a wall stops (contact 'stop') or slides (contact 'slide')."""

from __future__ import annotations

import math

import numpy as np
import pytest
from maze_world_helpers import drive_to, endless

from maze_sim import geometry as g
from maze_sim.world import STOP_GAP, TMazeWorld
from maze_sim.world_params import WorldParams

SAFE = g.DISC_RADIUS - 1e-3  # m: the world guarantees at least this clearance after a step


def attack(world: WorldParams | TMazeWorld, steps: int, rng: np.random.Generator,
           targets: list[tuple[float, float]]) -> float:
    """Drive with max-speed and over-max commands; return the smallest clearance seen."""
    world = world if isinstance(world, TMazeWorld) else TMazeWorld(world)
    limit = world.params.speed_limit
    worst = math.inf
    for k in range(steps):
        p = world.true_position
        mode = k % 4
        if mode == 0:  # random direction, up to 3 × the limit
            angle = rng.uniform(0.0, 2.0 * math.pi)
            v = rng.uniform(1.0, 3.0) * limit * np.array([math.cos(angle), math.sin(angle)])
        elif mode == 1:  # one of the 8 axis / diagonal directions, straight into walls
            angle = rng.integers(8) * math.pi / 4
            v = 2.0 * limit * np.array([math.cos(angle), math.sin(angle)])
        else:  # home in on a corner, a wall interior or the obstacle, far too fast
            target = np.array(targets[rng.integers(len(targets))])
            v = 10.0 * limit * (target - p) / max(np.hypot(*(target - p)), 1e-9)
        obs = world.step(v)
        worst = min(worst, g.wall_clearance(*obs.true_position, world.obstacle_rect))
        assert g.in_free_space(*obs.true_position, SAFE, world.obstacle_rect), (k, obs)
    return worst


CORNERS = [(0.0, 3.0), (3.0, 3.0), (0.0, 2.0), (3.0, 2.0), (1.0, 0.0), (2.0, 0.0),
           (1.0, 2.0), (2.0, 2.0), (0.5, 1.0), (2.5, 1.0), (-1.0, 4.0), (1.5, -2.0)]


CONTACTS = ("stop", "slide")
PRESSED = {"stop": STOP_GAP + 1e-6, "slide": 1e-6}  # m beyond the radius when pressed on a wall


@pytest.mark.parametrize("contact", CONTACTS)
@pytest.mark.parametrize("exp", [2, 3])
def test_disc_never_overlaps_walls_under_attack(exp, contact):
    world = TMazeWorld(endless(exp, obstacle="off", contact=contact))
    world.reset(seed=exp)
    worst = attack(world, 3000, np.random.default_rng(exp), CORNERS)
    assert worst < g.DISC_RADIUS + PRESSED[contact]  # it did get pressed against walls


@pytest.mark.parametrize("contact", CONTACTS)
@pytest.mark.parametrize("x0", [0.6, 0.9, 1.6, 1.9])
def test_disc_never_overlaps_the_obstacle_under_attack(x0, contact):
    rect = g.obstacle_rect(x0)
    world = TMazeWorld(endless(3, contact=contact))
    world.reset(seed=4, obstacle=rect)
    assert world.obstacle_rect == rect
    obstacle_points = [(rect.x0, rect.y0), (rect.x1, rect.y0), rect.centre,
                       (rect.x0 - 0.05, 3.0), (rect.x1 + 0.05, 3.0)]
    rng = np.random.default_rng(int(x0 * 10))
    attack(world, 1000, rng, obstacle_points + CORNERS[:4])
    world.reset(seed=4, obstacle=rect)  # a stopped disc may sit where no straight path leads
    drive_to(world, (g.STEM_X, 2.25), 10)  # below the obstacle's corner: 'stop' never slides
    drive_to(world, (rect.centre[0], 2.25), 20)
    for _ in range(5):  # press up against the obstacle's underside, far too fast
        y = world.step((0.0, 50.0)).true_position[1]
        assert y == pytest.approx(rect.y0 - g.DISC_RADIUS, abs=1e-3)


def test_commands_faster_than_the_limit_are_clamped_and_free_motion_is_exact():
    world = TMazeWorld(WorldParams(exp=2))
    world.reset(seed=0)
    world.step((0.3, 0.4))  # m/s for 0.5 s
    np.testing.assert_allclose(world.true_position, (1.65, 1.7), atol=1e-9)
    limit = world.params.speed_limit
    assert limit == pytest.approx(1.5 * 0.5 / 0.5)
    before = world.true_position
    world.step((0.0, -100.0))
    moved = before - world.true_position
    np.testing.assert_allclose(moved, (0.0, limit * 0.5), atol=1e-9)


@pytest.mark.parametrize("contact", CONTACTS)
def test_wall_stops_the_disc_at_its_radius(contact):
    world = TMazeWorld(endless(2, contact=contact))
    world.reset(seed=0)
    for _ in range(5):
        world.step((1.0, 0.0))  # into the stem's right wall x = 2
    x = world.true_position[0]
    assert 2.0 - g.DISC_RADIUS - 1e-3 <= x <= 2.0 - g.DISC_RADIUS + 1e-3
    assert world.true_position[1] == pytest.approx(1.5, abs=1e-6)  # no sideways drift


def test_a_move_into_a_wall_stops_at_its_last_free_point_or_slides():
    """From the start, half a metre right and a quarter up per step: 'stop' halts where the
    disc first touches the stem's wall (x = 1.9, a fifth of the way short: y = 1.7) and
    stays there; 'slide' keeps the upward part of every move."""
    stops, slides = TMazeWorld(endless(2, contact="stop")), TMazeWorld(endless(2, contact="slide"))
    for world in (stops, slides):
        world.reset(seed=0)
    for _ in range(2):
        stops.step((1.0, 0.5))
        slides.step((1.0, 0.5))
        np.testing.assert_allclose(stops.true_position, (1.9, 1.7), atol=STOP_GAP)
        assert stops.true_position[0] < 1.9
    np.testing.assert_allclose(slides.true_position, (1.9, 2.0), atol=2e-3)
