"""`efe-glean results`: `results/README.md`, the index of every table's rows, made from the
rows' own `summary.json` files (results/<table>/<row>/summary.json), so that it always says
what the committed summaries hold.

Per row: the variant, the model's origin and sha256, the world, the run seed, n, our figures
with their 95 % Wilson intervals, the paper's figure, whether the paper's figure lies inside
our interval ("reproduced", for the faithful variants), and the command that made the row.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

from efe_glean_ros.common.stats import wilson
from efe_glean_ros.experiments.summary import TUNING_SEEDS, seed_role

# The paper's figures (Tables 2, 3, 4 and A1): rates as fractions.
PAPER_TABLE2 = {"preferred_selected": 1.00, "preferred_sample_share": 0.1009}
PAPER_TABLE3 = {"efe-glean": (0.96, 0.94), "habituation": (0.55, 0.70), "t-glean": (0.00, 0.60)}
PAPER_TABLE4 = {60: (0.96, 0.97), 30: (0.96, 0.74), 1: (1.00, 0.36)}  # τ_p: (CS, success)
PAPER_A1 = {"0.1": (0.03, 0.21), "1.0": (0.18, 0.83), "10.0": (0.43, 1.0), "100.0": (0.74, 1.0)}
TABLES = ("table2", "table3", "table4", "generalisation")
FAITHFUL = ("paper", "reference")
HEADER = ["# Results", "",
          "Every row is one `efe-glean experiment` run (n trials of one run seed, N = 100 "
          "samples, 100 + 100 iterations unless the row says otherwise); its folder holds "
          "`summary.json` and `summary.md`. Rates are given with their 95 % Wilson interval; "
          "a row *reproduces* the paper's figure when that figure lies inside the interval. "
          "Variants: `docs/agent.md`; the authors' networks: `docs/authors-models.md`; the "
          "world: `docs/world.md`. Regenerate this page with `efe-glean results`; run the "
          "rows with `launch_scripts/run_tables.sh`.", "",
          "Rows of earlier versions of the agent are kept, with their own command lines, in "
          "each table's `archive/` folder: they ran what is now the `extended` variant in the "
          "sliding, centre-sensing world (`--variant extended --contact slide "
          "--colour-sensing centre`). Checked for Table 2: `efe-glean experiment --exp 1 "
          "--trials 100 --variant extended --out DIR` gives `table2/archive/table2/"
          "summary.json`'s results key for key. The rows named `…-per-unit-import` ran the "
          "authors' networks imported with their meta-priors scaled by D / z, which their "
          "stored posteriors reject (`docs/authors-models.md`). The Table 2 rows named "
          "`…-squared-error` ran the `reference` variant when it compared Exp. 1's softmax "
          "heads with their targets by the squared error (`--exp1-target-error squared` "
          "runs it so).", ""]


def load_rows(root: Path) -> dict[str, list[tuple[str, dict]]]:
    """{table: [(row name, summary), …]} for every results/<table>/<row>/summary.json."""
    rows: dict[str, list[tuple[str, dict]]] = {}
    for table in TABLES:
        for path in sorted((root / table).glob("*/summary.json"),
                           key=lambda p: natural_key(p.parent.name)):
            try:
                summary = json.loads(path.read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise ValueError(f"{path}: not a readable summary ({exc})") from None
            rows.setdefault(table, []).append((path.parent.name, summary))
    return rows


def natural_key(name: str) -> list:
    """Sort key that orders numbers inside names by value: tau5 before tau15 before tau60."""
    return [int(part) if i % 2 else part for i, part in enumerate(re.split(r"(\d+)", name))]


def pct(rate: float) -> str:
    return f"{100 * rate:.0f} %"


def with_interval(successes: int, n: int) -> str:
    lo, hi = wilson(successes, n)
    return f"{pct(successes / n)} [{100 * lo:.0f}, {100 * hi:.0f}]" if n else "–"


def inside(successes: int, n: int, paper: float) -> bool:
    lo, hi = wilson(successes, n)
    return n > 0 and lo - 1e-9 <= paper <= hi + 1e-9


def verdict(config: Mapping, checks: Sequence[bool]) -> str:
    if config.get("variant") not in FAITHFUL:
        return "(not a faithful variant)"
    return "yes" if all(checks) else "no"


def model_cell(config: Mapping) -> str:
    origin = config.get("model_origin", config.get("model", "?"))
    return f"{origin} (`{config.get('model_sha256', '?')[:8]}`)"


def n_cell(results: Mapping) -> str:
    """n, and of how many planned while the row is unfinished (its interval is of n)."""
    n, planned = results["trials"], results.get("trials_planned", results["trials"])
    return f"{n}" if results.get("complete", True) else f"{n} of {planned} (unfinished)"


def world_cell(config: Mapping) -> str:
    if "contact" not in config:
        return "–"
    return f"{config['contact']}, {config['colour_sensing']}"


def table2_lines(rows: list[tuple[str, dict]]) -> list[str]:
    out = ["## Table 2 and Table A1 (Exp. 1, the first step)", "",
           "| row | variant | model | n | preferred policy selected | preferred samples | "
           "G preferred / other | reproduced (selected) | command |",
           "|---|---|---|---|---|---|---|---|---|",
           f"| paper | | | 100 | {pct(PAPER_TABLE2['preferred_selected'])} | 10.09 % | "
           "0.747 ± 0.744 / 10.15 ± 3.82 | | |"]
    a1 = ["", "| row | β | P(pick = argmin) (paper) | P(pick preferred) (paper) |",
          "|---|---|---|---|"]
    for name, s in rows:
        c, r = s["config"], s["results"]
        n, picked = r["trials"], r.get("preferred_selected", 0)
        g_pref, g_other = r.get("efe_preferred_mean_sd"), r.get("efe_other_mean_sd")
        g = (f"{g_pref[0]:.2f} ± {g_pref[1]:.2f} / {g_other[0]:.2f} ± {g_other[1]:.2f}"
             if g_pref and g_other else "–")
        ok = verdict(c, [inside(picked, n, PAPER_TABLE2["preferred_selected"])])
        out.append(f"| {name} | {c.get('variant', '?')} | {model_cell(c)} | {n_cell(r)} | "
                   f"{with_interval(picked, n)} | {100 * r.get('preferred_sample_share', 0):.2f} %"
                   f" | {g} | {ok} | `{s['run']['command']}` |")
        for beta, values in r.get("table_a1", {}).items():
            paper = PAPER_A1.get(beta, (None, None))
            a1.append(f"| {name} | {beta} | {values['p_pick_is_argmin']:.2f} ({paper[0]}) | "
                      f"{values['p_pick_is_preferred']:.2f} ({paper[1]}) |")
    return out + a1


def maze_lines(title: str, rows: list[tuple[str, dict]], paper_of, key_name: str) -> list[str]:
    out = [title, "", f"| row | {key_name} | variant | model | world | seed | n | CS rate | "
           "success | paper CS / success | reproduced | command |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, s in rows:
        c, r = s["config"], s["results"]
        key, n = paper_of(c), r["trials"]
        paper = (PAPER_TABLE3 if key_name == "agent" else PAPER_TABLE4).get(key)
        shown = f"{pct(paper[0])} / {pct(paper[1])}" if paper else "–"
        ok = verdict(c, [inside(r["cs"], n, paper[0]), inside(r["success"], n, paper[1])]) \
            if paper else "–"
        out.append(f"| {name} | {key} | {c.get('variant', '?')} | {model_cell(c)} | "
                   f"{world_cell(c)} | {c['seed']} | {n_cell(r)} | {with_interval(r['cs'], n)} | "
                   f"{with_interval(r['success'], n)} | {shown} | {ok} | "
                   f"`{s['run']['command']}` |")
    return out


def generalisation_lines(rows: list[tuple[str, dict]]) -> list[str]:
    """The worlds and agents nobody tuned on: per row its world, agent, variant, model,
    profile, run seed (held out or tuning), CS rate, success and steps, and wall time."""
    out = ["## Generalisation (held-out run seeds, named worlds)", "",
           f"Run seeds {TUNING_SEEDS.start}–{TUNING_SEEDS.stop - 1} are the tuning range; a "
           "row of any other seed is held out. World `paper` is the authors' maze "
           "(`docs/world.md`).", "",
           "| row | exp | world | agent | variant | profile | model | seed | n | CS rate | "
           "success | steps | wall | command |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, s in rows:
        c, r, run = s["config"], s["results"], s["run"]
        seed = f"{c['seed']} ({seed_role(c['seed'])})"
        steps = f"{r['steps_mean']:.1f} ± {r['steps_sd']:.1f}" if "steps_mean" in r else "–"
        out.append(f"| {name} | {c['exp']} | {c.get('world', 'paper')} | {c['agent']} | "
                   f"{c.get('variant', '?')} | {c.get('profile', '?')} | {model_cell(c)} | "
                   f"{seed} | {n_cell(r)} | {with_interval(r['cs'], r['trials'])} | "
                   f"{with_interval(r['success'], r['trials'])} | {steps} | "
                   f"{run.get('trial_wall_s_total', 0) / 60:.0f} min | `{run['command']}` |")
    return out


def index_markdown(root: Path) -> str:
    """The whole results/README.md for the rows under `root`."""
    rows = load_rows(root)
    lines = list(HEADER)
    if "table2" in rows:
        lines += table2_lines(rows["table2"]) + [""]
    if "table3" in rows:
        lines += maze_lines("## Table 3 (Exp. 2)", rows["table3"],
                            lambda c: c["agent"], "agent") + [""]
    if "table4" in rows:
        lines += maze_lines("## Table 4 (Exp. 3, the past window τ_p)", rows["table4"],
                            lambda c: c["past_window"] or 60, "τ_p") + [""]
    if "generalisation" in rows:
        lines += generalisation_lines(rows["generalisation"]) + [""]
    return "\n".join(lines).rstrip() + "\n"


def results_main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="efe-glean results",
                                description="regenerate results/README.md from the summaries")
    p.add_argument("--root", default="results", help="the results folder (default results)")
    p.add_argument("--check", action="store_true",
                   help="only compare: exit 1 if README.md differs from what it would be")
    args = p.parse_args(argv)
    root = Path(args.root)
    try:
        text = index_markdown(root)
    except ValueError as exc:
        print(f"efe-glean results: {exc}", file=sys.stderr)
        return 2
    target = root / "README.md"
    if args.check:
        same = target.is_file() and target.read_text() == text
        print(f"{target}: {'up to date' if same else 'differs from the summaries'}")
        return 0 if same else 1
    target.write_text(text)
    print(f"wrote {target}")
    return 0
