"""The PV-RNN of the paper (Section 3.1, eq. 3–5), as one PyTorch module.

Per layer l (bottom-up, layer 0 next to the outputs) and step t:

    z_t = μ^q_t + σ^q_t ⊙ ε_t                                     (reparameterisation)
    h_t = (1 − 1/τ) h_{t−1} + (1/τ) (W_dd d_{t−1} + W_dz z_t + W_top d^{l+1}_t + b_h)
    d_t = tanh(h_t)
    prior      μ^p_t = tanh(W_μ d_{t−1} + b_μ),  σ^p_t = exp(W_σ d_{t−1} + b_σ)
               (N(0, I) at the first step of a trial, or with `first_prior` 'learned'
               the same heads applied to d_0)
    posterior  μ^q_t = tanh(A^μ_t),  σ^q_t = clip(exp(A^σ_t), σ_min, σ_max)
    output     x̂_t = W_out d^0_t + b_out, softmax per categorical head, tanh per tanh head

The paper leaves the biases out "for brevity"; they are kept here. The state before a
trial's first step is h_0 = 0 (`initial_state` 'zero'), or a learned h_0 per layer with
d_0 = tanh(h_0) ('learned'): the authors' trained networks have one
(`docs/authors-models.md`).

Why the adaptive vectors A are *arguments*: the posterior is nothing but A, and three users
hold different A for the same weights: training (one A per training sequence), error
regression and planning (one A per sample). The module owns only weights and the input
normalisation.

Why the loop looks the way it does: z_t depends on A and ε only, never on the recurrent
state, so W_dz z (and, once the upper layer has run, W_top d^{l+1}) are computed for the
whole window at once; only `h ← a h + c (u_t + W_dd d)` stays sequential. Running the top
layer over the whole window first, then the layer below, is the same computation as
"top first within each step" because no layer feeds the one above it. The prior is a
function of d_{t−1} only and is likewise computed for the window in one go.
Prior *sampling* (`generate`) cannot be reordered (z_t depends on d_{t−1}) and steps
through time in the paper's order.

Units: the module works in normalised units (continuous channels in [−0.75, 0.75] over the
training data's range, categorical channels as they are); `normalise` / `denormalise`
convert, with the statistics stored as buffers so they travel with the weights.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor, nn

from efe_glean_ros.pvrnn.config import ModelConfig
from efe_glean_ros.pvrnn.free_energy import gaussian_kl


class LayerState(NamedTuple):
    """A layer's recurrent state after some step: h and d = tanh(h), each (B, d)."""

    h: Tensor
    d: Tensor


@dataclass
class PVRNNOutput:
    """What running a window gives back (lists are per layer, bottom-up)."""

    raw: Tensor  # (B, T, D) read-out before softmax: normalised units / logits
    pred: Tensor  # (B, T, D) predictions: normalised units / probabilities
    kl: list[Tensor]  # (B, T) KL(q ‖ p) per layer, summed over z (unweighted)
    state: list[LayerState]  # states at the window's last step (to continue from)
    z: list[Tensor] | None = None  # (B, T, z) posterior samples (return_latents)
    mu_q: list[Tensor] | None = None  # (B, T, z)
    sigma_q: list[Tensor] | None = None  # (B, T, z), clipped
    mu_p: list[Tensor] | None = None  # (B, T, z)
    sigma_p: list[Tensor] | None = None  # (B, T, z)
    d: list[Tensor] | None = None  # (B, T, d) deterministic states


@dataclass
class PriorRollout:
    """Free-running generation from the prior (lists per layer, bottom-up)."""

    raw: Tensor  # (B, T, D)
    pred: Tensor  # (B, T, D) normalised units / probabilities
    z: list[Tensor]  # (B, T, z)
    mu_p: list[Tensor]  # (B, T, z)
    sigma_p: list[Tensor]  # (B, T, z)
    state: list[LayerState]


def _uniform(shape: tuple[int, ...], fan_in: int, generator: torch.Generator | None) -> Tensor:
    """U(−1/√fan_in, 1/√fan_in): PyTorch's default Linear scale, from a passed generator."""
    bound = 1.0 / math.sqrt(fan_in)
    return (torch.rand(shape, generator=generator) * 2.0 - 1.0) * bound


class PVRNNLayer(nn.Module):
    """The weights of one layer; the arithmetic lives in `PVRNN` (it spans layers)."""

    def __init__(self, d: int, z: int, d_above: int | None,
                 generator: torch.Generator | None = None, learned_h0: bool = False) -> None:
        super().__init__()
        if learned_h0:  # registered only then: zero-start models keep their weight names
            self.h0 = nn.Parameter(torch.zeros(d))  # (d,) internal state before step 1
        self.w_dd = nn.Parameter(_uniform((d, d), d, generator))  # (d, d) recurrent
        self.b_h = nn.Parameter(torch.zeros(d))  # (d,)
        self.w_dz = nn.Parameter(_uniform((d, z), z, generator))  # (d, z) latent input
        self.w_top = (nn.Parameter(_uniform((d, d_above), d_above, generator))
                      if d_above is not None else None)  # (d, d_above) top-down
        self.w_mu = nn.Parameter(_uniform((z, d), d, generator))  # (z, d) prior mean
        self.b_mu = nn.Parameter(torch.zeros(z))
        self.w_sigma = nn.Parameter(_uniform((z, d), d, generator))  # (z, d) prior log σ
        self.b_sigma = nn.Parameter(torch.zeros(z))


class PVRNN(nn.Module):
    """Multi-layer PV-RNN with per-modality read-out heads; see the module docstring."""

    def __init__(self, config: ModelConfig, generator: torch.Generator | None = None) -> None:
        super().__init__()
        self.config = config
        sizes = [layer.d for layer in config.layers]
        self.layers = nn.ModuleList(
            PVRNNLayer(layer.d, layer.z, sizes[i + 1] if i + 1 < len(sizes) else None,
                       generator, config.initial_state == "learned")
            for i, layer in enumerate(config.layers))
        self.w_out = nn.Parameter(_uniform((config.obs_dim, sizes[0]), sizes[0], generator))
        self.b_out = nn.Parameter(torch.zeros(config.obs_dim))
        mask = torch.tensor(config.continuous_mask())
        self.register_buffer("continuous", mask)  # (D,) bool: normalised channels
        self.register_buffer("norm_centre", torch.zeros(config.obs_dim))  # (D,) data units
        self.register_buffer("norm_half", torch.ones(config.obs_dim))  # (D,) half range
        self._softmax = [h.channels for h in config.heads if h.kind == "softmax"]
        self._tanh = [h.channels for h in config.heads if h.kind == "tanh"]

    # ------------------------------------------------------------------ normalisation
    def set_normalisation(self, data: Tensor | np.ndarray) -> None:
        """Continuous channels: the data's [min, max] → [−r, r] (r = config.norm_range).

        A constant channel (max = min) maps to 0. Categorical channels are left alone.
        """
        x = torch.as_tensor(np.asarray(data), dtype=torch.float64).reshape(-1, self.config.obs_dim)
        lo, hi = x.min(0).values, x.max(0).values
        centre = torch.where(self.continuous, (lo + hi) / 2, torch.zeros_like(lo))
        half = (hi - lo) / 2
        half = torch.where(self.continuous & (half > 1e-12), half, torch.ones_like(half))
        self.norm_centre.copy_(centre.to(self.norm_centre.dtype))
        self.norm_half.copy_(half.to(self.norm_half.dtype))

    def normalise(self, x: Tensor) -> Tensor:
        """(…, D) data units → model units."""
        r = self.config.norm_range
        scaled = (x - self.norm_centre) / self.norm_half * r
        return torch.where(self.continuous, scaled, x)

    def denormalise(self, x: Tensor) -> Tensor:
        """(…, D) model units → data units (categorical channels unchanged)."""
        r = self.config.norm_range
        return torch.where(self.continuous, x / r * self.norm_half + self.norm_centre, x)

    # ------------------------------------------------------------------ helpers
    @property
    def dtype(self) -> torch.dtype:
        return self.w_out.dtype

    def initial_state(self, batch: int) -> list[LayerState]:
        """(h, d) per layer before a trial's first step, (batch, d) each: zeros, or the
        learned h_0 and d_0 = tanh(h_0) (`ModelConfig.initial_state`)."""
        if self.config.initial_state == "zero":
            return [LayerState(torch.zeros(batch, lay.d, dtype=self.dtype),
                               torch.zeros(batch, lay.d, dtype=self.dtype))
                    for lay in self.config.layers]
        return [LayerState(h, torch.tanh(h)) for h in
                (p.h0.detach().expand(batch, -1).clone() for p in self.layers)]

    @property
    def unit_first_prior(self) -> bool:
        """True if the prior of a trial's first step is N(0, I), not computed from d_0."""
        return self.config.first_prior == "unit"

    def zero_adaptive(self, batch: int, steps: int) -> tuple[list[Tensor], list[Tensor]]:
        """A^μ and A^σ of zeros (μ^q = 0, σ^q = 1), per layer (batch, steps, z)."""
        shapes = [(batch, steps, lay.z) for lay in self.config.layers]
        return ([torch.zeros(s, dtype=self.dtype) for s in shapes],
                [torch.zeros(s, dtype=self.dtype) for s in shapes])

    def sample_eps(self, batch: int, steps: int,
                   generator: torch.Generator | None) -> list[Tensor]:
        """ε ~ N(0, I) per layer (batch, steps, z), from the passed generator."""
        return [torch.randn((batch, steps, lay.z), generator=generator, dtype=self.dtype)
                for lay in self.config.layers]

    def zero_eps(self, batch: int, steps: int) -> list[Tensor]:
        """ε = 0: z is the posterior mean (deterministic read-outs, e.g. inspection)."""
        return [torch.zeros((batch, steps, lay.z), dtype=self.dtype)
                for lay in self.config.layers]

    def posterior(self, a_mu: Tensor, a_sigma: Tensor) -> tuple[Tensor, Tensor]:
        """(μ^q, log σ^q) from A, (B, T, z) each; σ clipped to [σ_min, σ_max]."""
        lo, hi = math.log(self.config.sigma_min), math.log(self.config.sigma_max)
        return torch.tanh(a_mu), torch.clamp(a_sigma, lo, hi)

    def prior(self, layer: int, d_prev: Tensor) -> tuple[Tensor, Tensor]:
        """(μ^p, log σ^p) from the layer's previous d, (…, d) → (…, z) each."""
        p = self.layers[layer]
        return (torch.tanh(d_prev @ p.w_mu.T + p.b_mu), d_prev @ p.w_sigma.T + p.b_sigma)

    def readout(self, d0: Tensor) -> tuple[Tensor, Tensor]:
        """Layer-0 d (…, d0) → (raw, pred), each (…, D): raw has the tanh heads' tanh
        applied, pred also the softmax over categorical heads."""
        raw = d0 @ self.w_out.T + self.b_out
        if self._tanh:
            bounded = torch.tanh(raw)
            keep = torch.ones(raw.shape[-1], dtype=torch.bool, device=raw.device)
            for sl in self._tanh:
                keep[sl] = False
            raw = torch.where(keep, raw, bounded)
        pred = raw
        if self._softmax:
            parts, at = [], 0
            for sl in self._softmax:
                parts.append(raw[..., at:sl.start])
                parts.append(torch.softmax(raw[..., sl], dim=-1))
                at = sl.stop
            parts.append(raw[..., at:])
            pred = torch.cat(parts, dim=-1)
        return raw, pred

    def _check(self, a_mu: Sequence[Tensor], a_sigma: Sequence[Tensor]) -> tuple[int, int]:
        n = self.config.n_layers
        if len(a_mu) != n or len(a_sigma) != n:
            raise ValueError(f"need A^μ and A^σ for {n} layers, got {len(a_mu)} and "
                             f"{len(a_sigma)}")
        batch, steps = a_mu[0].shape[:2]
        for i, lay in enumerate(self.config.layers):
            for name, a in (("A^mu", a_mu[i]), ("A^sigma", a_sigma[i])):
                if tuple(a.shape) != (batch, steps, lay.z):
                    raise ValueError(f"layer {i} {name} has shape {tuple(a.shape)}, want "
                                     f"{(batch, steps, lay.z)}")
        return batch, steps

    # ------------------------------------------------------------------ posterior run
    def _noise_and_state(self, batch: int, steps: int, eps, generator, state):
        """(ε, state) with the defaults: ε drawn from `generator` if not given (one of the
        two is required; zero_eps gives the mean), state zeros (a trial start) if None."""
        if eps is None:
            if generator is None:
                raise ValueError("pass eps or a torch.Generator (zero_eps for the mean)")
            eps = self.sample_eps(batch, steps, generator)
        return eps, self.initial_state(batch) if state is None else state

    def forward(self, a_mu: Sequence[Tensor], a_sigma: Sequence[Tensor],
                eps: Sequence[Tensor] | None = None, *,
                generator: torch.Generator | None = None,
                state: Sequence[LayerState] | None = None, first_step: bool = True,
                return_latents: bool = False) -> PVRNNOutput:
        """Run a window of T steps driven by the posterior q(z) = N(tanh A^μ, exp A^σ).

        a_mu, a_sigma: per layer (B, T, z). eps: per layer (B, T, z), or None to draw it
        from `generator` (one of the two is required; `zero_eps` gives the posterior mean).
        state: per layer the (h, d) at the step before the window (None: zeros, a trial
        start). first_step: the window's first step is the trial's first step, so its prior
        is N(0, I) where `unit_first_prior` (the meta-prior w_first is applied by the free
        energy, not here).
        """
        batch, steps = self._check(a_mu, a_sigma)
        eps, state = self._noise_and_state(batch, steps, eps, generator, state)
        n = self.config.n_layers
        d_seq: list[Tensor] = [torch.empty(0)] * n
        new_state: list[LayerState] = [state[i] for i in range(n)]
        zs, mus_q, logs_q, mus_p, logs_p, kls = ([None] * n for _ in range(6))
        for i in reversed(range(n)):  # top layer first: lower layers read its d_t
            lay, p = self.config.layers[i], self.layers[i]
            mu_q, log_q = self.posterior(a_mu[i], a_sigma[i])  # (B, T, z)
            z = mu_q + torch.exp(log_q) * eps[i]  # (B, T, z)
            u = z @ p.w_dz.T + p.b_h  # (B, T, d)
            if p.w_top is not None:
                u = u + d_seq[i + 1] @ p.w_top.T
            keep, gain = 1.0 - 1.0 / lay.tau, 1.0 / lay.tau
            h, d = state[i]
            ds = []
            for t in range(steps):
                h = keep * h + gain * (u[:, t] + d @ p.w_dd.T)  # (B, d)
                d = torch.tanh(h)
                ds.append(d)
            new_state[i] = LayerState(h, d)
            d_seq[i] = torch.stack(ds, dim=1)  # (B, T, d)
            d_prev = torch.cat([state[i].d[:, None], d_seq[i][:, :-1]], dim=1)  # (B, T, d)
            mu_p, log_p = self.prior(i, d_prev)  # (B, T, z)
            if first_step and self.unit_first_prior:  # N(0, I) at the trial's first step
                mu_p = torch.cat([torch.zeros_like(mu_p[:, :1]), mu_p[:, 1:]], dim=1)
                log_p = torch.cat([torch.zeros_like(log_p[:, :1]), log_p[:, 1:]], dim=1)
            kls[i] = gaussian_kl(mu_q, log_q, mu_p, log_p)  # (B, T)
            zs[i], mus_q[i], logs_q[i], mus_p[i], logs_p[i] = z, mu_q, log_q, mu_p, log_p
        raw, pred = self.readout(d_seq[0])  # (B, T, D)
        out = PVRNNOutput(raw=raw, pred=pred, kl=list(kls), state=new_state)
        if return_latents:
            out.z, out.mu_q, out.mu_p, out.d = list(zs), list(mus_q), list(mus_p), d_seq
            out.sigma_q = [torch.exp(x) for x in logs_q]
            out.sigma_p = [torch.exp(x) for x in logs_p]
        return out

    # ------------------------------------------------------------------ prior run
    def generate(self, batch: int, steps: int, generator: torch.Generator | None = None, *,
                 eps: Sequence[Tensor] | None = None,
                 state: Sequence[LayerState] | None = None,
                 first_step: bool = True) -> PriorRollout:
        """Free-running generation: z_t drawn from the prior, step by step, top first.

        eps: per layer (batch, steps, z), or None to draw from `generator` (zeros give the
        prior-mean trajectory). state: (h, d) per layer before the first generated step.
        """
        eps, state = self._noise_and_state(batch, steps, eps, generator, state)
        n = self.config.n_layers
        hs = [state[i].h for i in range(n)]
        ds = [state[i].d for i in range(n)]
        zs, mus, sigmas, d0s = ([[] for _ in range(n)], [[] for _ in range(n)],
                                [[] for _ in range(n)], [])
        for t in range(steps):
            for i in reversed(range(n)):
                lay, p = self.config.layers[i], self.layers[i]
                if first_step and t == 0 and self.unit_first_prior:
                    mu_p = torch.zeros(batch, lay.z, dtype=self.dtype)
                    log_p = torch.zeros_like(mu_p)
                else:
                    mu_p, log_p = self.prior(i, ds[i])  # (B, z)
                z = mu_p + torch.exp(log_p) * eps[i][:, t]  # (B, z)
                u = ds[i] @ p.w_dd.T + z @ p.w_dz.T + p.b_h
                if p.w_top is not None:
                    u = u + ds[i + 1] @ p.w_top.T  # the upper layer's d_t, already updated
                hs[i] = (1.0 - 1.0 / lay.tau) * hs[i] + u / lay.tau
                ds[i] = torch.tanh(hs[i])
                zs[i].append(z)
                mus[i].append(mu_p)
                sigmas[i].append(torch.exp(log_p))
            d0s.append(ds[0])
        raw, pred = self.readout(torch.stack(d0s, dim=1))
        stack = [[torch.stack(x, dim=1) for x in group] for group in (zs, mus, sigmas)]
        return PriorRollout(raw=raw, pred=pred, z=stack[0], mu_p=stack[1], sigma_p=stack[2],
                            state=[LayerState(hs[i], ds[i]) for i in range(n)])
