"""`efe-glean report BAG --out FILE.png`: a figure of one recorded run, from the bag alone.

Left: the maze as the simulator published it (`/maze/world`: walls, coloured floors, the
obstacle), the path the disc took (`/maze/position`), and the candidate plans
(`/agent/candidates`) at a few steps, each with its selected plan drawn bold. Right: the
selected plan's expected free energy with its extrinsic and epistemic terms, and the
prior-preference variance σ² over the steps (`/agent/status`) — the paper's Fig. 6 and 8.
Everything is read back from the MCAP file, so a figure can be drawn for any bag, also one
recorded elsewhere.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from efe_glean_ros.bag_summary import trial_events
from efe_glean_ros.recording.bag_reader import BagError, deserialize, read_bag
from msg_defs import contract as c
from msg_defs.conversions import point_xy, stamp_ns, status_values

STATUS_SERIES = ("efe", "extrinsic", "epistemic", "preference_variance")


@dataclass
class RunRecord:
    """What a report draws, in step order (lists have one entry per planned step)."""

    world: list = field(default_factory=list)  # visualization_msgs/Marker of /maze/world
    path: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (S, 2) m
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
    for m in contents.on_topic(c.WORLD.name):
        run.world = list(deserialize(m).markers)
    path = {}
    for m in contents.on_topic(c.POSITION.name):
        msg = deserialize(m)
        stamp = stamp_ns(msg.header.stamp)
        if t0 <= stamp <= t1:
            path[stamp] = point_xy(msg)
    run.path = np.array([path[k] for k in sorted(path)]).reshape(-1, 2)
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


def _xy(marker) -> np.ndarray:
    return np.array([(p.x, p.y) for p in marker.points])


def snapshot_steps(steps: Sequence[int], count: int = 3) -> list[int]:
    """`count` steps spread over the run: the first, the last, and between."""
    steps = sorted(steps)
    if len(steps) <= count:
        return steps
    picks = np.linspace(0, len(steps) - 1, count).round().astype(int)
    return sorted({steps[i] for i in picks})


def draw_report(run: RunRecord, out: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    fig = plt.figure(figsize=(12, 5.5))
    grid = fig.add_gridspec(2, 2, width_ratios=(1.1, 1.0))
    maze = fig.add_subplot(grid[:, 0])
    for mk in run.world:
        if mk.type != mk.CUBE:
            continue
        x, y, w, h = mk.pose.position.x, mk.pose.position.y, mk.scale.x, mk.scale.y
        maze.add_patch(Rectangle((x - w / 2, y - h / 2), w, h, zorder=1 if mk.ns == "floors"
                                 else 2, facecolor=(mk.color.r, mk.color.g, mk.color.b),
                                 alpha=max(0.35, mk.color.a), edgecolor="none"))
    colours = plt.get_cmap("viridis")
    snaps = snapshot_steps(list(run.candidates))
    for j, step in enumerate(snaps):
        colour = colours(j / max(1, len(snaps) - 1))
        for plan in run.candidates[step]:
            maze.plot(plan[:, 0], plan[:, 1], color=colour, alpha=0.15, lw=0.7, zorder=3)
        if step in run.selected:
            chosen = run.selected[step]
            maze.plot(chosen[:, 0], chosen[:, 1], color=colour, lw=2.2, zorder=4,
                      label=f"plans at step {step} (selected bold)")
    if len(run.path):
        maze.plot(run.path[:, 0], run.path[:, 1], "k.-", lw=1.5, ms=4, zorder=5,
                  label="path taken")
    maze.set(xlim=(0, 3), ylim=(0, 3), aspect="equal", xlabel="x (m)", ylabel="y (m)")
    maze.legend(loc="lower left", fontsize=8)
    maze.set_title(title, fontsize=10)

    efe = fig.add_subplot(grid[0, 1])
    for key, style in (("efe", "k-"), ("extrinsic", "r--"), ("epistemic", "b:")):
        efe.plot(run.steps, run.series[key], style, marker=".", label=key)
    efe.set(ylabel="selected plan", title="expected free energy G = extrinsic − epistemic")
    efe.legend(fontsize=8)
    var = fig.add_subplot(grid[1, 1], sharex=efe)
    var.plot(run.steps, run.series["preference_variance"], "g-", marker=".")
    var.set(xlabel="step", ylabel="σ² (MAD)", yscale="log",
            title="prior-preference variance")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def report_main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="efe-glean report", description=__doc__.splitlines()[0])
    p.add_argument("bag", help="bag directory (or its .mcap file)")
    p.add_argument("--out", required=True, help="figure file (.png, .pdf, .svg)")
    p.add_argument("--trial", type=int, default=0, help="which recorded trial (default 0)")
    p.add_argument("--allow-damaged", action="store_true",
                   help="draw what can be recovered from a damaged or unfinished bag (a "
                   "recorder that was killed) instead of refusing it")
    args = p.parse_args(argv)
    try:
        run = read_run(Path(args.bag), args.trial, args.allow_damaged)
        if not run.steps:
            raise BagError(f"{args.bag}: no {c.STATUS.name} messages of trial {args.trial}")
        outcome = run.outcome
        title = (f"{Path(args.bag).name}: trial {args.trial}, goal {run.start.get('goal_side')}"
                 + (f", CS seen {outcome.get('cs_seen')}, success {outcome.get('success')}"
                    if outcome else ", unfinished"))
        draw_report(run, Path(args.out), title)
    except (BagError, OSError, ValueError) as exc:
        print(f"efe-glean report: {exc}", file=sys.stderr)
        return 2
    print(f"report: {args.out} ({len(run.steps)} steps, {len(run.candidates)} with candidates)")
    return 0
