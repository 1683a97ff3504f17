"""The summary of an experiment run: rates with 95 % Wilson intervals, step counts, timings,
as `summary.json` and `summary.md` (every rate with its interval, every run with its seeds).

Everything but the `run` block depends only on the settings and the trials: the same
settings and seed give the same summary whatever the worker count or machine. `run` is this
invocation: its command line, worker count and what this machine took. Trials are summarised
in trial-index order.
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Mapping, Sequence
from pathlib import Path

from efe_glean_ros.common.stats import mean_sd, wilson
from efe_glean_ros.experiments.timeline import timeline, timeline_markdown

TUNING_SEEDS = range(0, 10)  # run seeds settings may be chosen on; every other one is held out


def seed_role(seed: int) -> str:
    """'tuning' for a run seed that settings may be chosen on, else 'held out'."""
    return "tuning" if seed in TUNING_SEEDS else "held out"


def summarise(trials: Sequence[Mapping], config: Mapping, planned: int, run: Mapping) -> dict:
    """summary.json's content from the finished trials (any order), the run's config and
    `run` (command, workers, elapsed_s of this invocation)."""
    done = sorted(trials, key=lambda t: t["trial_index"])
    n = len(done)
    if config["exp"] == 1:
        from efe_glean_ros.experiments.exp1 import plan_classes, table2_and_a1

        results = {"trials": n, "trials_planned": planned, "complete": n >= planned,
                   **({**table2_and_a1(done), "plan_classes": plan_classes(done)}
                      if done else {})}
        return {"seed": config["seed"], "seed_role": seed_role(config["seed"]),
                "config": dict(config),
                "git_revision": config.get("git_revision"), "results": results,
                "run": {**run, "trial_wall_s_total": sum(t["wall_s"] for t in done)},
                "trials": n}
    cs, success = sum(t["cs_seen"] for t in done), sum(t["success"] for t in done)
    steps_mean, steps_sd = mean_sd([float(t["steps"]) for t in done])
    step_ms = sorted(ms for t in done for ms in t["step_ms"][1:])  # step 0 pays the warm-up
    results = {
        "trials": n, "trials_planned": planned, "complete": n >= planned,
        "cs": cs, "cs_rate": cs / n if n else math.nan, "cs_rate_ci95": list(wilson(cs, n)),
        "success": success, "success_rate": success / n if n else math.nan,
        "success_rate_ci95": list(wilson(success, n)),
        "steps_mean": steps_mean, "steps_sd": steps_sd,
        "goal_sides": {side: sum(t["goal_side"] == side for t in done)
                       for side in ("left", "right")},
        "failed_trials": [t["trial_index"] for t in done if not t["success"]],
        **({"by_goal_and_obstacle": by_goal_and_obstacle(done)}
           if config["exp"] == 3 and all("obstacle" in t for t in done) else {}),
        **({"timeline": timeline(done, config.get("past_window") or None)}
           if done and all("positions" in t for t in done)
           else {}),
    }
    timing = {
        **run, "trial_wall_s_total": sum(t["wall_s"] for t in done),
        "step_ms_median": statistics.median(step_ms) if step_ms else math.nan,
        "step_ms_p90": step_ms[int(0.9 * (len(step_ms) - 1))] if step_ms else math.nan,
    }
    return {"seed": config["seed"], "seed_role": seed_role(config["seed"]),
            "config": dict(config), "git_revision": config.get("git_revision"),
            "results": results, "run": timing,
            # the flat keys, for scripts that read one level
            **{k: results[k] for k in ("trials", "cs_rate", "cs_rate_ci95", "success_rate",
                                       "success_rate_ci95")}}


def obstacle_side(obstacle: Sequence[float] | None) -> str:
    """'left' / 'right' of the stem's centre line for an obstacle (x0, y0, x1, y1), or 'none'."""
    if obstacle is None:
        return "none"
    from maze_sim.geometry import STEM_X

    return "left" if (obstacle[0] + obstacle[2]) / 2 < STEM_X else "right"


def by_goal_and_obstacle(trials: Sequence[Mapping]) -> dict:
    """{goal side: {obstacle side: [successes, trials]}}: where an Exp. 3 agent fails (the
    obstacle in the goal's arm is the hard case, docs/experiments.md)."""
    cells: dict = {}
    for t in trials:
        cell = cells.setdefault(t["goal_side"], {}).setdefault(obstacle_side(t["obstacle"]),
                                                               [0, 0])
        cell[0] += int(bool(t["success"]))
        cell[1] += 1
    return cells


def _cells_markdown(cells: Mapping) -> list[str]:
    sides = sorted({o for row in cells.values() for o in row})
    lines = ["Success by goal side (rows) and obstacle side (columns):", "",
             "| goal / obstacle | " + " | ".join(sides) + " |",
             "|---|" + "---|" * len(sides)]
    for goal in sorted(cells):
        row = cells[goal]
        lines.append(f"| goal {goal} | " + " | ".join(
            f"{row[o][0]}/{row[o][1]}" if o in row else "—" for o in sides) + " |")
    return [*lines, ""]


def _pct(rate: float, ci: Sequence[float]) -> str:
    return f"{100 * rate:.0f} % [{100 * ci[0]:.0f}, {100 * ci[1]:.0f}]"


def summary_markdown(s: Mapping) -> str:
    """summary.md: the rates with their intervals, then the settings and timings."""
    r, t, c = s["results"], s["run"], s["config"]
    state = "" if r["complete"] else f" (partial: {r['trials']} of {r['trials_planned']})"
    settings = ["Settings: " + ", ".join(f"{k} {v}" for k, v in c.items()
                                         if not k.startswith("git_revision")), "",
                f"Command: `{t['command']}`; git revision {s['git_revision']}.", ""]
    if c["exp"] == 1:
        from efe_glean_ros.experiments.exp1 import table_markdown

        body = table_markdown(r) if r["trials"] else ["No trial finished yet.", ""]
        return "\n".join([f"# Exp. 1 first step, {r['trials']} trials{state}", "", *body,
                          f"Trials 0–{r['trials_planned'] - 1} of run seed {s['seed']}; "
                          "Fig. 4a: fig4a.png.", "", *settings,
                          f"Time on this machine: {t['trial_wall_s_total'] / 60:.1f} min "
                          "summed over trials.", ""])
    lines = [
        f"# Exp. {c['exp']} {c['agent']}, {r['trials']} trials{state}", "",
        "| measure | value (95 % Wilson interval) |", "|---|---|",
        f"| CS rate | {r['cs']}/{r['trials']} = {_pct(r['cs_rate'], r['cs_rate_ci95'])} |",
        f"| success rate | {r['success']}/{r['trials']} = "
        f"{_pct(r['success_rate'], r['success_rate_ci95'])} |",
        f"| steps | {r['steps_mean']:.1f} ± {r['steps_sd']:.1f} |", "",
        *(_cells_markdown(r["by_goal_and_obstacle"]) if "by_goal_and_obstacle" in r else []),
        *(timeline_markdown(r["timeline"]) if "timeline" in r else []),
        f"Trials 0–{r['trials_planned'] - 1} of run seed {s['seed']} (trial i: world "
        "`trial_seed(seed, i)`, planner `agent_seed(seed, i)`); failed trials: "
        f"{r['failed_trials'] or 'none'}.", "", *settings,
        f"Time on this machine: the trials took {t['trial_wall_s_total'] / 60:.1f} min in all "
        f"(the sum over trials; workers run them side by side), this invocation "
        f"{t['elapsed_s'] / 60:.1f} min on {t['workers']} worker(s); median step "
        f"{t['step_ms_median']:.0f} ms, p90 {t['step_ms_p90']:.0f} ms.", ""]
    return "\n".join(lines)


def write_summary(out: Path, summary: Mapping) -> None:
    """summary.json and summary.md in `out`, each written whole (temp file, then rename)."""
    for name, text in (("summary.json", json.dumps(summary, indent=1) + "\n"),
                       ("summary.md", summary_markdown(summary))):
        tmp = out / f".{name}.tmp"
        tmp.write_text(text)
        tmp.replace(out / name)
