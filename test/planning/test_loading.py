"""`load_agent`: an agent plans over its network's training length. A network trained on
the paper's 25-step sequences leaves the setting alone (and out of the records); one trained
in a world with longer trials plans over its own length; an explicit `trial_steps` wins."""

from __future__ import annotations

from pathlib import Path

import pytest
from tiny_checkpoints import untrained_checkpoint

from efe_glean_ros.planning.loading import load_agent


@pytest.mark.parametrize(("length", "given", "steps"), [(25, None, 25), (35, None, 35),
                                                        (35, 20, 20)])
def test_an_agent_plans_over_its_network_s_training_length(
        tmp_path: Path, length: int, given: int | None, steps: int) -> None:
    agent = load_agent(2, "efe-glean", untrained_checkpoint(tmp_path, 2, length), samples=2,
                       trial_steps=given)
    assert agent.config.steps == steps
    assert agent.config.trial_steps == (None if (length, given) == (25, None) else steps)
