"""What a run records of its network: the steps a network trained on longer sequences plans
over (recorded where they are not the experiment's, and no part of the run's identity,
which the model's sha256 already fixes)."""

from __future__ import annotations

from pathlib import Path

from tiny_checkpoints import untrained_checkpoint

from efe_glean_ros.experiments.run import IDENTITY_EXEMPT, plan_steps


def test_a_run_records_the_steps_its_network_plans_over_where_they_are_not_the_paper_s(
        tmp_path: Path) -> None:
    assert plan_steps(untrained_checkpoint(tmp_path, 2, 25), 2) == {}
    assert plan_steps(untrained_checkpoint(tmp_path, 2, 35), 2) == {"trial_steps": 35}
    assert plan_steps(untrained_checkpoint(tmp_path, 3, 80), 3) == {"trial_steps": 80}
    assert "trial_steps" in IDENTITY_EXEMPT  # the model's sha256 fixes it already
