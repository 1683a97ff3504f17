r"""The paper's two baselines as it defines them (Section 4.2, Table 3), ROS-free.

- **T-GLean** (the authors' earlier model): goal-directed plan generation without EFE
  sampling. One posterior over the past and the future window is fitted by gradient: in
  the past to what was observed, in the future to the preferred goal ĝ on the goal channels
  alone (position and colour there are what the plan is for, so they carry no target):

      min_A  Σ_{t ≤ t_c} [Σ_l w KL_l,t − log p(x_t, ĝ | d_t)]
           + Σ_{t > t_c} [Σ_l w KL_l,t − log p(ĝ | d_t)]

  Its plan is the posterior-mean prediction of that one posterior; no candidates are
  sampled and no EFE is computed.
- **Habituation-only**: error regression with no goal — the goal channels of the past carry
  no target — and the model's own prediction of the next step (`without_goal`).

Head weights (H, T) say which heads are observed at which step (`reconstruction_nll`).
"""

from __future__ import annotations

import torch
from torch import Tensor

from efe_glean_ros.planning.error_regression import (
    AdaptiveWindow,
    fit_columns,
    kl_scale_of,
    zeros_eps,
)
from efe_glean_ros.pvrnn.config import ModelConfig
from efe_glean_ros.pvrnn.model import PVRNN


def goal_free_weights(config: ModelConfig, steps: int, dtype: torch.dtype,
                      device: torch.device | str = "cpu") -> Tensor:
    """(H, steps): every head observed except the goal (a window fitted without ĝ)."""
    weights = torch.ones((len(config.heads), steps), dtype=dtype, device=device)
    weights[[h.name for h in config.heads].index("goal")] = 0.0
    return weights


def without_goal(config: ModelConfig, past: Tensor) -> tuple[Tensor, Tensor | None]:
    """(target, head weights) of a past window (P, D) fitted without ĝ. A softmax goal head
    with an all-zero target contributes neither cost nor gradient, so there the goal block
    is zeroed and no weights are needed (the tick kernel then runs the fit); a continuous
    goal head gets weight 0 (`goal_free_weights`, autograd)."""
    goal = config.head("goal")
    if goal.kind == "softmax":
        target = past.clone()
        target[..., goal.channels] = 0.0
        return target, None
    return past, goal_free_weights(config, past.shape[-2], past.dtype, past.device)


def goal_directed_plan(model: PVRNN, window: AdaptiveWindow, past_target: Tensor,
                       n_future: int, goal_pref: Tensor, *, n_itr: int, lr: float,
                       generator: torch.Generator, resample: bool = True,
                       kl_norm: str = "sum") -> tuple[Tensor, Tensor]:
    """T-GLean's plan: (posterior-mean predictions of the future (N, F, D), losses (n_itr,)).

    Fits columns [0, P + F) of `window` (updated in place) to past_target (P, D) and to
    goal_pref (G,) on the goal channels of the F future steps (module docstring).
    """
    config = model.config
    n, steps = window.samples, past_target.shape[-2]
    width = steps + n_future
    window.ensure_width(width)
    device = window.a_mu[0].device
    target = torch.zeros((n, width, config.obs_dim), dtype=model.dtype, device=device)
    target[:, :steps] = past_target
    target[:, steps:, config.head("goal").channels] = goal_pref
    weights = torch.ones((len(config.heads), width), dtype=model.dtype, device=device)
    for i, head in enumerate(config.heads):
        if head.name != "goal":
            weights[i, steps:] = 0.0  # the future is given its goal only
    first = window.start == 0
    a_mu, a_sigma, losses = fit_columns(model, window, width, target, n_itr=n_itr, lr=lr,
                                        generator=generator, resample=resample,
                                        kl_scale=kl_scale_of(kl_norm, width),
                                        head_weights=weights)
    with torch.no_grad():
        out = model(a_mu, a_sigma, zeros_eps(model, n, width, device), state=window.held,
                    first_step=first)
    return out.pred[:, steps:], losses
