"""`efe-glean bench ...`: benchmarks that print their figures (never timed unit tests).

    efe-glean bench train --exp {1,2,3} [--epochs N] [--threads T] [--autograd] [--json]

Times full-batch training epochs of the shipped configuration at the paper's data size and
prints ms per epoch (median of 5 blocks), epochs per second and the projected wall time of
the reference's 200,000 epochs.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence


def bench_train(args: argparse.Namespace) -> int:
    from efe_glean_ros.pvrnn.training import benchmark

    result = benchmark(args.exp, epochs=args.epochs, threads=args.threads,
                       fused=not args.autograd)
    if args.json:
        print(json.dumps(result))
    else:
        kind = "plain autograd" if args.autograd else "fused backward (as shipped)"
        print(f"Exp. {args.exp} training, {kind}, {args.threads} thread(s): "
              f"{result['ms_per_epoch']:.2f} ms/epoch (median of 5 blocks of "
              f"{result['epochs_timed'] // 5}), {result['epochs_per_s']:.0f} epochs/s; "
              f"200,000 epochs would take {result['projected_h_200k']:.2f} h")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="efe-glean bench", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    what = parser.add_subparsers(dest="what", required=True)
    p = what.add_parser("train", help="training epochs per second")
    p.add_argument("--exp", type=int, choices=(1, 2, 3), required=True)
    p.add_argument("--epochs", type=int, default=300, help="epochs timed (default 300)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--autograd", action="store_true", help="time the plain autograd reference")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=bench_train)
    return parser


def bench_main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)
