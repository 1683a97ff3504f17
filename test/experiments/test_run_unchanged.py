"""The same seeds give the same trials: short experiments of each kind, run now, equal the
summaries committed in test/data/seeded_runs (made with the commands below), key for key.
A change that only moves or renames code must leave them equal; a change that means to
alter the agent's behaviour remakes them, and says so."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from repo_paths import TEST_DATA

from efe_glean_ros.experiments.run import experiment_main

DATA = TEST_DATA / "seeded_runs"
COMMANDS = {
    "exp1": ["--exp", "1", "--trials", "3", "--samples", "8", "--iterations", "5"],
    "exp2": ["--exp", "2", "--trials", "2", "--samples", "6", "--iterations", "4"],
    "exp3": ["--exp", "3", "--trials", "1", "--samples", "4", "--iterations", "3",
             "--past-window", "30"],
}
RECORDED_ELSEWHERE = ("git_revision", "model", "model_origin")  # machine and checkout


def _approx(value):
    """Floats to 1e-9 relative (the same arithmetic; JSON's round trip); all else exact."""
    if isinstance(value, float):
        return pytest.approx(value, rel=1e-9, abs=1e-12)
    if isinstance(value, dict):
        return {k: _approx(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_approx(v) for v in value]
    return value


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_a_seeded_run_gives_the_committed_summary(name: str, tmp_path: Path) -> None:
    out = tmp_path / name
    assert experiment_main([*COMMANDS[name], "--workers", "1", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    config = {k: v for k, v in summary["config"].items() if k not in RECORDED_ELSEWHERE}
    expected = json.loads((DATA / f"{name}.json").read_text())
    assert config == expected["config"]
    assert summary["results"] == _approx(expected["results"])
