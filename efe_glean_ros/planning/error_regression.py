r"""Online posterior inference over the past window (paper Section 3.3).

At the current step, with c observations in model time, the past window covers model steps
[s, c), s = max(0, c − τ_p): it grows from the trial start and slides once c > τ_p. The
N samples are one batch: each has its own adaptive vectors A (B = N rows of every tensor)
and its own noise ε; nothing loops over samples in Python. Error regression minimises the
evidence free energy of eq. 6 over the window,

    F_e = Σ_{t∈[s,c)} [ Σ_l w_{l,t} KL(q(z^l_t) ‖ p(z^l_t | d^l_{t−1})) − log p(x_t, ĝ | d_t) ]

with `n_itr` Adam steps (lr 0.1) on A only — the weights are frozen by the caller
(`model.requires_grad_(False)`) — against what was actually observed. The goal channels of
the past targets hold the preferred goal ĝ: the paper's posterior is q(z_t | x_t, ĝ) with
ĝ "given at each time step", and the goal is never observed during a trial, so conditioning
the past on ĝ is the only reading that gives those channels a target.

The belief lives in an `AdaptiveWindow`: A over model steps [start, start + width) (the past
window followed by the future window the planner uses) and the recurrent state *before*
`start`, which is held fixed: no gradient reaches it. When the window slides, the held state
is advanced through the dropped steps with their current posterior mean (ε = 0) — the
deterministic summary of what was inferred there — and those columns of A are dropped.

Noise: with `resample=True` (the default) ε is drawn afresh at every Adam iteration
(stochastic variational inference, as PV-RNN error regression usually does): a fixed ε can
be fitted by the posterior itself, which is an artefact of the draw, not evidence. With
`resample=False` one ε per sample is drawn for the step and kept for all iterations.
Noise is drawn on the CPU from the caller's `torch.Generator` and then moved to the device,
so a seed gives the same draws on every device.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from efe_glean_ros.planning.adam_state import AdamState, PackedAdam
from efe_glean_ros.planning.profiles import KL_NORMS
from efe_glean_ros.pvrnn.free_energy import evidence_free_energy
from efe_glean_ros.pvrnn.model import PVRNN, LayerState
from efe_glean_ros.pvrnn.tick_kernel import WindowKernel


# --------------------------------------------------------------------------- helpers
def draw_eps(model: PVRNN, batch: int, steps: int, generator: torch.Generator,
             device: torch.device | str = "cpu") -> list[Tensor]:
    """ε ~ N(0, I) per layer, (batch, steps, z), drawn on the CPU from `generator`."""
    return [torch.randn((batch, steps, lay.z), generator=generator, dtype=model.dtype)
            .to(device) for lay in model.config.layers]


def zeros_eps(model: PVRNN, batch: int, steps: int,
              device: torch.device | str = "cpu") -> list[Tensor]:
    """ε = 0 per layer (batch, steps, z): runs the posterior mean."""
    return [torch.zeros((batch, steps, lay.z), dtype=model.dtype, device=device)
            for lay in model.config.layers]


def zero_state(model: PVRNN, batch: int, device: torch.device | str = "cpu") -> list[LayerState]:
    """(h, d) per layer, (batch, d): the state before a trial's first step, on `device`
    (zeros, or the model's learned h_0: `PVRNN.initial_state`)."""
    return [LayerState(s.h.to(device), s.d.to(device)) for s in model.initial_state(batch)]


def optimise_adaptive(model: PVRNN, a_mu: Sequence[Tensor], a_sigma: Sequence[Tensor],
                      target: Tensor, state: Sequence[LayerState], first_step: bool, *,
                      n_itr: int, lr: float, generator: torch.Generator,
                      eps: Sequence[Tensor] | None = None, resample: bool = True,
                      fused: bool = True, tol: float = 0.0, kl_scale: float = 1.0,
                      head_weights: Tensor | None = None, adam: AdamState | None = None
                      ) -> tuple[list[Tensor], list[Tensor], Tensor]:
    """`n_itr` Adam steps on A minimising Σ_n F_e,n over a window; returns (A^μ, A^σ, losses).

    a_mu, a_sigma: per layer (B, T, z) initial values (not modified); target (B, T, D);
    state: per layer (B, d), held. eps: per layer (B, T, z) used at every iteration when
    `resample` is False (drawn once from `generator` if None); with `resample` True a fresh
    ε is drawn from `generator` each iteration. The loss is the *sum* over samples, so each
    sample's gradient is that of its own F_e, whatever N. losses: (n_itr,) mean F_e per
    sample at each iteration (before its update), only as many as were run. fused=True
    runs the tick kernel (`_optimise_packed`), False plain autograd (the reference).
    kl_scale: a factor on every meta-prior of the window (`kl_scale_of`). head_weights
    (H, T): a factor per head and step on the accuracy term (`reconstruction_nll`); the
    tick kernel has none, so a fit with them runs on autograd. adam: where Adam's moments
    start (None: a fresh Adam); updated in place to where they end (`adam_state`).

    tol > 0 stops early once converged: when the mean F_e of the last `CONVERGENCE_WINDOW`
    iterations differs from that of the window before by at most tol × its size (means over
    windows, because a fresh ε per iteration makes single values noisy); at most `n_itr`.
    """
    batch, steps = a_mu[0].shape[:2]
    device = a_mu[0].device
    n = model.config.n_layers
    losses = torch.zeros(n_itr, dtype=torch.float64)
    if n_itr <= 0 or steps == 0:
        return [a.detach().clone() for a in a_mu], [a.detach().clone() for a in a_sigma], losses
    fixed = None if resample else (list(eps) if eps is not None
                                   else draw_eps(model, batch, steps, generator, device))

    def noise() -> list[Tensor]:
        return fixed if fixed is not None else draw_eps(model, batch, steps, generator, device)

    if fused and head_weights is None:
        return _optimise_packed(model, a_mu, a_sigma, target, state, first_step, n_itr, lr,
                                noise, tol, losses, kl_scale, adam)
    params = [a.detach().clone().requires_grad_(True) for a in (*a_mu, *a_sigma)]
    optimiser = torch.optim.Adam(params, lr=lr)
    if adam is not None:
        for p, m, v in zip(params, adam.m_mu + adam.m_sigma, adam.v_mu + adam.v_sigma,
                           strict=True):
            optimiser.state[p] = {"step": torch.tensor(float(adam.steps)),
                                  "exp_avg": m.clone(), "exp_avg_sq": v.clone()}
    for it in range(n_itr):
        optimiser.zero_grad(set_to_none=True)
        out = model(params[:n], params[n:], noise(), state=state, first_step=first_step)
        fe = evidence_free_energy(out.raw, target, out.kl, model.config, first_step=first_step,
                                  kl_scale=kl_scale, head_weights=head_weights)
        (fe.total * batch).backward()
        optimiser.step()
        losses[it] = float(fe.total.detach())
        if tol > 0 and converged(losses[:it + 1], tol):
            losses = losses[:it + 1]
            break
    if adam is not None:
        moments = [optimiser.state[p] for p in params]
        adam.m_mu, adam.m_sigma = ([s["exp_avg"] for s in moments[:n]],
                                   [s["exp_avg"] for s in moments[n:]])
        adam.v_mu, adam.v_sigma = ([s["exp_avg_sq"] for s in moments[:n]],
                                   [s["exp_avg_sq"] for s in moments[n:]])
        adam.steps += len(losses)
    return [p.detach() for p in params[:n]], [p.detach() for p in params[n:]], losses


def _optimise_packed(model: PVRNN, a_mu: Sequence[Tensor], a_sigma: Sequence[Tensor],
                     target: Tensor, state: Sequence[LayerState], first_step: bool,
                     n_itr: int, lr: float, noise, tol: float, losses: Tensor,
                     kl_scale: float = 1.0, adam: AdamState | None = None
                     ) -> tuple[list[Tensor], list[Tensor], Tensor]:
    """`optimise_adaptive` on the packed tick layout of `pvrnn.tick_kernel`: A, ε and the
    Adam moments are each one tensor, the gradient comes from the kernel's own backward
    (no autograd graph), and Adam is one fused update of that tensor (`PackedAdam`): the
    two paths agree to float rounding."""
    batch, steps = a_mu[0].shape[:2]
    kernel = WindowKernel(model, target.permute(1, 2, 0).contiguous(), first_step,
                          kl_scale=kl_scale)
    layout = kernel.layout
    p = layout.pack_adaptive(a_mu, a_sigma)
    eps = p.new_zeros((layout.ticks, layout.z, batch))
    h0, d0 = layout.pack_state(state)
    optimiser = (PackedAdam(p, lr) if adam is None else
                 PackedAdam(p, lr, layout.pack_adaptive(adam.m_mu, adam.m_sigma),
                            layout.pack_adaptive(adam.v_mu, adam.v_sigma), adam.steps))
    for it in range(n_itr):
        f = kernel.forward(p, layout.pack(noise(), eps), h0, d0)
        optimiser.step(kernel.backward(f, 1.0)[0])
        losses[it] = float(f.per_seq.sum()) / batch
        if tol > 0 and converged(losses[:it + 1], tol):
            losses = losses[:it + 1]
            break
    if adam is not None:
        m, v = optimiser.exp_avg, optimiser.exp_avg_sq
        adam.m_mu, adam.m_sigma = layout.unpack(m[0]), layout.unpack(m[1])
        adam.v_mu, adam.v_sigma = layout.unpack(v[0]), layout.unpack(v[1])
        adam.steps += len(losses)
    return layout.unpack(p[0]), layout.unpack(p[1]), losses


CONVERGENCE_WINDOW = 10  # iterations per mean in `converged`


def converged(losses: Tensor, tol: float, window: int = CONVERGENCE_WINDOW) -> bool:
    """|mean(last window) − mean(window before)| ≤ tol · |mean(window before)|."""
    if losses.numel() < 2 * window:
        return False
    last, before = losses[-window:].mean(), losses[-2 * window:-window].mean()
    return bool((last - before).abs() <= tol * before.abs())


# --------------------------------------------------------------------------- the belief
@dataclass
class AdaptiveWindow:
    """The agent's posterior over model time: A over [start, start + width), held state.

    a_mu, a_sigma: per layer (N, width, z). held: per layer (N, d), the state after model
    step start − 1 (zeros when start = 0: the trial start). Columns [0, c − start) are the
    past window, the rest the future window the planner uses. adam: the Adam moments of
    every column, kept between steps ('carried' `adam_state`), or None (a fresh Adam at
    every optimisation).
    """

    start: int
    a_mu: list[Tensor]
    a_sigma: list[Tensor]
    held: list[LayerState]
    adam: AdamState | None = None

    @classmethod
    def empty(cls, model: PVRNN, samples: int, device: torch.device | str = "cpu",
              carried: bool = False) -> AdaptiveWindow:
        """No columns yet, held state zero: the belief at a trial start; `carried`: keep
        Adam's moments from step to step."""
        a_mu = [torch.zeros((samples, 0, lay.z), dtype=model.dtype, device=device)
                for lay in model.config.layers]
        a_sigma = [a.clone() for a in a_mu]
        return cls(start=0, a_mu=a_mu, a_sigma=a_sigma, held=zero_state(model, samples, device),
                   adam=AdamState.zeros_like(a_mu, a_sigma) if carried else None)

    @property
    def width(self) -> int:
        return int(self.a_mu[0].shape[1])

    @property
    def samples(self) -> int:
        return int(self.a_mu[0].shape[0])

    def ensure_width(self, width: int) -> None:
        """Append zero columns (μ^q = 0, σ^q = 1) until the window is `width` wide."""
        extra = width - self.width
        if extra <= 0:
            return
        self.a_mu = [torch.cat([a, a.new_zeros((a.shape[0], extra, a.shape[2]))], 1)
                     for a in self.a_mu]
        self.a_sigma = [torch.cat([a, a.new_zeros((a.shape[0], extra, a.shape[2]))], 1)
                        for a in self.a_sigma]
        if self.adam is not None:
            self.adam.map_columns(
                lambda t: torch.cat([t, t.new_zeros((t.shape[0], extra, t.shape[2]))], 1))

    def slide_to(self, model: PVRNN, new_start: int) -> None:
        """Drop the columns before `new_start`, advancing the held state through them with
        their current posterior mean (ε = 0). Columns not yet in the window count as 0."""
        drop = new_start - self.start
        if drop <= 0:
            return
        self.ensure_width(drop)
        first = self.start == 0
        with torch.no_grad():
            out = model([a[:, :drop] for a in self.a_mu], [a[:, :drop] for a in self.a_sigma],
                        zeros_eps(model, self.samples, drop, self.a_mu[0].device),
                        state=self.held, first_step=first)
        self.held = list(out.state)
        self.a_mu = [a[:, drop:].contiguous() for a in self.a_mu]
        self.a_sigma = [a[:, drop:].contiguous() for a in self.a_sigma]
        if self.adam is not None:
            self.adam.map_columns(lambda t: t[:, drop:].contiguous())
        self.start = new_start


def fit_columns(model: PVRNN, window: AdaptiveWindow, width: int, target: Tensor,
                **options) -> tuple[list[Tensor], list[Tensor], Tensor]:
    """Optimise columns [0, width) of `window` against target (N, width, D) from its held
    state, write them back (with the window's Adam moments when it keeps them) and return
    (A^μ, A^σ of those columns, losses). options: those of `optimise_adaptive`."""
    adam = None if window.adam is None else window.adam.first(width)
    a_mu, a_sigma, losses = optimise_adaptive(
        model, [a[:, :width] for a in window.a_mu], [a[:, :width] for a in window.a_sigma],
        target, window.held, window.start == 0, adam=adam, **options)
    for i in range(model.config.n_layers):
        window.a_mu[i] = torch.cat([a_mu[i], window.a_mu[i][:, width:]], 1)
        window.a_sigma[i] = torch.cat([a_sigma[i], window.a_sigma[i][:, width:]], 1)
    if adam is not None:
        window.adam.put_first(adam)
    return a_mu, a_sigma, losses


@dataclass
class ErrorRegressionResult:
    """What error regression leaves besides the updated window (lists are per layer)."""

    losses: Tensor  # (n_itr,) mean F_e per sample at each iteration
    fe: Tensor  # (N,) F_e of each sample after ER, under the posterior sample `eps`
    state: list[LayerState]  # (N, d) per layer after model step c − 1: a posterior sample
    eps: list[Tensor]  # (N, P, z) the noise of that posterior sample


def past_free_energy(model: PVRNN, window: AdaptiveWindow, target: Tensor,
                     eps: Sequence[Tensor] | None = None, head_weights: Tensor | None = None
                     ) -> tuple[Tensor, list[LayerState]]:
    """(F_e per sample (N,), state after the window) of the past columns, no gradient.

    target (P, D) or (N, P, D): the normalised past observations (goal block = ĝ);
    eps per layer (N, P, z), or None for the posterior mean (ε = 0); head_weights (H, P).
    """
    n, steps = window.samples, target.shape[-2]
    target = target.expand(n, *target.shape[-2:])
    device = window.a_mu[0].device
    if eps is None:
        eps = zeros_eps(model, n, steps, device)
    with torch.no_grad():
        out = model([a[:, :steps] for a in window.a_mu], [a[:, :steps] for a in window.a_sigma],
                    eps, state=window.held, first_step=window.start == 0)
        fe = evidence_free_energy(out.raw, target, out.kl, model.config,
                                  first_step=window.start == 0, head_weights=head_weights)
    return fe.per_sequence, list(out.state)


def kl_scale_of(kl_norm: str, width: int) -> float:
    """The factor on the meta-prior when a window of `width` steps is fitted.

    'sum': 1, eq. 6 as in training. 'window-mean': 1 / width, a KL divided by the window's
    current size while the reconstruction is not, so that a long window fits its
    observations with a KL term a window-length weaker than training's. The authors'
    scripts leave the weighting of a window to their closed library and show neither
    (docs/agent.md); 'window-mean' is kept as the alternative to measure.
    """
    if kl_norm not in KL_NORMS:
        raise ValueError(f"kl_norm must be one of {KL_NORMS}, got {kl_norm!r}")
    return 1.0 if kl_norm == "sum" else 1.0 / max(1, width)


def error_regression(model: PVRNN, window: AdaptiveWindow, target: Tensor, *, n_itr: int,
                     lr: float, generator: torch.Generator, resample: bool = True,
                     fused: bool = True, tol: float = 0.0, kl_norm: str = "sum",
                     head_weights: Tensor | None = None) -> ErrorRegressionResult:
    """Fit the past columns [0, P) of `window` to the observations; updates `window` in place.

    target (P, D) or (N, P, D): the normalised observations of model steps
    [window.start, window.start + P) with the goal block set to ĝ. P = 0 (nothing observed
    yet in model time) does nothing and returns the held state. Afterwards one posterior
    sample per sample is drawn (fresh ε from `generator`) and run to the window's end: its
    state at t_c is where the prior rollout of the planner starts. kl_norm: `kl_scale_of`.
    head_weights (H, P): which heads are observed (`reconstruction_nll`; None: all).
    """
    n, steps = window.samples, target.shape[-2]
    device = window.a_mu[0].device
    if steps == 0:
        return ErrorRegressionResult(losses=torch.zeros(0, dtype=torch.float64),
                                     fe=torch.zeros(n, dtype=model.dtype, device=device),
                                     state=list(window.held), eps=zeros_eps(model, n, 0, device))
    window.ensure_width(steps)
    target = target.expand(n, steps, target.shape[-1])
    _, _, losses = fit_columns(model, window, steps, target, n_itr=n_itr, lr=lr,
                               generator=generator, resample=resample, fused=fused, tol=tol,
                               kl_scale=kl_scale_of(kl_norm, steps), head_weights=head_weights)
    eps = draw_eps(model, n, steps, generator, device)
    fe, state = past_free_energy(model, window, target, eps, head_weights)
    return ErrorRegressionResult(losses=losses, fe=fe, state=state, eps=eps)


def atanh_clipped(x: Tensor, limit: float = 0.999) -> Tensor:
    """atanh(x) with x clipped to ±`limit`: A^μ whose tanh gives a prior mean (finite)."""
    return torch.atanh(x.clamp(-limit, limit))


def log_sigma_clipped(model: PVRNN, sigma: Tensor) -> Tensor:
    """log σ clipped to the posterior's [log σ_min, log σ_max]: A^σ giving a prior σ."""
    lo, hi = math.log(model.config.sigma_min), math.log(model.config.sigma_max)
    return torch.log(sigma).clamp(lo, hi)
