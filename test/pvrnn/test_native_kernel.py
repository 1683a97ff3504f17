"""The compiled tick loops (`pvrnn.native_kernel`): the window kernel gives the same
free energy and gradients with it as with torch's calls (float32, to float rounding), it is
used by default where it applies, and it falls back to torch's calls with a reason when it
is switched off, cannot compile, or does not apply."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from efe_glean_ros.pvrnn import native_kernel, native_tick_loops
from efe_glean_ros.pvrnn.config import preset
from efe_glean_ros.pvrnn.model import PVRNN, LayerState
from efe_glean_ros.pvrnn.tick_kernel import WindowKernel

needs_compiler = pytest.mark.skipif(native_kernel._compiler() is None,
                                    reason="no C compiler here: the torch path is the only one")


@pytest.fixture
def fresh_loader(monkeypatch, tmp_path):
    """A loader that forgets its cached result, with a private build cache."""
    monkeypatch.setenv(native_kernel.ENV_CACHE, str(tmp_path / "cache"))
    native_kernel._load.cache_clear()
    yield monkeypatch
    native_kernel._load.cache_clear()


# the presets, and Exp. 3's shape as the authors' networks have it: tanh read-outs of
# precision 2, a learned h_0 and a first prior computed from d_0
CASES = {1: preset(1), 2: preset(2), 3: preset(3),
         "authors": replace(preset(3), heads=tuple(replace(h, kind="tanh", precision=2.0)
                                                   for h in preset(3).heads),
                            initial_state="learned", first_prior="learned")}


def window_case(exp: int | str, batch: int, steps: int, first: bool, seed: int = 0):
    """A float32 model with perturbed weights and a random window (A, ε, state, target)."""
    g = torch.Generator().manual_seed(seed)
    config = CASES[exp]
    model = PVRNN(config, g)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=g))
    a_mu = [torch.randn((batch, steps, lay.z), generator=g) for lay in config.layers]
    a_sigma = [torch.randn((batch, steps, lay.z), generator=g) for lay in config.layers]
    eps = [torch.randn((batch, steps, lay.z), generator=g) for lay in config.layers]
    state = model.initial_state(batch) if first else [
        LayerState(0.5 * torch.randn((batch, lay.d), generator=g),
                   torch.tanh(torch.randn((batch, lay.d), generator=g)))
        for lay in config.layers]
    target = torch.rand((steps, config.obs_dim, batch), generator=g)
    return model, a_mu, a_sigma, eps, state, target


def run_kernel(case, first: bool, native: bool, weighted: bool = False):
    model, a_mu, a_sigma, eps, state, target = case
    weight = None  # a (T, B) factor on the accuracy term, fixed per case
    if weighted:
        weight = torch.rand(target[:, 0].shape, generator=torch.Generator().manual_seed(1))
        weight = weight.to(target.dtype)
    kernel = WindowKernel(model, target, first, rec_weight=weight, native=native)
    lay = kernel.layout
    p = lay.pack_adaptive(a_mu, a_sigma)
    f = kernel.forward(p, lay.pack(eps, p.new_zeros((lay.ticks, lay.z, p.shape[-1]))),
                       *lay.pack_state(state))
    grad, weights = kernel.backward(f, 1.0, weight_grads=True)
    return kernel, f.per_seq.clone(), grad.clone(), {k: v.clone() for k, v in weights.items()}


def as_double(case):
    model, *tensors, state, target = case
    return (model.double(), *[[t.double() for t in part] for part in tensors],
            [LayerState(s.h.double(), s.d.double()) for s in state], target.double())


def worst_error(result, exact) -> float:
    """The largest error of a float32 run against the float64 one, relative to the size of
    each output (free energy, A gradient, every weight gradient)."""
    _, per_seq, grad, weights = result
    _, x_per_seq, x_grad, x_weights = exact
    pairs = [(per_seq, x_per_seq), (grad, x_grad)] + [(weights[k], x_weights[k])
                                                       for k in x_weights]
    return max(float((a.double() - b).abs().max() / b.abs().max().clamp_min(1e-12))
               for a, b in pairs)


@needs_compiler
@pytest.mark.parametrize("exp", sorted(CASES, key=str))
@pytest.mark.parametrize("first", [True, False])
@pytest.mark.parametrize("weighted", [False, True])
def test_native_ticks_are_as_exact_as_torchs_calls(exp, first, weighted, fresh_loader):
    """Both float32 paths against the float64 kernel: the native one's error is of the
    size of torch's own float32 error (the C exp is good to a few ulp), not larger."""
    case = window_case(exp, batch=37, steps=9, first=first)
    exact = run_kernel(as_double(window_case(exp, batch=37, steps=9, first=first)), first,
                       native=False, weighted=weighted)
    fast = run_kernel(case, first, native=True, weighted=weighted)
    ref = run_kernel(case, first, native=False, weighted=weighted)
    assert fast[0].native is not None and ref[0].native is None
    native_error, torch_error = worst_error(fast, exact), worst_error(ref, exact)
    assert native_error < 1e-4
    assert native_error <= 4 * torch_error + 1e-6, (native_error, torch_error)


@needs_compiler
def test_native_is_the_default_on_cpu_float32_and_the_library_is_reused(fresh_loader):
    case = window_case(2, batch=4, steps=3, first=False)
    kernel = WindowKernel(case[0], case[5], False)
    assert kernel.native is not None
    assert native_kernel.status().startswith("native (")
    built = sorted((native_kernel.cache_dir()).glob("window_ticks-*.so"))
    assert len(built) == 1
    native_kernel._load.cache_clear()
    assert native_kernel.available() is not None  # loads the cached build, no new one
    assert sorted(native_kernel.cache_dir().glob("window_ticks-*.so")) == built


def test_switched_off_by_the_environment(fresh_loader):
    fresh_loader.setenv(native_kernel.ENV_SWITCH, "0")
    case = window_case(2, batch=4, steps=3, first=False)
    assert WindowKernel(case[0], case[5], False).native is None
    assert native_kernel.status() == f"torch ({native_kernel.ENV_SWITCH}=0)"
    with pytest.raises(RuntimeError, match="native tick kernel was asked for"):
        WindowKernel(case[0], case[5], False, native=True)
    threads = torch.get_num_threads()
    try:  # without the native loops the threads go to torch
        native_kernel.use_threads(2)
        assert torch.get_num_threads() == 2 and native_kernel.loop_threads() == 1
    finally:
        torch.set_num_threads(threads)
    with pytest.raises(ValueError, match="threads must be >= 1"):
        native_kernel.use_threads(0)


def test_a_compiler_that_fails_leaves_the_torch_path_with_its_message(fresh_loader, tmp_path):
    broken = tmp_path / "broken-cc"
    broken.write_text("#!/bin/sh\necho 'cc: error: this compiler is broken' >&2\nexit 1\n")
    broken.chmod(0o755)
    fresh_loader.setenv("CC", str(broken))
    assert native_kernel.available() is None
    assert "this compiler is broken" in native_kernel.status()
    fresh_loader.setenv("CC", str(tmp_path / "no-such-cc"))
    native_kernel._load.cache_clear()
    assert "no C compiler" in native_kernel.status()
    case = window_case(1, batch=2, steps=3, first=True)
    assert WindowKernel(case[0], case[5], True).native is None


def test_float64_kernels_keep_torchs_calls(fresh_loader):
    model, *_, target = window_case(1, batch=2, steps=3, first=True)
    model = model.double()
    assert WindowKernel(model, target.double(), True).native is None
    with pytest.raises(RuntimeError, match="contiguous float32 CPU"):
        WindowKernel(model, target.double(), True, native=True)


def test_tile_plan_covers_every_possible_non_zero_and_skips_zero_blocks():
    """The product's plan: every row once, rows of one pattern together, each tile's
    segments cover its rows' non-zero columns, and only gaps under MIN_SKIP are filled."""
    mask = torch.zeros((15, 40), dtype=torch.bool)
    mask[:8, :30] = True  # a layer's block and its top-down input
    mask[8:13, 25:35] = True
    mask[13:, 36:] = True
    mask[13:, 33] = True  # a gap of 2 to the block at 36: filled
    plan = native_tick_loops._tile_plan(mask).tolist()
    tiles, at, seen, segments = plan[0], 1, [], {}
    for _ in range(tiles):
        n, rows = plan[at], plan[at + 1:at + 1 + native_tick_loops.TILE_ROWS]
        n_seg = plan[at + 1 + native_tick_loops.TILE_ROWS]
        segs = plan[at + 2 + native_tick_loops.TILE_ROWS:
                    at + 2 + native_tick_loops.TILE_ROWS + 2 * n_seg]
        at += 2 + native_tick_loops.TILE_ROWS + 2 * n_seg
        covered = torch.zeros(40, dtype=torch.bool)
        for lo, hi in zip(segs[::2], segs[1::2], strict=True):
            covered[lo:hi] = True
        assert bool((mask[rows[:n]].any(0) <= covered).all())
        assert len({tuple(mask[r].tolist()) for r in rows[:n]}) == 1
        seen += rows[:n]
        segments[tuple(rows[:n])] = segs
    assert at == len(plan) and sorted(seen) == list(range(15))
    assert tiles == 4  # rows 0–5, 6–7, 8–12, 13–14
    assert segments[(13, 14)] == [33, 40]  # the 2-column gap is multiplied, not skipped
    assert segments[(8, 9, 10, 11, 12)] == [25, 35]


@needs_compiler
@pytest.mark.parametrize("batch", [37, 100])
def test_threads_split_the_batch_without_changing_a_bit(batch, fresh_loader):
    """Each sample's columns run the same instructions whichever thread has them (the split
    falls on the micro-kernel's 16-column boundaries), so the result is bit-identical."""
    case = window_case(3, batch=batch, steps=7, first=False)
    threads = torch.get_num_threads()
    try:
        native_kernel.use_threads(1)
        one = run_kernel(case, False, native=True)
        native_kernel.use_threads(3)
        assert native_kernel.loop_threads() == 3 and torch.get_num_threads() == 1
        three = run_kernel(case, False, native=True)
    finally:
        native_kernel.use_threads(1)
        torch.set_num_threads(threads)
    assert torch.equal(one[1], three[1]) and torch.equal(one[2], three[2])
    assert all(torch.equal(one[3][k], three[3][k]) for k in one[3])


def test_argument_types_come_from_the_c_declarations():
    """ctypes passes an argument it has no type for as a C int: the types are read from the
    C file itself, so a changed signature cannot be called with a stale list."""
    import ctypes

    source = ("void f(const float *restrict a, int64_t n,\n       float s, int32_t *b) {}\n"
              "static void hidden(float *x) {}\n")
    assert native_kernel._argtypes(source) == {
        "f": [ctypes.c_void_p, ctypes.c_int64, ctypes.c_float, ctypes.c_void_p]}
