"""`efe-glean inspect-model [PATH | --exp N] --data PATH [--json]`: the model check of a
checkpoint (`inspect_model.inspect_checkpoint`) from the command line.

Why its own module: the check returns a dict for tests and scripts; this module holds only
the command's options, its human-readable report of that dict (`format_report`) and the
exit code.

Module entry point (the CLI's `efe-glean inspect-model` calls `inspect_main`):
    python -m efe_glean_ros.pvrnn.inspect_command --exp 2 --data PATH
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from efe_glean_ros.pvrnn.inspect_model import inspect_checkpoint, shipped_model_path


def format_report(r: dict) -> str:
    """The human-readable form of `inspect_checkpoint`'s dict."""
    lines = [f"model {r['path']} (Exp. {r['exp']}, {r['epochs']} epochs, seed {r['seed']})"]
    if r.get("rec_position_mae") is not None:
        lines.append(f"reconstruction: position MAE {r['rec_position_mae']:.4f} m "
                     f"(max {r['rec_position_max']:.3f}), "
                     f"colour {100 * r['colour_accuracy']:.1f} %")
    else:
        lines.append(f"reconstruction: position {100 * r['position_accuracy']:.1f} %, "
                     f"colour {100 * r['colour_accuracy']:.1f} %")
    lines.append(f"prior ({r['prior_samples']} samples): CS visited {r['prior_cs_share']:.3f} "
                 f"(data {r['data_cs_share']:.3f}), ends on red {r['prior_red_share']:.3f} "
                 f"(data {r['data_red_share']:.3f})")
    if r.get("pattern_share_gap") is not None:
        lines.append(f"pattern shares: prior within {r['pattern_share_gap']:.3f} of the data's "
                     "(largest gap over the patterns)")
    if r["patterns_expected"]:
        lines.append(f"patterns seen: {len(r['patterns_seen'])} of "
                     f"{len(r['patterns_expected'])}: {', '.join(r['patterns_seen'])}; "
                     f"{r['prior_other_share']:.3f} of the samples fit none")
    if r.get("heldout_rec_position_mae") is not None:
        lines.append(f"held-out ({r['heldout_sequences']} sequences, fitted posterior): "
                     f"position MAE {r['heldout_rec_position_mae']:.4f} m, "
                     f"colour {100 * r['heldout_colour_accuracy']:.1f} %")
    if r.get("er_position_mae") is not None:
        lines.append(f"held-out, online error regression ({r['er_iterations']} its, lr "
                     f"{r['er_lr']}): position MAE {r['er_position_mae']:.4f} m (per sequence: "
                     f"median {r['er_position_mae_seq_median']:.4f}, max "
                     f"{r['er_position_mae_seq_max']:.3f}), colour "
                     f"{100 * r['er_colour_accuracy']:.1f} %")
    for i, lay in enumerate(r.get("balance", {}).get("layers", [])):
        lines.append(
            f"meta-prior the stored A imply, layer {i + 1}: w {lay['fitted_w']:.3g} (R² "
            f"{lay['r2_w']:.2f}), first step {lay['fitted_w_first']:.3g} (R² "
            f"{lay['r2_w_first']:.2f}); configured {lay['configured_w']:.3g} (R² "
            f"{lay['r2_configured_w']:.2f}) / {lay['configured_w_first']:.3g} (R² "
            f"{lay['r2_configured_w_first']:.2f})")
    top = list(r["pattern_counts"].items())[:10]
    lines.append("most frequent: " + ", ".join(f"{k} {v}" for k, v in top))
    return "\n".join(lines)


def inspect_main(argv: Sequence[str] | None = None) -> int:
    """`efe-glean inspect-model [PATH | --exp N] --data PATH [--json]`; exit code."""
    p = argparse.ArgumentParser(prog="efe-glean inspect-model",
                                description="posterior reconstruction and prior generation")
    p.add_argument("path", nargs="?", help="checkpoint (default: the shipped model of --exp)")
    p.add_argument("--exp", type=int, choices=(1, 2, 3))
    p.add_argument("--data", required=True, help="the model's training set (.npz or .npy)")
    p.add_argument("--samples", type=int, default=1000, help="prior rollouts")
    p.add_argument("--seed", type=int, default=0, help="seed of the prior rollouts")
    p.add_argument("--heldout", default=None, help="new teacher sequences (.npz) to fit a "
                   "posterior to and reconstruct (e.g. collected with another seed)")
    p.add_argument("--er", action="store_true", help="also run online error regression on "
                   "the --heldout sequences (slow)")
    p.add_argument("--balance", type=int, default=0, metavar="SAMPLES",
                   help="also measure the meta-prior the stored A imply (their stationarity "
                   "under eq. 6), averaging the gradients over SAMPLES noise draws (e.g. 256)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    from efe_glean_ros.pvrnn.training import load_training_array

    if args.path is None and args.exp is None:
        p.error("give a checkpoint PATH or --exp N")
    path = args.path or shipped_model_path(args.exp)
    try:
        data, _ = load_training_array(args.data)
        heldout = load_training_array(args.heldout)[0] if args.heldout else None
        result = inspect_checkpoint(path, data, samples=args.samples, seed=args.seed,
                                    heldout=heldout, er=args.er, balance=args.balance)
    except ValueError as exc:
        print(f"efe-glean inspect-model: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(result, indent=2) if args.json else format_report(result))
    return 0


if __name__ == "__main__":
    sys.exit(inspect_main())
