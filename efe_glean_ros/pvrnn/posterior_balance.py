r"""The meta-prior that a trained network's own posteriors imply, measured from its stored A.

Training minimises eq. 6 over the weights and every training sequence's adaptive vectors A
together, so when it ends the A sit where the expected gradient of the free energy with
respect to them vanishes:

    E_ε[ ∂rec/∂A_l ]  +  w_l · E_ε[ ∂KL_l,t≥1/∂A_l ]  +  w_l^first · E_ε[ ∂KL_l,0/∂A_l ]  ≈  0

(rec the accuracy term in this project's units, ½ Σ (x − x̂)² and the cross-entropy;
KL_l summed over the layer's z units; the other layers' KL terms reach A_l only through the
deterministic states and are left out of layer l's fit). Measuring the three expected
gradients at the stored A (Monte-Carlo over ε, as training sampled it) and fitting w_l and
w_l^first by least squares over layer l's entries of A gives the balance of accuracy and
complexity the network was trained under, in this project's units, whatever library
trained it. Why: the authors' configs state w in their library's units, and reconstruction
from the stored A cannot tell which factor that library applies (the A were fitted with it);
their stationarity can. R² says how much of the accuracy gradient the fit explains; the same
R² for the checkpoint's own w tests the configured conversion (negative: that w would move
the stored A more than leaving them alone would). The fit is a measurement with noise
(Adam's last steps jitter the A), not an identity: `docs/authors-models.md` gives its
figures on a network trained here with known w and on the authors' three.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor

from efe_glean_ros.pvrnn.free_energy import reconstruction_nll
from efe_glean_ros.pvrnn.model import PVRNN


def _gradients(model: PVRNN, a_mu: list[Tensor], a_sigma: list[Tensor], target: Tensor,
               eps: list[Tensor]) -> list[list[Tensor]]:
    """Per term (rec, then KL_l later and KL_l first for every layer), per layer, the
    gradient with respect to A^μ_l and A^σ_l stacked: (2, S, T, z)."""
    out = model(a_mu, a_sigma, eps)
    terms = [reconstruction_nll(out.raw, target, model.config.heads).sum()]
    for kl in out.kl:
        terms += [kl[:, 1:].sum(), kl[:, 0].sum()]
    n, grads = len(a_mu), []
    for k, term in enumerate(terms):
        g = torch.autograd.grad(term, [*a_mu, *a_sigma], retain_graph=k < len(terms) - 1,
                                allow_unused=True)
        grads.append([torch.stack([torch.zeros_like(p) if gi is None else gi
                                   for gi, p in ((g[i], a_mu[i]), (g[n + i], a_sigma[i]))])
                      for i in range(n)])
    return grads


def _fit(y: np.ndarray, x: np.ndarray) -> tuple[float, float]:
    """Least-squares k of y ≈ k x, and its R² (1: x explains y; ≤ 0: it does not)."""
    k = float(x @ y / max(x @ x, 1e-300))
    return k, _r2(y, x, k)


def _r2(y: np.ndarray, x: np.ndarray, k: float) -> float:
    return float(1.0 - ((y - k * x) ** 2).sum() / max((y ** 2).sum(), 1e-300))


def implied_meta_prior(model: PVRNN, a_mu: Sequence[Tensor], a_sigma: Sequence[Tensor],
                       target: Tensor, samples: int = 256, seed: int = 0) -> dict:
    """The meta-prior per layer that makes the stored A stationary (module docstring).

    w_l is fitted on the entries of A_l at steps t ≥ 1 (where only the later steps' KL
    reaches), then w_l^first on those at t = 0 with w_l's part taken out. target (S, T, D):
    the training set in the model's units (`PVRNN.normalise`), in the network's channel
    order. Returns {"layers": [{"fitted_w", "r2_w", "fitted_w_first", "r2_w_first",
    "configured_w", "r2_configured_w", "configured_w_first", "r2_configured_w_first"}],
    "samples", "seed"}."""
    if samples < 1:
        raise ValueError(f"samples must be >= 1, got {samples}")
    model = copy.deepcopy(model).double()  # the caller's model keeps its dtype
    mu = [a.detach().double().clone().requires_grad_() for a in a_mu]
    sigma = [a.detach().double().clone().requires_grad_() for a in a_sigma]
    target = target.double()
    gen = torch.Generator().manual_seed(seed)
    total = None
    for _ in range(samples):
        eps = [torch.randn(a.shape, generator=gen, dtype=torch.float64) for a in mu]
        g = _gradients(model, mu, sigma, target, eps)
        total = g if total is None else [[a + b for a, b in zip(ta, tb, strict=True)]
                                         for ta, tb in zip(total, g, strict=True)]
    mean = [[(v / samples).numpy() for v in term] for term in total]
    layers = []
    for i, lay in enumerate(model.config.layers):
        rec, later, first = mean[0][i], mean[1 + 2 * i][i], mean[2 + 2 * i][i]
        y, x = -rec[:, :, 1:].reshape(-1), later[:, :, 1:].reshape(-1)
        w, r2_w = _fit(y, x)
        w_cfg, w_first_cfg = lay.w, model.config.first_step_weights()[i]
        y0 = -rec[:, :, :1].reshape(-1)
        x0, later0 = first[:, :, :1].reshape(-1), later[:, :, :1].reshape(-1)
        w_first, r2_first = _fit(y0 - w * later0, x0)
        layers.append({"fitted_w": w, "r2_w": r2_w, "fitted_w_first": w_first,
                       "r2_w_first": r2_first, "configured_w": w_cfg,
                       "r2_configured_w": _r2(y, x, w_cfg), "configured_w_first": w_first_cfg,
                       "r2_configured_w_first": _r2(y0 - w_cfg * later0, x0, w_first_cfg)})
    return {"layers": layers, "samples": samples, "seed": seed}
