"""`efe-glean import-model DIR --config TOML --out FILE.pt`: a LibPvrnn folder as a checkpoint.

The checkpoint is this project's weights-only format (`checkpoint`), holding the network,
its normalisation, the authors' training sequences' adaptive vectors and where they came
from (folder, epoch, config sha256). With the training set at hand (`--data`, or the
config's `dataset_path` when it resolves) the data's sha256 is recorded and the import
prints how well the stored A reconstruct it, so that a wrong mapping shows at once.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from efe_glean_ros.pvrnn.checkpoint import UNKNOWN_DATA, data_sha256, save_checkpoint
from efe_glean_ros.pvrnn.inspect_model import reconstruction
from efe_glean_ros.pvrnn.libpvrnn_import import READINGS, import_libpvrnn

IMPORT_REVISION = "none: imported from LibPvrnn"  # the file is a function of the authors'
# folder alone, so that the same folder gives the same bytes and sha256 at every revision of
# this project (results name a model by its sha256); each result records its own revision


def _training_set(args: argparse.Namespace, settings: dict) -> Path | None:
    """--data, else the config's dataset_path (relative to the config) if it exists."""
    if args.data:
        return Path(args.data)
    rel = settings.get("dataset", {}).get("dataset_path")
    guess = (Path(args.config).parent / rel) if rel else None
    return guess if guess is not None and guess.is_file() else None


def import_main(argv: Sequence[str] | None = None) -> int:
    """Parse, import, save; one line on stderr and status 2 for anything refused."""
    p = argparse.ArgumentParser(prog="efe-glean import-model",
                                description="turn a LibPvrnn result folder into a checkpoint")
    p.add_argument("folder", help="LibPvrnn result folder (holds parameters/ and learning/)")
    p.add_argument("--config", required=True, help="the TOML the network was trained with")
    p.add_argument("--out", required=True, help="checkpoint to write (.pt)")
    p.add_argument("--epoch", type=int, default=None,
                   help="saved epoch to read (default: learning/lastEpo.txt, else the latest)")
    p.add_argument("--data", default=None, help="the network's training set (.npy), to "
                   "record its sha256 and check the reconstruction (default: the config's "
                   "dataset_path, if it resolves)")
    p.add_argument("--exp", type=int, choices=(1, 2, 3), default=None,
                   help="experiment whose head names to use (default: from the slices)")
    p.add_argument("--reading", choices=READINGS, default="stated",
                   help="how the configs' meta-priors are read: as stated on the plain squared "
                   "error (default; what the stored posteriors imply, docs/authors-models.md) "
                   "or per-unit (scaled by D / z, against ½ err²)")
    args = p.parse_args(argv)
    try:
        got = import_libpvrnn(args.folder, args.config, epoch=args.epoch, exp=args.exp,
                              reading=args.reading)
        data_path = _training_set(args, got.settings)
        data = None
        if data_path is not None:
            try:
                data = np.load(data_path, allow_pickle=False).astype(np.float32)
            except (OSError, ValueError) as exc:
                raise ValueError(f"{data_path}: cannot read the training set ({exc})") from None
            want = (got.a_mu[0].shape[0], got.a_mu[0].shape[1], got.model.config.obs_dim)
            if data.shape != want:
                raise ValueError(f"{data_path}: shape {data.shape}, the network was trained "
                                 f"on {want}")
        shape = list(data.shape) if data is not None else \
            [got.a_mu[0].shape[0], got.a_mu[0].shape[1], got.model.config.obs_dim]
        folder = Path(args.folder)
        save_checkpoint(
            args.out, got.model, got.a_mu, got.a_sigma,
            data_sha=data_sha256(data) if data is not None else UNKNOWN_DATA,
            data_shape=shape, seed=got.seed, epoch=got.epoch, log=[],
            data_meta={"exp": got.exp, "source": "LibPvrnn", "folder": folder.resolve().name,
                       "config": Path(args.config).name, "config_sha256": got.config_sha256,
                       "dataset": data_path.name if data_path else None,
                       **({"channel_permutation": got.channel_permutation}
                          if got.channel_permutation else {})},
            train_settings={"libpvrnn": got.settings}, revision=IMPORT_REVISION)
    except ValueError as exc:
        print(f"efe-glean import-model: {exc}", file=sys.stderr)
        return 2
    digest = hashlib.sha256(Path(args.out).read_bytes()).hexdigest()
    print(f"imported {args.folder} epoch {got.epoch} as Exp. {got.exp} → {args.out} "
          f"(sha256 {digest[:12]}…, {shape[0]} training sequences)")
    if data is not None:
        ours = data if got.channel_permutation is None else data[..., got.channel_permutation]
        r = reconstruction(got.model, got.a_mu, got.a_sigma, ours, got.exp)
        pos = (f"position MAE {r['rec_position_mae']:.4f}" if r["rec_position_mae"] is not None
               else f"position accuracy {r['position_accuracy']:.3f}")
        print(f"reconstruction of {data_path.name} from the stored A: {pos}, colour accuracy "
              f"{r['colour_accuracy']:.3f}, pattern accuracy {r['rec_pattern_accuracy']:.3f}")
    else:
        print("training set not found: pass --data to record its sha256 and check the "
              "reconstruction")
    return 0
