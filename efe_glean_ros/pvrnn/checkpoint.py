"""Checkpoints as plain data: saved with `torch.save`, loaded with `weights_only=True`.

Why plain data: a checkpoint travels (it ships with the package, it is passed around on the
command line), and a pickled class would run code on load. Everything here is a dict of
tensors, lists, numbers and strings, which `torch.load(path, weights_only=True)` reads
without executing anything; a file that needs more (a pickle with code) is refused.

Layout (FORMAT):
    format, config (ModelConfig.to_dict), state_dict (weights + normalisation buffers),
    adaptive {'mu': [(S, T, z) per layer], 'sigma': [...]}: the training sequences' A,
    data_sha256, data_shape, data_meta (exp, seed of the collected set), seed, epoch,
    git_revision, log (list of dicts), train_settings (dict), content_sha256 (a digest of
    config, weights and A: torch's zip format has no checksum of its own, so a flipped bit
    would otherwise load silently), and, for resuming only, optimizer (torch optimizer
    state_dict) and rng_state (the noise generator's state).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import pickle
import zipfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from efe_glean_ros.common.provenance import git_revision
from efe_glean_ros.pvrnn.config import ModelConfig
from efe_glean_ros.pvrnn.model import PVRNN

FORMAT = "efe_glean_ros.pvrnn.checkpoint/1"
UNKNOWN_DATA = "unknown"  # data_sha256 of an imported network whose training set was not at hand
REQUIRED = ("format", "config", "state_dict", "adaptive", "data_sha256", "seed", "epoch",
            "git_revision", "log", "content_sha256")


def data_sha256(data: np.ndarray | Tensor) -> str:
    """sha256 of the float32 C-order bytes of a training array (what the model saw)."""
    array = data.detach().cpu().numpy() if isinstance(data, Tensor) else np.asarray(data)
    return hashlib.sha256(np.ascontiguousarray(array, dtype=np.float32).tobytes()).hexdigest()


def content_digest(config: dict, state_dict: dict, adaptive: dict) -> str:
    """sha256 over the config (as sorted JSON), every weight and every A, in a fixed order."""
    h = hashlib.sha256(json.dumps(config, sort_keys=True).encode())

    def add(name: str, tensor: Tensor) -> None:
        h.update(f"{name}:{tuple(tensor.shape)}:{tensor.dtype}".encode())
        h.update(np.ascontiguousarray(tensor.detach().cpu().numpy()).tobytes())

    for key in sorted(state_dict):
        add(key, state_dict[key])
    for part in ("mu", "sigma"):
        for i, tensor in enumerate(adaptive[part]):
            add(f"A.{part}.{i}", tensor)
    return h.hexdigest()


def save_checkpoint(path: str | Path, model: PVRNN, a_mu: Sequence[Tensor],
                    a_sigma: Sequence[Tensor], *, data_sha: str,
                    data_shape: Sequence[int], seed: int, epoch: int, log: list[dict],
                    data_meta: dict | None = None, train_settings: dict | None = None,
                    optimizer_state: dict | None = None, rng_state: Tensor | None = None,
                    revision: str | None = None) -> Path:
    """Write a checkpoint atomically (temp file + rename: a crash never leaves half a file).

    Leave out `optimizer_state` / `rng_state` for a small file that loads but cannot resume.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    blob = {
        "format": FORMAT,
        "config": model.config.to_dict(),
        "state_dict": {k: v.detach().clone() for k, v in model.state_dict().items()},
        "adaptive": {"mu": [a.detach().clone() for a in a_mu],
                     "sigma": [a.detach().clone() for a in a_sigma]},
        "data_sha256": str(data_sha),
        "data_shape": [int(s) for s in data_shape],
        "data_meta": dict(data_meta or {}),
        "seed": int(seed),
        "epoch": int(epoch),
        "git_revision": revision if revision is not None else git_revision(),
        "log": list(log),
        "train_settings": dict(train_settings or {}),
    }
    blob["content_sha256"] = content_digest(blob["config"], blob["state_dict"], blob["adaptive"])
    if optimizer_state is not None:
        blob["optimizer"] = optimizer_state
    if rng_state is not None:
        blob["rng_state"] = rng_state.clone()
    return _write(path, blob)


def _write(path: Path, blob: dict) -> Path:
    """torch.save to a temp file in the same folder, then rename over `path`. Saved through
    a file object, so the zip's folder name is torch's fixed "archive", not the temp file's
    name: the same blob gives the same bytes (and sha256) in every export."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        torch.save(blob, f)
    os.replace(tmp, path)
    return path


def thin_log(log: list[dict], max_entries: int = 500) -> list[dict]:
    """Every k-th entry (and the last) so that at most about `max_entries` remain."""
    if len(log) <= max_entries:
        return list(log)
    step = math.ceil(len(log) / max_entries)
    kept = list(log[::step])
    if kept[-1] is not log[-1]:
        kept.append(log[-1])
    return kept


def export_model(src: str | Path, dst: str | Path, max_log: int = 500) -> Path:
    """The shippable copy of a training checkpoint: no optimiser / noise state (it cannot be
    resumed) and the training log thinned to about `max_log` entries; weights, A, config,
    provenance and checksum unchanged. Why: a model that ships should be a few hundred KB.
    """
    blob = load_checkpoint(src)
    blob.pop("optimizer", None)
    blob.pop("rng_state", None)
    blob["log"] = thin_log(blob["log"], max_log)
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    return _write(dst, blob)


def load_checkpoint(path: str | Path) -> dict:
    """The checkpoint's dict, checked; ValueError with what is wrong and where otherwise.

    Refuses a missing file, a truncated or corrupt one, one that is not weights-only (a
    pickle that would run code is rejected by `weights_only=True` before anything runs),
    one of another format, one whose tensors do not fit its own config, and one whose
    content does not match its checksum.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such checkpoint file")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"{path}: not a weights-only checkpoint, refused without loading "
                         f"it ({first})") from None
    except (RuntimeError, EOFError, OSError, zipfile.BadZipFile, ValueError, KeyError,
            AttributeError, TypeError, IndexError) as exc:
        raise ValueError(f"{path}: truncated or corrupt checkpoint "
                         f"({type(exc).__name__}: {str(exc).splitlines()[0][:200]})") from None
    if not isinstance(blob, dict):
        raise ValueError(f"{path}: a checkpoint is a dict, this file holds a "
                         f"{type(blob).__name__}")
    missing = [k for k in REQUIRED if k not in blob]
    if missing:
        raise ValueError(f"{path}: not a PV-RNN checkpoint (missing {', '.join(missing)})")
    if blob["format"] != FORMAT:
        raise ValueError(f"{path}: checkpoint format {blob['format']!r}, want {FORMAT!r}")
    try:
        config = ModelConfig.from_dict(blob["config"])
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    _check_shapes(path, config, blob)
    if content_digest(blob["config"], blob["state_dict"], blob["adaptive"]) != \
            blob["content_sha256"]:
        raise ValueError(f"{path}: weights or config do not match the checkpoint's checksum "
                         "(tampered with or corrupted)")
    return blob


def _check_shapes(path: Path, config: ModelConfig, blob: dict) -> None:
    """Every tensor has the shape the config implies; ValueError naming the first that not."""
    want = {k: tuple(v.shape) for k, v in PVRNN(config).state_dict().items()}
    have = blob["state_dict"]
    if not isinstance(have, dict):
        raise ValueError(f"{path}: state_dict is not a dict")
    extra, lost = sorted(set(have) - set(want)), sorted(set(want) - set(have))
    if extra or lost:
        raise ValueError(f"{path}: weights do not match the config: unexpected {extra}, "
                         f"missing {lost}")
    for key, shape in want.items():
        tensor = have[key]
        if not isinstance(tensor, Tensor) or tuple(tensor.shape) != shape:
            got = tuple(tensor.shape) if isinstance(tensor, Tensor) else type(tensor).__name__
            raise ValueError(f"{path}: weight {key} has shape {got}, config "
                             f"{config.name!r} needs {shape}")
    adaptive = blob["adaptive"]
    if not (isinstance(adaptive, dict) and set(adaptive) >= {"mu", "sigma"}):
        raise ValueError(f"{path}: adaptive vectors missing")
    shape = blob.get("data_shape")
    for part in ("mu", "sigma"):
        vectors = adaptive[part]
        if len(vectors) != config.n_layers:
            raise ValueError(f"{path}: A^{part} has {len(vectors)} layers, config has "
                             f"{config.n_layers}")
        for i, (a, lay) in enumerate(zip(vectors, config.layers, strict=True)):
            ok = isinstance(a, Tensor) and a.dim() == 3 and a.shape[2] == lay.z
            if ok and shape is not None:
                ok = tuple(a.shape[:2]) == (shape[0], shape[1])
            if not ok:
                got = tuple(a.shape) if isinstance(a, Tensor) else type(a).__name__
                raise ValueError(f"{path}: layer {i} A^{part} has shape {got}, needs "
                                 f"(S, T, {lay.z}) with (S, T) = data_shape {shape}")


def model_from_checkpoint(blob: dict) -> PVRNN:
    """A PV-RNN with the checkpoint's config, weights and normalisation (eval mode)."""
    model = PVRNN(ModelConfig.from_dict(blob["config"]))
    model.load_state_dict(blob["state_dict"])
    return model.eval()


def load_model(path: str | Path) -> tuple[PVRNN, dict]:
    """(model, meta) from a checkpoint file; meta is the rest of the checkpoint's dict.

    ValueError (one line: what and where) for anything `load_checkpoint` refuses.
    """
    blob = load_checkpoint(path)
    model = model_from_checkpoint(blob)
    meta = {k: v for k, v in blob.items() if k != "state_dict"}
    meta["path"] = str(path)
    return model, meta
