r"""The free energy of a window and its gradient, with all layers stepped together.

Why: error regression and plan generation spend nearly all their time in one call, the
evidence free energy of a window (eq. 6) and its gradient with respect to A, repeated 100 +
100 times per agent step. At the planner's sizes (N = 100 samples, 80 + 20 units) the cost
is the number of small sequential calls, not arithmetic: a layer-by-layer loop makes six
calls per layer and step. Here every layer advances in the *same* call, so a step of the
whole network is one (N × D) @ (D × D) matmul, one leak and one logistic, D = Σ d_l.

The pieces: `tick_layout` places every layer in a skewed time of K = T + L − 1 ticks and
packs the weights as the matrices of one tick (`TickLayout`, `PackedWeights`);
`tick_buffers` holds the working tensors, allocated once per kernel; `window_likelihood`
the accuracy term of the read-outs; `native_tick_loops` the same loops in C. This module
holds the kernel itself (`WindowKernel`): the forward, the hand-derived backward, and the
weight gradients.

The step (row vectors, c = 1/τ per unit, a = 1 − c; j = k + 1 indexes the state):
    H_j = a ⊙ H_{j−1} + c ⊙ (S_{j−1} R + z_k Wz + b_h),   S_j = tanh H_j.
Logistic domain: the kernel runs U = 2H and P = σ(U) = (S + 1) / 2 instead of H and S,
because torch's CPU tanh costs about 3 ns an element on AVX2 machines and its logistic
under 1 (the tanh was a quarter of a step there). tanh(x) = 2σ(2x) − 1 is exact, so the
change is a re-parameterisation folded into the packed weights
(`tick_layout.PackedWeights.of`): columns that read S read 2P − 1, rows that write H write
2H. The step becomes
    U_j = a ⊙ U_{j−1} + [P_{j−1}; z_k; 1] F',   P_j = σ(U_j)
and its backward, with δ_j = ∂F/∂U_j and [∂F/∂P_j; ∂F/∂z_j] = F'ᵀ applied to tick j's
output gradients (the prior heads and read-out of P_j, δ_{j+1} of the next state):
    δ_j = a ⊙ δ_{j+1} + P_j (1 − P_j) ⊙ ∂F/∂P_j.
The weight gradients are those of the original weights (S = 2P − 1, ∂F/∂H = 2δ). The
Gaussian KL gives ∂/∂μq = (μq − μp)/σp², ∂/∂log σq = σq²/σp² − 1, ∂/∂μp = −∂/∂μq and
∂/∂log σp = 1 − (σq² + (μq − μp)²)/σp². No gradient reaches the held state.

It computes exactly `PVRNN.forward` + `free_energy.evidence_free_energy` (tests compare
values and gradients with autograd), on any device. On the CPU in float32 all ticks of a
direction run in one C call (`native_tick_loops`: the matmul skips the packed matrices' zero
blocks, the leak and the logistic follow in the same pass over a tick) when it compiles
here (`native=None`, the default); `native=False` keeps torch's calls, which give the
same values to float rounding.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from efe_glean_ros.pvrnn.model import PVRNN
from efe_glean_ros.pvrnn.native_tick_loops import NativeTickLoops
from efe_glean_ros.pvrnn.tick_buffers import TickBuffers, WindowPass
from efe_glean_ros.pvrnn.tick_layout import PackedWeights, TickLayout
from efe_glean_ros.pvrnn.window_likelihood import WindowLikelihood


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
        self.likelihood = WindowLikelihood(target, model.config, rec_weight)
        self.layout = TickLayout(model.config, steps, first_step, ref.dtype, ref.device)
        if kl_scale != 1.0:  # every meta-prior of the window times kl_scale (native: by pointer)
            self.layout.kl_w.mul_(kl_scale)
        self.weights = PackedWeights.of(model, self.layout)
        self.buf = TickBuffers(self.layout, batch, model.config.obs_dim, ref.dtype, ref.device)
        self.log_lo = math.log(model.config.sigma_min)
        self.log_hi = math.log(model.config.sigma_max)
        self._one = ref.new_ones(())
        self.native = NativeTickLoops.of(self, native)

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
