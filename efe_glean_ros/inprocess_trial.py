"""One T-maze trial in-process: the simulator, the P controller and a policy in one loop.

    run_trial(2, "efe-glean", seed=0, samples=30) -> {'cs_seen': ..., 'success': ..., ...}

The loop is the ROS stack's lockstep without DDS: the world's observation of step k becomes
a `Percept`, the policy answers with a waypoint, the controller law turns it into a
velocity held for one interval, and the world answers with the observation of step k + 1,
until the world says the trial is done (its steps are run, or 3 consecutive steps on red).
The final observation is never answered (no command is due then), as in the agent node.

This module may import maze_sim (it drives the simulator); the agent core it drives
(`efe_glean_ros.planning`) does not.

    python -m efe_glean_ros.inprocess_trial --exp 2 --agent efe-glean --seeds 0 1 2 \
        [--samples N] [--iterations K] [--selection RULE] [--past-window P] [--fixed-eps]
        [--start-after-first-move] [--plan-source {posterior,rollout}] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence

import numpy as np

from efe_glean_ros.controller_law import KP_REFERENCE, ControlLaw
from efe_glean_ros.decision import Percept
from efe_glean_ros.planning.agent import AGENT_TYPES, load_agent
from maze_sim.world import TMazeWorld, WorldParams, trial_seed

POLICIES = (*AGENT_TYPES, "teacher")


def percept_of(obs) -> Percept:
    """The world's `Observation` as the agent's `Percept` (noisy position, colour, ranges)."""
    return Percept(step=int(obs.step), position=np.asarray(obs.position, dtype=float),
                   rgb=np.asarray(obs.rgb, dtype=float), ranges=np.asarray(obs.ranges, float))


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def run_trial(exp: int, agent_type: str, seed: int, trial_index: int = 0,
              model_path: str | None = None, policy=None, **overrides) -> dict:
    """Run one seeded trial; returns a JSON-able dict.

    The world is seeded with `trial_seed(seed, trial_index)` and the agent with `seed`;
    `overrides` are AgentConfig fields (samples, er_iterations, …). `policy` may be a ready
    agent (re-used across trials: it is reset here). Keys: exp, agent, seed, goal_side,
    cs_seen, success, steps, waypoints (list of [x, y]), positions (true, per step from 0),
    colours, selected, efe, extrinsic, epistemic, preference_variance, step_ms, timings_ms
    (per step: phase → ms), wall_s.
    """
    if agent_type not in POLICIES:
        raise ValueError(f"agent must be one of {POLICIES}, got {agent_type!r}")
    params = WorldParams(exp=exp)
    world = TMazeWorld(params)
    law = ControlLaw(kp=KP_REFERENCE, max_step=params.max_step, interval=params.interval_s)
    obs = world.reset(seed=trial_seed(seed, trial_index))
    if policy is None:
        if agent_type == "teacher":
            from efe_glean_ros.teacher_policy import TeacherPolicy

            policy = TeacherPolicy(exp)
        else:
            policy = load_agent(exp, agent_type, model_path, **overrides)
    if agent_type == "teacher":
        policy.reset(world.goal_side)
    else:
        policy.reset(seed)
    out: dict = {"exp": exp, "agent": agent_type, "seed": seed, "trial_index": trial_index,
                 "goal_side": world.goal_side, "waypoints": [], "positions": [],
                 "colours": [], "selected": [], "efe": [], "extrinsic": [], "epistemic": [],
                 "preference_variance": [], "step_ms": [], "timings_ms": []}
    t0 = time.perf_counter()
    while not world.done:
        out["positions"].append(obs.true_position.tolist())
        out["colours"].append(obs.colour)
        t = time.perf_counter()
        decision = policy.step(percept_of(obs))
        out["step_ms"].append((time.perf_counter() - t) * 1e3)
        out["waypoints"].append(np.asarray(decision.waypoint, float).tolist())
        out["selected"].append(int(decision.selected))
        for key in ("efe", "extrinsic", "epistemic", "preference_variance"):
            out[key].append(_finite(getattr(decision, key)))
        out["timings_ms"].append({k: round(v, 3) for k, v in decision.timings_ms.items()})
        obs = world.step(law.velocity(obs.position, decision.waypoint))
    out["positions"].append(obs.true_position.tolist())
    out["colours"].append(obs.colour)
    out.update(cs_seen=bool(world.cs_seen), success=bool(world.success),
               steps=int(world.step_index), wall_s=time.perf_counter() - t0)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Run seeded trials and print one line each (or one JSON object per line)."""
    p = argparse.ArgumentParser(prog="python -m efe_glean_ros.inprocess_trial",
                                description=__doc__.splitlines()[0])
    p.add_argument("--exp", type=int, choices=(2, 3), default=2)
    p.add_argument("--agent", choices=POLICIES, default="efe-glean")
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--samples", type=int, default=None, help="N (default: the paper's 100)")
    p.add_argument("--iterations", type=int, default=None,
                   help="ER and plan iterations each (default: the paper's 100)")
    p.add_argument("--selection", choices=("argmin", "softmax", "sticky"), default=None)
    p.add_argument("--past-window", type=int, default=None)
    p.add_argument("--fixed-eps", action="store_true",
                   help="one ε per sample and step instead of one per iteration")
    p.add_argument("--start-after-first-move", action="store_true",
                   help="world step k is model step k − 1 (start_is_step_zero=False)")
    p.add_argument("--plan-source", choices=("rollout", "posterior"), default=None)
    p.add_argument("--model", default=None)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    overrides: dict = {}
    if args.samples is not None:
        overrides["samples"] = args.samples
    if args.iterations is not None:
        overrides["er_iterations"] = overrides["plan_iterations"] = args.iterations
    if args.selection is not None:
        overrides["selection"] = args.selection
    if args.past_window is not None:
        overrides["past_window"] = args.past_window
    if args.fixed_eps:
        overrides["resample_eps"] = False
    if args.start_after_first_move:
        overrides["start_is_step_zero"] = False
    if args.plan_source is not None:
        overrides["plan_source"] = args.plan_source
    policy = None
    if args.agent != "teacher":
        policy = load_agent(args.exp, args.agent, args.model, **overrides)
    cs = success = 0
    for seed in args.seeds:
        result = run_trial(args.exp, args.agent, seed, model_path=args.model, policy=policy,
                           **overrides)
        cs += result["cs_seen"]
        success += result["success"]
        if args.json:
            print(json.dumps(result), flush=True)
        else:
            ms = np.median(result["step_ms"][1:] or result["step_ms"])
            print(f"seed {seed}: goal {result['goal_side']}, CS seen {result['cs_seen']}, "
                  f"success {result['success']}, {result['steps']} steps, median "
                  f"{ms:.0f} ms/step, {result['wall_s']:.1f} s", flush=True)
    if not args.json:
        n = len(args.seeds)
        print(f"{args.agent} Exp. {args.exp}: CS {cs}/{n}, success {success}/{n}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
