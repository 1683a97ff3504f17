"""What an agent keeps of its steps besides the decision: the per-candidate terms of the
latest step (`StepTerms`), its belief and noise state between two steps (`AgentSnapshot`),
and the wall time of each phase of a step (`_Clock`).

Plain containers and a timer, apart from the agent's step so that figures and logs can hold
them without the planner.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from efe_glean_ros.planning.error_regression import AdaptiveWindow


@dataclass
class StepTerms:
    """Per-candidate numbers of the latest step, for plots and logs (numpy, (N,) each)."""

    efe: np.ndarray | None = None
    extrinsic: np.ndarray | None = None
    epistemic: np.ndarray | None = None
    past_fe: np.ndarray | None = None  # F_e of each sample after error regression
    er_losses: np.ndarray | None = None  # (n_itr,) mean F_e per iteration
    plan_losses: np.ndarray | None = None
    a_mu: list[Tensor] | None = None  # per layer (N, P + F, z): the candidates' A^μ (figures)
    past_steps: int = 0  # P: the window's past columns; column P is the first future step
    rollout_ends: np.ndarray | None = None  # (N, 2) m: where each sample's prior rollout ends
    goal_ends: np.ndarray | None = None  # (N, G) data units: each candidate's goal at its end


@dataclass
class AgentSnapshot:
    """An agent's belief and noise state between two steps (`EfeGleanAgent.snapshot`)."""

    window: AdaptiveWindow
    plan_window: AdaptiveWindow
    generator_state: Tensor
    observations: list[Tensor]
    unseen: int
    next_step: int
    seed: int
    held_target: Tensor | None
    followed: tuple[int, float] | None = None


class _Clock:
    """Wall milliseconds per phase (synchronising CUDA so that a phase is what it costs)."""

    def __init__(self, device: torch.device, out: dict[str, float]) -> None:
        self.device, self.out = device, out
        self.t = time.perf_counter()

    def lap(self, name: str) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
        now = time.perf_counter()
        self.out[name] = self.out.get(name, 0.0) + (now - self.t) * 1e3
        self.t = now
