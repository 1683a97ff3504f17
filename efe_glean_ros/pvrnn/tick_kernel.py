r"""The free energy of a window and its gradient, with all layers stepped together.

Why: error regression and plan generation spend nearly all their time in one call, the
evidence free energy of a window (eq. 6) and its gradient with respect to A, repeated 100 +
100 times per agent step. At the planner's sizes (N = 100 samples, 80 + 20 units) the cost
is the number of small sequential calls, not arithmetic: a layer-by-layer loop makes six
calls per layer and step. Here every layer advances in the *same* call, so a step of the
whole network is one (N × D) @ (D × D) matmul, one leak and one logistic, D = Σ d_l.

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
diagonal. The working tensors are allocated once per kernel and reused by every call
(`_Buffers`): fresh multi-megabyte tensors each iteration cost page faults that were a
third of the step.

The step (row vectors, c = 1/τ per unit, a = 1 − c; j = k + 1 indexes the state):
    H_j = a ⊙ H_{j−1} + c ⊙ (S_{j−1} R + z_k Wz + b_h),   S_j = tanh H_j.
Logistic domain: the kernel runs U = 2H and P = σ(U) = (S + 1) / 2 instead of H and S,
because torch's CPU tanh costs about 3 ns an element on AVX2 machines and its logistic
under 1 (the tanh was a quarter of a step there). tanh(x) = 2σ(2x) − 1 is exact, so the
change is a re-parameterisation folded into the packed weights (`PackedWeights.of`):
columns that read S read 2P − 1, rows that write H write 2H. The step becomes
    U_j = a ⊙ U_{j−1} + [P_{j−1}; z_k; 1] F',   P_j = σ(U_j)
and its backward, with δ_j = ∂F/∂U_j and [∂F/∂P_j; ∂F/∂z_j] = F'ᵀ applied to tick j's
output gradients (the prior heads and read-out of P_j, δ_{j+1} of the next state):
    δ_j = a ⊙ δ_{j+1} + P_j (1 − P_j) ⊙ ∂F/∂P_j.
The weight gradients are those of the original weights (S = 2P − 1, ∂F/∂H = 2δ). The
Gaussian KL gives ∂/∂μq = (μq − μp)/σp², ∂/∂log σq = σq²/σp² − 1, ∂/∂μp = −∂/∂μq and
∂/∂log σp = 1 − (σq² + (μq − μp)²)/σp². No gradient reaches the held state.

It computes exactly `PVRNN.forward` + `free_energy.evidence_free_energy` (tests compare
values and gradients with autograd), on any device. On the CPU in float32 all ticks of a
direction run in one C call (`native_kernel`: the matmul skips the packed matrices' zero
blocks, the leak and the logistic follow in the same pass over a tick) when it compiles
here (`native=None`, the default); `native=False` keeps torch's calls, which give the
same values to float rounding.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from efe_glean_ros.pvrnn import native_kernel
from efe_glean_ros.pvrnn.config import ModelConfig
from efe_glean_ros.pvrnn.free_energy import meta_prior_weights
from efe_glean_ros.pvrnn.model import PVRNN, LayerState

HEAD_CODES = {"linear": 0, "softmax": 1, "tanh": 2}  # a read-out's kind, for the C side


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
    """The model's weights as the matrices of a tick, in the logistic domain (module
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


class _Buffers:
    """The kernel's working tensors, allocated once (index j of the state P_j):

    inputs (K + 1, D + Z + 1, B): [k] = [P_k; z_k; 1], the input of tick k;
    outputs (K + 2, D + 2Z + O, B): [k + 1] = what tick k produced ([0] holds U_0 = 2 h0);
    grads (K + 2, D + 2Z + O, B): [k + 1] = ∂F/∂ that output, with δ = ∂F/∂U in the U block;
    back (K + 1, D + Z, B): [k] = [∂F/∂P_k; ∂F/∂z_k] from the backward matmul.
    Tick K is one extra matmul that only reads out the bottom layer's last state.
    """

    LATENT = ("mu_q", "log_q", "sig_q", "mu_p", "log_p", "inv_var_p", "diff", "var_q",
              "ratio", "kl", "g_mu_q")

    def __init__(self, layout: TickLayout, batch: int, obs_dim: int, dtype: torch.dtype,
                 device: torch.device) -> None:
        k, d, z = layout.ticks, layout.d, layout.z
        for name in self.LATENT:
            setattr(self, name, torch.empty((k, z, batch), dtype=dtype, device=device))
        self.inputs = torch.zeros((k + 1, d + z + 1, batch), dtype=dtype, device=device)
        self.inputs[:, d + z] = 1.0
        self.outputs = torch.empty((k + 2, d + 2 * z + obs_dim, batch), dtype=dtype,
                                   device=device)
        self.grads = torch.zeros_like(self.outputs)
        self.back = torch.empty((k + 1, d + z, batch), dtype=dtype, device=device)
        self.grad = torch.empty((2, k, z, batch), dtype=dtype, device=device)
        self.batch = batch
        # named blocks: z in the inputs; prior μ, log σ and read-out in the outputs, and
        # their gradients at the same places; the tick states; ∂z from the backward matmul
        t, mu, sig, obs = layout.steps, slice(d, d + z), slice(d + z, d + 2 * z), \
            slice(d + 2 * z, None)
        self.z_in, self.states = self.inputs[:k, d:d + z], self.inputs[:, :d]
        self.prior_mu, self.prior_log = self.outputs[1:k + 1, mu], self.outputs[1:k + 1, sig]
        self.read_out = self.outputs[k + 2 - t:, obs]  # (T, O, B)
        self.g_pre_mu, self.g_log_p = self.grads[1:k + 1, mu], self.grads[1:k + 1, sig]
        self.g_delta, self.g_read_out = self.grads[1:k + 1, :d], self.grads[k + 2 - t:, obs]
        self.g_z = self.back[:k, d:]
        # per-tick views, made once: building them is a third of a tick's Python time
        self.xs, self.outs, self.grs = self.inputs.unbind(0), self.outputs.unbind(0), \
            self.grads.unbind(0)
        self.s_rows = [x[:d] for x in self.xs]  # P_j
        self.h_rows = [o[:d] for o in self.outs]  # U_j
        self.delta_rows = [g[:d] for g in self.grs]  # δ_j
        self.backs = self.back.unbind(0)
        self.back_rows = [b[:d] for b in self.backs]


@dataclass
class WindowPass:
    """What a forward leaves for the backward besides the kernel's buffers (valid until
    the kernel's next forward)."""

    per_seq: Tensor  # (B,) F_e of each sequence / sample
    rec: Tensor  # (T, B) −log p(x_t | d_t), weighted if a rec_weight was given
    p: Tensor  # (2, K, Z, B) the A it ran
    eps: Tensor  # (K, Z, B)
    g_raw: Tensor  # (T, O, B) ∂rec/∂read-out: the kernel's buffer, which backward scales


class WindowKernel:
    """Eq. 6 over a window for one model, weight set and set of targets.

    target (T, O, B): the normalised observations, time-major with the batch last;
    rec_weight: optional (T, B) factor on the accuracy term; kl_scale: a factor on every
    meta-prior of the window (`error_regression.kl_scale_of`). `forward(p, eps, h0, d0)` →
    WindowPass; `backward(pass, scale)` → ∂/∂p (and the weight gradients with
    `weight_grads=True`) of scale · Σ_b per_seq_b. The gradient is a buffer of the kernel,
    overwritten by the next backward.
    """

    def __init__(self, model: PVRNN, target: Tensor, first_step: bool,
                 rec_weight: Tensor | None = None, native: bool | None = None,
                 kl_scale: float = 1.0) -> None:
        self.config = model.config
        ref = model.w_out
        steps, batch = target.shape[0], target.shape[2]
        self.likelihood = _Likelihood(target, model.config, rec_weight)
        self.layout = TickLayout(model.config, steps, first_step, ref.dtype, ref.device)
        if kl_scale != 1.0:  # every meta-prior of the window times kl_scale (native: by pointer)
            self.layout.kl_w.mul_(kl_scale)
        self.weights = PackedWeights.of(model, self.layout)
        self.buf = _Buffers(self.layout, batch, model.config.obs_dim, ref.dtype, ref.device)
        self.log_lo = math.log(model.config.sigma_min)
        self.log_hi = math.log(model.config.sigma_max)
        self._one = ref.new_ones(())
        self.native = _NativeWindow.of(self, native)

    def reload_weights(self, model: PVRNN) -> None:
        """Repack `model`'s current weights (an optimiser step changed them), keeping the
        layout, the buffers and the targets: a trainer holds one kernel for a whole run,
        because allocating an Exp. 3 kernel's buffers every epoch costs page faults."""
        self.weights = PackedWeights.of(model, self.layout)
        if self.native is not None:
            self.native.use_weights(self.weights)

    def forward(self, p: Tensor, eps: Tensor, h0: Tensor, d0: Tensor) -> WindowPass:
        """p (2, K, Z, B) packed A; eps (K, Z, B); h0, d0 (D, B) the held state."""
        b, nat = self.buf, self.native
        if nat is not None:
            p, eps = p.contiguous(), eps.contiguous()
            nat.latent_forward(p, eps)
        else:
            self._posterior(p, eps)
        torch.add(d0, 1.0, out=b.s_rows[0]).mul_(0.5)  # P = (S + 1) / 2
        torch.mul(h0, 2.0, out=b.h_rows[0])  # U = 2H
        if nat is not None:
            nat.forward()
            per_seq = nat.latent_kl()
        else:
            self._forward_ticks()
            per_seq = self._kl()
        if nat is not None:
            rec, g_raw = nat.likelihood(self.likelihood), b.g_read_out
        else:
            rec, g_raw = self.likelihood(b.read_out, out=b.g_read_out)  # (T, B), (T, O, B)
        return WindowPass(per_seq=per_seq + rec.sum(0), rec=rec, p=p, eps=eps, g_raw=g_raw)

    def backward(self, f: WindowPass, scale: float | Tensor, weight_grads: bool = False
                 ) -> tuple[Tensor, dict[str, Tensor] | None]:
        """(∂/∂p (2, K, Z, B), weight grads by name or None) of scale · Σ_b per_seq_b, for
        the pass of the kernel's latest forward."""
        lay, nat = self.layout, self.native
        unit = isinstance(scale, float) and scale == 1.0
        if not unit:
            f.g_raw.mul_(scale)  # f.g_raw is b.g_read_out: one backward per forward
        if nat is not None:
            nat.latent_grad_prior(float(scale))
            nat.backward()
            grad = nat.latent_grad_a(float(scale), f)
        else:
            k_w = lay.kl_w if unit else lay.kl_w * scale
            self._grad_prior(k_w)
            self._backward_ticks()
            grad = self._grad_a(f, k_w)
        if not weight_grads:
            return grad, None
        return grad, self._weight_grads()

    # torch's calls, where the native ones do not apply (module docstring: the formulas)
    def _posterior(self, p: Tensor, eps: Tensor) -> None:
        """μq, log σq (clipped), σq and z = μq + σq ε into the tick inputs."""
        b = self.buf
        _tanh(p[0], out=b.mu_q)
        torch.clamp(p[1], self.log_lo, self.log_hi, out=b.log_q)
        torch.exp(b.log_q, out=b.sig_q)
        torch.addcmul(b.mu_q, b.sig_q, eps, out=b.z_in)

    def _forward_ticks(self) -> None:
        """The forward loop, then the last step's read-out."""
        lay, w, b = self.layout, self.weights, self.buf
        xs, outs, hs, ss = b.xs, b.outs, b.h_rows, b.s_rows
        for k in range(lay.ticks):  # the only sequential part: 3 calls per tick, all layers
            torch.mm(w.forward, xs[k], out=outs[k + 1])
            hs[k + 1].addcmul_(hs[k], w.keep)
            torch.sigmoid(hs[k + 1], out=ss[k + 1])
            held = lay.held_cols[k]
            if held:  # lower layers not started: keep the state before the window
                hs[k + 1][:held] = hs[0][:held]
                ss[k + 1][:held] = ss[0][:held]
        torch.mm(w.forward, xs[lay.ticks], out=outs[lay.ticks + 1])

    def _kl(self) -> Tensor:
        """The prior from the tick outputs, every latent's KL, and (B,) Σ kl_w · KL."""
        lay, b = self.layout, self.buf
        _tanh(b.prior_mu, out=b.mu_p)
        log_p = b.prior_log
        if lay.prior_mask is not None:
            b.mu_p.mul_(lay.prior_mask)
            log_p = torch.mul(b.prior_log, lay.prior_mask, out=b.log_p)
        torch.mul(log_p, -2.0, out=b.inv_var_p).exp_()
        torch.sub(b.mu_q, b.mu_p, out=b.diff)
        torch.mul(b.sig_q, b.sig_q, out=b.var_q)
        torch.addcmul(b.var_q, b.diff, b.diff, out=b.ratio).mul_(b.inv_var_p)
        torch.sub(log_p, b.log_q, out=b.kl).add_(b.ratio, alpha=0.5).sub_(0.5)
        return (b.kl * lay.kl_w).sum((0, 1))

    def _grad_prior(self, k_w: Tensor) -> None:
        """∂F/∂μq of the KL, and the prior heads' gradients into the tick gradients."""
        lay, b = self.layout, self.buf
        g_pre_mu, g_log_p = b.g_pre_mu, b.g_log_p  # (K, Z, B)
        torch.mul(b.diff, b.inv_var_p, out=b.g_mu_q).mul_(k_w)
        _tanh_grad(b.g_mu_q, b.mu_p, out=g_pre_mu).neg_()  # −∂/∂μq (1 − μp²)
        torch.sub(self._one, b.ratio, out=g_log_p).mul_(k_w)
        if lay.prior_mask is not None:
            g_pre_mu.mul_(lay.prior_mask)
            g_log_p.mul_(lay.prior_mask)

    def _grad_a(self, f: WindowPass, k_w: Tensor) -> Tensor:
        """∂F/∂A from the KL's ∂/∂μq, ∂/∂σq and the backward's ∂F/∂z."""
        b = self.buf
        g_z, grad = b.g_z, b.grad
        _tanh_grad(b.g_mu_q.add_(g_z), b.mu_q, out=grad[0])  # (∂/∂μq) (1 − μq²)
        torch.mul(b.var_q, b.inv_var_p, out=grad[1]).sub_(1.0).mul_(k_w)
        grad[1].addcmul_(g_z.mul_(f.eps), b.sig_q)  # + ∂z/∂log σq
        # 0 where the clip is active (one call: hardtanh's backward is that mask)
        torch.ops.aten.hardtanh_backward.grad_input(grad[1], f.p[1], self.log_lo, self.log_hi,
                                                    grad_input=grad[1])
        return grad

    def _backward_ticks(self) -> None:
        """The backward loop with torch's calls: back[j] = [∂F/∂P_j; ∂F/∂z_j] from tick
        j's output gradients, then δ_j through the logistic and the leak."""
        lay, w, b = self.layout, self.weights, self.buf
        grs, backs, back_rows, deltas, ss = b.grs, b.backs, b.back_rows, b.delta_rows, b.s_rows
        for j in range(lay.ticks, -1, -1):
            torch.mm(w.backward, grs[j + 1], out=backs[j])
            if j == 0:
                break
            _sigmoid_grad(back_rows[j], ss[j], out=deltas[j]).addcmul_(deltas[j + 1], w.keep)
            held = lay.held_cols[j - 1]
            if held:  # held cells are constants: no gradient flows through them
                deltas[j][:held] = 0.0

    def _weight_grads(self) -> dict[str, Tensor]:
        """The weight grads per block, from one contraction: tick j's input [P_j; z_j; 1]
        meets the gradient of what it produced, grads[j + 1], so Σ_j,b grads[j + 1] ⊗
        inputs[j] is the gradient of the whole packed forward matrix (one matmul over
        ticks × batch; its structural-zero blocks are computed and dropped). Then back
        from the logistic domain: S = 2P − 1 on the input side, and the H rows' gradient
        2δ times c for the c-scaled weights."""
        lay, b = self.layout, self.buf
        d, z, n_k = lay.d, lay.z, lay.ticks
        x, y = b.inputs[:n_k + 1], b.grads[1:n_k + 2]
        g = torch.mm(y.transpose(0, 1).reshape(y.shape[1], -1),
                     x.transpose(0, 1).reshape(x.shape[1], -1).T)  # (D + 2Z + O, D + Z + 1)
        one = d + z
        g[:, :d].mul_(2.0).sub_(g[:, one:one + 1])  # Σ g ⊗ S = 2 Σ g ⊗ P − Σ g
        g[:d].mul_(2.0 * self.weights.gain)
        mu, sig, obs = slice(d, d + z), slice(d + z, d + 2 * z), slice(d + 2 * z, None)
        return {"r": g[:d, :d].T, "wz": g[:d, d:one].T, "b_h": g[:d, one],
                "w_mu": g[mu, :d].T, "w_sigma": g[sig, :d].T, "b_mu": g[mu, one],
                "b_sigma": g[sig, one], "w_out": g[obs, :lay.d_low], "b_out": g[obs, one]}

    def model_grads(self, grads: dict[str, Tensor]) -> list[Tensor | None]:
        """The packed weight grads as per-parameter grads: per layer (w_dd, b_h, w_dz,
        w_top or None, w_mu, b_mu, w_sigma, b_sigma), then (w_out, b_out)."""
        lay = self.layout
        out: list[Tensor | None] = []
        for i in range(lay.n_layers):
            rows, zc = lay.dcols(i), lay.zcols(i)
            top = grads["r"][lay.dcols(i + 1), rows].T if i + 1 < lay.n_layers else None
            out += [grads["r"][rows, rows].T, grads["b_h"][rows], grads["wz"][zc, rows].T, top,
                    grads["w_mu"][rows, zc].T, grads["b_mu"][zc],
                    grads["w_sigma"][rows, zc].T, grads["b_sigma"][zc]]
        return out + [grads["w_out"], grads["b_out"]]

    def kl_per_layer(self) -> Tensor:
        """(L,) Σ over steps and units of each layer's KL in the latest forward, averaged
        over the batch (unweighted)."""
        lay, kl = self.layout, self.buf.kl
        return torch.stack([kl[lay.span(i), lay.zcols(i)].sum() / self.buf.batch
                            for i in range(lay.n_layers)])


class _NativeWindow:
    """The kernel's tick loops through `native_kernel`: one C call runs every forward tick,
    one every backward tick, and a few more do the latent units' and the read-outs'
    elementwise work around them (`WindowKernel`'s torch methods of the same names say
    what each computes). A tick's block sits at a fixed stride in the kernel's buffers
    (allocated once, contiguous), so the C side needs only base pointers and strides. Each
    product follows a tile plan (`_tile_plan`) of the packed matrix's structural zeros,
    made once per process from the model's shapes, so repacked weights keep it. The C side
    splits the batch over `native_kernel.use_threads`' count. Only for float32 CPU
    buffers."""

    def __init__(self, lib: native_kernel.NativeWindow, kernel: WindowKernel) -> None:
        b, lay = kernel.buf, kernel.layout
        self._lib, self._buf = lib, b
        self._plan_fwd, self._plan_bwd = _tile_plans(kernel.config)
        self._held = torch.tensor(lay.held_cols, dtype=torch.int32)
        self._d, self._z, self._ticks, self._batch = lay.d, lay.z, lay.ticks, b.batch
        self._mask = None if lay.prior_mask is None else lay.prior_mask.data_ptr()
        self._kl_w = lay.kl_w.data_ptr()
        self._lo, self._hi = kernel.log_lo, kernel.log_hi  # A^σ's clip
        self._per_seq = b.kl.new_empty(b.batch)
        self._rec = b.kl.new_empty((lay.steps, b.batch))
        self._heads = torch.tensor([v for head in kernel.config.heads for v in (
            head.channels.start, head.size, HEAD_CODES[head.kind])],
            dtype=torch.int32)
        self._inputs, self._outputs, self._grads, self._back = \
            b.inputs, b.outputs, b.grads, b.back
        self.use_weights(kernel.weights)

    @classmethod
    def of(cls, kernel: WindowKernel, wanted: bool | None) -> _NativeWindow | None:
        """The native loops if `wanted` (None: whenever possible) and they apply here."""
        if wanted is False:
            return None
        b, keep = kernel.buf, kernel.weights.keep
        fits = keep.device.type == "cpu" and keep.dtype == torch.float32 and all(
            x.is_contiguous() for x in (keep, b.inputs, b.outputs, b.grads, b.back))
        lib = native_kernel.available() if fits else None
        if lib is None:
            if wanted:
                raise RuntimeError("the native tick kernel was asked for but cannot run: "
                                   + (native_kernel.status() if fits else
                                      "it needs contiguous float32 CPU tensors"))
            return None
        return cls(lib, kernel)

    def use_weights(self, weights: PackedWeights) -> None:
        """Multiply by `weights` from now on (repacked weights of the same model)."""
        self._w = weights
        self._bias = weights.forward[:, -1].contiguous()  # the column of the input's 1

    def latent_forward(self, p: Tensor, eps: Tensor) -> None:
        """`WindowKernel._posterior` (p and eps contiguous)."""
        b, x = self._buf, self._inputs
        self._lib.latent_forward(p.data_ptr(), eps.data_ptr(), b.mu_q.data_ptr(),
                                 b.log_q.data_ptr(), b.sig_q.data_ptr(), x.data_ptr(),
                                 x.stride(0), self._d, self._ticks, self._z, self._batch, self._lo,
                                 self._hi)

    def latent_kl(self) -> Tensor:
        """`WindowKernel._kl` (the returned (B,) tensor is a buffer)."""
        b, y = self._buf, self._outputs
        self._lib.latent_kl(y.data_ptr(), y.stride(0), self._d, self._mask, self._kl_w,
                            b.mu_q.data_ptr(), b.log_q.data_ptr(), b.sig_q.data_ptr(),
                            b.mu_p.data_ptr(), b.inv_var_p.data_ptr(), b.diff.data_ptr(),
                            b.var_q.data_ptr(), b.ratio.data_ptr(), b.kl.data_ptr(),
                            self._per_seq.data_ptr(), self._ticks, self._z, self._batch)
        return self._per_seq

    def latent_grad_prior(self, scale: float) -> None:
        """`WindowKernel._grad_prior` with k_w = scale · kl_w."""
        b, g = self._buf, self._grads
        self._lib.latent_grad_prior(scale, self._kl_w, self._mask, b.diff.data_ptr(),
                                    b.inv_var_p.data_ptr(), b.mu_p.data_ptr(),
                                    b.ratio.data_ptr(), b.g_mu_q.data_ptr(), g.data_ptr(),
                                    g.stride(0), self._d, self._ticks, self._z, self._batch)

    def latent_grad_a(self, scale: float, f: WindowPass) -> Tensor:
        """`WindowKernel._grad_a` with k_w = scale · kl_w, into the kernel's gradient."""
        b, back = self._buf, self._back
        self._lib.latent_grad_a(scale, self._kl_w, back.data_ptr(), back.stride(0),
                                self._d, b.g_mu_q.data_ptr(), b.mu_q.data_ptr(),
                                b.var_q.data_ptr(), b.inv_var_p.data_ptr(), f.eps.data_ptr(),
                                b.sig_q.data_ptr(), f.p.data_ptr(), b.grad.data_ptr(),
                                self._ticks, self._z, self._batch, self._lo, self._hi)
        return b.grad

    def likelihood(self, lik: _Likelihood) -> Tensor:
        """`lik(read-outs, out=their gradient block)`: returns rec (T, B), a buffer."""
        steps, at, b = lik.target.shape[0], self._d + 2 * self._z, self._batch
        first = self._ticks + 2 - steps  # the output block of the first step's read-out
        y, g = self._outputs, self._grads
        offset = (first * y.stride(0) + at * b) * y.element_size()
        weight = lik.rec_weight
        self._lib.likelihood(y.data_ptr() + offset, y.stride(0), lik.target.data_ptr(),
                             None if weight is None else weight.data_ptr(),
                             g.data_ptr() + offset, g.stride(0), self._rec.data_ptr(),
                             self._heads.data_ptr(), self._heads.shape[0] // 3, steps,
                             lik.target.shape[1], b)
        return self._rec

    def forward(self) -> None:
        """Every forward tick and the read-out tick (the loop of `WindowKernel.forward`)."""
        w, x, y = self._w.forward, self._inputs, self._outputs
        self._lib.window_forward(self._plan_fwd.data_ptr(), w.data_ptr(), w.stride(0),
                                 self._bias.data_ptr(), self._w.keep.data_ptr(), x.data_ptr(),
                                 x.stride(0), y.data_ptr(), y.stride(0), self._held.data_ptr(),
                                 self._d, self._ticks, self._batch,
                                 native_kernel.loop_threads())

    def backward(self) -> None:
        """Every backward tick (the loop of `WindowKernel.backward`)."""
        w, g, back, x = self._w.backward, self._grads, self._back, self._inputs
        self._lib.window_backward(self._plan_bwd.data_ptr(), w.data_ptr(), w.stride(0),
                                  self._w.keep.data_ptr(), g.data_ptr(), g.stride(0),
                                  back.data_ptr(), back.stride(0), x.data_ptr(), x.stride(0),
                                  self._held.data_ptr(), self._d, self._ticks, self._batch,
                                  native_kernel.loop_threads())


@functools.lru_cache(maxsize=16)
def _tile_plans(config: ModelConfig) -> tuple[Tensor, Tensor]:
    """The forward and backward products' plans (`_tile_plan`) for a model of these shapes:
    they depend on nothing else, so each process makes them once per model (read-only)."""
    forward, backward = PackedWeights.structure(config)
    return _tile_plan(forward), _tile_plan(backward)


TILE_ROWS = 6  # TM of the C file's micro-kernel
MIN_SKIP = 4  # a gap of fewer zero columns is multiplied rather than skipped


def _tile_plan(mask: Tensor) -> Tensor:
    """The C product's plan (its format is in `window_ticks.c`) for a matrix whose
    non-zero entries may lie where `mask` (M × N, bool) is True. Rows with the same pattern
    go into the same tiles of up to TILE_ROWS rows, so that a tile's column segments (the
    union of its rows' non-zero columns, gaps under MIN_SKIP filled) skip whole zero blocks."""
    groups: dict[bytes, list[int]] = {}
    for row, pattern in enumerate(mask.to(torch.uint8).numpy()):
        groups.setdefault(pattern.tobytes(), []).append(row)
    plan: list[int] = [0]
    for rows in groups.values():
        for start in range(0, len(rows), TILE_ROWS):
            tile = rows[start:start + TILE_ROWS]
            runs: list[list[int]] = []
            for col in mask[tile].any(0).nonzero().flatten().tolist():
                if runs and col - runs[-1][1] < MIN_SKIP:
                    runs[-1][1] = col + 1
                else:
                    runs.append([col, col + 1])
            plan += [len(tile), *tile, *[tile[-1]] * (TILE_ROWS - len(tile)), len(runs)]
            plan += [c for run in runs for c in run]
            plan[0] += 1
    return torch.tensor(plan, dtype=torch.int32)


def _tanh_grad(grad: Tensor, y: Tensor, out: Tensor) -> Tensor:
    """out = grad ⊙ (1 − y²), y = tanh(x): the derivative through a tanh, in one call."""
    return torch.ops.aten.tanh_backward.grad_input(grad, y, grad_input=out)


def _sigmoid_grad(grad: Tensor, y: Tensor, out: Tensor) -> Tensor:
    """out = grad ⊙ y (1 − y), y = σ(x): the derivative through a logistic, in one call."""
    return torch.ops.aten.sigmoid_backward.grad_input(grad, y, grad_input=out)


def _tanh(x: Tensor, out: Tensor) -> Tensor:
    """out = tanh(x) as 2σ(2x) − 1: torch's CPU tanh is about 3 ns an element on AVX2
    machines, its logistic under 1 ns, so four passes of the latter take half the time."""
    torch.mul(x, 2.0, out=out)
    torch.sigmoid(out, out=out)
    return out.mul_(2.0).sub_(1.0)


class _Likelihood:
    """−log p(x_t | d_t) of read-outs against fixed targets, and its gradient:
    linear heads Gaussian with σ² = 1, tanh heads the same on tanh of the read-out (its
    gradient through the tanh), softmax heads categorical. Adjacent linear heads are
    one slice and adjacent softmax heads of one size one (n, size) block, so that Exp. 2's
    colour and goal share their calls; what depends only on the targets is computed once."""

    def __init__(self, target: Tensor, config: ModelConfig, rec_weight: Tensor | None) -> None:
        self.target = target.contiguous()  # the native path reads them as flat blocks
        self.rec_weight = None if rec_weight is None else rec_weight.contiguous()
        target, rec_weight = self.target, self.rec_weight
        self.linear: list[slice] = []
        self.tanh = [head.channels for head in config.heads if head.kind == "tanh"]
        groups: list[list[int]] = []  # [start, heads, size] of adjacent softmax heads
        for head in config.heads:
            sl = head.channels
            if head.kind == "tanh":
                continue
            if head.kind == "linear":
                if self.linear and self.linear[-1].stop == sl.start:
                    sl = slice(self.linear.pop().start, sl.stop)
                self.linear.append(sl)
            elif groups and groups[-1][2] == head.size and \
                    groups[-1][0] + groups[-1][1] * head.size == sl.start:
                groups[-1][1] += 1
            else:
                groups.append([sl.start, 1, head.size])
        steps, batch = target.shape[0], target.shape[2]
        self.softmax: list[tuple[slice, tuple[int, ...], Tensor, Tensor, Tensor]] = []
        for start, n, size in groups:
            sl, shape = slice(start, start + n * size), (steps, n, size, batch)
            want = target[:, sl].reshape(shape)
            self.softmax.append((sl, shape, want, -want, want.sum(2, keepdim=True)))

    def __call__(self, raw: Tensor, out: Tensor) -> tuple[Tensor, Tensor]:
        """raw (T, O, B) → (−log p (T, B), ∂/∂raw (T, O, B) written to `out`), weighted by
        rec_weight."""
        g_raw = torch.sub(raw, self.target, out=out)  # linear heads; softmax heads overwrite
        rec = raw.new_zeros((raw.shape[0], raw.shape[2]))
        for sl in self.linear:
            err = g_raw[:, sl]
            rec.add_((err * err).sum(1), alpha=0.5)
        for sl in self.tanh:
            y = torch.tanh(raw[:, sl])
            err = y - self.target[:, sl]
            rec.add_((err * err).sum(1), alpha=0.5)
            g_raw[:, sl] = err * (1.0 - y * y)
        for sl, shape, want, neg_want, want_sum in self.softmax:
            logp = torch.log_softmax(raw[:, sl].view(shape), dim=2)
            rec.sub_((want * logp).sum((1, 2)))
            torch.addcmul(neg_want, logp.exp_(), want_sum, out=g_raw[:, sl].view(shape))
        if self.rec_weight is not None:
            rec.mul_(self.rec_weight)
            g_raw.mul_(self.rec_weight[:, None, :])
        return rec, g_raw
