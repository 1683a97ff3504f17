"""One T-maze trial in-process: the simulator, the P controller and a policy in one loop.

    run_trial(2, "efe-glean", seed=0, samples=30) -> {'cs_seen': ..., 'success': ..., ...}

The loop is the ROS stack's lockstep without DDS: the world's observation of step k becomes
a `Percept`, the policy answers with a waypoint, the controller law turns it into a
velocity held for one interval, and the world answers with the observation of step k + 1,
until the world says the trial is done (its steps are run, or 3 consecutive steps on red).
The final observation is never answered (no command is due then), as in the agent node.

This module may import maze_sim (it drives the simulator); the agent core it drives
(`efe_glean_ros.planning`) does not. `efe-glean trial` (trial_command) is its command line.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from efe_glean_ros.control.decision import Percept, agent_seed
from efe_glean_ros.control.law import KP_REFERENCE, ControlLaw
from efe_glean_ros.planning.agent_config import AGENT_TYPES
from efe_glean_ros.planning.loading import load_agent
from maze_sim.geometry import DISC_RADIUS, Rect
from maze_sim.world import TMazeWorld
from maze_sim.world_params import WorldParams, trial_seed

POLICIES = (*AGENT_TYPES, "teacher")


def percept_of(obs) -> Percept:
    """The world's `Observation` as the agent's `Percept` (noisy position, colour, ranges)."""
    return Percept(step=int(obs.step), position=np.asarray(obs.position, dtype=float),
                   rgb=np.asarray(obs.rgb, dtype=float), ranges=np.asarray(obs.ranges, float))


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def run_trial(exp: int, agent_type: str, seed: int, trial_index: int = 0,
              model_path: str | None = None, policy=None, world: WorldParams | None = None,
              recorder=None, **overrides) -> dict:
    """Run one seeded trial; returns a JSON-able dict.

    The world (settings `world`, default the experiment's) is seeded with
    `trial_seed(seed, trial_index)` and a planner with `agent_seed(seed, trial_index)`, as
    the simulator and agent nodes do; `overrides` are AgentConfig fields (samples,
    er_iterations, …). `policy` may be a ready agent (re-used across trials: it is reset
    here). `recorder` (an `inprocess_bag.TrialRecorder`) writes the trial to a bag as the
    stack would have published it; it is closed in any case. Keys: exp, agent, seed, goal_side,
    cs_seen, success, steps, waypoints (list of [x, y]), positions (true, per step from 0),
    colours, selected, efe, extrinsic, epistemic, preference_variance, step_ms, timings_ms
    (per step: phase → ms), iterations (per step: [error regression, plan generation]
    iterations run), plan_ends (per step: the selected plan's last position [x, y], or
    None), obstacle_contacts (steps that end with the disc touching the obstacle), wall_s.
    """
    if agent_type not in POLICIES:
        raise ValueError(f"agent must be one of {POLICIES}, got {agent_type!r}")
    params = WorldParams(exp=exp) if world is None else world
    if params.exp != exp:
        raise ValueError(f"world settings are for Exp. {params.exp}, the trial is Exp. {exp}")
    world = TMazeWorld(params)
    law = ControlLaw(kp=KP_REFERENCE, max_step=params.max_step, interval=params.interval_s)
    obs = world.reset(seed=trial_seed(seed, trial_index))
    if policy is None:
        if agent_type == "teacher":
            from efe_glean_ros.control.teacher_policy import TeacherPolicy

            policy = TeacherPolicy(exp)
        else:
            policy = load_agent(exp, agent_type, model_path, **overrides)
    if agent_type == "teacher":
        policy.reset(world.goal_side, params.world)
    else:
        policy.reset(agent_seed(seed, trial_index))
        if recorder is not None and hasattr(policy, "record"):
            recorder.note_agent(policy.record())
    out: dict = {"exp": exp, "agent": agent_type, "seed": seed, "trial_index": trial_index,
                 "goal_side": world.goal_side,
                 "obstacle": (None if world.obstacle_rect is None
                              else list(world.obstacle_rect.as_tuple())),
                 "waypoints": [], "positions": [],
                 "colours": [], "selected": [], "efe": [], "extrinsic": [], "epistemic": [],
                 "preference_variance": [], "step_ms": [], "timings_ms": [],
                 "iterations": [], "plan_ends": []}
    t0 = time.perf_counter()
    try:
        if recorder is not None:
            recorder.start(world, trial_seed(seed, trial_index), trial_index)
            recorder.observation(world, obs)
        while not world.done:
            out["positions"].append(obs.true_position.tolist())
            out["colours"].append(obs.colour)
            t = time.perf_counter()
            decision = policy.step(percept_of(obs))
            out["step_ms"].append((time.perf_counter() - t) * 1e3)
            out["waypoints"].append(np.asarray(decision.waypoint, float).tolist())
            plan = np.asarray(decision.plan, float).reshape(-1, 2)  # the selected plan, m
            out["plan_ends"].append(plan[-1].tolist() if len(plan) else None)
            out["selected"].append(int(decision.selected))
            for key in ("efe", "extrinsic", "epistemic", "preference_variance"):
                out[key].append(_finite(getattr(decision, key)))
            out["timings_ms"].append({k: round(v, 3) for k, v in decision.timings_ms.items()})
            terms = getattr(policy, "terms", None)  # planners: iterations actually run
            out["iterations"].append([len(x) if x is not None else 0 for x in
                                      (getattr(terms, "er_losses", None),
                                       getattr(terms, "plan_losses", None))])
            velocity = law.velocity(obs.position, decision.waypoint)
            if recorder is not None:
                recorder.decision(obs, decision)
                recorder.command(obs, velocity)
            obs = world.step(velocity)
            if recorder is not None:
                recorder.observation(world, obs)
        if recorder is not None:
            recorder.end(world)
    finally:
        if recorder is not None:
            recorder.close()
    out["positions"].append(obs.true_position.tolist())
    out["colours"].append(obs.colour)
    out.update(cs_seen=bool(world.cs_seen), success=bool(world.success),
               steps=int(world.step_index), wall_s=time.perf_counter() - t0,
               obstacle_contacts=obstacle_contacts(out["positions"], world.obstacle_rect))
    return out


CONTACT_TOLERANCE = 1e-3  # m beyond the disc's radius that still counts as touching


def obstacle_contacts(positions: Sequence[Sequence[float]], rect: Rect | None) -> int:
    """The steps whose true position leaves the disc touching the obstacle `rect` (None:
    no obstacle): its clearance at most the radius plus `CONTACT_TOLERANCE`."""
    if rect is None:
        return 0
    return sum(rect.signed_distance(x, y) <= DISC_RADIUS + CONTACT_TOLERANCE
               for x, y in positions)
