"""`efe-glean side-probe`: does the agent's belief follow the CS to the junction?

    efe-glean side-probe --exp 3 [--seeds 2] [any planner option of `efe-glean trial`]
                         [--obstacle | --obstacle-side left|right|goal|other] [--explain]
                         [--world W --contact C --colour-sensing S]

The teacher drives a CS-then-goal run ('cs-goal') while the EFE-GLean agent plans at every
step and its waypoints are ignored. The probe prints, per step, the share of the agent's
candidate plans that end in the goal's arm: 0.5 before the CS is expected (nothing tells
the arms apart yet), near 1 after it if the model carries the CS colour forward. The
runs are world seeds 100, 101, … with each goal side, agent seeds 0, 1, …; the agent is
the one `efe-glean trial` runs with the same planner options (by default the reference
variant, N = 100, 100 + 100 iterations). This measures the world model, the error
regression and plan generation directly, without the agent's own choice of whether to
visit the CS. `--obstacle` places the obstacle
where the world's seed draws it; `--obstacle-side` puts it in one arm (the middle of that
arm's range, `geometry.OBSTACLE_X0_RANGES`), or in the goal's arm or the other one, which
is where Exp. 3's belief about the hidden side is tested hardest: the range sensors see the
obstacle at the junction, about 10 steps after the CS. `--world` probes a named world
(`maze_sim.worlds`; the teacher walks its T, and its own obstacle ranges place the obstacle).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import numpy as np

from efe_glean_ros.common.settings import add_options
from efe_glean_ros.planning.planner_settings import (
    PLANNER_SETTINGS,
    agent_config_fields,
    check_planner_values,
    planner_values,
)
from efe_glean_ros.rollout.world_options import add_world_options, world_settings
from maze_sim import geometry as g
from maze_sim.world_params import WorldParams
from maze_sim.worlds import WORLDS, WorldVariant

PROBE_STEPS = 34  # through the junction (about step 26 for the teacher) and into the arm
WORLD_SEED0 = 100  # world seeds of the probe runs: 100, 101, …
OBSTACLE_SIDES = ("left", "right", "goal", "other")


def obstacle_for(placement: bool | str, goal_side: str,
                 variant: WorldVariant = WORLDS["paper"]) -> bool | g.Rect:
    """The world's `obstacle` argument for a probe run: a bool (none, or where the seed
    draws it) or the rectangle in the arm `placement` names, relative to the goal's, in the
    middle of that arm's range of `variant` (whose T sets its height)."""
    if isinstance(placement, bool):
        return placement
    if placement not in OBSTACLE_SIDES:
        raise ValueError(f"obstacle side must be one of {OBSTACLE_SIDES}, got {placement!r}")
    other = g.GOAL_SIDES[1 - g.GOAL_SIDES.index(goal_side)]
    arm = {"goal": goal_side, "other": other}.get(placement, placement)
    lo, hi = variant.obstacle_x0_ranges[g.GOAL_SIDES.index(arm)]
    return g.obstacle_rect((lo + hi) / 2, variant.maze)


def posterior_reading(agent, cs_step: int) -> tuple[np.ndarray, np.ndarray]:
    """What the agent's belief holds, means over its samples in data units: the colour its
    posterior reconstructs at model step `cs_step` (the CS visit), and the goal block it
    predicts at the latest step. Why: when the plans leave the goal's arm, these tell a
    belief that lost the CS (wrong colour or goal) from one that kept both and whose
    dynamics still turn the other way."""
    import torch

    from efe_glean_ros.planning.error_regression import zeros_eps

    model, window = agent.model, agent.window
    if cs_step < window.start:
        raise ValueError(f"the CS visit (step {cs_step}) has left the past window, which "
                         f"starts at step {window.start}")
    steps = len(agent.observations) - window.start
    with torch.no_grad():
        out = model([a[:, :steps] for a in window.a_mu], [a[:, :steps] for a in window.a_sigma],
                    zeros_eps(model, window.samples, steps), state=window.held,
                    first_step=window.start == 0)
    pred = model.denormalise(out.pred).mean(0)  # (P, D)
    heads = model.config
    return (pred[cs_step - window.start, heads.head("colour").channels].numpy(),
            pred[-1, heads.head("goal").channels].numpy())


def arm_split(terms, in_arm: np.ndarray, rollout_in_arm: np.ndarray) -> str:
    """One line of what the candidates ending in the goal's arm and in the other arm hold,
    means over each group: extrinsic and epistemic term, the past free energy of their
    belief, the goal they predict at their end. Why: when the plans leave the goal's arm,
    this tells a choice made by the extrinsic term (the other arm predicts the wrong goal)
    from one left to the epistemic term (every candidate predicts ĝ), and whether the
    beliefs behind the wrong arm explain the past worse."""
    def group(mask: np.ndarray) -> str:
        if not mask.any():
            return "none"
        return (f"{int(mask.sum())} (extrinsic {terms.extrinsic[mask].mean():.3f}, epistemic "
                f"{terms.epistemic[mask].mean():.3f}, past F_e {terms.past_fe[mask].mean():.1f}, "
                f"goal [{_fixed(terms.goal_ends[mask].mean(0))}])")
    return (f"rollouts in the goal's arm {rollout_in_arm.mean():.2f}; candidates in it "
            f"{group(in_arm)}, in the other {group(~in_arm)}")


def _fixed(values: np.ndarray) -> str:
    return " ".join(f"{v:.2f}" for v in values)


def _is_cs(rgb: np.ndarray) -> bool:
    """Whether a sensed floor colour is one of the CS colours (the nearest named colour)."""
    from efe_glean_ros.planning.observation_rows import colour_one_hot

    return g.COLOUR_NAMES[int(np.argmax(colour_one_hot(rgb)))] in g.CS_COLOURS.values()


def goal_arm_shares(exp: int, model: str | None, seeds: int, obstacle: bool | str,
                    explain: bool = False, world: dict[str, str] | None = None,
                    **fields) -> dict[str, list[list[float]]]:
    """{'left': [[share per step] per seed], 'right': …} for teacher-driven runs; `obstacle`
    as `obstacle_for` takes it (Exp. 3 only). `explain` prints, at every step after the
    CS, what the belief holds (`posterior_reading`). `world`: `WorldParams` settings
    (contact, colour_sensing, world). `fields`: the agent's AgentConfig fields
    (`planner_settings.agent_config_fields`)."""
    from efe_glean_ros.control.law import KP_REFERENCE, ControlLaw
    from efe_glean_ros.control.teacher_policy import TeacherPolicy
    from efe_glean_ros.planning.loading import load_agent
    from efe_glean_ros.rollout.inprocess import percept_of
    from maze_sim.world import TMazeWorld

    agent = load_agent(exp, "efe-glean", model, **fields)
    params = WorldParams(exp=exp, **(world or {}))
    law = ControlLaw(kp=KP_REFERENCE, max_step=params.max_step, interval=params.interval_s)
    out: dict[str, list[list[float]]] = {side: [] for side in g.GOAL_SIDES}
    for seed in range(seeds):
        for side in g.GOAL_SIDES:
            world = TMazeWorld(params)
            obs = world.reset(seed=WORLD_SEED0 + seed, goal_side=side,
                              obstacle=obstacle_for(obstacle, side, params.variant)
                              if exp == 3 else None)
            teacher = TeacherPolicy(exp, "cs-goal")
            teacher.reset(side, params.world)
            agent.reset(seed)
            shares, cs_step = [], None
            for step in range(min(PROBE_STEPS, params.steps)):
                percept = percept_of(obs)
                ends = agent.step(percept).candidates[:, -1, 0]
                in_arm = (ends < g.STEM_X) == (side == "left")
                shares.append(float(np.mean(in_arm)))
                if explain:
                    rolled = (agent.terms.rollout_ends[:, 0] < g.STEM_X) == (side == "left")
                    print(f"[side-probe] goal {side}, seed {seed}, step {step}: "
                          + arm_split(agent.terms, in_arm, rolled), file=sys.stderr, flush=True)
                if cs_step is None and exp == 3 and _is_cs(percept.rgb):
                    cs_step = step
                if explain and cs_step is not None:
                    colour, goal = posterior_reading(agent, cs_step)
                    print(f"[side-probe] goal {side}, seed {seed}, step {step}: share "
                          f"{shares[-1]:.2f}; the belief's CS colour (step {cs_step}) "
                          f"[{_fixed(colour)}], goal block [{_fixed(goal)}]", file=sys.stderr,
                          flush=True)
                if world.done:
                    break  # the teacher's run ended at the goal (stop_after_red)
                obs = world.step(law.velocity(obs.position, teacher.step(percept).waypoint))
            out[side].append(shares)
            print(f"[side-probe] goal {side}, seed {seed}: " +
                  " ".join(f"{s:.1f}" for s in shares[::2]) + " (every 2nd step)",
                  file=sys.stderr, flush=True)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="efe-glean side-probe", description=__doc__.splitlines()[0])
    p.add_argument("--exp", type=int, choices=(2, 3), default=3)
    p.add_argument("--seeds", type=int, default=2, help="runs per goal side (default 2)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--obstacle", action="store_true",
                       help="Exp. 3: with an obstacle where the world's seed puts it")
    where.add_argument("--obstacle-side", choices=OBSTACLE_SIDES, default=None,
                       help="Exp. 3: with an obstacle in this arm (goal: the goal's arm)")
    p.add_argument("--explain", action="store_true",
                   help="Exp. 3: print, step by step, the rollouts' and the candidates' split "
                   "between the arms with their terms, and after the CS the colour the "
                   "belief reconstructs there and the goal it predicts")
    add_world_options(p.add_argument_group("world"))
    add_options(p.add_argument_group("planner (auto / -1: the variant's or the profile's)"),
                PLANNER_SETTINGS)
    args = p.parse_args(argv)
    if args.exp != 3 and (args.obstacle or args.obstacle_side or args.explain):
        p.error("--obstacle, --obstacle-side and --explain are for Exp. 3")
    if args.seeds < 1:
        p.error("--seeds must be >= 1")
    try:
        values = planner_values(args)
        check_planner_values(values, "efe-glean")
        shares = goal_arm_shares(args.exp, args.model or None, args.seeds,
                                 args.obstacle_side or args.obstacle, args.explain,
                                 world_settings(args),
                                 **agent_config_fields(values, args.exp))
    except (OSError, ValueError) as exc:
        print(f"efe-glean side-probe: {exc}", file=sys.stderr)
        return 2
    steps = min(len(s) for side in shares.values() for s in side)  # a run ends at its goal
    runs = {side: np.array([s[:steps] for s in side_runs])  # (runs, steps) per goal side
            for side, side_runs in shares.items()}
    mean = np.concatenate(list(runs.values())).mean(0)
    by_side = {side: rows.mean(0) for side, rows in runs.items()}
    print("step  goal-arm share of the plans (mean over runs): all, goal "
          + ", goal ".join(by_side))
    for step in range(len(mean)):
        print(f"{step:4d}  {mean[step]:.2f}  " + "  ".join(f"{m[step]:.2f}"
                                                       for m in by_side.values()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
