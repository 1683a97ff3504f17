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
import sys
from collections.abc import Sequence
from pathlib import Path

from efe_glean_ros.common.settings import add_options, by_name
from efe_glean_ros.figures.run_record import (
    RunRecord,
    draw_maze,
    maze_extent,
    read_run,
    snapshot_steps,
)
from efe_glean_ros.planning.planner_settings import PLANNER_SETTINGS, agent_config_fields
from efe_glean_ros.recording.bag_reader import BagError
from msg_defs import contract as c


def draw_report(run: RunRecord, out: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(12, 5.5))
    grid = fig.add_gridspec(2, 2, width_ratios=(1.1, 1.0))
    maze = fig.add_subplot(grid[:, 0])
    draw_maze(maze, run.world)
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
    width, height = maze_extent(run.world)
    maze.set(xlim=(0, width), ylim=(0, height), aspect="equal", xlabel="x (m)",
             ylabel="y (m)")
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
    p.add_argument("bag", nargs="?", help="bag directory (or its .mcap file)")
    p.add_argument("--out", help="the overview figure (.png, .pdf, .svg)")
    p.add_argument("--figures", metavar="DIR", help="also (or instead) write the paper's "
                   "trial figures to DIR: fig6.png, fig8.png, fig9.png (paper_figures)")
    p.add_argument("--trial", type=int, default=0, help="which recorded trial (default 0)")
    p.add_argument("--allow-damaged", action="store_true",
                   help="draw what can be recovered from a damaged or unfinished bag (a "
                   "recorder that was killed) instead of refusing it")
    inside = p.add_argument_group(
        "the planner's inside (no BAG: runs one seeded in-process trial, records it to "
        "DIR/trial and draws Fig. 6, 8, 9, A2–A3 and A4–A5 into DIR; internals_figures)")
    inside.add_argument("--internals", metavar="DIR")
    inside.add_argument("--exp", type=int, choices=(2, 3), default=3)
    inside.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    inside.add_argument("--trial-index", type=int, default=0)
    add_options(inside, by_name(PLANNER_SETTINGS, "profile", "samples", "iterations", "model"))
    args = p.parse_args(argv)
    if args.internals is not None:
        if args.bag is not None or args.out is not None or args.figures is not None:
            p.error("--internals runs its own trial: give no BAG, --out or --figures")
        return _internals(args)
    if args.bag is None:
        p.error("give a BAG (or --internals DIR)")
    if args.out is None and args.figures is None:
        p.error("give --out FILE, --figures DIR or both")
    try:
        run = read_run(Path(args.bag), args.trial, args.allow_damaged)
        if not run.steps:
            raise BagError(f"{args.bag}: no {c.STATUS.name} messages of trial {args.trial}")
        outcome = run.outcome
        title = (f"{Path(args.bag).name}: trial {args.trial}, goal {run.start.get('goal_side')}"
                 + (f", CS seen {outcome.get('cs_seen')}, success {outcome.get('success')}"
                    if outcome else ", unfinished"))
        written = []
        if args.out is not None:
            draw_report(run, Path(args.out), title)
            written.append(args.out)
        if args.figures is not None:
            from efe_glean_ros.figures.paper import draw_trial_figures

            written += [str(f) for f in draw_trial_figures(run, Path(args.figures), title)]
    except (BagError, OSError, ValueError) as exc:
        print(f"efe-glean report: {exc}", file=sys.stderr)
        return 2
    print(f"report: {', '.join(written)} ({len(run.steps)} steps, {len(run.candidates)} "
          "with candidates)")
    return 0


def _internals(args) -> int:
    from efe_glean_ros.figures.internals import internals_figures

    out = Path(args.internals)
    if (out / "trial").exists():
        print(f"efe-glean report: {out / 'trial'} exists; choose a new --internals folder",
              file=sys.stderr)
        return 2
    print(f"report: Exp. {args.exp} seed {args.seed} trial {args.trial_index}, "
          f"{args.profile} profile, traced in-process …", file=sys.stderr)
    try:
        values = {s.name: getattr(args, s.name, s.default) for s in PLANNER_SETTINGS}
        overrides = agent_config_fields(values, args.exp)
        done = internals_figures(out, args.exp, args.seed, args.trial_index, args.model or None,
                                 **overrides)
    except (BagError, OSError, ValueError) as exc:
        print(f"efe-glean report: {exc}", file=sys.stderr)
        return 2
    t = done["trial"]
    for note in done["notes"]:
        print(f"report: {note}", file=sys.stderr)
    print(f"report: {', '.join(done['figures'])} (goal {t['goal_side']}, CS seen "
          f"{t['cs_seen']}, success {t['success']}, {t['steps']} steps)")
    return 0
