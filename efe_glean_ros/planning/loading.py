"""Loading an agent: the shipped checkpoint of an experiment (or any model file), an
AgentConfig from overrides, and the sha256 of the file for records. A model trained on
sequences of another length than the experiment's 25 / 60 steps (one trained in a world
with longer routes) plans over its own training length unless `trial_steps` is given.

Apart from the agent so that the agent itself never reads a file: EfeGleanAgent takes a
model in memory (the tests build tiny ones), load_agent builds it on a checkpoint.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from efe_glean_ros.planning.agent import EfeGleanAgent
from efe_glean_ros.planning.agent_config import TRIAL_STEPS, AgentConfig
from efe_glean_ros.pvrnn.checkpoint import load_model

MODELS_DIR = Path(__file__).resolve().parents[1] / "models"  # shipped expN.pt


def default_model_path(exp: int) -> Path:
    """The shipped model of an experiment: efe_glean_ros/models/exp{exp}.pt."""
    return MODELS_DIR / f"exp{exp}.pt"


def own_steps(meta: dict, exp: int) -> int | None:
    """The training sequences' length of a checkpoint (`meta`: its records), where it is not
    the experiment's 25 / 60 steps; None where it is."""
    length = (meta.get("data_shape") or [None, None])[1]
    return int(length) if length and length != TRIAL_STEPS.get(exp) else None


def load_agent(exp: int, agent_type: str = "efe-glean", model_path: str | Path | None = None,
               **overrides) -> EfeGleanAgent:
    """An agent on a checkpoint (default: the shipped model of `exp`); `overrides` are
    AgentConfig fields. ValueError (one line) for a missing or mismatched model file."""
    path = Path(model_path) if model_path is not None else default_model_path(exp)
    model, meta = load_model(path)
    steps = own_steps(meta, exp)
    if overrides.get("trial_steps") is None and steps is not None:
        overrides["trial_steps"] = steps  # a plan spans what it was trained on
    config = AgentConfig(**{"exp": exp, "agent": agent_type, **overrides})
    try:
        agent = EfeGleanAgent(model, config)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    agent.model_sha256 = hashlib.sha256(path.read_bytes()).hexdigest()
    return agent
