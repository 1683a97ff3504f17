"""The tick kernel's working memory: the tensors it allocates once and reuses, and what a
forward leaves for the backward.

Why its own module: `tick_kernel.WindowKernel` (torch's calls) and
`native_tick_loops.NativeTickLoops` (the C loops) read and write the same buffers, by view
and by pointer. They are allocated once per kernel and reused by every call: fresh
multi-megabyte tensors each iteration cost page faults that were a third of the step.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from efe_glean_ros.pvrnn.tick_layout import TickLayout


class TickBuffers:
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
