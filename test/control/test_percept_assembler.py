"""The agent node's percept assembly (no ROS): a step is complete once its position, range
and the colour published after its position have arrived; a restarted simulator's old steps
are dropped by their source time."""

from __future__ import annotations

import numpy as np

from efe_glean_ros.control.percept_assembler import PerceptAssembler


def burst(assembler: PerceptAssembler, stamp: int, source: int, rgb: float) -> None:
    """One simulator step as published: range, position, then colour (source times rising)."""
    assembler.add_range(stamp, source, np.full(4, stamp / 10))
    assembler.add_position(stamp, source + 1, np.array([1.5, stamp / 10]))
    assembler.add_colour(source + 2, np.full(3, rgb))


def test_a_step_pairs_with_the_colour_published_after_its_position() -> None:
    a = PerceptAssembler()
    a.add_range(5, 100, np.zeros(4))
    a.add_position(5, 101, np.array([1.0, 2.0]))
    assert a.latest() is None  # no colour yet
    a.add_colour(99, np.zeros(3))  # published before the position: another step's
    assert a.latest() is None
    a.add_colour(102, np.ones(3))
    stamp, xy, rgb, ranges = a.latest()
    assert stamp == 5 and np.array_equal(xy, [1.0, 2.0]) and np.array_equal(rgb, np.ones(3))


def test_earlier_steps_stay_available_for_a_skipped_step() -> None:
    a = PerceptAssembler()
    for k in range(4):
        burst(a, k, 10 * k, k / 4)
    assert a.latest()[0] == 3
    stamp, _, rgb, ranges = a.at(1)
    assert stamp == 1 and np.array_equal(rgb, np.full(3, 0.25)) and ranges[0] == 0.1
    assert a.at(7) is None


def test_drop_before_forgets_an_old_runs_steps() -> None:
    a = PerceptAssembler()
    for k in range(3):
        burst(a, k, 10 * k, 0.0)  # old run, source times 0 … 22
    burst(a, 0, 1000, 1.0)  # the restarted simulator's step 0, stamp 0 again
    a.drop_before(1000)
    assert a.latest() is None  # its position was dropped with the old one of the same stamp
    burst(a, 0, 1010, 1.0)
    stamp, _, rgb, _ = a.latest()
    assert stamp == 0 and np.array_equal(rgb, np.ones(3)) and a.at(2) is None
    burst(a, 24, 30, 0.0)  # an old run's step, still queued, delivered after the restart
    assert a.latest()[0] == 0 and a.at(24) is None
