r"""The expected free energy of a candidate plan (paper eq. 7), term by term.

For each candidate n, over its F future steps t = t_c + 1 … t_c + F only:

    G_n = (1/σ²) · mean_t Σ_k (ḡ_{n,t,k} − ĝ_k)²  −  mean_t Σ_l w_{l,t} KL(q_{n,l,t} ‖ p_{n,l,t})
          \____________ extrinsic _____________/      \______________ epistemic _____________/

Sign convention (written once, in `expected_free_energy`): every quantity here is reported
as it is defined above, both terms ≥ 0; G = extrinsic − epistemic, and *lower G is better*.
The extrinsic term is a cost (distance of the predicted goal from the preferred one); the
epistemic term is a value (information gain: how far the future posterior moves away from
the prior), hence the minus sign — the agent fits evidence in the past and *seeks* KL in
the future (paper: "the KL divergences in Equations (6) and (7) have opposite signs").

Reductions:
- extrinsic: the squared error is *summed* over the goal channels k (one Gaussian over the
  whole goal vector), then *averaged* over the future steps. The paper writes
  (ḡ − ĝ)² / (2σ²) summed over t; here the mean over t is taken and eq. 7's ½ is the
  `extrinsic_scale` setting (0.5 in the paper and reference variants, 1 in extended). With
  the KL term also averaged over t, the mean-vs-sum choice scales both terms alike and
  does not change the ranking.
- epistemic: per step the meta-prior–weighted sum over layers (the same w_{l,t} as in the
  evidence free energy, eq. 6), then averaged over the future steps.
- prior-preference variance σ² (`preference_variance`): the median absolute deviation of
  the predicted positions across the N candidates, averaged over future steps and both
  coordinates, floored at `MAD_FLOOR`.

All functions take torch tensors and are batched over candidates (no Python per sample).
Randomness (softmax selection) comes from a passed `torch.Generator`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor

from efe_glean_ros.planning.profiles import SELECTION_RULES, TARGET_ERRORS

MAD_FLOOR = 1e-3  # σ² floor in model (normalised) position units ≈ 1.7 mm in Exp. 2: when
# every candidate predicts the same path the MAD is 0 and the precision 1/σ² would be
# infinite; 1e-3 caps the precision at 1000, far above the values seen in trials (1–100).
PROBABILITY_FLOOR = 1e-30  # a softmax probability that underflowed to 0 costs 69 nats, not ∞



def extrinsic_term(goal_pred: Tensor, goal_pref: Tensor, sigma2: Tensor | float,
                   error: str = "squared") -> Tensor:
    """(1/σ²) · mean over future steps of Σ_k (ḡ_k − ĝ_k)²: the prior-preference cost.

    error 'nll' puts −Σ_k ĝ_k log ḡ_k (the cross-entropy of a probability head, in nats)
    in place of the squared error: a softmax head's error as a PV-RNN's likelihood of
    categorical data counts it (docs/agent.md, "The target error of Exp. 1").

    goal_pred (N, F, G): each candidate's predicted goal block at its F future steps (model
    units: probabilities for a softmax goal head, normalised values for a linear one).
    goal_pref (G,): the preferred goal ĝ in the same units. sigma2: the prior-preference
    variance, a scalar (float or 0-d tensor) or one per candidate (N,). Returns (N,).
    """
    if goal_pred.dim() != 3:
        raise ValueError(f"goal_pred must be (N, F, G), got {tuple(goal_pred.shape)}")
    if error not in TARGET_ERRORS:
        raise ValueError(f"error must be one of {TARGET_ERRORS}, got {error!r}")
    pref = goal_pref.to(goal_pred)
    if error == "nll":
        err = -(pref * goal_pred.clamp_min(PROBABILITY_FLOOR).log()).sum(-1)  # (N, F)
    else:
        err = ((goal_pred - pref) ** 2).sum(-1)  # (N, F) summed over G
    sigma2 = torch.as_tensor(sigma2, dtype=goal_pred.dtype, device=goal_pred.device)
    return err.mean(-1) / sigma2  # (N,)


def epistemic_term(kl_future: Sequence[Tensor] | Tensor, weights: Tensor) -> Tensor:
    """mean over future steps of Σ_l w_l KL_l: the information gain of each candidate.

    kl_future: per layer (N, F) KL(q ‖ p) summed over z (a list, or a stacked (L, N, F)).
    weights: the meta-prior per layer, (L,) or per layer and future step (L, F).
    Returns (N,), ≥ 0 when the KLs are.
    """
    kl = torch.stack(list(kl_future)) if not isinstance(kl_future, Tensor) else kl_future
    if kl.dim() != 3:
        raise ValueError(f"kl_future must be (L, N, F) or L tensors (N, F), got "
                         f"{tuple(kl.shape)}")
    w = weights.to(kl)
    if w.dim() == 1:
        w = w[:, None]  # (L, 1): the same weight at every future step
    if w.shape[0] != kl.shape[0]:
        raise ValueError(f"{w.shape[0]} layer weights for {kl.shape[0]} layers of KL")
    return (w[:, None, :] * kl).sum(0).mean(-1)  # (L, N, F) → (N, F) → (N,)


def pooled_within_groups(values: Tensor, groups: Sequence[int]) -> Tensor:
    """(N,) each candidate's `values` replaced by the mean over the candidates of its group
    (`groups` (N,) labels: those the model predicts to make the same decision,
    `contingent.decision_groups`).

    Why, for the epistemic term: information gain is an expectation over a policy's
    outcomes, and a candidate is one sampled outcome of the policy it plans. Its own future
    KL also carries how far its optimisation got (docs/agent.md); averaged over the
    candidates of the same policy, that leftover evens out and what the policy itself
    tells remains.
    """
    labels = torch.as_tensor(np.asarray(groups), dtype=torch.long, device=values.device)
    if values.dim() != 1 or labels.shape != values.shape:
        raise ValueError(f"values and groups must both be (N,), got {tuple(values.shape)} "
                         f"and {tuple(labels.shape)}")
    sums = torch.zeros(int(labels.max()) + 1, dtype=values.dtype, device=values.device)
    counts = torch.zeros_like(sums)
    sums.index_add_(0, labels, values)
    counts.index_add_(0, labels, torch.ones_like(values))
    return (sums / counts)[labels]


def preference_variance(positions: Tensor, floor: float = MAD_FLOOR) -> Tensor:
    """σ² = median over candidates of |x_n − mean_n x|, averaged over steps and dims.

    positions (N, F, 2): the candidates' predicted positions at the future steps (the
    prior-rollout predictions x^p, in model units). The median is the usual one (the mean
    of the two middle values for an even N, `torch.quantile(·, 0.5)`). Returns a 0-d tensor
    ≥ `floor` (see `MAD_FLOOR`). High spread → weak preference (exploration); low → strong.
    """
    if positions.dim() != 3:
        raise ValueError(f"positions must be (N, F, 2), got {tuple(positions.shape)}")
    deviation = (positions - positions.mean(0, keepdim=True)).abs()  # (N, F, 2)
    mad = torch.quantile(deviation, 0.5, dim=0)  # (F, 2) median over candidates
    return mad.mean().clamp_min(floor)


def expected_free_energy(extrinsic: Tensor, epistemic: Tensor,
                         epistemic_weight: float = 1.0) -> Tensor:
    """G = extrinsic − epistemic_weight · epistemic, (N,); the candidate to pick has the lowest.

    THE SIGN CONVENTION: extrinsic is a cost (+), epistemic a value (−): a candidate that
    reaches the preferred goal and gains information scores low. `epistemic_weight` is 1
    for EFE-GLean and 0 for T-GLean (extrinsic value only); −1 flips the sign (tests).
    """
    if extrinsic.shape != epistemic.shape:
        raise ValueError(f"extrinsic {tuple(extrinsic.shape)} and epistemic "
                         f"{tuple(epistemic.shape)} must have the same shape (N,)")
    return extrinsic - epistemic_weight * epistemic


def refuted_by_the_past(past_fe: Tensor, margin: float) -> Tensor:
    """(N,) True where a candidate's belief explains the past worse than the best one's
    by more than `margin` nats of free energy (`past_fe`: each sample's evidence free
    energy after error regression); all False when `margin` is 0 (off).

    Why: a candidate is scored on its future only, and a belief that cannot explain what
    was observed (a goal-left hypothesis after a green CS) scores a *large* epistemic value,
    because its plan's posterior must move far from its prior to fit both the past and its
    own future. The KL then measures a contradiction, not an expected information gain.
    """
    if past_fe.dim() != 1:
        raise ValueError(f"past_fe must be (N,), got {tuple(past_fe.shape)}")
    if not (math.isfinite(margin) and margin >= 0):
        raise ValueError(f"the evidence margin must be a finite number >= 0, got {margin}")
    if margin == 0:
        return torch.zeros_like(past_fe, dtype=torch.bool)
    return past_fe > past_fe.min() + margin


def selection_probabilities(efe: Tensor, beta: float) -> Tensor:
    """(N,) P(π_n) ∝ exp(−β G_n), computed stably (shifted by min G)."""
    return torch.softmax(-beta * (efe - efe.min()), dim=0)


def select(efe: Tensor, rule: str = "argmin", beta: float = 1.0,
           generator: torch.Generator | None = None, previous_index: int | None = None,
           previous_efe: float | None = None) -> int:
    """The index of the candidate to execute, from its EFE (N,).

    rule 'argmin': the lowest G (the paper's choice, Appendix A); ties go to the lowest index.
    rule 'softmax': a draw from P ∝ exp(−β G) with `generator` (required); β → ∞ is argmin.
    rule 'sticky': keep `previous_index` unless a candidate *strictly* beats `previous_efe`
    (then argmin); without a previous plan it is argmin. `previous_index` is whatever label
    the caller uses for the plan it holds — the agent passes 0, the slot that carries the
    kept plan (plan generation re-fits it there).
    rule 'follow': the same test with `previous_index` the candidate followed so far and
    `previous_efe` the lowest G recorded when a candidate was last chosen (the reference
    code's rule: a sample index names one error-regression belief from step to step).
    """
    if efe.dim() != 1 or efe.numel() == 0:
        raise ValueError(f"efe must be a non-empty (N,) tensor, got {tuple(efe.shape)}")
    if rule == "argmin":
        return int(torch.argmin(efe))
    if rule == "softmax":
        if generator is None:
            raise ValueError("softmax selection needs a torch.Generator")
        if not beta > 0:
            raise ValueError(f"softmax selection needs beta > 0, got {beta}")
        probs = selection_probabilities(efe, beta).to("cpu", torch.float64)
        return int(torch.multinomial(probs, 1, generator=generator))
    if rule in ("sticky", "follow"):
        best = int(torch.argmin(efe))
        if previous_index is None or previous_efe is None:
            return best
        return best if float(efe[best]) < float(previous_efe) else int(previous_index)
    raise ValueError(f"unknown selection rule {rule!r}; one of {SELECTION_RULES}")
