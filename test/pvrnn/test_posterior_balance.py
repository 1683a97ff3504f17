"""The meta-prior that stored posteriors imply (`efe_glean_ros.pvrnn.posterior_balance`):
A fitted here under a known meta-prior, with the weights frozen, give that meta-prior back;
under another, the configured one is rejected (negative R²)."""

from __future__ import annotations

import pytest
import torch

from efe_glean_ros.pvrnn.config import HeadConfig, LayerConfig, ModelConfig
from efe_glean_ros.pvrnn.free_energy import evidence_free_energy
from efe_glean_ros.pvrnn.model import PVRNN
from efe_glean_ros.pvrnn.posterior_balance import implied_meta_prior

W_TRUE, W_FIRST_TRUE = 0.3, 1.0
ITERATIONS, GAMMA = 600, 0.993  # the lr falls 0.05 → 0.0008: the A come to rest


def _stationary_posterior(model: PVRNN, target: torch.Tensor, draws: int = 16):
    """A fitted to `target` by Adam under the model's own w, the expected free energy over
    `draws` noise samples per iteration, the lr annealed so the A come to rest."""
    batch, steps = target.shape[:2]
    a_mu, a_sigma = model.zero_adaptive(batch, steps)
    adaptive = [a.requires_grad_() for a in (*a_mu, *a_sigma)]
    opt = torch.optim.Adam(adaptive, lr=0.05)
    sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma=GAMMA)
    gen = torch.Generator().manual_seed(1)
    rep = target.repeat(draws, 1, 1)
    for _ in range(ITERATIONS):
        eps = [torch.randn((batch * draws, steps, a.shape[-1]), generator=gen) for a in a_mu]
        out = model([a.repeat(draws, 1, 1) for a in a_mu],
                    [a.repeat(draws, 1, 1) for a in a_sigma], eps)
        fe = evidence_free_energy(out.raw, rep, out.kl, model.config, first_step=True)
        opt.zero_grad()
        fe.total.backward()
        opt.step()
        sched.step()
    return [a.detach() for a in a_mu], [a.detach() for a in a_sigma]


def test_posteriors_fitted_under_a_known_meta_prior_give_it_back() -> None:
    torch.manual_seed(0)
    config = ModelConfig(layers=(LayerConfig(d=12, z=2, tau=2.0, w=W_TRUE,
                                             w_first=W_FIRST_TRUE),),
                         heads=(HeadConfig("position", 0, 2, "tanh"),), obs_dim=2)
    model = PVRNN(config, generator=torch.Generator().manual_seed(0))
    for p in model.parameters():
        p.requires_grad_(False)
    t = torch.linspace(0, 3, 12)
    target = torch.stack([torch.stack([0.5 * torch.sin(t + k), 0.4 * torch.cos(2 * t - k)], -1)
                          for k in range(6)])  # (6, 12, 2)
    a_mu, a_sigma = _stationary_posterior(model, target)
    layer = implied_meta_prior(model, a_mu, a_sigma, target, samples=128)["layers"][0]
    assert layer["fitted_w"] == pytest.approx(W_TRUE, rel=0.3), layer
    assert layer["fitted_w_first"] == pytest.approx(W_FIRST_TRUE, rel=0.3), layer
    assert layer["r2_w"] > 0.5 and layer["r2_configured_w"] > 0.5, layer

    wrong = PVRNN(config.with_layer_values("w", (10 * W_TRUE,)))
    wrong.load_state_dict(model.state_dict())
    rejected = implied_meta_prior(wrong, a_mu, a_sigma, target, samples=64)["layers"][0]
    assert rejected["r2_configured_w"] < 0, rejected


def test_no_samples_is_refused() -> None:
    config = ModelConfig(layers=(LayerConfig(d=4, z=1, tau=1.0, w=0.1),),
                         heads=(HeadConfig("position", 0, 2, "tanh"),), obs_dim=2)
    model = PVRNN(config)
    a_mu, a_sigma = model.zero_adaptive(1, 3)
    with pytest.raises(ValueError, match="samples must be >= 1"):
        implied_meta_prior(model, a_mu, a_sigma, torch.zeros(1, 3, 2), samples=0)
