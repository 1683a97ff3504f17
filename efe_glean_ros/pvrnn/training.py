"""Learning (eq. 6): weights and per-sequence A together, full batch, by BPTT.

Every epoch draws fresh ε, evaluates the evidence free energy of all training sequences over
their whole length (the fused forward/backward of `fused.py`; `fused=False` uses plain
autograd through `model.forward`, the reference), and takes one Adam step on the weights
(with L2 weight decay, as the reference) and on every sequence's A (no decay: A is a
posterior, not a weight). Progress goes to stderr; a checkpoint is written every
`checkpoint_every` epochs and at the end, holding the optimiser and noise-generator state,
so `resume=True` continues bit for bit where an interrupted run stopped.

Threads: one by default. The matrices are small (≤ 80 × 80 per step), so a second OpenMP
thread buys little and, on this 2-core machine, collapses when anything else runs (spinning
workers): measured 6 ms/epoch (Exp. 2) with one thread against 7–13 ms with two.

The settings the shipped models were trained with are `recommended_settings`'; the command
line `efe-glean train` is `train_command`.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TextIO

import numpy as np
import torch
from torch import Tensor

from efe_glean_ros.pvrnn import native_kernel
from efe_glean_ros.pvrnn.checkpoint import (
    data_sha256,
    export_model,
    load_checkpoint,
    save_checkpoint,
)
from efe_glean_ros.pvrnn.config import ModelConfig, preset
from efe_glean_ros.pvrnn.free_energy import FreeEnergy, evidence_free_energy
from efe_glean_ros.pvrnn.fused import fused_free_energy, window_kernel
from efe_glean_ros.pvrnn.model import PVRNN
from efe_glean_ros.pvrnn.tick_kernel import WindowKernel

DATA_SHAPES = {1: (20, 3), 2: (80, 25), 3: (64, 60)}  # (sequences, steps) of the paper's sets
TORCH_ADAM_EPS = 1e-8  # torch's default Adam ε (per experiment: `recommended_settings`)


@dataclass(frozen=True)
class TrainSettings:
    """Optimiser and bookkeeping settings; stored in the checkpoint, checked on resume."""

    lr: float = 1e-3  # Adam step size of the reference
    beta1: float = 0.9  # Adam β1 (reference)
    beta2: float = 0.999  # Adam β2 (reference)
    weight_decay: float = 5e-4  # L2 on the weights, not on A (reference value)
    adam_eps: float = TORCH_ADAM_EPS  # Adam ε
    fused: bool = True  # hand-written backward (same numbers as autograd, ~5× faster)
    threads: int = 1  # torch intra-op threads: see the module docstring


@dataclass
class TrainResult:
    """What `train` leaves behind (the checkpoint at `out_path` holds the same)."""

    model: PVRNN
    a_mu: list[Tensor]  # per layer (S, T, z)
    a_sigma: list[Tensor]
    log: list[dict]
    epochs: int  # epochs done in total (including those before a resume)
    wall_s: float  # seconds spent in this call


# --------------------------------------------------------------------------- data
def load_training_array(path: str | Path) -> tuple[np.ndarray, dict]:
    """(S, T, D) float32 array and metadata from a collected .npz (or a bare .npy).

    Reads the format of `efe_glean_ros.rollout.collect.save_dataset` (keys `data`, `meta`)
    without importing it (the agent core does not import the simulator side).
    """
    path = Path(path)
    try:
        if path.suffix == ".npy":
            return np.load(path, allow_pickle=False).astype(np.float32), {}
        with np.load(path, allow_pickle=False) as npz:
            data = np.asarray(npz["data"], dtype=np.float32)
            meta = json.loads(str(npz["meta"])) if "meta" in npz else {}
    except (OSError, KeyError, ValueError, EOFError) as exc:
        raise ValueError(f"{path}: cannot read a training array ({exc})") from None
    if data.ndim != 3:
        raise ValueError(f"{path}: training data must be (S, T, D), got shape {data.shape}")
    keys = ("exp", "seed", "format", "git_revision", "cs_hold", "mirror", "contact",
            "colour_sensing", "world")  # what made the set: enough to collect it again
    return data, {k: meta[k] for k in keys if k in meta}


def _seeds(seed: int) -> tuple[int, int]:
    """Independent seeds for weight initialisation and for the training noise ε."""
    a, b = np.random.SeedSequence(int(seed)).generate_state(2)
    return int(a), int(b)


# --------------------------------------------------------------------------- progress
class Progress:
    """A text progress bar on a stream (tqdm is not a dependency).

    On a terminal it redraws one line; into a file (nohup) it appends a line every
    `file_every_s` seconds so the log stays readable.
    """

    def __init__(self, total: int, start: int, stream: TextIO | None,
                 every_s: float = 0.5, file_every_s: float = 30.0) -> None:
        self.total, self.start, self.stream = total, start, stream
        self.tty = bool(stream is not None and getattr(stream, "isatty", lambda: False)())
        self.every = every_s if self.tty else file_every_s
        self.t0 = time.perf_counter()
        self.last = -math.inf

    def update(self, epoch: int, parts: dict[str, float], force: bool = False) -> None:
        now = time.perf_counter()
        if self.stream is None or (not force and now - self.last < self.every):
            return
        self.last = now
        done = epoch - self.start
        rate = done / max(now - self.t0, 1e-9)  # epochs per second
        eta = (self.total - epoch) / rate if rate > 0 else math.inf
        frac = epoch / max(self.total, 1)
        bar = "#" * int(24 * frac) + "." * (24 - int(24 * frac))
        kl_layers = " ".join(f"{parts[k]:.3g}" for k in sorted(parts) if k.startswith("kl_"))
        line = (f"[{bar}] {epoch}/{self.total} loss {parts['loss']:.4g} "
                f"rec {parts['rec']:.4g} KL {parts['kl']:.4g} ({kl_layers}) "
                f"{rate:.0f} ep/s ETA {_hms(eta)}")
        if self.tty:
            self.stream.write("\r" + line)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.stream is not None and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _hms(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    s = int(seconds)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


# --------------------------------------------------------------------------- training
def free_energy_of(model: PVRNN, a_mu: Sequence[Tensor], a_sigma: Sequence[Tensor],
                   eps: Sequence[Tensor], target: Tensor, fused: bool,
                   kernel: WindowKernel | None = None) -> FreeEnergy:
    """The training loss of one epoch: F_e of whole sequences from their first step.
    kernel: the run's `window_kernel(model, target)`, reused every epoch (fused only)."""
    if fused:
        return fused_free_energy(model, a_mu, a_sigma, eps, target, kernel=kernel)
    out = model(a_mu, a_sigma, eps)
    return evidence_free_energy(out.raw, target, out.kl, model.config, first_step=True)


def _optimizer(model: PVRNN, adaptive: list[Tensor], s: TrainSettings) -> torch.optim.Adam:
    groups = [{"params": list(model.parameters()), "weight_decay": s.weight_decay},
              {"params": adaptive, "weight_decay": 0.0}]
    return torch.optim.Adam(groups, lr=s.lr, betas=(s.beta1, s.beta2), eps=s.adam_eps,
                            fused=True)


def train(data: np.ndarray, config: ModelConfig, epochs: int, seed: int,
          out_path: str | Path, lr: float = 1e-3,
          betas: tuple[float, float] = (0.9, 0.999), weight_decay: float = 5e-4,
          adam_eps: float = TORCH_ADAM_EPS, checkpoint_every: int = 5000, resume: bool = False,
          progress: bool = True, *,
          log_every: int = 100, threads: int = 1, fused: bool = True,
          ship_path: str | Path | None = None, data_meta: dict | None = None,
          stream: TextIO | None = None) -> TrainResult:
    """Train a PV-RNN on `data` (S, T, D) in data units for `epochs` epochs in total.

    out_path: the resumable checkpoint (rewritten every `checkpoint_every` epochs and at the
    end); ship_path: optionally also a small copy without optimiser state and with a
    thinned log (`checkpoint.export_model`: the file that ships). resume: continue from
    `out_path` (same data, config and settings required) up to `epochs` in total.
    log_every: epochs between entries of the training log.
    stream: where the progress bar goes (None: sys.stderr at call time).
    Returns the trained model and A; raises ValueError on mismatched data or checkpoint.
    """
    settings = TrainSettings(lr=lr, beta1=betas[0], beta2=betas[1],
                             weight_decay=weight_decay, adam_eps=adam_eps, fused=fused,
                             threads=threads)
    data = np.ascontiguousarray(data, dtype=np.float32)
    if data.ndim != 3 or data.shape[2] != config.obs_dim:
        raise ValueError(f"data must be (S, T, {config.obs_dim}) for config "
                         f"{config.name!r}, got {data.shape}")
    if epochs < 0 or checkpoint_every < 1 or log_every < 1:
        raise ValueError("epochs must be >= 0, checkpoint_every and log_every >= 1")
    native_kernel.use_threads(threads)
    sha = data_sha256(data)
    init_seed, noise_seed = _seeds(seed)
    model = PVRNN(config, torch.Generator().manual_seed(init_seed))
    model.set_normalisation(data)
    target = model.normalise(torch.from_numpy(data))  # (S, T, D) model units
    n_seq, steps = data.shape[:2]
    a_mu, a_sigma = model.zero_adaptive(n_seq, steps)
    adaptive = [a.requires_grad_() for a in (*a_mu, *a_sigma)]
    optimizer = _optimizer(model, adaptive, settings)
    noise = torch.Generator().manual_seed(noise_seed)
    log: list[dict] = []
    start = 0
    if resume:
        start, log = _restore(Path(out_path), model, a_mu, a_sigma, optimizer, noise,
                              sha=sha, config=config, seed=seed, settings=settings)

    def save(epoch: int) -> None:
        common = dict(data_sha=sha, data_shape=data.shape, seed=seed, epoch=epoch, log=log,
                      data_meta=data_meta, train_settings=asdict(settings))
        save_checkpoint(out_path, model, a_mu, a_sigma, optimizer_state=optimizer.state_dict(),
                        rng_state=noise.get_state(), **common)
        if ship_path is not None:
            export_model(out_path, ship_path)

    bar = Progress(epochs, start, (stream or sys.stderr) if progress else None)
    t0 = time.perf_counter()
    parts = {"loss": math.nan, "rec": math.nan, "kl": math.nan}
    kernel = window_kernel(model, target) if fused else None
    for epoch in range(start + 1, epochs + 1):
        eps = model.sample_eps(n_seq, steps, noise)
        fe = free_energy_of(model, a_mu, a_sigma, eps, target, fused, kernel)
        optimizer.zero_grad(set_to_none=True)
        fe.total.backward()
        optimizer.step()
        if epoch % log_every == 0 or epoch == epochs:
            parts = fe.as_floats()
            if not math.isfinite(parts["loss"]):  # the last checkpoint stays as it was
                raise FloatingPointError(f"free energy became {parts['loss']} at epoch "
                                         f"{epoch}; lower the learning rate")
            log.append({"epoch": epoch, **parts,
                        "wall_s": round(time.perf_counter() - t0, 3)})
            bar.update(epoch, parts, force=epoch == epochs)
        if epoch % checkpoint_every == 0 or epoch == epochs:
            save(epoch)
    if start >= epochs:  # nothing to do, but leave the files consistent
        save(start)
    bar.close()
    for a in adaptive:
        a.requires_grad_(False)
    return TrainResult(model=model.eval(), a_mu=a_mu, a_sigma=a_sigma, log=log,
                       epochs=max(start, epochs), wall_s=time.perf_counter() - t0)


def _restore(path: Path, model: PVRNN, a_mu: list[Tensor], a_sigma: list[Tensor],
             optimizer: torch.optim.Optimizer, noise: torch.Generator, *, sha: str,
             config: ModelConfig, seed: int, settings: TrainSettings) -> tuple[int, list[dict]]:
    """Load the state of an interrupted run into the fresh objects; (epoch, log)."""
    blob = load_checkpoint(path)
    if "optimizer" not in blob or "rng_state" not in blob:
        raise ValueError(f"{path}: has no optimiser state; it cannot be resumed")
    if blob["data_sha256"] != sha:
        raise ValueError(f"{path}: was trained on other data (sha256 "
                         f"{blob['data_sha256'][:12]}…, this data {sha[:12]}…)")
    if ModelConfig.from_dict(blob["config"]) != config:
        raise ValueError(f"{path}: was trained with another model config")
    if int(blob["seed"]) != int(seed):
        raise ValueError(f"{path}: was trained with seed {blob['seed']}, not {seed}")
    saved = blob.get("train_settings", {})
    if saved:  # a setting added since the checkpoint was written had its default then
        saved = {**asdict(TrainSettings()), **saved}
    if saved and saved != asdict(settings):
        raise ValueError(f"{path}: was trained with settings {saved}, not {asdict(settings)}")
    model.load_state_dict(blob["state_dict"])
    with torch.no_grad():
        for mine, theirs in zip((*a_mu, *a_sigma),
                                (*blob["adaptive"]["mu"], *blob["adaptive"]["sigma"]),
                                strict=True):
            mine.copy_(theirs)
    optimizer.load_state_dict(blob["optimizer"])
    noise.set_state(blob["rng_state"])
    return int(blob["epoch"]), list(blob["log"])


# --------------------------------------------------------------------------- benchmark
def benchmark(exp: int, epochs: int = 300, warmup: int = 30, threads: int = 1,
              fused: bool = True, data: np.ndarray | None = None, seed: int = 0) -> dict:
    """Time training epochs of the Exp. `exp` preset at the paper's data size.

    Synthetic data of the right shape unless `data` is given (the time does not depend on
    the values). Returns ms_per_epoch (median of 5 blocks), epochs_per_s and the projected
    hours for the reference's 200,000 epochs.
    """
    config = preset(exp)
    native_kernel.use_threads(threads)
    if data is None:
        rng = np.random.default_rng(seed)
        s, t = DATA_SHAPES[exp]
        data = rng.uniform(0, 1, (s, t, config.obs_dim)).astype(np.float32)
    model = PVRNN(config, torch.Generator().manual_seed(seed))
    model.set_normalisation(data)
    target = model.normalise(torch.from_numpy(data))
    a_mu, a_sigma = model.zero_adaptive(*data.shape[:2])
    adaptive = [a.requires_grad_() for a in (*a_mu, *a_sigma)]
    optimizer = _optimizer(model, adaptive, TrainSettings())
    noise = torch.Generator().manual_seed(seed)
    kernel = window_kernel(model, target) if fused else None
    blocks = []
    per_block = max(1, epochs // 5)
    for k in range(warmup + 5 * per_block):
        if k >= warmup and (k - warmup) % per_block == 0:
            t0 = time.perf_counter()
        eps = model.sample_eps(*data.shape[:2], noise)
        fe = free_energy_of(model, a_mu, a_sigma, eps, target, fused, kernel)
        optimizer.zero_grad(set_to_none=True)
        fe.total.backward()
        optimizer.step()
        if k >= warmup and (k - warmup) % per_block == per_block - 1:
            blocks.append((time.perf_counter() - t0) / per_block)
    ms = float(np.median(blocks)) * 1e3
    return {"exp": exp, "ms_per_epoch": ms, "epochs_per_s": 1e3 / ms,
            "projected_h_200k": 200_000 * ms / 1e3 / 3600, "threads": threads, "fused": fused,
            "epochs_timed": 5 * per_block,
            "tick_loops": native_kernel.status() if fused else "autograd"}
