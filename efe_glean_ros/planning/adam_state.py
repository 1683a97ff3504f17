"""Adam on the adaptive vectors, and what of it a window keeps from one step to the next.

Every step optimises A with Adam (β 0.9 / 0.999, ε 1e-8, lr 0.1 by default). Where its
moments start is a setting (`AgentConfig.adam_state`):
- 'fresh': at zero, with a step count of zero, at every step's optimisation. Adam's first
  updates are then about lr in every coordinate whatever its gradient's size, so every
  column of the window, the long-fitted ones too, moves by about lr at each step's start.
- 'carried': where the last optimisation of the same window left them, with its step
  count; new columns start at zero moments. The authors' scripts do this for the planner
  (they read each sample's A with its Adam moments `A_1M`, `A_2M`, average all three over the
  samples and write them back: `average_adaptive`), and their library keeps its
  error-regression optimiser between steps (its `online_error_regression` is called once a
  step on the same model); how it counts steps is not shown.

`AdamState` holds the moments per layer in A's own shapes (N, T, z), so that the window can
append, drop and average their columns as it does A's.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass
class AdamState:
    """Adam's first (m) and second (v) moments of A^μ and A^σ, per layer (N, T, z), and
    the number of updates made so far (Adam's bias correction counts them)."""

    m_mu: list[Tensor]
    m_sigma: list[Tensor]
    v_mu: list[Tensor]
    v_sigma: list[Tensor]
    steps: int = 0

    @classmethod
    def zeros_like(cls, a_mu: Sequence[Tensor], a_sigma: Sequence[Tensor]) -> AdamState:
        def zeros(tensors: Sequence[Tensor]) -> list[Tensor]:
            return [torch.zeros_like(a) for a in tensors]

        return cls(zeros(a_mu), zeros(a_sigma), zeros(a_mu), zeros(a_sigma))

    def lists(self) -> tuple[list[Tensor], ...]:
        return self.m_mu, self.m_sigma, self.v_mu, self.v_sigma

    def map_columns(self, change) -> None:
        """Apply `change` (a tensor (N, T, z) → tensor) to every moment, in place."""
        for tensors in self.lists():
            tensors[:] = [change(t) for t in tensors]

    def first(self, width: int) -> AdamState:
        """The moments of columns [0, width), with this state's step count."""
        return AdamState(*([t[:, :width] for t in ts] for ts in self.lists()), steps=self.steps)

    def put_first(self, part: AdamState) -> None:
        """Columns [0, width) ← `part`'s (width its own), and its step count."""
        for mine, theirs in zip(self.lists(), part.lists(), strict=True):
            mine[:] = [torch.cat([p, m[:, p.shape[1]:]], 1)
                       for m, p in zip(mine, theirs, strict=True)]
        self.steps = part.steps


class PackedAdam:
    """Adam (β 0.9 / 0.999, ε 1e-8, no weight decay) on one tensor, in place: the update of
    `torch.optim.Adam(fused=True)` called directly. Why not the optimiser object: its
    Python wrapper costs ~30 µs a step, more than the update itself at small windows.
    exp_avg / exp_avg_sq / steps: where the moments start (zeros and 0: a fresh Adam)."""

    def __init__(self, param: Tensor, lr: float, exp_avg: Tensor | None = None,
                 exp_avg_sq: Tensor | None = None, steps: int = 0) -> None:
        self.param, self.lr = param, lr
        self.exp_avg = torch.zeros_like(param) if exp_avg is None else exp_avg.clone()
        self.exp_avg_sq = torch.zeros_like(param) if exp_avg_sq is None else exp_avg_sq.clone()
        self.steps = torch.full((), float(steps), dtype=torch.float32, device=param.device)

    def step(self, grad: Tensor) -> None:
        self.steps += 1
        torch._fused_adam_([self.param], [grad], [self.exp_avg], [self.exp_avg_sq], [],
                           [self.steps], amsgrad=False, lr=self.lr, beta1=0.9, beta2=0.999,
                           weight_decay=0.0, eps=1e-8, maximize=False)
