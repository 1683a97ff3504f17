"""The accuracy term of a window's free energy for the tick kernel: −log p(x_t | d_t) of the
read-outs against fixed targets, and its gradient, per read-out head.

Why its own module: the likelihood depends only on the heads and the targets, not on the
ticks; `tick_kernel.WindowKernel` calls it with torch, and `native_tick_loops` hands its
targets and weights to the C side.
"""

from __future__ import annotations

import torch
from torch import Tensor

from efe_glean_ros.pvrnn.config import ModelConfig


class WindowLikelihood:
    """−log p(x_t | d_t) of read-outs against fixed targets, and its gradient:
    linear heads Gaussian with the head's precision 1/σ² (1 unless it says otherwise),
    tanh heads the same on tanh of the read-out (its
    gradient through the tanh), softmax heads categorical. Adjacent linear heads are
    one slice and adjacent softmax heads of one size one (n, size) block, so that Exp. 2's
    colour and goal share their calls; what depends only on the targets is computed once."""

    def __init__(self, target: Tensor, config: ModelConfig, rec_weight: Tensor | None) -> None:
        self.target = target.contiguous()  # the native path reads them as flat blocks
        self.rec_weight = None if rec_weight is None else rec_weight.contiguous()
        target, rec_weight = self.target, self.rec_weight
        self.linear: list[tuple[slice, float]] = []  # (channels, precision)
        self.tanh = [(head.channels, head.precision) for head in config.heads
                     if head.kind == "tanh"]
        groups: list[list[int]] = []  # [start, heads, size] of adjacent softmax heads
        for head in config.heads:
            sl = head.channels
            if head.kind == "tanh":
                continue
            if head.kind == "linear":
                if self.linear and self.linear[-1][0].stop == sl.start and \
                        self.linear[-1][1] == head.precision:
                    sl = slice(self.linear.pop()[0].start, sl.stop)
                self.linear.append((sl, head.precision))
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
        for sl, precision in self.linear:
            err = g_raw[:, sl]
            rec.add_((err * err).sum(1), alpha=0.5 * precision)
            if precision != 1.0:
                err.mul_(precision)
        for sl, precision in self.tanh:
            y = torch.tanh(raw[:, sl])
            err = y - self.target[:, sl]
            rec.add_((err * err).sum(1), alpha=0.5 * precision)
            g_raw[:, sl] = err * (1.0 - y * y) * precision
        for sl, shape, want, neg_want, want_sum in self.softmax:
            logp = torch.log_softmax(raw[:, sl].view(shape), dim=2)
            rec.sub_((want * logp).sum((1, 2)))
            torch.addcmul(neg_want, logp.exp_(), want_sum, out=g_raw[:, sl].view(shape))
        if self.rec_weight is not None:
            rec.mul_(self.rec_weight)
            g_raw.mul_(self.rec_weight[:, None, :])
        return rec, g_raw
