"""Learning (eq. 6): weights and per-sequence A together, full batch, by BPTT.

The command line of that training, `efe-glean train` (`train_main`; the first line above
is its --help description): the options, their defaults from `recommended_settings`, the
per-layer values, and one JSON line of the result. The loop itself is `training.train`.

Module entry point (the CLI's `efe-glean train` calls `train_main`):
    python -m efe_glean_ros.pvrnn.train_command --exp 2 --epochs E --seed S --data PATH --out PATH
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence

from efe_glean_ros.pvrnn.config import preset
from efe_glean_ros.pvrnn.recommended_settings import (
    PER_UNIT_ADAM_EPS,
    RECOMMENDED,
    recommended_adam_eps,
    recommended_config,
    scaled_per_unit,
)
from efe_glean_ros.pvrnn.training import load_training_array, train


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="efe-glean train", description=__doc__.splitlines()[0])
    p.add_argument("--exp", type=int, choices=(1, 2, 3), required=True)
    p.add_argument("--data", required=True, help="training set (.npz from collect, or .npy)")
    p.add_argument("--out", required=True, help="resumable checkpoint to write")
    p.add_argument("--ship", default=None, help="also write a small copy without optimiser "
                   "state here (e.g. efe_glean_ros/models/exp2.pt)")
    p.add_argument("--epochs", type=int, default=None, help="total epochs (default: "
                   + ", ".join(f"Exp. {k}: {v['epochs']}" for k, v in RECOMMENDED.items()) + ")")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--lr", type=float, default=None, help="Adam lr (default: recommended)")
    p.add_argument("--weight-decay", type=float, default=5e-4)
    p.add_argument("--meta-prior", default=None, metavar="W1,W2",
                   help="meta-prior w per layer, bottom-up (default: Table 1 of the paper, "
                   "as the shipped models; Exp. 1's and 3's scaled per unit, × D / z: "
                   "0.5 and 0.01,0.04)")
    p.add_argument("--first-step-weight", default=None, metavar="W1,W2",
                   help="meta-prior per layer at a trial's first step (default: the shipped "
                   "model's, Table 1's caption's 1.0 each, scaled per unit for Exp. 3; "
                   "'per-unit' scales 1.0 by D / z)")
    p.add_argument("--adam-eps", default=None, metavar="EPS",
                   help="Adam ε of training (default: the shipped model's, 1e-8 for Exp. 1 "
                   "and 2, 'per-unit' for Exp. 3; 'per-unit': 1e-4 on gradients D times "
                   "smaller, 1e-4 · D)")
    p.add_argument("--tau", default=None, metavar="T1,T2",
                   help="time constant τ per layer, bottom-up (default: Table 1 of the paper)")
    p.add_argument("--checkpoint-every", type=int, default=5000)
    p.add_argument("--log-every", type=int, default=100)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--autograd", action="store_true", help="plain autograd (the reference)")
    p.add_argument("--resume", action="store_true", help="continue from --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


# per-layer config field → option
LAYER_OPTIONS = {"w": "--meta-prior", "w_first": "--first-step-weight", "tau": "--tau"}


def _layer_values(field: str, text: str, n_layers: int) -> tuple[float, ...]:
    """The comma-separated values of a per-layer option, or a ValueError that names it."""
    option, parts = LAYER_OPTIONS[field], text.split(",")
    if len(parts) != n_layers:
        raise ValueError(f"{option} needs {n_layers} values (one per layer, bottom-up), "
                         f"got {len(parts)}")
    values = []
    for v in parts:
        try:
            values.append(float(v))
        except ValueError:
            raise ValueError(f"{option}: {v!r} is not a number") from None
    return tuple(values)


def _number(option: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{option}: {text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{option} must be a finite number > 0, got {text}")
    return value


def train_main(argv: Sequence[str] | None = None) -> int:
    """`efe-glean train ...`: returns an exit code (2 for bad input, with one message)."""
    args = build_parser().parse_args(argv)
    rec = RECOMMENDED[args.exp]
    epochs = rec["epochs"] if args.epochs is None else args.epochs
    lr = rec["lr"] if args.lr is None else args.lr
    try:
        data, meta = load_training_array(args.data)
        if meta.get("exp", args.exp) != args.exp:
            raise ValueError(f"{args.data} holds Exp. {meta['exp']} data, not Exp. {args.exp}")
        config = recommended_config(args.exp)
        if args.first_step_weight == "per-unit":
            config = config.with_layer_values(
                "w_first", scaled_per_unit(preset(args.exp), True).first_step_weights())
        for field, text in (("w", args.meta_prior), ("w_first", args.first_step_weight),
                            ("tau", args.tau)):
            if text and text != "per-unit":
                config = config.with_layer_values(
                    field, _layer_values(field, text, config.n_layers))
        adam_eps = (recommended_adam_eps(args.exp) if args.adam_eps is None
                    else PER_UNIT_ADAM_EPS * config.obs_dim if args.adam_eps == "per-unit"
                    else _number("--adam-eps", args.adam_eps))
        result = train(data, config, epochs, args.seed, args.out, lr=lr,
                       weight_decay=args.weight_decay, adam_eps=adam_eps,
                       checkpoint_every=args.checkpoint_every,
                       resume=args.resume, progress=not args.quiet, log_every=args.log_every,
                       threads=args.threads, fused=not args.autograd, ship_path=args.ship,
                       data_meta=meta)
    except (ValueError, FloatingPointError) as exc:
        print(f"efe-glean train: {exc}", file=sys.stderr)
        return 2
    last = result.log[-1] if result.log else {}
    print(json.dumps({"epochs": result.epochs, "wall_s": round(result.wall_s, 1),
                      "out": str(args.out), "ship": args.ship,
                      **{k: last[k] for k in ("loss", "rec", "kl") if k in last}}))
    return 0


if __name__ == "__main__":
    sys.exit(train_main())
