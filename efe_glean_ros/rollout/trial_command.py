"""`efe-glean trial`: one seeded T-maze trial, in-process or through the real ROS 2 stack.

    efe-glean trial --exp 2 --agent efe-glean --seed 0            # in-process (no DDS)
    efe-glean trial --exp 2 --agent efe-glean --seed 0 --ros      # four node processes + bag
    efe-glean trial ... --json                                     # one JSON object

Both paths run the same world (seeded `trial_seed(seed, 0)`), controller law and agent
(seeded `agent_seed(seed, 0)`), so for the same arguments they send the same waypoints: the
in-process loop is the stack's lockstep without DDS. `--seeds A B ...` runs several seeds
in-process and ends with the CS and success counts (the tables' command); `--record` also
writes an in-process trial to a bag, as the stack's recorder would have.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path

from efe_glean_ros.common.settings import add_options
from efe_glean_ros.planning.planner_settings import (
    PLANNER_SETTINGS,
    agent_config_fields,
    check_planner_values,
    planner_values,
)
from efe_glean_ros.rollout.world_options import add_world_options, world_settings

POLICIES = ("efe-glean", "habituation", "t-glean", "teacher")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="efe-glean trial", description=__doc__.splitlines()[0])
    p.add_argument("--exp", type=int, choices=(2, 3), default=2)
    p.add_argument("--agent", choices=POLICIES, default="efe-glean")
    seeds = p.add_mutually_exclusive_group()
    seeds.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    seeds.add_argument("--seeds", type=int, nargs="+", help="several seeds, in-process only")
    p.add_argument("--ros", action="store_true", help="through the ROS stack (records a bag)")
    p.add_argument("--json", action="store_true", help="print one JSON object per trial")
    p.add_argument("--record", action="store_true",
                   help="in-process: also write the trial to a bag in --bag-dir")
    planner = p.add_argument_group("planner (auto / -1: the variant's or the profile's)")
    add_options(planner, PLANNER_SETTINGS)
    planner.add_argument("--pattern", default="cs-goal", help="teacher: trajectory pattern")
    world = p.add_argument_group("world")
    world.add_argument("--goal-side", choices=("random", "left", "right"), default="random")
    world.add_argument("--obstacle", choices=("default", "present", "absent", "random"),
                       default="default")
    world.add_argument("--trial-steps", type=int, default=0,
                       help="0: the world's (25 / 60 in the paper's maze)")
    add_world_options(world)
    ros = p.add_argument_group("bags (--ros, --record)")
    ros.add_argument("--bag-dir", default="runs", help="where the bag goes (default runs/)")
    ros.add_argument("--bag-name", default=None, help="default: date-exp-agent-seed")
    ros.add_argument("--step-mode", choices=("lockstep", "realtime"), default="lockstep",
                     help="--ros: the simulator waits for each command (lockstep) or steps "
                     "on the wall clock (realtime)")
    ros.add_argument("--timeout", type=float, default=1800.0, help="wall seconds (1800)")
    return p


def agent_params(args: argparse.Namespace) -> dict:
    """The agent node's parameters; `agent_overrides` turns the same settings into the
    in-process AgentConfig."""
    out = {"exp": args.exp, "policy": args.agent, "seed": args.seed}
    if args.agent == "teacher":
        out["pattern"] = args.pattern
    else:
        out.update(planner_values(args),
                   model=str(Path(args.model).resolve()) if args.model else "")
    return out


def agent_overrides(args: argparse.Namespace) -> dict:
    """AgentConfig fields for the in-process planner, as the node derives them from its
    parameters; run_trial seeds the agent per trial (agent_seed)."""
    return agent_config_fields(planner_values(args), args.exp)


RESEND_PERIOD_S = 5.0  # a planner at N = 100 takes about a second per step: the default 1 s
# re-send would repeat every step while it plans (harmless, but it fills the bag)


def sim_params(args: argparse.Namespace) -> dict:
    return {"exp": args.exp, "seed": args.seed, "goal_side": args.goal_side,
            "obstacle": args.obstacle, "trial_steps": args.trial_steps,
            **world_settings(args),
            "resend_period": RESEND_PERIOD_S, "step_mode": args.step_mode}


def default_bag_name(args: argparse.Namespace, seed: int) -> str:
    return f"{datetime.now():%Y%m%d-%H%M%S}-exp{args.exp}-{args.agent}-seed{seed}"


def run_inprocess(args: argparse.Namespace, seed: int, policy=None,
                  argv: Sequence[str] = ()) -> dict:
    from efe_glean_ros.rollout.inprocess import run_trial
    from maze_sim.world_params import OBSTACLE_WORDS, WorldParams

    world = WorldParams(exp=args.exp, trial_steps=args.trial_steps or None,
                        goal_side=args.goal_side, obstacle=OBSTACLE_WORDS[args.obstacle],
                        **world_settings(args))
    if policy is None and args.agent == "teacher":
        from efe_glean_ros.control.teacher_policy import TeacherPolicy

        policy = TeacherPolicy(args.exp, args.pattern)
    recorder = bag = None
    if args.record:
        from efe_glean_ros.rollout.bag import TrialRecorder

        name = args.bag_name if args.bag_name and not args.seeds else default_bag_name(args, seed)
        bag = Path(args.bag_dir).resolve() / name
        recorder = TrialRecorder(bag, "efe-glean trial " + " ".join(map(shlex.quote, argv)),
                                 args.agent)
    result = run_trial(args.exp, args.agent, seed, model_path=args.model or None, policy=policy,
                       world=world, recorder=recorder,
                       **({} if args.agent == "teacher" else agent_overrides(args)))
    result["bag"] = None if bag is None else str(bag)
    return result


def run_ros(args: argparse.Namespace, argv: Sequence[str]) -> dict:
    from efe_glean_ros.rollout.ros_stack import StackSettings, run_ros_trial

    name = args.bag_name or default_bag_name(args, args.seed)
    settings = StackSettings(
        bag_dir=Path(args.bag_dir).resolve(), bag_name=name, sim=sim_params(args),
        controller={"exp": args.exp, "step_mode": args.step_mode}, agent=agent_params(args),
        run_args="efe-glean trial " + " ".join(shlex.quote(a) for a in argv),
        timeout_s=args.timeout)
    print(f"[trial] Exp. {args.exp} {args.agent} seed {args.seed} through the ROS stack; "
          f"bag {settings.bag_path}, node log {settings.bag_path}.log", file=sys.stderr)
    t0 = time.perf_counter()
    result = run_ros_trial(settings, progress=lambda line: print(f"[trial] {line}",
                                                                 file=sys.stderr, flush=True))
    result.update(exp=args.exp, agent=args.agent, seed=args.seed,
                  wall_s=time.perf_counter() - t0)
    return result


def summary_line(r: dict) -> str:
    yes = {True: "yes", False: "no"}
    planned = r.get("step_ms", [])[1:]  # the first step also pays for warm-up
    speed = f", median {sorted(planned)[len(planned) // 2]:.0f} ms/step" if planned else ""
    return (f"trial: Exp. {r['exp']} {r['agent']} seed {r['seed']}, goal {r['goal_side']}: "
            f"CS seen {yes[r['cs_seen']]}, success {yes[r['success']]}, {r['steps']} steps, "
            f"{r['wall_s']:.1f} s{speed}, bag {r['bag'] or 'none (in-process)'}")


def check_args(args: argparse.Namespace) -> None:
    if args.seeds and args.ros:
        raise ValueError("--seeds runs in-process; run --ros trials one seed at a time")
    if args.record and args.ros:
        raise ValueError("--ros always records; --record is for in-process trials")
    if args.step_mode == "realtime" and not args.ros:
        raise ValueError("--step-mode realtime needs --ros (in-process trials are lockstep)")
    for name in ("trial_steps", "seed"):
        if getattr(args, name) < 0:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 0, got "
                             f"{getattr(args, name)}")
    if args.agent != "teacher":
        check_planner_values(planner_values(args), args.agent)


def trial_main(argv: Sequence[str] | None = None) -> int:
    """Returns 0 when every trial succeeded, 1 when one failed, 2 for bad input."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    try:
        check_args(args)
        if args.ros:
            results = [run_ros(args, argv)]
        else:
            from efe_glean_ros.planning.loading import load_agent

            policy = None if args.agent == "teacher" else load_agent(
                args.exp, args.agent, args.model or None, **agent_overrides(args))
            results = []
            for seed in args.seeds or [args.seed]:
                args.seed = seed
                results.append(run_inprocess(args, seed, policy, argv))
                if not args.json:
                    print(summary_line(results[-1]), flush=True)
                else:
                    print(json.dumps(results[-1]), flush=True)
    except Exception as exc:  # one line for what the user can fix; tracebacks for bugs
        from efe_glean_ros.rollout.ros_stack import StackError

        if not isinstance(exc, (ValueError, OSError, StackError)):
            raise
        print(f"efe-glean trial: {exc}", file=sys.stderr)
        return 2
    if args.ros:
        print(json.dumps(results[0]) if args.json else summary_line(results[0]), flush=True)
    if len(results) > 1:
        cs, ok = sum(r["cs_seen"] for r in results), sum(r["success"] for r in results)
        n = len(results)
        print(f"{args.agent} Exp. {args.exp}, seeds {args.seeds[0]}..{args.seeds[-1]}: CS "
              f"{cs}/{n} ({100 * cs / n:.0f} %), success {ok}/{n} ({100 * ok / n:.0f} %)",
              file=sys.stderr if args.json else sys.stdout, flush=True)
    return 0 if all(r["success"] for r in results) else 1
