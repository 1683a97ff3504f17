"""The tiny planning world the agent's tests share: a 2-layer random PV-RNN with the Exp. 2
channel layout, an agent on it with few samples and iterations, and a made-up walk down the
stem. A plain module (no tests) so that every test_planning_agent_*.py file imports the same
ones."""

from __future__ import annotations

import numpy as np
import torch

from efe_glean_ros.control.decision import Percept
from efe_glean_ros.planning.agent import EfeGleanAgent
from efe_glean_ros.planning.agent_config import AgentConfig
from efe_glean_ros.pvrnn.config import HeadConfig, LayerConfig, ModelConfig
from efe_glean_ros.pvrnn.model import PVRNN

T_TINY = 6  # model steps per trial of the tiny tests


def tiny_model(seed: int = 0, dtype: torch.dtype = torch.float32) -> PVRNN:
    """Exp. 2 channel layout (x, y · colour one-hot · goal one-hot) on a 2-layer toy net."""
    config = ModelConfig(layers=(LayerConfig(d=8, z=2, tau=2.0, w=0.05),
                                 LayerConfig(d=4, z=1, tau=4.0, w=0.1)),
                         heads=(HeadConfig("position", 0, 2, "linear"),
                                HeadConfig("colour", 2, 4, "softmax"),
                                HeadConfig("goal", 6, 4, "softmax")), obs_dim=10, name="tiny")
    model = PVRNN(config, torch.Generator().manual_seed(seed))
    data = np.zeros((2, 10))
    data[0, :2], data[1, :2] = (0.25, 0.25), (2.75, 2.75)  # positions span the maze
    model.set_normalisation(data)
    return model.to(dtype)


def tiny_agent(**overrides) -> EfeGleanAgent:
    dtype = torch.float64 if overrides.get("dtype") == "float64" else torch.float32
    settings = dict(samples=5, er_iterations=4, plan_iterations=4, trial_steps=T_TINY, seed=3,
                    variant="paper")  # the tests of one variant's rules name theirs
    settings.update(overrides)
    return EfeGleanAgent(tiny_model(dtype=dtype), AgentConfig(**settings))


def percepts(count: int) -> list[Percept]:
    """A made-up walk down the stem: START, then steps of 0.3 m, white floor, blue at the end."""
    out = []
    for k in range(count):
        rgb = np.array([0.0, 0.0, 1.0]) if k >= 4 else np.ones(3)
        out.append(Percept(step=k, position=np.array([1.5, 1.5 - 0.3 * k]), rgb=rgb,
                           ranges=np.full(4, 0.7)))
    return out
