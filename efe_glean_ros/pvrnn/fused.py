"""The evidence free energy of a window with a hand-written backward (fast training).

Why: under plain autograd an Exp. 3 epoch records ~40 small ops per step and spends most
of its time in autograd bookkeeping (issue 5: ~35–80 ms per epoch on 2 cores). Here the
forward keeps only what is truly sequential in a Python loop — per layer and step one
matmul-add, one leak-add and one tanh — and computes z, the prior, the KL, the read-out
and the likelihood for the whole window in batched calls; the backward is derived by hand
(BPTT through the leaky tanh recurrence) with the same structure. It computes exactly the
quantity of `model.forward` + `free_energy.evidence_free_energy` (tests compare values and
gradients) and is a drop-in `torch.autograd.Function`: the trainer just calls `.backward()`.

Derivation (row vectors, per layer; a = 1 − 1/τ, c = 1/τ; δ_t = ∂F/∂h_t):
    h_t = a h_{t−1} + c (d_{t−1} W_ddᵀ + u_t),   u_t = z_t W_dzᵀ + b_h + d^{up}_t W_topᵀ
    δ_t = a δ_{t+1} + (1 − d_t²) ⊙ (G_t + c δ_{t+1} W_dd)
where G_t = ∂F/∂d_t through everything but h_{t+1}: the read-out (layer 0), the prior of
step t+1 (W_μ, W_σ) and the lower layer's top-down input (c δ^{low}_t W_top^{low}). Then
∂W_dd = c Σ δ_tᵀ d_{t−1}, ∂W_dz = c Σ δ_tᵀ z_t, ∂z_t = c δ_t W_dz, and the Gaussian KL
gives ∂/∂μq = (μq − μp)/σp², ∂/∂log σq = σq²/σp² − 1, ∂/∂μp = −∂/∂μq,
∂/∂log σp = 1 − (σq² + (μq − μp)²)/σp².

No gradient flows into the states held before the window (SPEC §3: they are fixed), and
only `total` is differentiable (the parts are for logging).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor

from efe_glean_ros.pvrnn.config import ModelConfig
from efe_glean_ros.pvrnn.free_energy import FreeEnergy, meta_prior_weights
from efe_glean_ros.pvrnn.model import PVRNN, LayerState

_PER_LAYER = 8  # tensors per layer in the flat parameter list (w_top is a 0-size stand-in)


def _flat_params(model: PVRNN) -> list[Tensor]:
    """Weights in the fixed order the Function expects: per layer, then the read-out."""
    out: list[Tensor] = []
    for p in model.layers:
        top = p.w_top if p.w_top is not None else p.w_dd.new_zeros(0)
        out += [p.w_dd, p.b_h, p.w_dz, top, p.w_mu, p.b_mu, p.w_sigma, p.b_sigma]
    return out + [model.w_out, model.b_out]


class _FusedFreeEnergy(torch.autograd.Function):
    """forward(ctx, config, first_step, target, rec_weight, *flat) → (total, rec, kl, per_seq).

    flat = weights (`_flat_params`), then A^μ (L), A^σ (L), ε (L), h0 (L), d0 (L);
    A and ε are (B, T, z), target (B, T, D) normalised, rec_weight (T, B) or None.
    Internally everything is time-major, (T, B, ·) contiguous, so that a step is a view and
    a whole window flattens to (T·B, ·) for one matmul.
    """

    @staticmethod
    def forward(ctx, config: ModelConfig, first_step: bool, target: Tensor,
                rec_weight: Tensor | None, *flat: Tensor):
        n = config.n_layers
        n_w = _PER_LAYER * n + 2
        weights, rest = flat[:n_w], flat[n_w:]
        a_mu, a_sigma, eps, h0, d0 = (rest[k * n:(k + 1) * n] for k in range(5))
        w_out, b_out = weights[-2], weights[-1]
        batch, steps = a_mu[0].shape[:2]
        rows = batch * steps
        lo, hi = math.log(config.sigma_min), math.log(config.sigma_max)
        w_meta = meta_prior_weights(config, steps, first_step, target.dtype)  # (L, T)

        saved: list[dict[str, Tensor]] = [dict() for _ in range(n)]
        kl_total = target.new_zeros(n)
        per_seq = target.new_zeros(batch)
        d_above: Tensor | None = None  # (T+1, B, d_up) of the layer above
        for i in reversed(range(n)):
            lay = config.layers[i]
            w_dd, b_h, w_dz, w_top, w_mu, b_mu, w_sig, b_sig = \
                weights[_PER_LAYER * i:_PER_LAYER * (i + 1)]
            keep, gain = 1.0 - 1.0 / lay.tau, 1.0 / lay.tau
            am = a_mu[i].transpose(0, 1).contiguous()  # (T, B, z) time-major
            asg = a_sigma[i].transpose(0, 1).contiguous()
            ep = eps[i].transpose(0, 1).contiguous()
            mu_q = torch.tanh(am)
            log_q = torch.clamp(asg, lo, hi)
            sig_q = torch.exp(log_q)
            z = torch.addcmul(mu_q, sig_q, ep)  # (T, B, z)
            # h starts as u_t = c (z_t W_dzᵀ + b_h + d^{up}_t W_topᵀ), for the whole window
            h = torch.addmm(b_h * gain, z.view(rows, lay.z), w_dz.T * gain)  # (T·B, d)
            if d_above is not None:
                h.addmm_(d_above[1:].reshape(rows, -1), w_top.T * gain)
            h = h.view(steps, batch, lay.d)  # (T, B, d)
            w_rec = (w_dd.T * gain).contiguous()  # (d, d) c W_ddᵀ
            d = h.new_empty((steps + 1, batch, lay.d))  # (T+1, B, d), d[0] = state
            d[0] = d0[i]
            h_t, d_t = h.unbind(0), d.unbind(0)
            h_prev = h0[i]
            for t in range(steps):  # the only sequential part: 3 in-place calls per step
                h_t[t].addmm_(d_t[t], w_rec)  # u_t + c d_{t−1} W_ddᵀ
                h_t[t].add_(h_prev, alpha=keep)  # + a h_{t−1}
                torch.tanh(h_t[t], out=d_t[t + 1])
                h_prev = h_t[t]
            # prior from d_{t−1} for every step at once (N(0, I) at a trial's first step)
            w_prior = torch.cat([w_mu, w_sig])  # (2z, d)
            prior = torch.addmm(torch.cat([b_mu, b_sig]), d[:-1].reshape(rows, lay.d),
                                w_prior.T).view(steps, batch, 2 * lay.z)
            mu_p = torch.tanh(prior[..., :lay.z])  # (T, B, z)
            log_p = prior[..., lay.z:]
            if first_step:
                mu_p[0] = 0.0
                log_p[0] = 0.0
            inv_var_p = torch.exp(-2.0 * log_p)
            diff = mu_q - mu_p
            var_q = sig_q * sig_q
            kl = (log_p - log_q + 0.5 * (var_q + diff * diff) * inv_var_p - 0.5).sum(-1)  # (T,B)
            kl_total[i] = kl.sum() / batch
            per_seq += (kl * w_meta[i][:, None]).sum(0)
            saved[i] = dict(mu_q=mu_q, sig_q=sig_q, ep=ep, z=z, d=d, mu_p=mu_p,
                            inv_var_p=inv_var_p, diff=diff, var_q=var_q, asg=asg,
                            w_prior=w_prior)
            d_above = d

        # read-out and likelihood, with ∂rec/∂raw computed on the way (needed by backward)
        assert d_above is not None
        d_low = d_above[1:].reshape(rows, -1)  # (T·B, d0)
        raw = torch.addmm(b_out, d_low, w_out.T)  # (T·B, D)
        x = target.transpose(0, 1).reshape(rows, -1)  # (T·B, D)
        g_raw = torch.empty_like(raw)
        rec = raw.new_zeros(rows)  # (T·B,)
        for head in config.heads:
            sl = head.channels
            out, want = raw[:, sl].contiguous(), x[:, sl].contiguous()
            if head.kind == "linear":
                err = out - want
                rec += 0.5 * (err * err).sum(-1)
                g_raw[:, sl] = err
            else:
                logp = torch.log_softmax(out, dim=-1)
                rec -= (want * logp).sum(-1)
                g_raw[:, sl] = torch.exp(logp) * want.sum(-1, keepdim=True) - want
        rec = rec.view(steps, batch)
        if rec_weight is not None:
            rec = rec * rec_weight
            g_raw *= rec_weight.reshape(rows, 1)
        per_seq += rec.sum(0)
        total = per_seq.mean()

        ctx.config, ctx.first_step, ctx.n_w = config, first_step, n_w
        ctx.batch, ctx.steps = batch, steps
        ctx.saved = saved
        ctx.save_for_backward(g_raw, d_low, *weights)
        ctx.w_meta = w_meta
        rec_mean = rec.sum() / batch
        ctx.mark_non_differentiable(rec_mean, kl_total, per_seq)
        return total, rec_mean, kl_total, per_seq

    @staticmethod
    def backward(ctx, g_total: Tensor, *_unused: Tensor):
        config: ModelConfig = ctx.config
        n, batch, steps = config.n_layers, ctx.batch, ctx.steps
        rows = batch * steps
        g_raw, d_low, *weights = ctx.saved_tensors
        needs = ctx.needs_input_grad[4:]  # per flat tensor
        n_w = ctx.n_w
        w_out = weights[-2]
        scale = g_total / batch  # () ∂total/∂per_seq
        g_raw = g_raw * scale  # (T·B, D)
        grads: list[Tensor | None] = [None] * (n_w + 5 * n)
        if needs[n_w - 2]:
            grads[n_w - 2] = g_raw.T @ d_low
        if needs[n_w - 1]:
            grads[n_w - 1] = g_raw.sum(0)
        g_d = g_raw @ w_out  # (T·B, d0) ∂F/∂d^0_t from the read-out
        for i in range(n):  # bottom-up: the layer above needs this layer's δ
            lay = config.layers[i]
            s = ctx.saved[i]
            w_dd, _b_h, w_dz, w_top = weights[_PER_LAYER * i:_PER_LAYER * i + 4]
            keep, gain = 1.0 - 1.0 / lay.tau, 1.0 / lay.tau
            k = (ctx.w_meta[i] * scale)[:, None, None]  # (T, 1, 1) w_l,t / B
            g_mu_q = k * s["diff"] * s["inv_var_p"]  # (T, B, z)
            g_log_q = k * (s["var_q"] * s["inv_var_p"] - 1.0)
            g_log_p = k * (1.0 - (s["var_q"] + s["diff"] ** 2) * s["inv_var_p"])
            g_pre_mu = -g_mu_q * (1.0 - s["mu_p"] ** 2)
            g_prior = torch.cat([g_pre_mu, g_log_p], dim=-1)  # (T, B, 2z)
            if ctx.first_step:
                g_prior[0] = 0.0  # N(0, I) is a constant
            d = s["d"]  # (T+1, B, d)
            d_prev = d[:-1].reshape(rows, lay.d)  # (T·B, d) d_{t−1}
            base = _PER_LAYER * i
            flat_prior = g_prior.view(rows, 2 * lay.z)
            if needs[base + 4] or needs[base + 6]:
                gw = flat_prior.T @ d_prev  # (2z, d)
                grads[base + 4], grads[base + 6] = gw[:lay.z], gw[lay.z:]
            if needs[base + 5] or needs[base + 7]:
                gb = flat_prior.sum(0)
                grads[base + 5], grads[base + 7] = gb[:lay.z], gb[lay.z:]
            # the prior of step t+1 reads d_t (that of step 0 reads the held state: dropped)
            g_d[:-batch].addmm_(flat_prior[batch:], s["w_prior"])
            # BPTT with δ'_t = c δ_t:  δ'_t = a δ'_{t+1} + c (1 − d_t²) ⊙ (G_t + δ'_{t+1} W_dd)
            dtanh = torch.addcmul(torch.full((), gain, dtype=d.dtype), d[1:], d[1:],
                                  value=-gain)  # (T, B, d) c (1 − d²)
            g_d = g_d.view(steps, batch, lay.d)
            delta = torch.empty_like(g_d)
            torch.mul(dtanh[steps - 1], g_d[steps - 1], out=delta[steps - 1])
            g_t, dt_t, de_t = g_d.unbind(0), dtanh.unbind(0), delta.unbind(0)
            for t in range(steps - 2, -1, -1):  # g_d is ours: accumulate into it in place
                g_t[t].addmm_(de_t[t + 1], w_dd)  # G_t + δ'_{t+1} W_dd
                torch.mul(g_t[t], dt_t[t], out=de_t[t])
                de_t[t].add_(de_t[t + 1], alpha=keep)
            flat_delta = delta.view(rows, lay.d)  # ∂F/∂(c · pre-activation input)
            if needs[base]:
                grads[base] = flat_delta.T @ d_prev
            if needs[base + 1]:
                grads[base + 1] = flat_delta.sum(0)
            if needs[base + 2]:
                grads[base + 2] = flat_delta.T @ s["z"].view(rows, lay.z)
            if i + 1 < n:
                d_up = ctx.saved[i + 1]["d"][1:].reshape(rows, -1)  # (T·B, d_up)
                if needs[base + 3]:
                    grads[base + 3] = flat_delta.T @ d_up
                g_up = flat_delta @ w_top  # (T·B, d_up): the next layer's G
            g_z = (flat_delta @ w_dz).view(steps, batch, lay.z)  # (T, B, z)
            a_idx = n_w + i
            if needs[a_idx]:
                grads[a_idx] = ((g_mu_q + g_z) * (1.0 - s["mu_q"] ** 2)).transpose(0, 1)
            if needs[a_idx + n]:
                lo, hi = math.log(config.sigma_min), math.log(config.sigma_max)
                inside = (s["asg"] >= lo) & (s["asg"] <= hi)
                g_ls = (g_log_q + g_z * s["ep"] * s["sig_q"]) * inside
                grads[a_idx + n] = g_ls.transpose(0, 1)
            if i + 1 < n:
                g_d = g_up
        return (None, None, None, None, *grads)


def fused_free_energy(model: PVRNN, a_mu: Sequence[Tensor], a_sigma: Sequence[Tensor],
                      eps: Sequence[Tensor], target: Tensor, *,
                      state: Sequence[LayerState] | None = None, first_step: bool = True,
                      rec_weight: Tensor | None = None) -> FreeEnergy:
    """Eq. 6 over a window, like `model(...)` + `evidence_free_energy`, with a fast backward.

    a_mu, a_sigma, eps: per layer (B, T, z); target (B, T, D) normalised; state: (h, d)
    per layer before the window (None: zeros); rec_weight: optional (T,) or (B, T).
    `total` is differentiable w.r.t. the weights and A (not ε, target or state).
    """
    model._check(a_mu, a_sigma)
    batch, steps = a_mu[0].shape[:2]
    if state is None:
        state = model.initial_state(batch)
    rw = None
    if rec_weight is not None:
        rw = torch.as_tensor(rec_weight, dtype=target.dtype)
        rw = (rw[:, None].expand(steps, batch) if rw.dim() == 1 else rw.T).contiguous()
    n = model.config.n_layers
    flat = [*_flat_params(model), *a_mu, *a_sigma, *eps,
            *(state[i].h.detach() for i in range(n)), *(state[i].d.detach() for i in range(n))]
    total, rec, kl, per_seq = _FusedFreeEnergy.apply(model.config, first_step, target, rw, *flat)
    return FreeEnergy(total=total, rec=rec, kl=kl, per_sequence=per_seq)
