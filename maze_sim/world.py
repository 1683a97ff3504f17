"""The continuous T-maze of Exp. 2 and 3: a velocity-commanded disc in a pymunk space.

One `step` is one sensor interval: the command (vx, vy) in m/s is held for `interval_s`
seconds, pymunk resolves the contacts with walls and obstacle, and the world answers with an
`Observation` (noisy position, floor colour, four range beams). Everything random (goal side,
obstacle, sensor noise) comes from one generator seeded by `reset(seed)`, so a seed fixes a
trial bit for bit. The settings are `maze_sim.world_params`; the walls and the disc, as
pymunk bodies, are `maze_sim.world_space`.

How a command meets the walls. With `contact` 'stop' (the default, the authors' maze) the
disc moves along the commanded segment and stops at its last collision-free point: it never
slides along a wall or the obstacle. With 'slide' pymunk integrates the velocity against the
walls, and the disc slides along them. Why the sliding steps look the way they do: Chipmunk,
under pymunk, integrates positions *first* in `Space.step`, then finds contacts and solves
velocities. A velocity written to the body just before `Space.step` is therefore integrated
unchecked, and the solver's correction is thrown away by the next write: the disc sinks into
walls. The command is instead applied in the body's `velocity_func`, i.e. in the velocity
phase the contact solver sees, so the solved (wall-respecting) velocity is what moves the
disc. A contact is only found once shapes overlap, so the last substep may leave an overlap
of up to one substep's travel; two closing substeps with a zero command integrate the last
solved velocity and then let the solver push the disc out (`collision_bias = 0` corrects
all of an overlap in one step, down to `collision_slop`). Free motion therefore covers
exactly velocity × interval, and after every step the disc overlaps nothing by more than
`world_space.COLLISION_SLOP`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk

from maze_sim import geometry as g
from maze_sim.world_params import GOAL_CHOICES, OBSTACLE_CHOICES, WorldParams
from maze_sim.world_space import WALL_CATEGORY, build_space, wall_rects

MOVING_THRESHOLD = 1e-3  # m per step: above this true displacement the disc is "moving"
STOP_GAP = 1e-4  # m: a stopped disc halts this far short of the wall it would touch


@dataclass(frozen=True, eq=False)
class Observation:
    """What the disc senses at one step (arrays are read-only)."""

    step: int  # index in the trial; 0 = at START, before any command
    time: float  # s since the trial start: step × interval
    position: np.ndarray  # (2,) m, disc centre plus Gaussian noise
    colour: str  # the sensed floor colour's name (geometry.COLOUR_NAMES; `colour_sensing`)
    rgb: np.ndarray  # (3,) that colour in [0, 1]
    ranges: np.ndarray  # (4,) m in [0, RANGE_MAX]: beams NE, NW, SW, SE from the centre
    true_position: np.ndarray  # (2,) m, noise-free disc centre


class TMazeWorld:
    """One T-maze trial at a time: `reset(seed)`, then `step(velocity)` until `done`."""

    def __init__(self, params: WorldParams | None = None) -> None:
        self.params = params if params is not None else WorldParams()
        self.params.validate()
        self._rng = np.random.default_rng(0)  # replaced by reset(seed)
        self._command = (0.0, 0.0)  # m/s, read by the disc's velocity_func
        self._goal_side = "left"
        self._cue_side = "left"  # the side the CS's colour names this trial
        self._obstacle: g.Rect | None = None
        self._build()
        self._step = 0
        self._cs_seen = False
        self._red_streak = 0
        self._started = False
        self._last: Observation | None = None

    # ----------------------------------------------------------------- physics
    def _build(self) -> None:
        self.space, self.body, self.disc = build_space(self._obstacle, self.maze)
        self.body.velocity_func = self._apply_command
        self._walls_only = pymunk.ShapeFilter(mask=WALL_CATEGORY)  # beams and the disc's
        # sweep see walls and the obstacle, not the disc itself

    def _apply_command(self, body: pymunk.Body, gravity: pymunk.Vec2d, damping: float,
                       dt: float) -> None:
        """Velocity phase of `Space.step`: the disc's velocity is the command, nothing else."""
        body.velocity = self._command

    def _integrate(self, velocity: tuple[float, float]) -> None:
        """Hold `velocity` for one interval: slide (pymunk's contacts) or stop at contact."""
        if self.params.contact == "stop":
            self._move_until_contact(velocity)
        else:
            self._slide(velocity)

    def _move_until_contact(self, velocity: tuple[float, float]) -> None:
        """The authors' move: the disc travels the commanded segment (velocity × interval)
        up to its last collision-free point, found by sweeping the disc along the segment
        through pymunk's space (a segment query as thick as the disc), and stops there."""
        start = self.body.position
        end = start + pymunk.Vec2d(*velocity) * self.params.interval_s
        length = (end - start).length
        if length == 0.0:
            return
        hit = self.space.segment_query_first(start, end, g.DISC_RADIUS, self._walls_only)
        if hit is not None:
            end = start + (end - start) * (max(0.0, hit.alpha * length - STOP_GAP) / length)
        self.body.position = end
        self.space.reindex_shapes_for_body(self.body)

    def _slide(self, velocity: tuple[float, float]) -> None:
        """pymunk integrates the command against the walls (module docstring: the two extra
        steps)."""
        dt = self.params.substep_s
        self._command = velocity
        for _ in range(self.params.substeps):
            self.space.step(dt)
        self._command = (0.0, 0.0)
        self.space.step(dt)  # integrates the last solved command velocity
        self.space.step(dt)  # pushes out any overlap the previous integration made
        self.body.velocity = (0.0, 0.0)

    # ----------------------------------------------------------------- trial control
    def reset(self, seed: int, goal_side: str | None = None,
              obstacle: str | bool | g.Rect | None = None) -> Observation:
        """Start a trial seeded by `seed`; returns the step-0 observation at START.

        `goal_side` ('left'/'right'/'random') and `obstacle` ('on'/'off'/'random', a bool, or
        an explicit `Rect`, e.g. `geometry.obstacle_rect(0.9)` for tests and replays) override
        the params for this trial. The random choices are always drawn, in a fixed order, so
        that an override changes nothing else about the trial (same noise, same goal).
        """
        self.params.validate()  # the params are mutable; catch a bad edit before it bites
        rng = np.random.default_rng(seed)
        goal_draw = g.GOAL_SIDES[int(rng.integers(2))]
        obstacle_draw = bool(rng.integers(2))
        variant = self.params.variant
        placement = g.sample_obstacle(rng, variant.obstacle_x0_ranges, variant.maze)

        goal = self.params.goal_side if goal_side is None else goal_side
        if goal not in GOAL_CHOICES:
            raise ValueError(f"goal_side must be one of {GOAL_CHOICES}, got {goal!r}")
        choice = self.params.obstacle_mode if obstacle is None else obstacle
        if isinstance(choice, g.Rect):
            if not g.in_free_space(*self.maze.start, g.DISC_RADIUS, choice, self.maze):
                raise ValueError(f"obstacle {choice.as_tuple()} overlaps the disc at the start")
            placement, with_obstacle = choice, True
        elif isinstance(choice, bool):
            with_obstacle = choice
        elif choice in OBSTACLE_CHOICES:
            with_obstacle = obstacle_draw if choice == "random" else choice == "on"
        else:
            raise ValueError(
                f"obstacle must be one of {OBSTACLE_CHOICES}, a bool or a Rect, got {choice!r}")
        if self.params.exp == 2 and (with_obstacle or choice == "random"):
            raise ValueError(f"Exp. 2 has no obstacle; got obstacle={choice!r}")

        self._rng = rng
        self._goal_side = goal_draw if goal == "random" else goal
        # drawn only where the cue may mislead, so the paper's trials keep their streams
        agrees = variant.cue_reliability >= 1.0 or rng.random() < variant.cue_reliability
        self._cue_side = variant.cue_side(self._goal_side, agrees)
        self._obstacle = placement if with_obstacle else None
        self._build()  # a fresh space: no contact cache survives from an earlier trial
        self._command = (0.0, 0.0)
        self._step = 0
        self._cs_seen = False
        self._red_streak = 0
        self._started = True
        return self._observe(moved=0.0)

    def step(self, velocity: np.ndarray | tuple[float, float]) -> Observation:
        """Hold `velocity` (vx, vy) in m/s for one interval; returns the new observation.

        Raises ValueError (world unchanged) for a non-finite or mis-shaped command and
        RuntimeError before `reset` or after the trial is done. Faster commands than
        `params.speed_limit` keep their direction at the limit's speed.
        """
        v = np.asarray(velocity, dtype=float)
        if v.shape != (2,):
            raise ValueError(f"velocity must be (vx, vy), got shape {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"velocity must be finite, got {v.tolist()}")
        if not self._started:
            raise RuntimeError("reset(seed) the world before stepping it")
        if self.done:
            raise RuntimeError(f"the trial is done (step {self._step}); reset it first")
        speed = float(np.hypot(v[0], v[1]))
        if speed > self.params.speed_limit:
            v = v * (self.params.speed_limit / speed)
        before = self.true_position
        self._integrate((float(v[0]), float(v[1])))
        self._step += 1
        return self._observe(moved=float(np.hypot(*(self.true_position - before))))

    # ----------------------------------------------------------------- sensing
    def _observe(self, moved: float) -> Observation:
        """Sense at the current true position and update the trial state."""
        true = self.true_position
        sigma = self.params.noise_moving if moved > MOVING_THRESHOLD else self.params.noise_still
        position = true + self._rng.normal(0.0, sigma, 2)
        ranges = self.true_ranges() + self._rng.normal(0.0, self.params.range_noise, 4)
        ranges = np.clip(ranges, 0.0, g.RANGE_MAX)
        colour = g.sensed_colour(true[0], true[1], self._goal_side, self.params.colour_reach,
                                 self._cue_side, self.maze)
        self._cs_seen |= colour in ("blue", "green")
        self._red_streak = self._red_streak + 1 if colour == "red" else 0
        arrays = [position, np.array(g.COLOUR_RGB[colour]), ranges, true]
        for array in arrays:
            array.setflags(write=False)
        self._last = Observation(
            step=self._step, time=self._step * self.params.interval_s, position=arrays[0],
            colour=colour, rgb=arrays[1], ranges=arrays[2], true_position=arrays[3])
        return self._last

    def true_ranges(self) -> np.ndarray:
        """(4,) noise-free beam lengths in m from the disc centre (NE, NW, SW, SE), ≤ RANGE_MAX.

        The beams see walls and obstacle only (a shape filter hides the disc itself).
        """
        x, y = self.body.position
        out = np.full(4, g.RANGE_MAX)
        for k, angle in enumerate(g.RANGE_ANGLES):
            end = (x + g.RANGE_MAX * math.cos(angle), y + g.RANGE_MAX * math.sin(angle))
            hit = self.space.segment_query_first((x, y), end, 0.0, self._walls_only)
            if hit is not None:
                out[k] = hit.alpha * g.RANGE_MAX
        return out

    # ----------------------------------------------------------------- state
    @property
    def maze(self) -> g.Maze:
        """The shape of this world's T (`worlds.WorldVariant.maze`)."""
        return self.params.variant.maze

    @property
    def goal_side(self) -> str:
        """'left' or 'right': where the red end is this trial."""
        return self._goal_side

    @property
    def cue_side(self) -> str:
        """The side the CS's colour names this trial (the goal's in the paper's world)."""
        return self._cue_side

    @property
    def obstacle_rect(self) -> g.Rect | None:
        """The obstacle of this trial, or None."""
        return self._obstacle

    @property
    def step_index(self) -> int:
        """Steps taken in this trial (the index of the latest observation)."""
        return self._step

    @property
    def time(self) -> float:
        """s since the trial start."""
        return self._step * self.params.interval_s

    @property
    def true_position(self) -> np.ndarray:
        """(2,) m, the noise-free disc centre."""
        return np.array(self.body.position, dtype=float)

    @property
    def observation(self) -> Observation | None:
        """The latest observation (None before the first reset)."""
        return self._last

    @property
    def colour(self) -> str:
        """The colour the sensor reads now (`WorldParams.colour_sensing`)."""
        x, y = self.true_position
        return g.sensed_colour(x, y, self._goal_side, self.params.colour_reach, self._cue_side,
                               self.maze)

    @property
    def cs_seen(self) -> bool:
        """True once the colour sensor has read blue or green in this trial (step 0 included)."""
        return self._cs_seen

    @property
    def red_streak(self) -> int:
        """Consecutive observations, up to the latest, on the red floor."""
        return self._red_streak

    @property
    def on_red(self) -> bool:
        return self._red_streak > 0

    @property
    def done(self) -> bool:
        """The trial has run its steps or sat on red for `stop_after_red` steps."""
        if self._step >= self.params.steps:
            return True
        limit = self.params.stop_after_red
        return limit > 0 and self._red_streak >= limit

    @property
    def success(self) -> bool:
        """The trial is done and its final observation is on red."""
        return self.done and self.on_red

    # ----------------------------------------------------------------- drawing
    def wall_rects(self) -> tuple[g.Rect, ...]:
        """The static wall boxes (not the obstacle), as the physics uses them."""
        return wall_rects(self.maze)

    def static_rects(self) -> tuple[g.Rect, ...]:
        """Every static box: walls, then the obstacle if there is one."""
        return wall_rects(self.maze) + (() if self._obstacle is None else (self._obstacle,))

    def floor_regions(self) -> list[tuple[g.Rect, str]]:
        """The coloured ends of this trial as (rectangle, colour name)."""
        return g.floor_regions(self._goal_side, self._cue_side, self.maze)
