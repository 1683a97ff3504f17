"""One trial in a worker process, for the local pool and the Ray actors alike: the worker
loads the model once (`init_worker`) and then runs trials by (run seed, index) alone
(`run_trial_here`), so a trial does not depend on which worker ran it."""

from __future__ import annotations

import time

RESULT_KEYS = ("trial_index", "goal_side", "obstacle", "cs_seen", "success", "steps", "positions",
               "colours", "waypoints", "plan_ends", "selected", "efe", "extrinsic",
               "epistemic", "preference_variance", "step_ms", "iterations",
               "obstacle_contacts", "wall_s")

_WORKER: dict = {}


def init_worker(exp: int, agent: str, path: str, overrides: dict, world: dict) -> None:
    """Each worker loads the model once and plans with one torch thread; `world`: the
    WorldParams fields of every trial (`world_options.world_settings`)."""
    import torch

    torch.set_num_threads(1)
    _WORKER.update(exp=exp, agent=agent, overrides=overrides, world=world)
    if exp == 1:
        from efe_glean_ros.pvrnn.checkpoint import load_model

        _WORKER["model"] = load_model(path)[0].requires_grad_(False)
        return
    from efe_glean_ros.planning.loading import load_agent

    _WORKER["policy"] = load_agent(exp, agent, path, threads=1, **overrides)


def run_trial_here(seed: int, index: int) -> dict:
    from efe_glean_ros.control.decision import agent_seed
    from efe_glean_ros.rollout.inprocess import run_trial
    from maze_sim.world_params import trial_seed

    if _WORKER["exp"] == 1:
        from efe_glean_ros.experiments.exp1 import first_step

        started = time.perf_counter()
        o = _WORKER["overrides"]
        out = first_step(_WORKER["model"], seed, index, o["samples"], o["er_iterations"],
                         lr=o["lr"], goal_steps=o["goal_steps"], er_kl=o["er_kl"],
                         plan_init=o["plan_init"], score=o["score"],
                         extrinsic_scale=o["extrinsic_scale"],
                         target_error=o["target_error"])
        out["wall_s"] = time.perf_counter() - started
    else:
        from maze_sim.world_params import WorldParams

        result = run_trial(_WORKER["exp"], _WORKER["agent"], seed, index,
                           policy=_WORKER["policy"],
                           world=WorldParams(exp=_WORKER["exp"], **_WORKER["world"]))
        out = {k: result[k] for k in RESULT_KEYS}
    out.update(run_seed=seed, world_seed=trial_seed(seed, index),
               agent_seed=agent_seed(seed, index))
    return out
