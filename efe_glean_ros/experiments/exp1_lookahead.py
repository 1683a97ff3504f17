"""Exp. 1: the contingent tree's paths asked of the model by imagined observations.

The contingent risk (`planning.contingent`) scores each sample's policy as a tree of moves
and colours whose risks come from the N samples. The samples spread thin over that tree:
about 20 paths hold 100 samples, some hold one, and some samples are incoherent (a white
side end that turns red a step later, white imagined at the CS), so that one sample can
decide a path; after a colour, a move no sample made is no option at all (seed 0's trial
85: green at the CS in 14 samples, none of which goes right afterwards). `imagined_risks`
asks the model itself, for every path: error regression, as at a real step, over the
trial so far followed by the imagined observations — each place and the colour seen there
— and then the last move's place alone, its colour and goal channels without a target;
the extrinsic term of the goal the fitted posterior then predicts (at ε = 0, as plan
generation scores a plan), once per fit of `REPLICAS`. The tree counts each fit as one more
sample at its path. Both halves are needed (docs/agent.md, Table 2): the
samples hold the model's uncertainty where the imagined colours leave the outcome open (a
side end seen from the centre is red in about half of them, while a single fit commits to
one colour), and the fits condition on the imagined colour where the samples are few.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from efe_glean_ros.planning.efe_terms import extrinsic_term
from efe_glean_ros.planning.error_regression import AdaptiveWindow, error_regression, zeros_eps
from efe_glean_ros.pvrnn.model import PVRNN

REPLICAS = 8  # posterior fits per path, each counted as one sample there (docs/agent.md)


def predicted_moves(places: Sequence[Sequence[int]]) -> dict[int, tuple[int, ...]]:
    """place → the places that some sample's plan moves to next from it (`places` (N, F):
    each plan's decoded place per future step): the moves the tree may ask about after a
    colour, as the model predicts them, rather than the maze's own transition table."""
    moves: dict[int, set[int]] = {}
    for row in places:
        for here, there in zip(row[:-1], row[1:], strict=True):
            moves.setdefault(int(here), set()).add(int(there))
    return {place: tuple(sorted(to)) for place, to in moves.items()}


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
                   kl_norm: str = "sum", scored_steps: int = 1) -> dict[tuple, list[float]]:
    """{path: the extrinsic term each of `REPLICAS` fits predicts at the path's end} for
    each path (m1, c1, …, mK) after the observed start (1, D), all fitted as one batch;
    σ² that of the step's plans and the term averaged over the last `scored_steps` steps
    (1: where the policy ends; K: every future step), so that the values compare with the
    samples' own extrinsic terms."""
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
    window = AdaptiveWindow.empty(model, batch)  # a trial start: nothing held
    error_regression(model, window, target, n_itr=n_itr, lr=lr, generator=generator,
                     kl_norm=kl_norm)
    with torch.no_grad():
        out = model(window.a_mu, window.a_sigma, zeros_eps(model, batch, steps),
                    state=window.held, first_step=True)
    goal = model.config.head("goal").channels
    risk = extrinsic_term(out.pred[:, steps - scored_steps:, goal], goal_pref, sigma2)
    return dict(zip(paths, risk.view(len(paths), REPLICAS).tolist(), strict=True))
