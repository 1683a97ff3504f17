"""Exp. 1: the risk of a move no sample made, asked of the model by imagined observations.

The contingent risk (`planning.contingent`) scores each sample's policy as a tree of moves
and colours estimated from the N samples. Where the samples leave a gap — after the colour
seen at a place, a move none of them made — the tree has no such option, and a policy that
checks the CS can score as if one of its colours led nowhere (seed 0's trial 85: green at
the CS in 14 samples and none of them goes right afterwards). `imagined_risks` fills each
gap with the model's own answer: error regression, as at a real step, over the trial so
far followed by the imagined observation — the place and the colour seen there — and then
the move's place alone at the last step, its colour and goal channels left without a
target; the extrinsic term of the goal the fitted posterior then predicts there (at ε = 0,
as plan generation scores a plan), averaged over `REPLICAS` fits. Only gaps are filled:
where samples made a move, their mean is kept, since they carry the model's uncertainty
(a side end seen from the centre is red in about half of them, a single posterior fit
commits to one colour).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from efe_glean_ros.planning.efe_terms import extrinsic_term
from efe_glean_ros.planning.error_regression import (
    kl_scale_of,
    optimise_adaptive,
    zero_state,
    zeros_eps,
)
from efe_glean_ros.pvrnn.model import PVRNN

REPLICAS = 8  # posterior fits averaged per gap; 1, 4, 8 and 16 pick alike (README, Exp. 1)


def imagined_target(model: PVRNN, observed: torch.Tensor, path: Sequence[int],
                    red: int) -> torch.Tensor:
    """(1 + K, D) targets for a path (m1, c1, …, mK) after the observed start (1, D):
    at each step but the last, the place, the colour and "reached" iff the colour is red;
    at the last step the place alone (zeros elsewhere: a softmax head with an all-zero
    target adds nothing to the free energy)."""
    config = model.config
    place, colour, goal = (config.head(h).channels for h in ("position", "colour", "goal"))
    moves, colours = path[0::2], path[1::2]
    target = torch.zeros((1 + len(moves), config.obs_dim), dtype=model.dtype)
    target[0] = observed[0]
    for k, move in enumerate(moves, start=1):
        target[k, place.start + move] = 1.0
        if k <= len(colours):
            target[k, colour.start + colours[k - 1]] = 1.0
            target[k, goal.start + (0 if colours[k - 1] == red else 1)] = 1.0
    return target


def imagined_risks(model: PVRNN, observed: torch.Tensor, paths: Sequence[tuple],
                   goal_pref: torch.Tensor, sigma2: torch.Tensor | float, red: int, *,
                   n_itr: int, lr: float, generator: torch.Generator,
                   kl_norm: str = "sum", scored_steps: int = 1) -> dict[tuple, float]:
    """{path: the extrinsic term the model predicts at the path's end} for each path
    (m1, c1, …, mK) after the observed start (1, D), all fitted as one batch; σ² that of
    the step's plans and the term averaged over the last `scored_steps` steps (1: where
    the policy ends; K: every future step), so that the values compare with the samples'
    own extrinsic terms."""
    if not paths:
        return {}
    if len({len(p) for p in paths}) != 1:
        raise ValueError(f"imagined paths must all have the same length, got {paths}")
    if not 1 <= scored_steps <= (len(paths[0]) + 1) // 2:
        raise ValueError(f"scored_steps must be 1 to the paths' {(len(paths[0]) + 1) // 2} "
                         f"moves, got {scored_steps}")
    target = torch.stack([imagined_target(model, observed, p, red) for p in paths]
                         ).repeat_interleave(REPLICAS, 0)  # (P · R, T, D)
    batch, steps = target.shape[:2]
    a = [torch.zeros((batch, steps, lay.z), dtype=model.dtype) for lay in model.config.layers]
    start = zero_state(model, batch)
    a_mu, a_sigma, _ = optimise_adaptive(
        model, a, [x.clone() for x in a], target, start, True, n_itr=n_itr, lr=lr,
        generator=generator, kl_scale=kl_scale_of(kl_norm, steps))
    with torch.no_grad():
        out = model(a_mu, a_sigma, zeros_eps(model, batch, steps), state=start, first_step=True)
    goal = model.config.head("goal").channels
    risk = extrinsic_term(out.pred[:, steps - scored_steps:, goal], goal_pref, sigma2)
    return dict(zip(paths, risk.view(len(paths), REPLICAS).mean(1).tolist(), strict=True))
