"""When a maze trial reads the CS, when the CS leaves its past window and when it takes
its side, from its recorded steps (the summary's timeline and per-trial records, Table 4).

Per trial (index k: world step k):

- `cs_step`: the first step whose sensed colour (`colours`; else the floor under the
  recorded position) is the CS's blue or green;
- `cs_leaves_window`: the first step whose past window of τ_p steps no longer holds a step
  that sensed the CS (None with the whole trial as the window, or no CS seen): with START
  as model step 0 the window at step j holds steps j − τ_p + 1 … j;
- `side_step`: the step of its last crossing of the stem's centre line, after which it
  stays on one side, the side of the arm it ends in;
- `last_side_change`: the last step at which the side of the chosen plan's end
  (`plan_ends`) differs from the step before's (0 if it never changes);
- `obstacle_contacts`: the steps that end with the disc touching the obstacle.

They tell which past windows a trial's outcome can depend on. Error regression over the
last τ_p steps sees the whole past until step τ_p, so two runs that differ only in τ_p are
the same computation until then; if every trial has taken its side by that step, the
window cannot change which arm it takes.
"""

from __future__ import annotations

import statistics
from collections.abc import Mapping, Sequence

from maze_sim.geometry import CS_COLOURS, STEM_X, floor_colour


def sensed(trial: Mapping) -> list[str]:
    """The colour sensed at each step: recorded, or the floor under the recorded position."""
    if "colours" in trial:
        return list(trial["colours"])
    return [floor_colour(x, y, trial["goal_side"]) for x, y in trial["positions"]]


def cs_steps(trial: Mapping) -> list[int]:
    """Every step that sensed the CS, blue or green (in a world whose cue may name the other
    side, either colour is the CS's)."""
    cs = set(CS_COLOURS.values())
    return [step for step, colour in enumerate(sensed(trial)) if colour in cs]


def cs_step(trial: Mapping) -> int | None:
    """The first step that sensed the CS; None if it never did."""
    steps = cs_steps(trial)
    return steps[0] if steps else None


def cs_leaves_window(trial: Mapping, past_window: int | None) -> int | None:
    """The first step whose window of `past_window` steps holds no CS step (module
    docstring); None for the whole trial as the window or a trial that never sensed it."""
    steps = cs_steps(trial)
    if not past_window or not steps:
        return None
    return steps[-1] + past_window


def last_side_change(plan_ends: Sequence[Sequence[float] | None]) -> int:
    """The last step whose chosen plan ends on the other side of the stem's centre line
    than the step before's plan (0 if the side never changes)."""
    last, before = 0, None
    for step, end in enumerate(plan_ends):
        if end is None:
            continue
        side = end[0] > STEM_X
        if before is not None and side != before:
            last = step
        before = side
    return last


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


def per_trial(trial: Mapping, past_window: int | None) -> dict:
    """One trial's record: the steps of the module docstring."""
    return {"trial_index": trial["trial_index"], "cs_step": cs_step(trial),
            "cs_leaves_window": cs_leaves_window(trial, past_window),
            "side_step": side_step(trial["positions"]),
            "last_side_change": (last_side_change(trial["plan_ends"])
                                 if "plan_ends" in trial else None),
            "obstacle_contacts": trial.get("obstacle_contacts")}


def timeline(trials: Sequence[Mapping], past_window: int | None = None) -> dict:
    """The per-trial records, and for each step the trials it counts with the median, min
    and max (over the trials where it is defined)."""
    records = [per_trial(t, past_window) for t in trials]
    spans = {key: _spread([r[key] for r in records if r[key] is not None])
             for key in ("cs_step", "cs_leaves_window", "side_step", "last_side_change",
                         "obstacle_contacts")}
    return {**spans, "trials": records}


def timeline_markdown(spans: Mapping) -> list[str]:
    """summary.md's timeline line."""
    def one(span: Mapping) -> str:
        if not span["trials"]:
            return "none"
        n = span["trials"]
        return (f"{span['median']:g} (median; {span['min']}–{span['max']}, {n} "
                f"trial{'s' if n != 1 else ''})")

    lines = [f"Timeline (world steps): the CS first sensed at {one(spans['cs_step'])}; the "
             f"last crossing of the stem's centre line at {one(spans['side_step'])}."]
    for key, what in (("cs_leaves_window", "the CS leaves the past window"),
                      ("last_side_change", "the chosen plan last changes side"),
                      ("obstacle_contacts", "steps touching the obstacle")):
        if spans.get(key, {}).get("trials"):
            lines.append(f"{what}: {one(spans[key])}.")
    return lines + [""]
