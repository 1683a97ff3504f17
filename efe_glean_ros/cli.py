"""`efe-glean`: the project's command line.

    efe-glean collect --exp N --seed S --out PATH      training set from the simulator + teacher
    efe-glean train --exp N --data PATH --out PATH [--epochs E] [--seed S] [--resume]
    efe-glean import-model DIR --config TOML --out FILE.pt [--epoch N]
                                      the authors' LibPvrnn network as a checkpoint
    efe-glean inspect-model [PATH | --exp N] --data PATH [--json]
                                      reconstruction and what the prior generates
    efe-glean side-probe --exp 3 [--model PATH]
                                      does the belief follow the CS? (the teacher drives)
    efe-glean bench train --exp N      epochs per second, projected time for 200,000 epochs
    efe-glean trial --exp N --agent A --seed S [--ros] [--json]
                                      one trial in-process, or through the whole ROS stack
    efe-glean experiment --exp N --agent A --trials 100 --out DIR [--workers W]
                                      a table's worth of seeded trials, resumable, summarised
    efe-glean results [--check]       results/README.md from every row's summary.json
    efe-glean report BAG --out FILE.png [--figures DIR] | --internals DIR [--seed S ...]
                                      figures of a run: path, plans, EFE, variance, Fig. 6–9, A2–A5
    efe-glean node-params NODE        parameter names a node declares (used by the scripts)
    efe-glean contract                the topics and services, as the README's table
    efe-glean replay BAG [--rate R]   republish a bag with its recorded timing
    efe-glean wait-topic TOPIC [--subscribers N] [--timeout S]
                                      wait until the graph shows N subscribers of TOPIC
    efe-glean bag info BAG [--json]   topics, counts, trial events of a bag
    efe-glean bag outcome BAG         one line per recorded trial; exit 1 unless all succeeded
    efe-glean bag repair BAG          rebuild the index and metadata.yaml of a crashed bag

Each verb imports only what it needs, so `efe-glean --help` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
from pathlib import Path

# Verbs that own their argument parsing: module path and function taking argv, returning a status.
DELEGATED = {
    "collect": ("efe_glean_ros.rollout.collect", "main"),
    "train": ("efe_glean_ros.pvrnn.train_command", "train_main"),
    "import-model": ("efe_glean_ros.pvrnn.import_command", "import_main"),
    "inspect-model": ("efe_glean_ros.pvrnn.inspect_command", "inspect_main"),
    "side-probe": ("efe_glean_ros.experiments.side_probe", "main"),
    "bench": ("efe_glean_ros.bench.bench", "bench_main"),
    "trial": ("efe_glean_ros.rollout.trial_command", "trial_main"),
    "experiment": ("efe_glean_ros.experiments.run", "experiment_main"),
    "report": ("efe_glean_ros.figures.report", "report_main"),
    "results": ("efe_glean_ros.experiments.results_index", "results_main"),
}

NODE_MODULES = {
    "maze_sim": "efe_glean_ros.nodes.sim_node",
    "controller": "efe_glean_ros.nodes.controller_node",
    "agent": "efe_glean_ros.nodes.agent_node",
    "recorder": "efe_glean_ros.nodes.recorder_node",
    "replay": "efe_glean_ros.nodes.replay_node",
    "view": "efe_glean_ros.nodes.view_node",
}


def cmd_node_params(args: argparse.Namespace) -> int:
    params = importlib.import_module(NODE_MODULES[args.node]).PARAMS
    if args.verbose:
        for p in params:
            print(f"{p.name:22s} {p.default!r:12} {p.description}")
    else:
        print(" ".join(p.name for p in params))
    return 0


def cmd_contract(_args: argparse.Namespace) -> int:
    from msg_defs.contract_table import contract_markdown

    print(contract_markdown(), end="")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from efe_glean_ros.nodes.replay_node import main as replay_main

    ros_args = ["--ros-args", "-p", f"bag:={args.bag}", "-p", f"rate:={args.rate}"]
    replay_main(["replay", *ros_args])
    return 0


def cmd_wait_topic(args: argparse.Namespace) -> int:
    import rclpy

    from efe_glean_ros.nodes.graph_wait import StatusWatcher

    rclpy.init()
    node = StatusWatcher()
    try:
        if not node.wait_for_subscribers(args.topic, args.subscribers, args.timeout):
            print(f"efe-glean wait-topic: {args.topic} has "
                  f"{node.count_subscribers(args.topic)} subscribers after {args.timeout} s, "
                  f"wanted {args.subscribers}", file=sys.stderr)
            return 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def cmd_bag_info(args: argparse.Namespace) -> int:
    from efe_glean_ros.recording.summary import summarise_bag

    summary = summarise_bag(Path(args.bag))
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"bag: {summary['path']}")
        print(f"messages: {summary['messages']}  duration: {summary['duration_s']:.3f} s"
              + ("  (TRUNCATED: " + summary["error"] + ")" if summary["truncated"] else ""))
        for topic, info in summary["topics"].items():
            print(f"  {topic:22s} {info['type']:38s} {info['count']:6d}")
        started = set()
        for event in summary["trial_events"]:
            if event.get("event") == "start":  # the simulator re-sends it with a re-sent step
                if event.get("trial") in started:
                    continue
                started.add(event.get("trial"))
            print(f"  trial {event.get('trial')}: {event.get('event')} "
                  f"(step {event.get('step')}, cs_seen {event.get('cs_seen')}, "
                  f"success {event.get('success')})")
    return 0


def cmd_bag_outcome(args: argparse.Namespace) -> int:
    from efe_glean_ros.recording.summary import summarise_bag

    ends = [e for e in summarise_bag(Path(args.bag))["trial_events"] if e["event"] == "end"]
    if not ends:
        print(f"efe-glean bag outcome: {args.bag} records no finished trial", file=sys.stderr)
        return 1
    for end in ends:
        verdict = "SUCCESS" if end["success"] == "true" else "FAILURE"
        print(f"trial {end['trial']}: {verdict} (goal {end['goal_side']}, CS seen "
              f"{end['cs_seen']}, {end['step']} steps) bag {args.bag}")
    return 0 if all(e["success"] == "true" for e in ends) else 1


def cmd_bag_repair(args: argparse.Namespace) -> int:
    from efe_glean_ros.recording.bag_repair import repair_bag

    print(repair_bag(Path(args.bag)))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="efe-glean", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    verbs = parser.add_subparsers(dest="verb", required=True)
    for verb in DELEGATED:  # listed in --help; their own parsers handle the arguments
        verbs.add_parser(verb, help=f"see efe-glean {verb} --help", add_help=False)

    p = verbs.add_parser("node-params", help="parameters a node declares")
    p.add_argument("node", choices=sorted(NODE_MODULES))
    p.add_argument("-v", "--verbose", action="store_true", help="with defaults and meanings")
    p.set_defaults(func=cmd_node_params)

    p = verbs.add_parser("contract", help="the topics and services as a Markdown table")
    p.set_defaults(func=cmd_contract)

    p = verbs.add_parser("replay", help="republish a recorded bag")
    p.add_argument("bag", help="bag directory (or its .mcap file)")
    p.add_argument("--rate", type=float, default=1.0, help="speed factor (default 1.0)")
    p.set_defaults(func=cmd_replay)

    p = verbs.add_parser("wait-topic", help="wait for subscribers of a topic (graph)")
    p.add_argument("topic")
    p.add_argument("--subscribers", type=int, default=1)
    p.add_argument("--timeout", type=float, default=30.0, help="seconds (default 30)")
    p.set_defaults(func=cmd_wait_topic)

    bag = verbs.add_parser("bag", help="inspect or repair a bag").add_subparsers(
        dest="bag_verb", required=True)
    p = bag.add_parser("info", help="topics, counts and trial events")
    p.add_argument("bag")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bag_info)
    p = bag.add_parser("outcome", help="success of each recorded trial")
    p.add_argument("bag")
    p.set_defaults(func=cmd_bag_outcome)
    p = bag.add_parser("repair", help="rebuild index and metadata.yaml after a crash")
    p.add_argument("bag")
    p.set_defaults(func=cmd_bag_repair)
    return parser


def default_ament_prefix() -> None:
    """Pip-installed ROS packages live in this interpreter's prefix, and ament_index (message
    definitions, package shares) finds them only through AMENT_PREFIX_PATH: env.sh sets it,
    a bare `efe-glean` from the venv gets it here."""
    if not os.environ.get("AMENT_PREFIX_PATH") and \
            (Path(sys.prefix) / "share" / "ament_index").is_dir():
        os.environ["AMENT_PREFIX_PATH"] = sys.prefix


def main(argv: list[str] | None = None) -> None:
    try:
        _main(sys.argv[1:] if argv is None else argv)
    except BrokenPipeError:  # `efe-glean … | head`: the reader left; no traceback
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        sys.exit(141)  # 128 + SIGPIPE, as a shell tool would end


def _main(argv: list[str]) -> None:
    default_ament_prefix()
    if argv and argv[0] in DELEGATED:
        module, function = DELEGATED[argv[0]]
        sys.exit(getattr(importlib.import_module(module), function)(argv[1:]))
    args = build_parser().parse_args(argv)
    try:
        status = args.func(args)
    except Exception as exc:
        from efe_glean_ros.recording.bag_reader import BagError

        if not isinstance(exc, BagError):
            raise
        verb = " ".join(v for v in (args.verb, getattr(args, "bag_verb", None)) if v)
        print(f"efe-glean {verb}: {exc}", file=sys.stderr)  # one line: what and where
        status = 2
    sys.exit(status)


if __name__ == "__main__":
    main()
