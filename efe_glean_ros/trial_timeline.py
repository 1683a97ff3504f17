"""When a maze trial reads the CS and when it takes its side, from its recorded positions
(the summary's timeline, README Table 4).

Two steps of each trial's `positions` (index k: where the agent was at world step k):

- `cs_step`: the first step with the CS (a blue or green floor) under the agent;
- `side_step`: the step of its last crossing of the stem's centre line, after which it
  stays on one side, the side of the arm it ends in.

They tell which past windows a trial's outcome can depend on. Error regression over the
last τ_p steps sees the whole past until step τ_p, so two runs that differ only in τ_p are
the same computation until then; if every trial has taken its side by that step, the
window cannot change which arm it takes.
"""

from __future__ import annotations

import statistics
from collections.abc import Mapping, Sequence

from maze_sim.geometry import CS_COLOURS, STEM_X, floor_colour


def cs_step(positions: Sequence[Sequence[float]], goal_side: str) -> int | None:
    """The first step with the CS under the agent; None if it never stands on it."""
    cs = CS_COLOURS[goal_side]
    for step, (x, y) in enumerate(positions):
        if floor_colour(x, y, goal_side) == cs:
            return step
    return None


def side_step(positions: Sequence[Sequence[float]]) -> int:
    """The step from which the agent stays strictly on one side of the stem's centre line
    (0 if it never crosses it; a step exactly on the line counts as a crossing)."""
    last = 0
    for step in range(1, len(positions)):
        before, now = positions[step - 1][0] - STEM_X, positions[step][0] - STEM_X
        if before * now <= 0:
            last = step
    return last


def _spread(values: Sequence[int]) -> dict:
    return ({"trials": len(values), "median": statistics.median(values), "min": min(values),
             "max": max(values)} if values else {"trials": 0})


def timeline(trials: Sequence[Mapping]) -> dict:
    """{'cs_step': ..., 'side_step': ...}, each the trials it counts with the median, min
    and max step (cs_step over the trials that stood on the CS)."""
    cs = [s for t in trials if (s := cs_step(t["positions"], t["goal_side"])) is not None]
    return {"cs_step": _spread(cs), "side_step": _spread([side_step(t["positions"])
                                                          for t in trials])}


def timeline_markdown(spans: Mapping) -> list[str]:
    """summary.md's timeline line."""
    def one(span: Mapping) -> str:
        if not span["trials"]:
            return "none"
        n = span["trials"]
        return (f"{span['median']:g} (median; {span['min']}–{span['max']}, {n} "
                f"trial{'s' if n != 1 else ''})")

    return [f"Timeline (world steps): the CS first underfoot at {one(spans['cs_step'])}; the "
            f"last crossing of the stem's centre line at {one(spans['side_step'])}.", ""]
