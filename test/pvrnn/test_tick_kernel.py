"""The planner's hot loop (`pvrnn.tick_kernel`, `error_regression._optimise_packed`): the
all-layers-per-tick kernel gives the free energy and the gradients of A and of the weights
that autograd gives through `PVRNN.forward` + `evidence_free_energy`, for one, two and
three layers, at a trial's first step and later; the packed optimiser follows the autograd
optimiser; the packed Adam is torch's."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from efe_glean_ros.planning.adam_state import PackedAdam
from efe_glean_ros.planning.error_regression import optimise_adaptive
from efe_glean_ros.pvrnn.config import HeadConfig, LayerConfig, ModelConfig, preset
from efe_glean_ros.pvrnn.free_energy import evidence_free_energy
from efe_glean_ros.pvrnn.fused import _flat_params
from efe_glean_ros.pvrnn.model import PVRNN, LayerState
from efe_glean_ros.pvrnn.tick_kernel import WindowKernel


def three_layers() -> ModelConfig:
    return ModelConfig(layers=(LayerConfig(d=6, z=2, tau=1.0, w=0.1),
                               LayerConfig(d=5, z=1, tau=3.0, w=0.2),
                               LayerConfig(d=3, z=2, tau=6.0, w=0.3)),
                       heads=(HeadConfig("position", 0, 2, "linear"),
                              HeadConfig("colour", 2, 3, "softmax"),
                              HeadConfig("extra", 5, 1, "linear")), obs_dim=6, name="three")


CONFIGS = {"exp1": preset(1), "exp2": preset(2), "exp3": preset(3), "three": three_layers(),
           # the authors' networks: a learned h_0 and a first prior computed from d_0
           "learned-start": replace(preset(2), initial_state="learned", first_prior="learned"),
           "tanh-heads": replace(preset(3), heads=tuple(replace(h, kind="tanh")
                                                       for h in preset(3).heads)),
           # Gaussian heads of other precisions (LibPvrnn's "fc" layers: 2), both kinds
           "precisions": replace(preset(3), heads=tuple(
               replace(h, kind="tanh" if i % 2 else "linear", precision=(2.0, 0.5, 1.0, 3.0)[i])
               for i, h in enumerate(preset(3).heads)))}


def random_case(config: ModelConfig, batch: int, steps: int, first: bool, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    model = PVRNN(config, g).double()
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.2 * torch.randn(p.shape, generator=g, dtype=p.dtype))

    def rand(*shape: int, scale: float = 1.0) -> torch.Tensor:
        return scale * torch.randn(shape, generator=g, dtype=torch.float64)

    a_mu = [rand(batch, steps, lay.z).requires_grad_() for lay in config.layers]
    a_sigma = [rand(batch, steps, lay.z, scale=2.0) for lay in config.layers]
    with torch.no_grad():
        a_sigma[0][0, 0, 0] = -30.0  # clipped: no gradient there
    a_sigma = [a.requires_grad_() for a in a_sigma]
    eps = [rand(batch, steps, lay.z) for lay in config.layers]
    state = model.initial_state(batch) if first else [
        LayerState(rand(batch, lay.d, scale=0.3), torch.tanh(rand(batch, lay.d)))
        for lay in config.layers]
    target = torch.rand((batch, steps, config.obs_dim), generator=g, dtype=torch.float64)
    return model, a_mu, a_sigma, eps, state, target


@pytest.mark.parametrize("name", sorted(CONFIGS))
@pytest.mark.parametrize("first", [True, False])
@pytest.mark.parametrize("steps", [1, 5])
def test_kernel_equals_autograd(name, first, steps):
    model, a_mu, a_sigma, eps, state, target = random_case(CONFIGS[name], 3, steps, first)
    rec_weight = torch.rand((3, steps), dtype=torch.float64)
    out = model(a_mu, a_sigma, eps, state=state, first_step=first)
    ref = evidence_free_energy(out.raw, target, out.kl, model.config, first_step=first,
                               rec_weight=rec_weight)
    (ref.total * 3).backward()

    kernel = WindowKernel(model, target.permute(1, 2, 0).contiguous(), first,
                          rec_weight.T.contiguous())
    lay = kernel.layout
    p = lay.pack_adaptive([a.detach() for a in a_mu], [a.detach() for a in a_sigma])
    f = kernel.forward(p, lay.pack(eps, p.new_zeros((lay.ticks, lay.z, 3))),
                       *lay.pack_state(state))
    grad, weights = kernel.backward(f, 1.0, weight_grads=True)

    torch.testing.assert_close(f.per_seq, ref.per_sequence, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(kernel.kl_per_layer(), ref.kl, rtol=1e-12, atol=1e-12)
    for mine, theirs in zip(lay.unpack(grad[0]) + lay.unpack(grad[1]), a_mu + a_sigma,
                            strict=True):
        torch.testing.assert_close(mine, theirs.grad, rtol=1e-10, atol=1e-12)
    assert float(lay.unpack(grad[1])[0][0, 0, 0]) == 0.0
    for mine, param in zip(kernel.model_grads(weights), _flat_params(model), strict=True):
        if mine is None:
            assert param.numel() == 0
        else:
            torch.testing.assert_close(mine, param.grad, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("resample", [True, False])
def test_packed_optimiser_follows_the_autograd_optimiser(resample):
    model, a_mu, a_sigma, _, state, target = random_case(preset(2), 4, 6, first=False)
    model.requires_grad_(False)
    runs = []
    for fused in (True, False):
        gen = torch.Generator().manual_seed(3)
        runs.append(optimise_adaptive(model, [a.detach() for a in a_mu],
                                      [a.detach() for a in a_sigma], target, state, False,
                                      n_itr=30, lr=0.1, generator=gen, resample=resample,
                                      fused=fused))
    (fast_mu, fast_sigma, fast_loss), (ref_mu, ref_sigma, ref_loss) = runs
    torch.testing.assert_close(fast_loss, ref_loss, rtol=1e-9, atol=1e-9)
    for mine, theirs in zip(fast_mu + fast_sigma, ref_mu + ref_sigma, strict=True):
        torch.testing.assert_close(mine, theirs, rtol=1e-8, atol=1e-10)


def test_packed_adam_is_torch_adam():
    g = torch.Generator().manual_seed(0)
    start = torch.randn((3, 4), generator=g, dtype=torch.float64)
    grads = [torch.randn((3, 4), generator=g, dtype=torch.float64) for _ in range(5)]
    mine, theirs = start.clone(), start.clone().requires_grad_()
    adam, reference = PackedAdam(mine, 0.1), torch.optim.Adam([theirs], lr=0.1)
    for grad in grads:
        adam.step(grad)
        theirs.grad = grad.clone()
        reference.step()
    torch.testing.assert_close(mine, theirs.detach(), rtol=1e-12, atol=1e-14)


def test_kl_scale_is_a_scaled_meta_prior_on_both_paths():
    """kl_scale multiplies every meta-prior of the window: the packed and the autograd
    optimisers agree under it, and it is the same fit as a model whose w (and first-step
    weight) are scaled; 'window-mean' is 1 / width."""
    from efe_glean_ros.planning.error_regression import kl_scale_of

    model, a_mu, a_sigma, _, state, target = random_case(preset(3), 3, 5, first=True)
    model.requires_grad_(False)
    scaled = PVRNN(preset(3).with_layer_values("w", (0.005 / 5, 0.01 / 5))
                   .with_layer_values("w_first", (1 / 5, 1 / 5))).double()
    scaled.load_state_dict(model.state_dict())
    scaled.requires_grad_(False)
    runs = []
    for net, fused, scale in ((model, True, 0.2), (model, False, 0.2), (scaled, True, 1.0)):
        runs.append(optimise_adaptive(net, [a.detach() for a in a_mu],
                                      [a.detach() for a in a_sigma], target, state, True,
                                      n_itr=20, lr=0.1, generator=torch.Generator().manual_seed(5),
                                      fused=fused, kl_scale=scale))
    for other in runs[1:]:
        for mine, theirs in zip(runs[0][0] + runs[0][1], other[0] + other[1], strict=True):
            torch.testing.assert_close(mine, theirs, rtol=1e-8, atol=1e-10)
    unscaled = optimise_adaptive(model, [a.detach() for a in a_mu],
                                 [a.detach() for a in a_sigma], target, state, True, n_itr=20,
                                 lr=0.1, generator=torch.Generator().manual_seed(5))
    assert not torch.allclose(unscaled[0][0], runs[0][0][0])
    assert kl_scale_of("sum", 40) == 1.0 and kl_scale_of("window-mean", 40) == 1 / 40
    with pytest.raises(ValueError, match="kl_norm must be one of"):
        kl_scale_of("mean", 4)
