"""The paper's trial figures from one recorded run: Fig. 6, Fig. 8 and Fig. 9, from the bag.

    efe-glean report BAG --figures DIR     # DIR/fig6.png, fig8.png and (with an obstacle) fig9.png

- **Fig. 6, plans over a trial**: the maze at six steps spread over the run, each with the
  N candidate plans of that step (thin), the selected one (bold) and the path so far.
- **Fig. 8, EFE against prior-preference variance**: the selected plan's G *without* the
  MAD precision, i.e. extrinsic · σ² − epistemic (the status carries the extrinsic term
  already divided by σ²), beside σ² itself. The paper's point: σ² is largest at the start,
  where the future is most uncertain, and the unscaled G rises as the goal nears.
- **Fig. 9, replanning around the obstacle** (Exp. 3 with an obstacle): the plans the
  step before a range beam first reaches the obstacle, at that step, and two steps on. A
  beam "reaches" the obstacle when the noise-free ray from the recorded position meets the
  obstacle before any wall within the sensor's reach (`first_obstacle_step`).

Everything comes from the bag (`report.read_run`), so the figures can be drawn for any
recording of the stack or of `efe-glean trial --record`.
"""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np

from efe_glean_ros.figures.run_record import RunRecord, draw_maze, maze_extent, snapshot_steps
from maze_sim.geometry import RANGE_ANGLES, RANGE_MAX

Box = tuple[float, float, float, float]  # x0, y0, x1, y1 in m


def ray_box_distance(origin: np.ndarray, angle: float, box: Box) -> float:
    """Distance along the ray from `origin` at `angle` to the box's boundary (slab method);
    inf when the ray misses it or the box lies behind. 0 when the origin is inside."""
    direction = (math.cos(angle), math.sin(angle))
    near, far = -math.inf, math.inf
    for axis, (lo, hi) in enumerate(((box[0], box[2]), (box[1], box[3]))):
        o, d = float(origin[axis]), direction[axis]
        if abs(d) < 1e-12:
            if not lo <= o <= hi:
                return math.inf
            continue
        t0, t1 = sorted(((lo - o) / d, (hi - o) / d))
        near, far = max(near, t0), min(far, t1)
    if near > far or far < 0:
        return math.inf
    return max(near, 0.0)


def obstacle_box(run: RunRecord) -> Box | None:
    """The trial's obstacle rectangle from its start event, or None."""
    raw = run.start.get("obstacle", "None")
    value = ast.literal_eval(raw) if raw not in ("", "None", "null") else None
    return None if value is None else tuple(float(v) for v in value)


def wall_boxes(run: RunRecord) -> list[Box]:
    """The walls of `/maze/world` as boxes."""
    boxes = []
    for mk in run.world:
        if mk.type == mk.CUBE and mk.ns == "walls":
            x, y, w, h = mk.pose.position.x, mk.pose.position.y, mk.scale.x, mk.scale.y
            boxes.append((x - w / 2, y - h / 2, x + w / 2, y + h / 2))
    return boxes


def first_obstacle_step(run: RunRecord) -> int | None:
    """The first step whose position puts the obstacle inside a beam's reach, or None."""
    obstacle = obstacle_box(run)
    if obstacle is None:
        return None
    walls = wall_boxes(run)
    for step, xy in zip(run.path_steps, run.path, strict=True):
        for angle in RANGE_ANGLES:
            hit = ray_box_distance(xy, angle, obstacle)
            wall = min((ray_box_distance(xy, angle, b) for b in walls), default=math.inf)
            if hit <= RANGE_MAX and hit <= wall:
                return step
    return None


def _plans_panel(ax, run: RunRecord, step: int, colour, show_path: bool = True) -> None:
    draw_maze(ax, run.world)
    for plan in run.candidates.get(step, []):
        ax.plot(plan[:, 0], plan[:, 1], color=colour, alpha=0.15, lw=0.7, zorder=3)
    if step in run.selected:
        chosen = run.selected[step]
        ax.plot(chosen[:, 0], chosen[:, 1], color=colour, lw=2.2, zorder=4)
    if show_path and len(run.path):
        past = run.path[np.asarray(run.path_steps) <= step]
        ax.plot(past[:, 0], past[:, 1], "k.-", lw=1.2, ms=3, zorder=5)
        ax.plot(*past[-1], "o", ms=7, mfc="white", mec="k", zorder=6)
    width, height = maze_extent(run.world)
    ax.set(xlim=(0, width), ylim=(0, height), aspect="equal", xticks=[], yticks=[])
    ax.set_title(f"step {step}", fontsize=9)


def draw_fig6(run: RunRecord, out: Path, title: str, panels: int = 6) -> Path:
    import matplotlib.pyplot as plt

    steps = snapshot_steps(list(run.candidates), panels)
    fig, axes = plt.subplots(1, len(steps), figsize=(2.6 * len(steps), 3.1), squeeze=False)
    cmap = plt.get_cmap("viridis")
    for j, (ax, step) in enumerate(zip(axes[0], steps, strict=True)):
        _plans_panel(ax, run, step, cmap(j / max(1, len(steps) - 1)))
    fig.suptitle(f"Fig. 6: candidate plans (thin), selected (bold), path so far — {title}",
                 fontsize=10)
    return save_figure(fig, out)


def unscaled_efe(run: RunRecord) -> np.ndarray:
    """G without the MAD precision: extrinsic · σ² − epistemic, per planned step."""
    s = {k: np.asarray(v, dtype=float) for k, v in run.series.items()}
    return s["extrinsic"] * s["preference_variance"] - s["epistemic"]


def draw_fig8(run: RunRecord, out: Path, title: str) -> Path:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 3.8))
    ax.plot(run.steps, unscaled_efe(run), "k-", marker=".", label="G with σ² = 1")
    ax.set(xlabel="step", ylabel="G of the selected plan, σ² = 1")
    twin = ax.twinx()
    twin.plot(run.steps, run.series["preference_variance"], "b--", marker=".",
              label="prior-preference variance σ² (MAD)")
    twin.set_ylabel("σ² (MAD over the candidates)", color="b")
    lines = ax.get_lines() + twin.get_lines()
    ax.legend(lines, [ln.get_label() for ln in lines], fontsize=8, loc="upper center")
    ax.set_title(f"Fig. 8: EFE without prior-preference variance — {title}", fontsize=10)
    return save_figure(fig, out)


def draw_fig9(run: RunRecord, out: Path, title: str) -> Path | None:
    """None (nothing written) when the trial has no obstacle or never comes near it."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    first = first_obstacle_step(run)
    if first is None:
        return None
    planned = sorted(run.candidates)
    wanted = [first - 1, first, first + 2]
    steps = sorted({min(planned, key=lambda s, w=w: abs(s - w)) for w in wanted})
    fig, axes = plt.subplots(1, len(steps), figsize=(3.4 * len(steps), 3.6), squeeze=False)
    box = obstacle_box(run)
    for ax, step, colour in zip(axes[0], steps, ("tab:blue", "tab:orange", "tab:green"),
                                strict=False):
        _plans_panel(ax, run, step, colour)
        ax.add_patch(Rectangle(box[:2], box[2] - box[0], box[3] - box[1], fill=False,
                               ec="red", lw=1.5, zorder=7))
        note = "obstacle first in range" if step == first else \
            ("before" if step < first else "after")
        ax.set_title(f"step {step}: {note}", fontsize=9)
    fig.suptitle(f"Fig. 9: replanning around the obstacle (red box) — {title}", fontsize=10)
    return save_figure(fig, out)


def save_figure(fig, out: Path, tight: bool = True) -> Path:
    """Write `fig` to `out` (folders made as needed) at the figures' resolution, close it."""
    import matplotlib.pyplot as plt

    if tight:
        fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def draw_trial_figures(run: RunRecord, out_dir: Path, title: str) -> list[Path]:
    """fig6.png, fig8.png and, when the trial meets its obstacle, fig9.png in `out_dir`."""
    import matplotlib

    matplotlib.use("Agg")
    written = [draw_fig6(run, out_dir / "fig6.png", title),
               draw_fig8(run, out_dir / "fig8.png", title)]
    fig9 = draw_fig9(run, out_dir / "fig9.png", title)
    return written + ([fig9] if fig9 is not None else [])
