"""`efe-glean results`: results/README.md is made from the committed summaries alone, and
says "reproduced" exactly where a faithful row's interval holds the paper's figure."""

from __future__ import annotations

import json
from pathlib import Path

from repo_paths import REPO

from efe_glean_ros.experiments.results_index import index_markdown, inside, results_main

RESULTS = REPO / "results"


def test_the_committed_index_is_what_the_committed_summaries_give():
    assert (RESULTS / "README.md").read_text() == index_markdown(RESULTS), \
        "results/README.md is stale: run efe-glean results"


def maze_row(root: Path, table: str, name: str, *, variant: str, agent: str, cs: int,
             success: int, past_window: int = 0) -> None:
    folder = root / table / name
    folder.mkdir(parents=True)
    summary = {"config": {"variant": variant, "agent": agent, "seed": 0,
                          "past_window": past_window, "model_origin": "ours: Exp. 2",
                          "model_sha256": "ab" * 32, "contact": "stop",
                          "colour_sensing": "overlap"},
               "results": {"trials": 100, "cs": cs, "success": success},
               "run": {"command": f"efe-glean experiment --out {name}"}}
    (folder / "summary.json").write_text(json.dumps(summary))


def test_reproduced_means_a_faithful_row_whose_intervals_hold_the_paper(tmp_path, capsys):
    maze_row(tmp_path, "table3", "a-close", variant="paper", agent="efe-glean", cs=97,
             success=92)
    maze_row(tmp_path, "table3", "b-far", variant="reference", agent="habituation", cs=90,
             success=70)
    maze_row(tmp_path, "table3", "c-extended", variant="extended", agent="efe-glean", cs=96,
             success=94)
    maze_row(tmp_path, "table4", "d-tau30", variant="paper", agent="efe-glean", cs=95,
             success=75, past_window=30)
    text = index_markdown(tmp_path)
    rows = {line.split(" | ")[0][2:]: line for line in text.splitlines()
            if line.startswith("| ") and " | " in line}
    assert "| yes |" in rows["a-close"] and "97 % [92, 99]" in rows["a-close"]
    assert "| no |" in rows["b-far"]  # CS 90 % against the paper's 55 %
    assert "(not a faithful variant)" in rows["c-extended"]
    assert "| 30 |" in rows["d-tau30"] and "| yes |" in rows["d-tau30"]
    assert results_main(["--root", str(tmp_path), "--check"]) == 1  # no README yet
    assert results_main(["--root", str(tmp_path)]) == 0
    assert results_main(["--root", str(tmp_path), "--check"]) == 0
    assert "up to date" in capsys.readouterr().out
    assert inside(96, 100, 0.96) and not inside(50, 100, 0.96)


def test_an_unfinished_row_says_of_how_many(tmp_path):
    maze_row(tmp_path, "table4", "tau60", variant="reference", agent="efe-glean", cs=40,
             success=20, past_window=60)
    path = tmp_path / "table4" / "tau60" / "summary.json"
    summary = json.loads(path.read_text())
    summary["results"].update(trials=40, trials_planned=100, complete=False)
    path.write_text(json.dumps(summary))
    assert "| 40 of 100 (unfinished) |" in index_markdown(tmp_path)


def test_a_generalisation_row_says_its_world_and_whether_its_seed_was_held_out(tmp_path):
    for name, seed, world in (("held", 1000, "unreliable-cue"), ("tuned", 3, None)):
        maze_row(tmp_path, "generalisation", name, variant="extended", agent="efe-glean",
                 cs=80, success=70)
        path = tmp_path / "generalisation" / name / "summary.json"
        summary = json.loads(path.read_text())
        summary["config"].update(seed=seed, exp=2, profile="paper",
                                 **({"world": world} if world else {}))
        summary["results"].update(steps_mean=21.5, steps_sd=2.0)
        summary["run"]["trial_wall_s_total"] = 600.0
        path.write_text(json.dumps(summary))
    rows = {line.split(" | ")[0][2:]: line for line in index_markdown(tmp_path).splitlines()
            if line.startswith("| ") and " | " in line}
    assert "| unreliable-cue |" in rows["held"] and "| 1000 (held out) |" in rows["held"]
    assert "| paper |" in rows["tuned"] and "| 3 (tuning) |" in rows["tuned"]
    assert "| 21.5 ± 2.0 | 10 min |" in rows["held"]


def test_rows_are_ordered_by_the_numbers_in_their_names(tmp_path):
    for tau in (60, 5, 15, 1):
        maze_row(tmp_path, "table4", f"ref-tau{tau}", variant="reference", agent="efe-glean",
                 cs=90, success=50, past_window=tau)
    names = [line.split(" | ")[0][2:] for line in index_markdown(tmp_path).splitlines()
             if line.startswith("| ref-tau")]
    assert names == ["ref-tau1", "ref-tau5", "ref-tau15", "ref-tau60"]
