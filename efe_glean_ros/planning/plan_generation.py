r"""Plan generation over the future window and the scores of the candidates.

With c observations in model time, the past window [s, c) and the F future steps [c, c + F):

1. Future sampling: from each sample's posterior state after step c − 1 (a posterior sample,
   `ErrorRegressionResult.state`), run the network forward on its *prior*, z_t = μ^p_t +
   σ^p_t ε_t, to get the mean predictions x^p_t and g^p_t at every future step
   (`rollout_prior`; at a trial's first step the prior is N(0, I)).
2. Plan generation: optimise each sample's A over past + future (`n_itr` Adam steps, lr
   0.1) to minimise the evidence free energy with the past observations (goal block ĝ) as
   targets in the past and the sample's own predictions x^p, g^p in the future.
3. Scores (`efe_terms`): the extrinsic term from the predicted goal ḡ in the future window
   against ĝ, scaled by the MAD precision 1/σ² (σ² from the spread of the rollout's
   predicted positions x^p across candidates), the epistemic term from the future KL of
   the optimised posterior (run with ε = 0), and G = extrinsic − epistemic.
   The candidate plan and ḡ are the optimised posterior-mean run's predictions. The other
   reading of the paper's "x^p_{t_c+1}", the prior rollout's x^p, g^p, checked the CS far
   less often with the shipped Exp. 2 model (1/10 trials against 7/10, paper settings):
   the rollout's goal prediction is not conditioned on ĝ, so its extrinsic term differs
   widely across candidates and favours the direct paths, while the posterior's ḡ is held
   near ĝ by the past targets, leaving the choice to the epistemic term.
   Where the future A start (`init`): 'zero', the paper's, at A = 0 (μ^q 0, σ^q 1) at a
   trial's first plan and from then on at the A the sync left; 'prior', at every step at
   each sample's own prior rollout (μ^p, σ^p; the past columns keep the sync's A). Why it
   matters: at the first plan, 100 iterations from A = 0 leave a KL residual of about 5
   nats per step in Exp. 3's fast layer (0.4 from the prior), so the epistemic term, and
   with it the argmin over N candidates, ranks how far each sample's optimisation got,
   not how much its future informs. Starting from the prior at the first plan only is
   not enough: the sync then averages priors whose σ differ by orders of magnitude, and
   the next steps' KL residual is as large (docs/agent.md, "Where the plan starts").
4. Sync (`average_adaptive`): after selection, every sample's A over the whole window is
   reset to the mean over the candidates (Fig. 1a (iii)); it is the next step's warm start.

Everything is one batch over the N samples; shapes are noted as (N, F, D) etc.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from efe_glean_ros.planning.efe_terms import (
    MAD_FLOOR,
    epistemic_term,
    expected_free_energy,
    extrinsic_term,
    preference_variance,
)
from efe_glean_ros.planning.error_regression import (
    AdaptiveWindow,
    ErrorRegressionResult,
    atanh_clipped,
    draw_eps,
    fit_columns,
    kl_scale_of,
    log_sigma_clipped,
    zeros_eps,
)
from efe_glean_ros.planning.profiles import PLAN_INITS
from efe_glean_ros.pvrnn.free_energy import meta_prior_weights
from efe_glean_ros.pvrnn.model import PVRNN, LayerState


@dataclass
class PriorPrediction:
    """A free-running prior rollout (lists per layer, bottom-up)."""

    pred: Tensor  # (N, F, D) mean predictions x^p, g^p: normalised units / probabilities
    mu_p: list[Tensor]  # (N, F, z) prior means
    sigma_p: list[Tensor]  # (N, F, z) prior standard deviations
    state: list[LayerState]  # (N, d) after the last step


def rollout_prior(model: PVRNN, state: Sequence[LayerState], eps: Sequence[Tensor],
                  first_step: bool) -> PriorPrediction:
    """Generate from the prior, top layer first at every step, from held states (no grad).

    state: per layer (N, d) after the step before the rollout; eps: per layer (N, F, z);
    first_step: the rollout's first step is the trial's first (prior N(0, I) there, where
    the model's `unit_first_prior`).
    Same arithmetic as `PVRNN.generate`, but every tensor stays on the states' device.
    """
    n_layers = model.config.n_layers
    steps = eps[0].shape[1]
    hs = [state[i].h for i in range(n_layers)]
    ds = [state[i].d for i in range(n_layers)]
    mus: list[list[Tensor]] = [[] for _ in range(n_layers)]
    sigmas: list[list[Tensor]] = [[] for _ in range(n_layers)]
    d0s = []
    with torch.no_grad():
        for t in range(steps):
            for i in reversed(range(n_layers)):
                lay, p = model.config.layers[i], model.layers[i]
                if first_step and t == 0 and model.unit_first_prior:
                    mu_p = torch.zeros_like(eps[i][:, 0])
                    log_p = torch.zeros_like(mu_p)
                else:
                    mu_p, log_p = model.prior(i, ds[i])  # (N, z)
                sigma_p = torch.exp(log_p)
                z = mu_p + sigma_p * eps[i][:, t]  # (N, z)
                u = ds[i] @ p.w_dd.T + z @ p.w_dz.T + p.b_h  # (N, d)
                if p.w_top is not None:
                    u = u + ds[i + 1] @ p.w_top.T  # the layer above, already at step t
                hs[i] = (1.0 - 1.0 / lay.tau) * hs[i] + u / lay.tau
                ds[i] = torch.tanh(hs[i])
                mus[i].append(mu_p)
                sigmas[i].append(sigma_p)
            d0s.append(ds[0])
        _, pred = model.readout(torch.stack(d0s, dim=1))  # (N, F, D)
    return PriorPrediction(pred=pred, mu_p=[torch.stack(m, 1) for m in mus],
                           sigma_p=[torch.stack(s, 1) for s in sigmas],
                           state=[LayerState(hs[i], ds[i]) for i in range(n_layers)])


@dataclass
class PlanResult:
    """The N candidates of one step and their scores (model units unless said)."""

    rollout: PriorPrediction  # the prior predictions x^p, g^p that served as targets
    plan: Tensor  # (N, F, D) the candidate plans: x^p (rollout) or the posterior's run
    posterior_pred: Tensor  # (N, F, D) the optimised posterior's predictions (ε = 0)
    positions: Tensor  # (N, F, 2) metres: plan's position head
    goal_pred: Tensor  # (N, F, G) plan's goal block, the ḡ of the extrinsic term
    kl_future: Tensor  # (L, N, F) KL(q ‖ p) per layer at the future steps (unweighted)
    extrinsic: Tensor  # (N,) as it enters G (scaled by 1/σ²)
    epistemic: Tensor  # (N,) meta-prior-weighted future KL (before epistemic_weight)
    efe: Tensor  # (N,) G = extrinsic − epistemic_weight · epistemic
    mad: Tensor  # () the measured prior-preference variance (MAD), floored
    sigma2: Tensor  # () the σ² used in the extrinsic term (the MAD, or 1 without it)
    losses: Tensor  # (n_itr,) mean F_e per sample over past + future, per iteration
    a_mu: list[Tensor]  # per layer (N, P + F, z): each candidate's optimised A^μ, before the
    # sync averages them (μ^q = tanh(A^μ); the paper's Fig. A2–A3)


def generate_plans(model: PVRNN, window: AdaptiveWindow, past_target: Tensor,
                   er: ErrorRegressionResult, n_future: int, goal_pref: Tensor, *,
                   n_itr: int, lr: float, generator: torch.Generator,
                   epistemic_weight: float = 1.0, extrinsic_scale: float = 1.0,
                   use_mad: bool = True,
                   resample: bool = True, fused: bool = True,
                   mad_floor: float = MAD_FLOOR, held_target: Tensor | None = None,
                   tol: float = 0.0,
                   kl_norm: str = "sum", init: str = "zero") -> PlanResult:
    """Roll out, optimise past + future A, and score the N candidates; updates `window`.

    past_target (P, D): normalised observations of the past columns (goal block ĝ), P ≥ 0;
    er: the error-regression result of this step (its state is the rollout's start, its
    ε the past noise when `resample` is False); n_future F ≥ 1; goal_pref (G,) ĝ in model
    units. epistemic_weight / use_mad select the agent: EFE-GLean (1, True) or T-GLean
    (0, False: σ² = 1); extrinsic_scale multiplies the extrinsic term (0.5: eq. 7's
    1/(2σ²)). With `resample` False each sample keeps one ε for the whole step
    (past: ER's posterior sample; future: the rollout's noise) and is scored under it;
    otherwise ε is redrawn every iteration and the plan is scored at ε = 0.
    held_target (F', D): for sticky selection, slot 0 carries the plan kept from the last
    step; its future targets are that plan's own remaining predictions instead of a new
    rollout (the first min(F', F) future steps), so it is re-fitted and re-scored, not new.
    tol: stop the
    optimisation once converged (`error_regression.converged`; 0: always `n_itr`).
    kl_norm: how the KL enters the fit (`error_regression.kl_scale_of`, over past +
    future); the epistemic term of G always takes the meta-prior as it is. init: where the
    future A start, 'zero' or 'prior' (the module docstring).
    """
    if init not in PLAN_INITS:
        raise ValueError(f"init must be one of {PLAN_INITS}, got {init!r}")
    config = model.config
    n, steps = window.samples, past_target.shape[-2]
    device = window.a_mu[0].device
    width = steps + n_future
    window.ensure_width(width)
    first = window.start == 0
    pos, goal = config.head("position").channels, config.head("goal").channels

    # 1. future sampling from each sample's posterior state at t_c
    eps_future = draw_eps(model, n, n_future, generator, device)
    rollout = rollout_prior(model, er.state, eps_future, first_step=first and steps == 0)
    if init == "prior":
        start_at_prior(model, window, rollout, steps)

    # 2. plan generation: past observations and own predictions as targets
    target = torch.cat([past_target.expand(n, steps, config.obs_dim), rollout.pred], 1)
    if held_target is not None and held_target.shape[0] > 0:
        kept = min(held_target.shape[0], n_future)
        target[0, steps:steps + kept] = held_target[:kept]
    fixed_eps = [torch.cat([e, f], 1) for e, f in zip(er.eps, eps_future, strict=True)] \
        if steps > 0 else eps_future
    a_mu, a_sigma, losses = fit_columns(
        model, window, width, target, n_itr=n_itr, lr=lr, generator=generator,
        eps=fixed_eps, resample=resample, fused=fused, tol=tol,
        kl_scale=kl_scale_of(kl_norm, width))

    # 3. scores of the optimised candidates
    eval_eps = zeros_eps(model, n, width, device) if resample else fixed_eps
    with torch.no_grad():
        out = model(a_mu, a_sigma, eval_eps, state=window.held, first_step=first)
    posterior_pred = out.pred[:, steps:]  # (N, F, D)
    plan = posterior_pred  # (N, F, D)
    kl_future = torch.stack([k[:, steps:] for k in out.kl])  # (L, N, F)
    w = meta_prior_weights(config, width, first, model.dtype, device)[:, steps:]  # (L, F)
    mad = preference_variance(rollout.pred[..., pos], floor=mad_floor)
    sigma2 = mad if use_mad else torch.ones((), dtype=model.dtype, device=device)
    extrinsic = extrinsic_scale * extrinsic_term(plan[..., goal], goal_pref, sigma2)
    positions = model.denormalise(plan)[..., pos]
    epistemic = epistemic_term(kl_future, w)
    efe = expected_free_energy(extrinsic, epistemic, epistemic_weight)
    return PlanResult(rollout=rollout, plan=plan, posterior_pred=posterior_pred,
                      positions=positions, goal_pred=plan[..., goal],
                      kl_future=kl_future, extrinsic=extrinsic, epistemic=epistemic, efe=efe,
                      mad=mad, sigma2=sigma2, losses=losses, a_mu=a_mu)


def start_at_prior(model: PVRNN, window: AdaptiveWindow, rollout: PriorPrediction,
                   steps: int) -> None:
    """Window columns [steps, steps + F) ← each sample's own prior rollout (μ^p, σ^p), in
    place: a belief that expects what its own prior does, before it sees (or fits) it."""
    n_future = rollout.mu_p[0].shape[1]
    for i in range(model.config.n_layers):
        window.a_mu[i][:, steps:steps + n_future] = atanh_clipped(rollout.mu_p[i])
        window.a_sigma[i][:, steps:steps + n_future] = log_sigma_clipped(model,
                                                                         rollout.sigma_p[i])


def average_adaptive(window: AdaptiveWindow, keep: int | None = None) -> None:
    """Sync: every sample's A (all columns) ← the mean over the N candidates, in place.

    keep: for sticky selection, the index of the selected candidate, whose A is copied
    into slot 0 (which then carries the kept plan into the next step) instead of the mean.
    """
    def synced(a: Tensor) -> Tensor:
        out = a.mean(0, keepdim=True).expand_as(a).contiguous()
        if keep is not None:
            out[0] = a[keep]
        return out

    window.a_mu = [synced(a) for a in window.a_mu]
    window.a_sigma = [synced(a) for a in window.a_sigma]
    if window.adam is not None:  # the authors' scripts average the moments with A
        window.adam.map_columns(synced)
