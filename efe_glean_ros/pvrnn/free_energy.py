r"""The evidence free energy of eq. 6, as small named terms.

    F_e = Σ_t [ Σ_l w_l,t · KL(q(z^l_t) ‖ p(z^l_t | d^l_{t−1}))  −  log p(x_t, ĝ | d_t) ]
          \_______________ complexity _______________/   \____ accuracy ____/

Sign convention: every term here is a cost (lower is better). The likelihood is a
fixed-variance Gaussian for continuous heads (σ² = 1 unless the head says otherwise,
`HeadConfig.precision`), so −log p is ½ (x − x̂)² / σ² up to a constant that is dropped (it
moves nothing); softmax heads use the categorical cross-entropy
−Σ x log softmax(x̂). Both are in the model's own (normalised) units. w_l,t is the layer's
meta-prior, replaced by `w_first` at a trial's first step (Table 1 caption).

Reduction: summed over channels, z units and steps of a sequence (eq. 6 is a sum over t),
then averaged over the batch, so that the loss of a full-batch epoch does not scale with the
number of sequences (the per-sequence values are kept in `per_sequence`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from efe_glean_ros.pvrnn.config import HeadConfig, ModelConfig


def gaussian_kl(mu_q: Tensor, log_sigma_q: Tensor, mu_p: Tensor, log_sigma_p: Tensor) -> Tensor:
    """KL(N(μq, σq²) ‖ N(μp, σp²)) of diagonal Gaussians, summed over the last axis.

    Shapes (..., z) → (...). In log σ so that a tiny σ stays exact:
        Σ_k [ log σp − log σq + (σq² + (μq − μp)²) / (2 σp²) − ½ ]
    """
    var_ratio = torch.exp(2.0 * (log_sigma_q - log_sigma_p))  # σq² / σp²
    mean_term = (mu_q - mu_p) ** 2 * torch.exp(-2.0 * log_sigma_p)  # (μq − μp)² / σp²
    return (log_sigma_p - log_sigma_q + 0.5 * (var_ratio + mean_term) - 0.5).sum(-1)


def reconstruction_nll(raw: Tensor, target: Tensor, heads: Sequence[HeadConfig],
                       head_weights: Tensor | None = None) -> Tensor:
    """−log p(x_t | d_t) per step: raw read-out (B, T, D) vs target (B, T, D) → (B, T).

    `raw` is the model's read-out before any softmax (a tanh head's tanh included); targets
    of softmax heads are one-hot (or any distribution), of continuous heads normalised values.
    head_weights (H, T): a factor per head and step, 0 where a head is not observed (a
    baseline without a goal; a plan whose future is given only its goal).
    """
    parts = []
    for head in heads:
        out, want = raw[..., head.channels], target[..., head.channels]
        if head.continuous:
            parts.append((0.5 * head.precision) * ((out - want) ** 2).sum(-1))
        else:
            parts.append(-(want * torch.log_softmax(out, dim=-1)).sum(-1))
    stacked = torch.stack(parts, dim=0)  # (H, B, T)
    if head_weights is not None:
        stacked = stacked * head_weights.to(stacked)[:, None, :]
    return stacked.sum(0)


def meta_prior_weights(config: ModelConfig, steps: int, first_step: bool,
                       dtype: torch.dtype = torch.float32,
                       device: torch.device | None = None) -> Tensor:
    """(L, steps) meta-prior per layer and step; column 0 is each layer's first-step weight
    (`ModelConfig.first_step_weights`) if `first_step`."""
    w = torch.tensor([layer.w for layer in config.layers], dtype=dtype, device=device)
    weights = w[:, None].expand(len(config.layers), steps).clone()
    if first_step and steps > 0:
        weights[:, 0] = torch.tensor(config.first_step_weights(), dtype=dtype, device=device)
    return weights


@dataclass
class FreeEnergy:
    """F_e and its parts. `total` carries gradients; the parts are for logs and tests."""

    total: Tensor  # () mean over the batch of per_sequence
    rec: Tensor  # () mean over the batch of Σ_t −log p(x_t | d_t)
    kl: Tensor  # (L,) mean over the batch of Σ_t KL_l,t, unweighted (w not applied)
    per_sequence: Tensor  # (B,) Σ_t [Σ_l w_l,t KL_l,t + rec_t]

    def as_floats(self) -> dict[str, float]:
        """{'loss', 'rec', 'kl', 'kl_0', 'kl_1', ...} as Python floats, for logging."""
        kl = self.kl.detach()
        out = {"loss": float(self.total.detach()), "rec": float(self.rec.detach()),
               "kl": float(kl.sum())}
        out.update({f"kl_{i}": float(v) for i, v in enumerate(kl)})
        return out


def evidence_free_energy(raw: Tensor, target: Tensor, kl_layers: Sequence[Tensor],
                         config: ModelConfig, first_step: bool = True,
                         rec_weight: Tensor | None = None, kl_scale: float = 1.0,
                         head_weights: Tensor | None = None) -> FreeEnergy:
    """Eq. 6 over a window from the model's read-out and per-layer KL.

    raw (B, T, D): `PVRNNOutput.raw`; target (B, T, D): normalised observations;
    kl_layers: per layer (B, T); first_step: the window starts the trial (w = w_first at
    column 0); rec_weight: optional (T,) or (B, T) factor on the accuracy term per step
    (e.g. 0 where nothing was observed); kl_scale: a factor on every meta-prior;
    head_weights (H, T): `reconstruction_nll`'s.
    """
    rec_bt = reconstruction_nll(raw, target, config.heads, head_weights)  # (B, T)
    if rec_weight is not None:
        rec_bt = rec_bt * rec_weight
    kl = torch.stack(list(kl_layers), dim=0)  # (L, B, T)
    w = meta_prior_weights(config, kl.shape[-1], first_step, kl.dtype, kl.device) * kl_scale
    per_sequence = rec_bt.sum(-1) + (w[:, None, :] * kl).sum((0, 2))  # (B,)
    return FreeEnergy(total=per_sequence.mean(), rec=rec_bt.sum(-1).mean(),
                      kl=kl.sum(-1).mean(-1), per_sequence=per_sequence)
