r"""Where each layer of a window sits in the tick kernel's skewed time and packed features,
and the model's weights packed as the matrices of one tick.

Why its own module: the tick kernel (`tick_kernel`), its working tensors (`tick_buffers`)
and its C loops (`native_tick_loops`) all index by this layout and multiply by these
matrices; this module holds the layout alone, no arithmetic of the free energy.

Ticks. Layer l reads the layer above at the *same* step t (top-down input d^{l+1}_t), so
all layers cannot run step t at once. Instead layer l runs step t at tick k = t + s_l with
the skew s_l = L − 1 − l (the top layer first): then every input a layer needs at tick k —
its own d and h at the step before and the upper layer's d at this step — was produced at
tick k − 1. Over the window of T steps there are K = T + L − 1 ticks; a layer outside its
steps at a tick is padding: before its first step it is held at the state before the window
(`held_cols`), after its last step it computes values nothing reads.

Everything per layer lives in this skewed time, packed along the feature axis, bottom layer
first, feature-major (the batch is the last, contiguous axis, so that every block of a tick's
rows is one contiguous slab and the elementwise calls run vectorised): A as (2, K, Z, B) =
(A^μ, A^σ) of all layers, ε and z as (K, Z, B), the state as (K + 1, D, B) with index 0 the
held state. Padding entries of A and ε are 0 and carry no
weight in the free energy, so their gradient is exactly 0 and Adam leaves them at 0. The
weights are packed once per kernel (`PackedWeights`): R (D × D) holds W_ddᵀ on the diagonal
blocks and W_topᵀ above them; Wz (Z × D) and the prior's W_μᵀ, W_σᵀ (D × Z) are block
diagonal, all in the logistic domain of `tick_kernel`'s docstring.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from efe_glean_ros.pvrnn.config import ModelConfig
from efe_glean_ros.pvrnn.free_energy import meta_prior_weights
from efe_glean_ros.pvrnn.model import PVRNN, LayerState


class TickLayout:
    """Where each layer sits in packed features and skewed time, for a window of T steps.

    d_off[l], z_off[l]: first column of layer l in the state (D) and latent (Z) axes;
    skew[l]: the tick of its step 0; held_cols[k]: columns [0, held_cols[k]) are held at the
    pre-window state after tick k (the lower layers not started yet; 0 once all run);
    kl_w (K, Z, 1): the meta-prior of each latent at each tick, 0 on padding; prior_mask
    (K, Z, 1) or None: 0 where the prior is N(0, I) (each layer's step 0 of a trial, unless
    the model's first prior is learned).
    """

    def __init__(self, config: ModelConfig, steps: int, first_step: bool,
                 dtype: torch.dtype, device: torch.device) -> None:
        layers = config.layers
        n = len(layers)
        self.n_layers, self.steps, self.ticks = n, steps, steps + n - 1
        self.d_off = [sum(lay.d for lay in layers[:i]) for i in range(n + 1)]
        self.z_off = [sum(lay.z for lay in layers[:i]) for i in range(n + 1)]
        self.d, self.z = self.d_off[n], self.z_off[n]
        self.d_low = layers[0].d
        self.skew = [n - 1 - i for i in range(n)]
        self.held_cols = [self.d_off[n - 1 - k] if k < n - 1 else 0 for k in range(self.ticks)]
        w_meta = meta_prior_weights(config, steps, first_step, dtype, device)  # (L, T)
        self.kl_w = torch.zeros((self.ticks, self.z, 1), dtype=dtype, device=device)
        for i in range(n):
            self.kl_w[self.span(i), self.zcols(i), 0] = w_meta[i][:, None]
        self.prior_mask = None
        if first_step and steps > 0 and config.first_prior == "unit":
            self.prior_mask = torch.ones((self.ticks, self.z, 1), dtype=dtype, device=device)
            for i in range(n):
                self.prior_mask[self.skew[i], self.zcols(i), 0] = 0.0

    def span(self, i: int) -> slice:
        """Layer i's ticks: those of its steps 0 … T − 1."""
        return slice(self.skew[i], self.skew[i] + self.steps)

    def zcols(self, i: int) -> slice:
        return slice(self.z_off[i], self.z_off[i + 1])

    def dcols(self, i: int) -> slice:
        return slice(self.d_off[i], self.d_off[i + 1])

    def pack(self, per_layer: Sequence[Tensor], out: Tensor) -> Tensor:
        """Write per-layer (B, T, z) tensors into `out` (K, Z, B); padding is left as is."""
        for i, x in enumerate(per_layer):
            out[self.span(i), self.zcols(i)] = x.permute(1, 2, 0)
        return out

    def unpack(self, packed: Tensor) -> list[Tensor]:
        """Per-layer (B, T, z) copies of `packed` (K, Z, B)."""
        return [packed[self.span(i), self.zcols(i)].permute(2, 0, 1).contiguous()
                for i in range(self.n_layers)]

    def pack_adaptive(self, a_mu: Sequence[Tensor], a_sigma: Sequence[Tensor]) -> Tensor:
        """A^μ, A^σ per layer (B, T, z) → (2, K, Z, B), padding 0."""
        out = a_mu[0].new_zeros((2, self.ticks, self.z, a_mu[0].shape[0]))
        self.pack(a_mu, out[0])
        self.pack(a_sigma, out[1])
        return out

    def pack_state(self, state: Sequence[LayerState]) -> tuple[Tensor, Tensor]:
        """Per-layer (h, d), each (B, d_l) → (h, d), each (D, B)."""
        return (torch.cat([s.h for s in state], -1).detach().T.contiguous(),
                torch.cat([s.d for s in state], -1).detach().T.contiguous())


@dataclass
class PackedWeights:
    """The model's weights as the matrices of a tick, in the logistic domain (`tick_kernel`'s
    docstring: the kernel runs U = 2H and P = σ(U) = (S + 1) / 2 instead of H and S).

    forward (D + 2Z + O, D + Z + 1): a tick's input column [P_k; z_k; 1] to its output
    column [U_{k+1} before the leak; prior W_μ d + b_μ; prior log σ; read-out of d_k], O the
    observation size: the recurrence, both prior heads and the read-out in one matmul.
    backward (D + Z, D + 2Z + O): its transpose without the bias column, from an output
    column's gradients [∂F/∂U_{k+1}; ∂/∂prior μ pre-tanh; ∂/∂prior log σ; ∂/∂read-out]
    to [∂F/∂P_k; ∂F/∂z_k].
    """

    forward: Tensor
    backward: Tensor
    keep: Tensor  # (D, 1) a = 1 − 1/τ per unit
    gain: Tensor  # (D, 1) c = 1/τ per unit

    @classmethod
    def of(cls, model: PVRNN, layout: TickLayout) -> PackedWeights:
        """Pack `model`'s current weights (detached: the backward gives weight grads itself)."""
        ref = model.w_out.detach()
        d, z, obs = layout.d, layout.z, model.config.obs_dim
        fwd = ref.new_zeros((d + 2 * z + obs, d + z + 1))  # [S; z; 1] → [H-part; μ; σ; x]
        gain = ref.new_empty(d)
        one, mu, sig, out = d + z, slice(d, d + z), slice(d + z, d + 2 * z), slice(d + 2 * z, None)
        for i, (lay, p) in enumerate(zip(model.config.layers, model.layers, strict=True)):
            rows, zc = layout.dcols(i), layout.zcols(i)
            zi = slice(d + zc.start, d + zc.stop)
            gain[rows] = 1.0 / lay.tau
            fwd[rows, rows] = p.w_dd.detach() / lay.tau
            if p.w_top is not None:
                fwd[rows, layout.dcols(i + 1)] = p.w_top.detach() / lay.tau
            fwd[rows, zi] = p.w_dz.detach() / lay.tau
            fwd[rows, one] = p.b_h.detach() / lay.tau
            for block, w, b in ((mu, p.w_mu, p.b_mu), (sig, p.w_sigma, p.b_sigma)):
                cols = slice(block.start + zc.start, block.start + zc.stop)
                fwd[cols, rows], fwd[cols, one] = w.detach(), b.detach()
        fwd[out, :layout.d_low], fwd[out, one] = ref, model.b_out.detach()
        # S = 2P − 1 on the input side, U = 2H on the output side
        fwd[:, one] -= fwd[:, :d].sum(1)
        fwd[:, :d] *= 2.0
        fwd[:d] *= 2.0
        return cls(forward=fwd.contiguous(), backward=fwd[:, :one].T.contiguous(),
                   keep=(1.0 - gain)[:, None], gain=gain[:, None])

    @classmethod
    def structure(cls, config: ModelConfig) -> tuple[Tensor, Tensor]:
        """Where `forward` (without its bias column) and `backward` can be non-zero for
        any weights of a model of these shapes: the pattern of a packing of all-one
        weights (every block is written by assignment, so nothing cancels)."""
        ones = PVRNN(config, torch.Generator().manual_seed(0))  # not the global generator
        with torch.no_grad():
            for param in ones.parameters():
                param.fill_(1.0)
        packed = cls.of(ones, TickLayout(config, 1, False, torch.float32, torch.device("cpu")))
        return packed.forward[:, :-1] != 0, packed.backward != 0

