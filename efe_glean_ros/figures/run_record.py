"""A recorded run read back as arrays (`read_run`) and the maze drawn under it: what the
report, the paper's figures and the internals figures all start from."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from efe_glean_ros.recording.bag_reader import BagError, deserialize, read_bag
from efe_glean_ros.recording.summary import trial_events
from maze_sim.geometry import BAR_Y1, MAZE_WIDTH
from msg_defs import contract as c
from msg_defs.conversions import point_xy, stamp_ns, status_values

STATUS_SERIES = ("efe", "extrinsic", "epistemic", "preference_variance")


@dataclass
class RunRecord:
    """What a report draws, in step order (lists have one entry per planned step)."""

    world: list = field(default_factory=list)  # visualization_msgs/Marker of /maze/world
    path: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (S, 2) m
    path_steps: list[int] = field(default_factory=list)  # (S,) the step of each path row
    steps: list[int] = field(default_factory=list)
    series: dict[str, list[float]] = field(default_factory=lambda: {k: [] for k in
                                                                    STATUS_SERIES})
    candidates: dict[int, list[np.ndarray]] = field(default_factory=dict)  # step → (H, 2)s
    selected: dict[int, np.ndarray] = field(default_factory=dict)  # step → (H, 2)
    outcome: dict[str, str] = field(default_factory=dict)  # the trial's end event
    start: dict[str, str] = field(default_factory=dict)  # the trial's start event


def read_run(bag: Path, trial: int = 0, allow_damaged: bool = False) -> RunRecord:
    """The messages of trial `trial` in `bag`; BagError if it holds no such trial, or if
    the bag is damaged (truncated, garbled, unknown types) unless `allow_damaged`, which
    draws what could be recovered."""
    contents = read_bag(bag, recover=allow_damaged)
    run = RunRecord()
    events = trial_events(contents)
    starts = [e for e in events if e.get("event") == "start" and e.get("trial") == str(trial)]
    if not starts:
        raise BagError(f"{bag}: no start event of trial {trial} on {c.TRIAL.name}")
    run.start = starts[0]
    run.outcome = next((e for e in events if e.get("event") == "end"
                        and e.get("trial") == str(trial)), {})
    t0 = int(run.start["start_time_ns"])
    interval_ns = float(run.start["interval"]) * 1e9
    t1 = t0 + int(run.outcome["step"]) * interval_ns if run.outcome else math.inf
    run.world = _world_of_trial([list(deserialize(m).markers)
                                 for m in contents.on_topic(c.WORLD.name)], t0)
    path = {}
    for m in contents.on_topic(c.POSITION.name):
        msg = deserialize(m)
        stamp = stamp_ns(msg.header.stamp)
        if t0 <= stamp <= t1:
            path[stamp] = point_xy(msg)
    run.path = np.array([path[k] for k in sorted(path)]).reshape(-1, 2)
    run.path_steps = [int(round((k - t0) / interval_ns)) for k in sorted(path)]
    seen: set[int] = set()
    for m in contents.on_topic(c.STATUS.name):
        v = status_values(deserialize(m))
        if v.get("trial") != str(trial) or int(v["step"]) in seen:
            continue
        seen.add(int(v["step"]))
        run.steps.append(int(v["step"]))
        for key in STATUS_SERIES:
            run.series[key].append(float(v.get(key, "nan")))
    for m in contents.on_topic(c.CANDIDATES.name):
        msg = deserialize(m)
        lines = [mk for mk in msg.markers if mk.points]
        if not lines:
            continue
        stamp = stamp_ns(lines[0].header.stamp)
        if not t0 <= stamp <= t1:
            continue
        step = int(round((stamp - t0) / interval_ns))
        run.candidates[step] = [_xy(mk) for mk in lines if mk.ns == "candidates"]
        chosen = [_xy(mk) for mk in lines if mk.ns == "selected"]
        if chosen:
            run.selected[step] = chosen[0]
    return run


def _world_of_trial(worlds: list[list], t0: int) -> list:
    """The `/maze/world` in force at a trial's start (stamped `t0`, sim time): the last one
    published at or before it. The simulator publishes one per trial (its floors and
    obstacle are the trial's), so the bag's last one belongs to its last trial."""
    stamped = [(stamp_ns(markers[0].header.stamp), markers) for markers in worlds if markers]
    before = [markers for stamp, markers in stamped if stamp <= t0]
    if before:
        return before[-1]
    return stamped[0][1] if stamped else []


def _xy(marker) -> np.ndarray:
    return np.array([(p.x, p.y) for p in marker.points])


def snapshot_steps(steps: Sequence[int], count: int = 3) -> list[int]:
    """`count` steps spread over the run: the first, the last, and between."""
    steps = sorted(steps)
    if len(steps) <= count:
        return steps
    picks = np.linspace(0, len(steps) - 1, count).round().astype(int)
    return sorted({steps[i] for i in picks})


def maze_extent(markers: Sequence) -> tuple[float, float]:
    """(width, height) in m of the maze that `/maze/world` drew: the far corner of its
    coloured floors (the top bar's ends lie against the top wall); the paper's 3 × 3 m when
    the bag holds no world."""
    corners = [(mk.pose.position.x + mk.scale.x / 2, mk.pose.position.y + mk.scale.y / 2)
               for mk in markers if mk.type == mk.CUBE and mk.ns == "floors"]
    if not corners:
        return (MAZE_WIDTH, BAR_Y1)
    return (max(x for x, _ in corners), max(y for _, y in corners))


def draw_maze(ax, markers: Sequence) -> None:
    """Walls, coloured floors and the obstacle of `/maze/world` on a matplotlib axis."""
    from matplotlib.patches import Rectangle

    for mk in markers:
        if mk.type != mk.CUBE:
            continue
        x, y, w, h = mk.pose.position.x, mk.pose.position.y, mk.scale.x, mk.scale.y
        ax.add_patch(Rectangle((x - w / 2, y - h / 2), w, h, zorder=1 if mk.ns == "floors"
                               else 2, facecolor=(mk.color.r, mk.color.g, mk.color.b),
                               alpha=max(0.35, mk.color.a), edgecolor="none"))
