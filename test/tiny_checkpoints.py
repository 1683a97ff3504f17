"""Untrained checkpoints of the experiments' network shapes, written to a test's folder: for
what reads a model file's records (its training length) rather than its weights."""

from __future__ import annotations

from pathlib import Path

from efe_glean_ros.pvrnn.checkpoint import save_checkpoint
from efe_glean_ros.pvrnn.config import preset
from efe_glean_ros.pvrnn.model import PVRNN


def untrained_checkpoint(folder: Path, exp: int, length: int) -> Path:
    """An untrained Exp. `exp` network as if trained on 4 sequences of `length` steps."""
    model = PVRNN(preset(exp))
    return save_checkpoint(folder / f"exp{exp}-{length}.pt", model,
                           *model.zero_adaptive(4, length), data_sha="x",
                           data_shape=(4, length, model.config.obs_dim), seed=0, epoch=1,
                           log=[], revision="test")
