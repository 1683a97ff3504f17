"""`efe-glean bench ...`: benchmarks that print their figures (never timed unit tests).

    efe-glean bench train --exp {1,2,3} [--epochs N] [--threads T] [--autograd] [--json]
    efe-glean bench plan --exp {2,3} [--profile paper|realtime] [--samples N] [--iterations K]
                         [--convergence-tol X] [--threads T] [--device D] [--autograd] [--json]
    efe-glean bench flood [--seconds 30] [--rate 1000] [--domain-id 42] [--json]
    efe-glean bench fuzz [--bags 5000] [--seed 0] [--json]

`train` times full-batch training epochs of the shipped configuration at the paper's data
size and prints ms per epoch (median of 5 blocks), epochs per second and the projected wall
time of the reference's 200,000 epochs. `plan` times complete EFE-GLean steps on the shipped
model (see `efe_glean_ros.bench.plan`): median and p90 step time, iterations per second,
achieved GFLOP/s and the ratio to a matmul roofline measured in the same run. `flood`
floods the controller, agent and recorder with 1 kHz waypoints and positions and prints
their latency, memory growth and what the recorder kept (`efe_glean_ros.bench.flood`).
`fuzz` reads thousands of mutated bags (`efe_glean_ros.recording.bag_fuzz`) and prints how
many gave sound messages and how many a BagError; anything else fails it.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence

from efe_glean_ros.common.settings import add_options, by_name
from efe_glean_ros.planning.planner_settings import PLANNER_SETTINGS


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
              f"200,000 epochs would take {result['projected_h_200k']:.2f} h; tick "
              f"loops: {result['tick_loops'].split(' ')[0]}")
    return 0


def bench_plan(args: argparse.Namespace) -> int:
    from efe_glean_ros.bench.plan import bench_plan, format_bench
    from efe_glean_ros.planning.profiles import resolve_profile

    s = resolve_profile({"profile": args.profile, "samples": args.samples,
                         "iterations": args.iterations,
                         "convergence_tol": args.convergence_tol}, args.exp)
    result = bench_plan(args.exp, samples=s["samples"], iterations=s["iterations"],
                        repeats=args.repeats, threads=args.threads, device=args.device,
                        tol=s["convergence_tol"], fused=not args.autograd)
    result["profile"] = args.profile
    print(json.dumps(result) if args.json else format_bench(result))
    return 0


def bench_flood(args: argparse.Namespace) -> int:
    from efe_glean_ros.bench.flood import bench_flood, format_flood

    result = bench_flood(seconds=args.seconds, rate=args.rate, domain_id=args.domain_id)
    print(json.dumps(result) if args.json else format_flood(result))
    return 0 if all(result["alive_at_end"].values()) else 1


def bench_fuzz(args: argparse.Namespace) -> int:
    import tempfile
    from pathlib import Path

    from efe_glean_ros.recording.bag_fuzz import fuzz_reader, sample_bag

    with tempfile.TemporaryDirectory(prefix="efe-fuzz-") as tmp:
        valid, originals = sample_bag(Path(tmp) / "sample")
        result = fuzz_reader(valid, originals, args.bags, args.seed, Path(tmp) / "fuzz.mcap")
    print(json.dumps(result) if args.json else
          f"{result['bags']} mutated bags (seed {result['seed']}), each read strictly and "
          f"with recovery: {result['read']} reads gave only the bag's own messages, "
          f"{result['bag_error']} were refused with a BagError, none failed otherwise; "
          f"{result['seconds']:.1f} s")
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
    p = what.add_parser("plan", help="EFE-GLean agent steps: time, GFLOP/s, roofline share")
    p.add_argument("--exp", type=int, choices=(2, 3), required=True)
    add_options(p, by_name(PLANNER_SETTINGS, "profile", "samples", "iterations",
                           "convergence_tol", "device"))
    p.add_argument("--repeats", type=int, default=3, help="timed steps per point (3)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--autograd", action="store_true",
                   help="time the plain autograd reference instead of the tick kernel")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=bench_plan)
    p = what.add_parser("flood", help="nodes under a 1 kHz waypoint + position flood")
    p.add_argument("--seconds", type=float, default=30.0, help="flood length (default 30)")
    p.add_argument("--rate", type=float, default=1000.0, help="pairs per second (1000)")
    p.add_argument("--domain-id", type=int, default=42,
                   help="ROS_DOMAIN_ID of the nodes under test (default 42; keep it private)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=bench_flood)
    p = what.add_parser("fuzz", help="the bag reader against thousands of mutated bags")
    p.add_argument("--bags", type=int, default=5000, help="mutated bags (default 5000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=bench_fuzz)
    return parser


def bench_main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)
