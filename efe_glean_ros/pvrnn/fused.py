"""The evidence free energy of a window as a differentiable call with a hand-written backward.

Why: under plain autograd an Exp. 3 epoch records ~40 small ops per step and spends most
of its time in autograd bookkeeping (~35–80 ms per epoch on 2 cores). The
arithmetic and its derivation live in `tick_kernel` (all layers stepped in one matmul per
tick, the backward derived by hand); this module only makes that kernel a drop-in
`torch.autograd.Function`, so the trainer and the inspection tools just call `.backward()`
and get the gradients of the weights and of A. It computes exactly the quantity of
`model.forward` + `free_energy.evidence_free_energy` (tests compare values and gradients).

No gradient flows into the states held before the window (they are fixed), and
only `total` is differentiable (the parts are for logging).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from efe_glean_ros.pvrnn.free_energy import FreeEnergy
from efe_glean_ros.pvrnn.model import PVRNN, LayerState
from efe_glean_ros.pvrnn.tick_kernel import WindowKernel


def _flat_params(model: PVRNN) -> list[Tensor]:
    """Weights in `WindowKernel.model_grads` order: per layer, then the read-out (a layer
    without a top-down weight gets a 0-size stand-in, which never receives a gradient)."""
    out: list[Tensor] = []
    for p in model.layers:
        top = p.w_top if p.w_top is not None else p.w_dd.new_zeros(0)
        out += [p.w_dd, p.b_h, p.w_dz, top, p.w_mu, p.b_mu, p.w_sigma, p.b_sigma]
    return out + [model.w_out, model.b_out]


class _KernelFreeEnergy(torch.autograd.Function):
    """forward(ctx, kernel, eps, h0, d0, *A, *weights) → (total, rec, kl, per_seq);
    A = A^μ then A^σ per layer (B, T, z); eps packed (K, Z, B), h0/d0 (D, B)."""

    @staticmethod
    def forward(ctx, kernel: WindowKernel, eps: Tensor, h0: Tensor, d0: Tensor,
                *tensors: Tensor):
        n = kernel.layout.n_layers
        a_mu, a_sigma = tensors[:n], tensors[n:2 * n]
        p = kernel.layout.pack_adaptive([a.detach() for a in a_mu],
                                        [a.detach() for a in a_sigma])
        f = kernel.forward(p, eps, h0, d0)
        batch = p.shape[-1]
        ctx.kernel, ctx.pass_, ctx.batch = kernel, f, batch
        total = f.per_seq.mean()
        rec, kl = f.rec.sum() / batch, kernel.kl_per_layer()
        ctx.mark_non_differentiable(rec, kl, f.per_seq)
        return total, rec, kl, f.per_seq

    @staticmethod
    def backward(ctx, g_total: Tensor, *_unused: Tensor):
        kernel: WindowKernel = ctx.kernel
        n = kernel.layout.n_layers
        needs = ctx.needs_input_grad[4:]
        weights_needed = any(needs[2 * n:])
        grad, packed = kernel.backward(ctx.pass_, g_total / ctx.batch, weights_needed)
        a_grads = kernel.layout.unpack(grad[0]) + kernel.layout.unpack(grad[1])
        w_grads = kernel.model_grads(packed) if packed is not None else [None] * len(needs[2 * n:])
        out = [g if need else None
               for g, need in zip(a_grads + w_grads, needs, strict=True)]
        return (None,) * 4 + tuple(out)


def window_kernel(model: PVRNN, target: Tensor, first_step: bool = True,
                  rec_weight: Tensor | None = None) -> WindowKernel:
    """The kernel `fused_free_energy` runs for target (B, T, D) and rec_weight (T,) or
    (B, T): make it once to reuse it over many calls on the same target."""
    batch, steps = target.shape[:2]
    rw = None
    if rec_weight is not None:
        rw = torch.as_tensor(rec_weight, dtype=target.dtype)
        rw = (rw[:, None].expand(steps, batch) if rw.dim() == 1 else rw.T).contiguous()
    return WindowKernel(model, target.detach().permute(1, 2, 0).contiguous(), first_step, rw)


def fused_free_energy(model: PVRNN, a_mu: Sequence[Tensor], a_sigma: Sequence[Tensor],
                      eps: Sequence[Tensor], target: Tensor, *,
                      state: Sequence[LayerState] | None = None, first_step: bool = True,
                      rec_weight: Tensor | None = None,
                      kernel: WindowKernel | None = None) -> FreeEnergy:
    """Eq. 6 over a window, like `model(...)` + `evidence_free_energy`, with a fast backward.

    a_mu, a_sigma, eps: per layer (B, T, z); target (B, T, D) normalised; state: (h, d)
    per layer before the window (None: zeros); rec_weight: optional (T,) or (B, T).
    kernel: one from `window_kernel` for this target, first_step and rec_weight, reused
    call after call (a trainer's epochs); its weights are repacked from `model` here.
    `total` is differentiable w.r.t. the weights and A (not ε, target or state).
    """
    batch, _ = model._check(a_mu, a_sigma)
    if state is None:
        state = model.initial_state(batch)
    if kernel is None:
        kernel = window_kernel(model, target, first_step, rec_weight)
    else:
        kernel.reload_weights(model)
    layout = kernel.layout
    noise = layout.pack(eps, target.new_zeros((layout.ticks, layout.z, batch)))
    h0, d0 = layout.pack_state(state)
    total, rec, kl, per_seq = _KernelFreeEnergy.apply(
        kernel, noise, h0, d0, *a_mu, *a_sigma, *_flat_params(model))
    return FreeEnergy(total=total, rec=rec, kl=kl, per_sequence=per_seq)
