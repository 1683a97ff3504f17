"""Helpers the continuous T-maze tests share: bit-for-bit comparison of observations,
params for a trial that never ends by itself, and a noise-free drive toward a point. They
live here because the determinism, physics, command, colour and sensor tests all use them."""

from __future__ import annotations

import numpy as np

from maze_sim.world import Observation, TMazeWorld
from maze_sim.world_params import WorldParams


def assert_same(a: Observation, b: Observation) -> None:
    """Bit-for-bit equality of two observations."""
    assert (a.step, a.time, a.colour) == (b.step, b.time, b.colour)
    for name in ("position", "rgb", "ranges", "true_position"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def endless(exp: int, **kw) -> WorldParams:
    """Params for a trial that never ends by itself (for long physics runs)."""
    return WorldParams(exp=exp, trial_steps=100_000, stop_after_red=0, **kw)

def drive_to(world: TMazeWorld, target: tuple[float, float], steps: int) -> list[Observation]:
    """A noise-free P controller (on the true position) toward `target`."""
    out = []
    for _ in range(steps):
        if world.done:
            break
        out.append(world.step(0.85 * (np.array(target) - world.true_position)
                              / world.params.interval_s))
    return out
