"""The tick kernel's loops through the C library (`native_kernel`), and the tile plans that
let its products skip the packed matrices' structural zeros.

Why its own module: the torch path of `tick_kernel.WindowKernel` is the reference and runs
on any device; this adapter, used where the buffers are contiguous float32 CPU tensors and
the C file compiles, only passes the kernel's buffers to `window_ticks.c` by pointer and
stride, and builds the product plans that file reads.
"""

from __future__ import annotations

import functools

import torch
from torch import Tensor

from efe_glean_ros.pvrnn import native_kernel
from efe_glean_ros.pvrnn.config import ModelConfig
from efe_glean_ros.pvrnn.tick_buffers import WindowPass
from efe_glean_ros.pvrnn.tick_layout import PackedWeights
from efe_glean_ros.pvrnn.window_likelihood import WindowLikelihood

HEAD_CODES = {"linear": 0, "softmax": 1, "tanh": 2}  # a read-out's kind, for the C side


class NativeTickLoops:
    """The kernel's tick loops through `native_kernel`: one C call runs every forward tick,
    one every backward tick, and a few more do the latent units' and the read-outs'
    elementwise work around them (`WindowKernel`'s torch methods of the same names say
    what each computes). A tick's block sits at a fixed stride in the kernel's buffers
    (allocated once, contiguous), so the C side needs only base pointers and strides. Each
    product follows a tile plan (`_tile_plan`) of the packed matrix's structural zeros,
    made once per process from the model's shapes, so repacked weights keep it. The C side
    splits the batch over `native_kernel.use_threads`' count. Only for float32 CPU
    buffers. `kernel` below is the `tick_kernel.WindowKernel` they run for (not imported
    here, even for its type: that module imports this one)."""

    def __init__(self, lib: native_kernel.NativeWindow, kernel) -> None:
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
        self._precision = torch.tensor([head.precision for head in kernel.config.heads],
                                       dtype=torch.float32)
        self._inputs, self._outputs, self._grads, self._back = \
            b.inputs, b.outputs, b.grads, b.back
        self.use_weights(kernel.weights)

    @classmethod
    def of(cls, kernel, wanted: bool | None) -> NativeTickLoops | None:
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

    def likelihood(self, lik: WindowLikelihood) -> Tensor:
        """`lik(read-outs, out=their gradient block)`: returns rec (T, B), a buffer."""
        steps, at, b = lik.target.shape[0], self._d + 2 * self._z, self._batch
        first = self._ticks + 2 - steps  # the output block of the first step's read-out
        y, g = self._outputs, self._grads
        offset = (first * y.stride(0) + at * b) * y.element_size()
        weight = lik.rec_weight
        self._lib.likelihood(y.data_ptr() + offset, y.stride(0), lik.target.data_ptr(),
                             None if weight is None else weight.data_ptr(),
                             g.data_ptr() + offset, g.stride(0), self._rec.data_ptr(),
                             self._heads.data_ptr(), self._precision.data_ptr(),
                             self._heads.shape[0] // 3, steps,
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
