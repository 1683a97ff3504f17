"""The scripted teacher (`maze_sim.teacher`) driving the world through the reference P
controller: every pattern reaches its end, CS patterns see the CS, and Exp. 3 gets past the
obstacle wherever it is."""

from __future__ import annotations

import numpy as np
import pytest

from maze_sim import geometry as g
from maze_sim.teacher import PATTERNS, STRIDE, Teacher, obstacle_in_sight
from maze_sim.world import Observation, TMazeWorld
from maze_sim.world_params import WorldParams

KP = 0.85  # the reference controller's gain


def run_trial(exp: int, pattern: str, goal: str, seed: int = 0,
              obstacle: bool | g.Rect | None = None) -> tuple[TMazeWorld, list[Observation],
                                                              list[np.ndarray]]:
    """One trial: teacher waypoint → v = Kp (w − p) / Δt → world, until done."""
    world = TMazeWorld(WorldParams(exp=exp))
    obs = world.reset(seed=seed, goal_side=goal, obstacle=obstacle)
    teacher = Teacher(pattern, exp)
    seen, waypoints = [obs], []
    while not world.done:
        waypoint = teacher.waypoint(obs.position, obs.ranges)
        waypoints.append(waypoint)
        obs = world.step(KP * (waypoint - obs.position) / world.params.interval_s)
        seen.append(obs)
    return world, seen, waypoints


def check_trial(world: TMazeWorld, seen: list[Observation], pattern: str, goal: str) -> None:
    end = pattern.removeprefix("cs-")
    colours = [o.colour for o in seen]
    assert world.cs_seen == pattern.startswith("cs-")
    if pattern.startswith("cs-"):
        assert {"left": "blue", "right": "green"}[goal] in colours
    if end == goal:
        assert world.success and world.step_index < world.params.steps  # stopped early on red
    else:
        assert not world.success and world.step_index == world.params.steps
        assert "red" not in colours
    final = np.array(g.LEFT_GOAL if end == "left" else g.RIGHT_GOAL)
    if end != goal:  # ran to the step limit: it holds in the middle of the end
        assert np.hypot(*(seen[-1].true_position - final)) < 0.06
    for obs in seen:
        assert g.in_free_space(*obs.true_position, g.DISC_RADIUS - 1e-3, world.obstacle_rect)


@pytest.mark.parametrize("goal", ["left", "right"])
@pytest.mark.parametrize("pattern", PATTERNS)
def test_exp2_every_pattern_reaches_its_end_within_25_steps(pattern, goal):
    for seed in range(3):
        world, seen, _ = run_trial(2, pattern, goal, seed)
        check_trial(world, seen, pattern, goal)


def test_exp2_trajectories_look_like_the_reference_data():
    """First sample one move from START; ends at x ≈ 0.25 / 2.75, y ≈ 2.5; CS at y ≈ 0.3."""
    _, seen, _ = run_trial(2, "cs-left", "left")
    xy = np.array([o.position for o in seen])
    # one stride: 0.85 × 0.28 m, the authors' median Exp. 2 step being 0.234 m
    assert 0.2 < np.hypot(*(xy[1] - g.START)) < 0.27
    assert xy[:, 1].min() == pytest.approx(0.3, abs=0.06)
    assert np.all(np.abs(xy[xy[:, 1] < 2.0, 0] - g.STEM_X) < 0.05)  # on the stem's centre line
    _, seen, _ = run_trial(2, "right", "left")  # runs all 25 steps, holding at the end
    tail = np.array([o.position for o in seen[-10:]])
    np.testing.assert_allclose(tail.mean(axis=0), g.RIGHT_GOAL, atol=0.035)  # hold radius


@pytest.mark.parametrize("goal", ["left", "right"])
@pytest.mark.parametrize("pattern", PATTERNS)
def test_exp3_every_pattern_gets_past_the_obstacle_within_60_steps(pattern, goal):
    placements = [None, 0.6, 0.9, 1.6, 1.9]  # no obstacle, and the extremes of both ranges
    for k, x0 in enumerate(placements):
        obstacle = False if x0 is None else g.obstacle_rect(x0)
        world, seen, _ = run_trial(3, pattern, goal, seed=k, obstacle=obstacle)
        check_trial(world, seen, pattern, goal)
        if x0 is not None:  # it went under the obstacle, not into it
            rect = world.obstacle_rect
            for obs in seen:
                assert g.wall_clearance(*obs.true_position, rect) >= g.DISC_RADIUS + 0.02


def test_exp3_random_obstacles_over_many_seeds():
    for seed in range(12):
        pattern, goal = PATTERNS[seed % 4], ("left", "right")[seed // 4 % 2]
        world, seen, _ = run_trial(3, pattern, goal, seed=100 + seed, obstacle=True)
        check_trial(world, seen, pattern, goal)


def test_exp3_dips_and_slows_down_beside_the_obstacle():
    world, seen, waypoints = run_trial(3, "left", "left", obstacle=g.obstacle_rect(0.9))
    rect = world.obstacle_rect
    under = [o for o in seen if rect.x0 <= o.true_position[0] <= rect.x1]
    assert under and all(2.15 < o.true_position[1] < 2.35 for o in under)  # free half: 2.25
    strides = [np.hypot(*(w - o.position)) for o, w in zip(seen, waypoints, strict=False)]
    beside = [s for o, s in zip(seen, strides, strict=False)
              if obstacle_in_sight(o.position, o.ranges)]
    assert beside and max(beside) <= STRIDE[3] / 2 + 1e-9  # half stride beside the obstacle
    assert max(strides) == pytest.approx(STRIDE[3])


def test_waypoints_never_exceed_the_stride_and_are_deterministic():
    for exp in (2, 3):
        _, seen, waypoints = run_trial(exp, "cs-right", "right", seed=5)
        stride = Teacher("cs-right", exp).max_step
        again = Teacher("cs-right", exp)
        for obs, waypoint in zip(seen, waypoints, strict=False):
            assert np.hypot(*(waypoint - obs.position)) <= stride + 1e-12
            np.testing.assert_array_equal(again.waypoint(obs.position, obs.ranges), waypoint)


def test_teacher_holds_at_the_last_vertex_and_resets():
    teacher = Teacher("left", 2)
    position = np.array(g.START)
    for _ in range(12):  # perfect tracking: the disc lands on every waypoint
        position = teacher.waypoint(position)
    assert teacher.at_last_vertex
    np.testing.assert_allclose(position, g.LEFT_GOAL)
    near_end = np.array(g.LEFT_GOAL) + 0.01
    np.testing.assert_array_equal(teacher.waypoint(near_end), near_end)  # holds still
    farther = np.array(g.LEFT_GOAL) + 0.05
    np.testing.assert_allclose(teacher.waypoint(farther), g.LEFT_GOAL)  # steps back in
    teacher.reset()
    assert teacher.index == 0
    np.testing.assert_allclose(teacher.waypoint(np.array(g.START)), (1.5, 1.5 + STRIDE[2]))


def test_a_rejoining_teacher_goes_on_along_its_path():
    teacher = Teacher("cs-left", 2)
    teacher.rejoin(np.array([1.5, 1.0]))  # in the stem: the CS may not have been seen yet
    assert teacher.index == 0 and teacher.waypoint(np.array([1.5, 1.0]))[1] < 1.0
    teacher.rejoin(np.array([1.0, g.BAR_Y]))  # in the bar, left of the junction
    assert teacher.at_last_vertex
    np.testing.assert_allclose(teacher.waypoint(np.array([1.0, g.BAR_Y])),
                               (1.0 - STRIDE[2], g.BAR_Y))
    teacher = Teacher("right", 2)
    teacher.rejoin(np.array([1.5, 2.0]))  # up the stem: on to the junction, then right
    assert teacher.index == 0
    teacher.rejoin(np.array([2.2, g.BAR_Y]))
    assert teacher.at_last_vertex


def test_bad_arguments_raise_value_error():
    with pytest.raises(ValueError, match="pattern"):
        Teacher("up", 2)
    with pytest.raises(ValueError):
        Teacher("left", 1)
    with pytest.raises(ValueError):
        Teacher("left", 2, max_step=0.0)
    with pytest.raises(ValueError, match="cs_hold"):
        Teacher("cs-left", 3, cs_hold=-1)


@pytest.mark.parametrize("exp", [2, 3])
def test_a_cs_hold_stands_that_many_more_steps_on_the_cs(exp):
    """cs_hold = k: the CS patterns sense the CS colour k more times, then go on as before
    (the other patterns are unchanged)."""
    from efe_glean_ros.rollout.collect import run_teacher_trial

    def cs_rows(rows: np.ndarray) -> int:
        if exp == 2:  # one-hot blue, green, red, white
            return int((rows[:, 2:6].argmax(1) < 2).sum())
        r, gr, b = rows[:, 2], rows[:, 3], rows[:, 4]  # RGB: blue or green, not white
        return int(((r < 0.5) & ((gr > 0.5) != (b > 0.5))).sum())

    base, _ = run_teacher_trial(exp, "cs-right", "left", seed=4, obstacle=False)
    held, _ = run_teacher_trial(exp, "cs-right", "left", seed=4, obstacle=False, cs_hold=4)
    assert cs_rows(held) == cs_rows(base) + 4
    straight = [run_teacher_trial(exp, "left", "left", seed=4, obstacle=False, cs_hold=h)[0]
                for h in (0, 4)]
    np.testing.assert_array_equal(straight[0], straight[1])
