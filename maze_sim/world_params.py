"""The settings of the continuous T-maze (Exp. 2 and 3) and the seeds of its trials.

`WorldParams` holds every knob of the world (experiment, interval, noise, contact and colour
models, goal and obstacle choices) and checks them when made; the per-experiment constants
it derives its defaults from, and the choice lists the simulator node and the command line
offer, live beside it. `trial_seed` gives each trial of a run its own random stream. They
sit apart from the world itself so that callers which only configure or seed trials
(option parsers, nodes, experiment workers) need not read the physics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from maze_sim import geometry as g
from maze_sim.worlds import WORLD_NAMES, WORLDS, WorldVariant

EXPERIMENTS = (2, 3)
INTERVAL_S = {2: 0.5, 3: 0.2}  # s of sim time per step (paper, Section 4)
TRIAL_STEPS = {2: 25, 3: 60}  # steps per trial (paper; also the training sequence lengths)
MAX_STEP = {2: 0.5, 3: 0.2}  # m per interval: the teacher's / controller's stride cap
SPEED_SAFETY = 1.5  # dimensionless: the speed limit's head-room over the stride cap
MAX_SUBSTEP_TRAVEL = 0.05  # m, half the disc radius: no substep may carry it past a wall
GOAL_CHOICES = ("left", "right", "random")
CONTACT_CHOICES = ("stop", "slide")  # how a move meets a wall (`WorldParams.contact`)
COLOUR_SENSING_CHOICES = ("overlap", "centre")  # where colour is read (`colour_sensing`)
OBSTACLE_CHOICES = ("on", "off", "random")
# The words the simulator node and `efe-glean trial` take for the obstacle. (Not on/off: ROS
# parameter values are parsed as YAML, in which on/off/yes/no are booleans, so
# `obstacle:=off` would arrive as false.)
OBSTACLE_WORDS = {"default": None, "present": "on", "absent": "off", "random": "random"}


def trial_seed(run_seed: int, trial_index: int) -> int:
    """The seed of trial `trial_index` of a run: independent streams per trial, in 32 bits."""
    return int(np.random.SeedSequence([int(run_seed), int(trial_index)]).generate_state(1)[0])


@dataclass
class WorldParams:
    """Settings of the continuous T-maze; `None` means "the experiment's value" (a property).

    Derived values are properties, so `dataclasses.replace(params, exp=3)` re-derives them.
    """

    exp: int = 2  # 2: one-hot colour; 3: RGB, range sensors, obstacle
    interval: float | None = None  # s per step override; None → 0.5 (Exp. 2) / 0.2 (Exp. 3)
    trial_steps: int | None = None  # steps per trial override; None → 25 / 60 (or the world's)
    noise_moving: float = 0.01  # m, position-noise sigma while moving (paper)
    noise_still: float = 0.005  # m, position-noise sigma while stationary (paper)
    range_noise: float = 0.0  # m, range-sensor noise sigma (the paper's beams are exact)
    max_speed: float | None = None  # m/s override of the speed limit; None → derived
    substeps: int = 20  # pymunk steps per interval (contact stability; travel ≤ 0.05 m each)
    stop_after_red: int = 3  # end a trial after this many consecutive steps on red; 0: never
    goal_side: str = "random"  # 'left' | 'right' | 'random' (fair coin per trial)
    obstacle: str | None = None  # 'on' | 'off' | 'random'; None → 'on' in Exp. 3, 'off' in 2
    contact: str = "stop"  # 'stop': a move that would hit a wall or the obstacle ends at its
    # last collision-free point (the authors' maze); 'slide': pymunk resolves the contact and
    # the disc slides along the wall
    colour_sensing: str = "overlap"  # 'overlap': the colour of any coloured end the disc
    # overlaps (the authors' maze); 'centre': the floor under the disc's centre
    world: str = "paper"  # a named world (`worlds.WORLDS`): the paper's maze or a variant

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ValueError naming the first bad setting."""
        if self.exp not in EXPERIMENTS:
            raise ValueError(f"exp must be one of {EXPERIMENTS}, got {self.exp!r}")
        if self.interval is not None and not (math.isfinite(self.interval) and self.interval > 0):
            raise ValueError(f"interval must be a positive number of seconds, got {self.interval}")
        if self.trial_steps is not None and not (
            isinstance(self.trial_steps, int) and self.trial_steps >= 1
        ):
            raise ValueError(f"trial_steps must be an int >= 1, got {self.trial_steps!r}")
        for name in ("noise_moving", "noise_still", "range_noise"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite sigma >= 0 m, got {value}")
        if self.max_speed is not None and not (
            math.isfinite(self.max_speed) and self.max_speed > 0
        ):
            raise ValueError(f"max_speed must be a positive speed in m/s, got {self.max_speed}")
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise ValueError(f"substeps must be an int >= 1, got {self.substeps!r}")
        if not (isinstance(self.stop_after_red, int) and self.stop_after_red >= 0):
            raise ValueError(f"stop_after_red must be an int >= 0, got {self.stop_after_red!r}")
        if self.goal_side not in GOAL_CHOICES:
            raise ValueError(f"goal_side must be one of {GOAL_CHOICES}, got {self.goal_side!r}")
        if self.obstacle is not None and self.obstacle not in OBSTACLE_CHOICES:
            raise ValueError(
                f"obstacle must be one of {OBSTACLE_CHOICES} or None, got {self.obstacle!r}")
        if self.contact not in CONTACT_CHOICES:
            raise ValueError(f"contact must be one of {CONTACT_CHOICES}, got {self.contact!r}")
        if self.colour_sensing not in COLOUR_SENSING_CHOICES:
            raise ValueError(f"colour_sensing must be one of {COLOUR_SENSING_CHOICES}, got "
                             f"{self.colour_sensing!r}")
        if self.world not in WORLDS:
            raise ValueError(f"world must be one of {WORLD_NAMES}, got {self.world!r}")
        if self.exp == 2 and self.obstacle_mode != "off":
            raise ValueError(f"Exp. 2 has no obstacle; obstacle must be 'off', got "
                             f"{self.obstacle!r}")
        travel = self.speed_limit * self.interval_s / self.substeps
        if travel > MAX_SUBSTEP_TRAVEL:
            raise ValueError(
                f"one substep may carry the disc {travel:.3g} m (speed limit "
                f"{self.speed_limit:.3g} m/s × {self.interval_s:.3g} s / {self.substeps} "
                f"substeps) > {MAX_SUBSTEP_TRAVEL} m; raise substeps or lower max_speed")

    @property
    def interval_s(self) -> float:
        """Seconds of sim time per step."""
        return INTERVAL_S[self.exp] if self.interval is None else float(self.interval)

    @property
    def steps(self) -> int:
        """Steps per trial (the observation of step `steps` is the trial's last)."""
        if self.trial_steps is not None:
            return self.trial_steps
        return self.variant.trial_steps.get(self.exp, TRIAL_STEPS[self.exp])

    @property
    def max_step(self) -> float:
        """The stride cap in m per interval that the teacher and controller respect."""
        return MAX_STEP[self.exp]

    @property
    def speed_limit(self) -> float:
        """m/s; faster commands are scaled down to this (head-room over the stride cap)."""
        if self.max_speed is not None:
            return float(self.max_speed)
        return SPEED_SAFETY * self.max_step / self.interval_s

    @property
    def substep_s(self) -> float:
        """The constant dt, in s, given to every `Space.step`."""
        return self.interval_s / self.substeps

    @property
    def colour_reach(self) -> float:
        """m from the disc centre within which a coloured end is sensed."""
        return g.DISC_RADIUS if self.colour_sensing == "overlap" else 0.0

    @property
    def variant(self) -> WorldVariant:
        """What the named world changes of the paper's maze."""
        return WORLDS[self.world]

    @property
    def obstacle_mode(self) -> str:
        """'on', 'off' or 'random', with the experiment's default filled in."""
        if self.obstacle is not None:
            return self.obstacle
        return "on" if self.exp == 3 else "off"
