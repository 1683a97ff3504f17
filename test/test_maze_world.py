"""The continuous T-maze (`maze_sim.world`, `maze_sim.geometry`): determinism, physics under
attack, command validation, colours, range sensors, parameters."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from maze_sim import geometry as g
from maze_sim.world import STOP_GAP, Observation, TMazeWorld, WorldParams, trial_seed

REPO = Path(__file__).resolve().parents[1]
ROOT2 = math.sqrt(2.0)
SAFE = g.DISC_RADIUS - 1e-3  # m: the world guarantees at least this clearance after a step


def assert_same(a: Observation, b: Observation) -> None:
    """Bit-for-bit equality of two observations."""
    assert (a.step, a.time, a.colour) == (b.step, b.time, b.colour)
    for name in ("position", "rgb", "ranges", "true_position"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def endless(exp: int, **kw) -> WorldParams:
    """Params for a trial that never ends by itself (for long physics runs)."""
    return WorldParams(exp=exp, trial_steps=100_000, stop_after_red=0, **kw)


# ----------------------------------------------------------------------------- determinism
@pytest.mark.parametrize("exp", [2, 3])
def test_same_seed_gives_identical_observations_every_step(exp):
    commands = np.random.default_rng(123).uniform(-2.0, 2.0, (60, 2))  # m/s, some over max
    worlds = [TMazeWorld(WorldParams(exp=exp, range_noise=0.01, stop_after_red=0))
              for _ in range(2)]
    firsts = [w.reset(seed=7) for w in worlds]
    assert_same(*firsts)
    assert worlds[0].goal_side == worlds[1].goal_side
    assert worlds[0].obstacle_rect == worlds[1].obstacle_rect
    for command in commands[: worlds[0].params.steps]:
        assert_same(worlds[0].step(command), worlds[1].step(command))


def test_reset_after_a_trial_matches_a_fresh_world():
    used = TMazeWorld(WorldParams(exp=3))
    used.reset(seed=1)
    for _ in range(20):
        used.step((1.5, 1.5))  # into the top-right corner: leaves contacts behind
    fresh = TMazeWorld(WorldParams(exp=3))
    assert_same(used.reset(seed=5), fresh.reset(seed=5))
    for _ in range(10):
        assert_same(used.step((0.2, 0.7)), fresh.step((0.2, 0.7)))


def test_different_seeds_give_different_noise():
    a, b = TMazeWorld(), TMazeWorld()
    oa, ob = a.reset(seed=1, goal_side="left"), b.reset(seed=2, goal_side="left")
    np.testing.assert_array_equal(oa.true_position, ob.true_position)
    assert not np.array_equal(oa.position, ob.position)
    assert not np.array_equal(a.step((0.5, 0.5)).position, b.step((0.5, 0.5)).position)


def test_goal_override_keeps_the_rest_of_the_trial():
    """The random draws happen whether or not they are overridden: same noise either way."""
    a, b = TMazeWorld(WorldParams(exp=3)), TMazeWorld(WorldParams(exp=3))
    oa, ob = a.reset(seed=3, goal_side="left"), b.reset(seed=3, goal_side="right")
    np.testing.assert_array_equal(oa.position, ob.position)
    assert a.obstacle_rect == b.obstacle_rect


def test_random_goal_side_and_obstacle_use_both_options():
    world = TMazeWorld(WorldParams(exp=3, obstacle="random"))
    sides, present, obstacle_sides = set(), set(), set()
    for seed in range(40):
        world.reset(seed=seed)
        sides.add(world.goal_side)
        present.add(world.obstacle_rect is not None)
        if world.obstacle_rect is not None:
            obstacle_sides.add(world.obstacle_rect.x0 < g.STEM_X)
    assert sides == {"left", "right"} and present == {True, False}
    assert obstacle_sides == {True, False}


def test_trial_seed_is_deterministic_and_distinct():
    seeds = [trial_seed(11, i) for i in range(100)]
    assert seeds == [trial_seed(11, i) for i in range(100)]
    assert len(set(seeds)) == 100 and trial_seed(12, 0) != trial_seed(11, 0)
    assert all(0 <= s < 2**32 for s in seeds)


# ----------------------------------------------------------------------------- physics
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


# ----------------------------------------------------------------------------- commands
@pytest.mark.parametrize("bad", [(math.nan, 0.0), (0.0, math.inf), (-math.inf, 1.0)])
def test_non_finite_velocity_raises_and_leaves_the_world_unchanged(bad):
    world, twin = TMazeWorld(), TMazeWorld()
    world.reset(seed=9)
    twin.reset(seed=9)
    world.step((0.4, 0.4))
    twin.step((0.4, 0.4))
    before = (world.step_index, world.true_position.copy(), world.red_streak, world.cs_seen)
    with pytest.raises(ValueError, match="finite"):
        world.step(bad)
    assert (world.step_index, world.red_streak, world.cs_seen) == (before[0], *before[2:])
    np.testing.assert_array_equal(world.true_position, before[1])
    assert_same(world.step((0.1, 0.2)), twin.step((0.1, 0.2)))  # noise stream untouched


def test_malformed_velocity_and_misuse_raise():
    world = TMazeWorld()
    with pytest.raises(RuntimeError, match="reset"):
        world.step((0.0, 0.0))
    world.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        world.step((1.0, 2.0, 3.0))


# ----------------------------------------------------------------------------- colours
@pytest.mark.parametrize(("goal", "left", "right", "bottom"),
                         [("left", "red", "white", "blue"), ("right", "white", "red", "green")])
def test_floor_colours_per_goal_side(goal, left, right, bottom):
    assert g.floor_colour(0.25, 2.5, goal) == left
    assert g.floor_colour(0.5, 2.0, goal) == left  # boundaries belong to the end
    assert g.floor_colour(2.75, 2.9, goal) == right
    assert g.floor_colour(1.5, 0.25, goal) == bottom
    assert g.floor_colour(1.5, 0.5, goal) == bottom
    for x, y in [g.START, (0.51, 2.5), (2.49, 2.5), (1.5, 0.51), (1.5, 2.5)]:
        assert g.floor_colour(x, y, goal) == "white"
    with pytest.raises(ValueError):
        g.floor_colour(1.5, 1.5, "up")


def test_overlap_sensing_reads_an_end_the_disc_overlaps_centre_sensing_only_under_it():
    assert g.sensed_colour(1.5, 0.59, "left", g.DISC_RADIUS) == "blue"  # rim over the CS
    assert g.sensed_colour(1.5, 0.61, "left", g.DISC_RADIUS) == "white"
    assert g.sensed_colour(0.59, 2.5, "left", g.DISC_RADIUS) == "red"
    assert g.sensed_colour(0.59, 2.5, "left") == "white" == g.floor_colour(0.59, 2.5, "left")
    for x, y in [(0.25, 2.5), (0.5, 2.0), (2.75, 2.9), (1.5, 0.5), g.START, (1.5, 0.51)]:
        for goal in g.GOAL_SIDES:
            assert g.sensed_colour(x, y, goal) == g.floor_colour(x, y, goal)
    worlds = {mode: TMazeWorld(endless(2, colour_sensing=mode)) for mode in ("overlap", "centre")}
    seen = {}
    for mode, world in worlds.items():
        world.reset(seed=0, goal_side="left")
        world.step((0.0, -1.0))  # to (1.5, 1.0)
        world.step((0.0, -0.82))  # to (1.5, 0.59): the disc's rim is over the CS
        seen[mode] = (world.observation.colour, world.cs_seen)
    assert seen == {"overlap": ("blue", True), "centre": ("white", False)}


def drive_to(world: TMazeWorld, target: tuple[float, float], steps: int) -> list[Observation]:
    """A noise-free P controller (on the true position) toward `target`."""
    out = []
    for _ in range(steps):
        if world.done:
            break
        out.append(world.step(0.85 * (np.array(target) - world.true_position)
                              / world.params.interval_s))
    return out


@pytest.mark.parametrize("goal", ["left", "right"])
def test_cs_then_goal_ends_the_trial_on_red(goal):
    world = TMazeWorld(WorldParams(exp=2))
    first = world.reset(seed=0, goal_side=goal)
    assert first.colour == "white" and not world.cs_seen
    cs = drive_to(world, g.CS_POINT, 6)[-1]
    assert cs.colour == {"left": "blue", "right": "green"}[goal] and world.cs_seen
    np.testing.assert_array_equal(cs.rgb, g.COLOUR_RGB[cs.colour])
    drive_to(world, g.JUNCTION, 6)
    end = g.LEFT_GOAL if goal == "left" else g.RIGHT_GOAL
    seen = drive_to(world, end, 20)
    reds = [o.step for o in seen if o.colour == "red"]
    assert world.done and world.success and world.red_streak == 3
    assert world.step_index == reds[0] + 2 < world.params.steps  # stopped early on red
    with pytest.raises(RuntimeError, match="done"):
        world.step((0.0, 0.0))


def test_wrong_end_runs_to_the_step_limit_without_success():
    world = TMazeWorld(WorldParams(exp=2, trial_steps=12))
    world.reset(seed=0, goal_side="left")
    drive_to(world, g.JUNCTION, 4)
    seen = drive_to(world, g.RIGHT_GOAL, 20)
    assert seen[-1].colour == "white" and seen[-1].step == 12
    assert world.done and not world.success and not world.cs_seen
    assert seen[-1].time == pytest.approx(12 * 0.5)


def test_stop_after_red_zero_never_stops_early():
    world = TMazeWorld(WorldParams(exp=2, stop_after_red=0))
    world.reset(seed=0, goal_side="left")
    drive_to(world, g.JUNCTION, 4)
    drive_to(world, g.LEFT_GOAL, 30)
    assert world.step_index == 25 and world.red_streak > 3 and world.success


# ----------------------------------------------------------------------------- sensors
def ranges_at(world: TMazeWorld, x: float, y: float) -> np.ndarray:
    world.body.position = (x, y)  # test-only teleport, to probe the sensor
    return world.true_ranges()


def test_range_sensors_at_known_positions():
    world = TMazeWorld(WorldParams(exp=3, obstacle="off"))
    first = world.reset(seed=0)
    np.testing.assert_allclose(first.ranges, [0.7] * 4)  # walls 0.5·√2 ≈ 0.707 away: clipped
    cases = {  # (x, y): NE, NW, SW, SE
        (1.2, 1.5): (0.7, 0.2 * ROOT2, 0.2 * ROOT2, 0.7),
        (0.3, 2.6): (0.4 * ROOT2, 0.3 * ROOT2, 0.3 * ROOT2, 0.7),
        (1.5, 0.3): (0.7, 0.7, 0.3 * ROOT2, 0.3 * ROOT2),
        (2.75, 2.75): (0.25 * ROOT2, 0.25 * ROOT2, 0.7, 0.25 * ROOT2),
        (1.1, 2.2): (0.7, 0.7, 0.2 * ROOT2, 0.7),  # SW passes the block's corner, hits its top
    }
    for (x, y), expected in cases.items():
        np.testing.assert_allclose(ranges_at(world, x, y), expected, atol=1e-9,
                                   err_msg=str((x, y)))


def test_range_sensors_see_the_obstacle_and_not_the_disc():
    world = TMazeWorld(WorldParams(exp=3))
    world.reset(seed=0, obstacle=g.obstacle_rect(0.9))  # [0.9, 1.4] × [2.5, 3]
    np.testing.assert_allclose(ranges_at(world, 1.5, 2.2), (0.7, 0.3 * ROOT2, 0.7, 0.7),
                               atol=1e-9)
    np.testing.assert_allclose(ranges_at(world, 0.6, 2.3), (0.3 * ROOT2, 0.7, 0.3 * ROOT2,
                                                            0.3 * ROOT2), atol=1e-9)
    world.reset(seed=0, obstacle=False)
    np.testing.assert_allclose(ranges_at(world, 1.5, 2.2), (0.7,) * 4, atol=1e-9)
    np.testing.assert_allclose(ranges_at(world, 0.6, 2.3)[0], 0.7, atol=1e-9)


def test_obstacle_is_never_in_sensor_range_of_the_start():
    world = TMazeWorld(WorldParams(exp=3))
    for seed in range(30):
        obs = world.reset(seed=seed)
        rect = world.obstacle_rect
        assert rect is not None
        assert rect.width == pytest.approx(g.OBSTACLE_SIZE) == rect.height
        assert rect.y1 == g.MAZE_SIZE and any(lo <= rect.x0 <= hi
                                              for lo, hi in g.OBSTACLE_X0_RANGES)
        np.testing.assert_array_equal(obs.ranges, [0.7] * 4)


def test_range_noise_is_applied_and_clipped():
    world = TMazeWorld(WorldParams(exp=3, range_noise=0.05))
    readings = np.array([world.reset(seed=s).ranges for s in range(50)])
    assert readings.max() <= g.RANGE_MAX and readings.min() >= 0.0
    assert np.any(readings < g.RANGE_MAX - 1e-3)  # noise pulled some below the clip


def test_position_noise_levels_still_and_moving():
    world = TMazeWorld(endless(2))
    world.reset(seed=0)
    still = np.array([world.step((0.0, 0.0)).position - world.true_position
                      for _ in range(400)])
    moving = []
    for k in range(400):
        obs = world.step((0.0, 0.4 if k % 2 else -0.4))  # 0.2 m up and down
        moving.append(obs.position - obs.true_position)
    assert np.std(still) == pytest.approx(0.005, rel=0.15)
    assert np.std(moving) == pytest.approx(0.01, rel=0.15)


# ----------------------------------------------------------------------------- geometry
def test_free_space_shrinks_the_union_not_each_corridor():
    r = g.DISC_RADIUS
    assert g.in_free_space(1.05, 2.05, r - 0.03)  # beside the corner of the stem's mouth
    assert g.in_free_space(*g.START, r) and not g.in_free_space(0.5, 1.0)
    assert not g.in_free_space(0.05, 2.5, r) and not g.in_free_space(3.1, 2.5)
    assert g.in_free_space(1.0, 2.0) and not g.in_free_space(1.0 - 0.01, 2.0 - 0.01)
    rect = g.obstacle_rect(0.6)
    assert not g.in_free_space(0.85, 2.45, r, rect) and g.in_free_space(0.85, 2.45, r)
    assert g.distance_to_free_space(*g.START) == 0.0
    assert g.distance_to_free_space(0.5, 1.0) == pytest.approx(0.5)
    assert g.distance_to_free_space(-1.0, 3.0) == pytest.approx(1.0)


def test_world_reports_its_static_boxes():
    world = TMazeWorld(WorldParams(exp=3))
    world.reset(seed=0)
    walls = world.wall_rects()
    assert g.LEFT_BLOCK in walls and g.RIGHT_BLOCK in walls
    assert world.static_rects() == (*walls, world.obstacle_rect)
    colours = {colour for _, colour in world.floor_regions()}
    assert "red" in colours and "white" in colours


# ----------------------------------------------------------------------------- parameters
def test_params_defaults_per_experiment():
    p2, p3 = WorldParams(exp=2), WorldParams(exp=3)
    assert (p2.interval_s, p2.steps, p2.obstacle_mode) == (0.5, 25, "off")
    assert (p3.interval_s, p3.steps, p3.obstacle_mode) == (0.2, 60, "on")
    assert dataclasses.replace(p2, exp=3).interval_s == 0.2  # derived, not frozen in
    assert WorldParams(exp=3, interval=0.1, trial_steps=5).steps == 5
    assert p3.speed_limit == pytest.approx(1.5 * 0.2 / 0.2)
    assert WorldParams(max_speed=0.3).speed_limit == 0.3


@pytest.mark.parametrize("kwargs", [
    {"exp": 1}, {"interval": 0.0}, {"interval": -1.0}, {"interval": math.nan},
    {"trial_steps": 0}, {"noise_moving": -0.1}, {"noise_still": math.inf},
    {"range_noise": -1e-3}, {"max_speed": 0.0}, {"substeps": 0}, {"stop_after_red": -1},
    {"goal_side": "up"}, {"obstacle": "maybe"}, {"exp": 2, "obstacle": "on"},
    {"max_speed": 100.0},  # one substep would carry the disc 2.5 m
])
def test_bad_params_raise_value_error(kwargs):
    with pytest.raises(ValueError):
        WorldParams(**kwargs)


def test_bad_reset_overrides_raise_value_error():
    with pytest.raises(ValueError):
        TMazeWorld().reset(seed=0, obstacle=True)  # Exp. 2
    with pytest.raises(ValueError):
        TMazeWorld(WorldParams(exp=3)).reset(seed=0, goal_side="up")
    with pytest.raises(ValueError):
        TMazeWorld(WorldParams(exp=3)).reset(seed=0, obstacle=g.Rect(1.3, 1.3, 1.8, 1.8))


def test_core_modules_do_not_import_rclpy():
    code = ("import sys, maze_sim.world, maze_sim.teacher, maze_sim.discrete_env; "
            "assert 'rclpy' not in sys.modules, 'rclpy imported'")
    subprocess.run([sys.executable, "-c", code], cwd=REPO, check=True)
