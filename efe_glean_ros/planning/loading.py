"""Loading an agent: the shipped checkpoint of an experiment (or any model file), an
AgentConfig from overrides, and the sha256 of the file for records.

Apart from the agent so that the agent itself never reads a file: EfeGleanAgent takes a
model in memory (the tests build tiny ones), load_agent builds it on a checkpoint.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from efe_glean_ros.planning.agent import EfeGleanAgent
from efe_glean_ros.planning.agent_config import AgentConfig
from efe_glean_ros.pvrnn.checkpoint import load_model

MODELS_DIR = Path(__file__).resolve().parents[1] / "models"  # shipped expN.pt


def default_model_path(exp: int) -> Path:
    """The shipped model of an experiment: efe_glean_ros/models/exp{exp}.pt."""
    return MODELS_DIR / f"exp{exp}.pt"


def load_agent(exp: int, agent_type: str = "efe-glean", model_path: str | Path | None = None,
               **overrides) -> EfeGleanAgent:
    """An agent on a checkpoint (default: the shipped model of `exp`); `overrides` are
    AgentConfig fields. ValueError (one line) for a missing or mismatched model file."""
    path = Path(model_path) if model_path is not None else default_model_path(exp)
    model, _meta = load_model(path)
    config = AgentConfig(**{"exp": exp, "agent": agent_type, **overrides})
    try:
        agent = EfeGleanAgent(model, config)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    agent.model_sha256 = hashlib.sha256(path.read_bytes()).hexdigest()
    return agent
