"""`efe-glean bench plan`: complete agent steps timed on the shipped model, with their FLOPs.

A teacher trial (pattern cs-goal, run to the full trial length) gives the observations. The
agent steps through it; at three points — early (step 2), mid-trial and the full window
(the last step) — the step is timed `repeats` times on copies of the agent's state after a
warm-up, so every timed step plans from the belief a real trial would have there. Steps in
between are fast-forwarded with one iteration each (they only build that belief).

FLOPs are counted from the model's shapes: per sample and model step, the forward matmuls
of every layer (recurrent, latent, top-down and prior weights) and of the read-out; the
backward with frozen weights needs only input gradients, the same count again. One step
costs `er_iterations` × (past steps) + `plan_iterations` × (past + future steps) of those,
times N. The roofline is a float32 matmul of the recurrent layer's own size (N × d × d),
measured in the same run with the same threads: what a step could reach if it were only
such matmuls.
"""

from __future__ import annotations

import copy
import time
from dataclasses import replace

import numpy as np
import torch

from efe_glean_ros.control.decision import Percept
from efe_glean_ros.planning.agent import EfeGleanAgent
from efe_glean_ros.planning.loading import load_agent
from efe_glean_ros.pvrnn import native_kernel
from efe_glean_ros.pvrnn.config import ModelConfig


def flops_per_sample_step(config: ModelConfig) -> float:
    """Forward + input-gradient FLOPs of one sample at one model step (multiply-add = 2)."""
    forward = 0.0
    layers = config.layers
    for i, lay in enumerate(layers):
        above = layers[i + 1].d if i + 1 < len(layers) else 0
        forward += 2 * (lay.d * lay.d + lay.d * lay.z + lay.d * above + 2 * lay.z * lay.d)
    forward += 2 * config.obs_dim * layers[0].d
    return 2 * forward


def matmul_roofline(n: int, d: int, seconds: float = 0.5, blocks: int = 5) -> float:
    """GFLOP/s of (n × d) @ (d × d) float32 matmuls on the current threads: the best of
    `blocks` timed blocks (a roofline is what the machine can reach; the best block is the
    stable statistic on a shared machine, and the stricter one)."""
    a, w = torch.randn(n, d), torch.randn(d, d)
    for _ in range(20):
        a @ w
    best = 0.0
    for _ in range(blocks):
        count, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds / blocks:
            for _ in range(50):
                a @ w
            count += 50
        best = max(best, 2 * n * d * d * count / (time.perf_counter() - t0) / 1e9)
    return best


class _PerceptTap:
    """A policy that passes every percept to `policy` and keeps a copy of it."""

    def __init__(self, policy) -> None:
        self.policy = policy
        self.percepts: list[Percept] = []

    def reset(self, *args) -> None:
        self.policy.reset(*args)

    def step(self, percept: Percept):
        self.percepts.append(percept)
        return self.policy.step(percept)


def teacher_percepts(exp: int, seed: int) -> list[Percept]:
    """The observations of a seeded cs-goal teacher trial run to its full length (every
    step a policy answers: 0 … T − 1)."""
    from efe_glean_ros.control.teacher_policy import TeacherPolicy
    from efe_glean_ros.rollout.inprocess import run_trial
    from maze_sim.world_params import WorldParams

    tap = _PerceptTap(TeacherPolicy(exp, "cs-goal"))
    run_trial(exp, "teacher", seed, policy=tap, world=WorldParams(exp=exp, stop_after_red=0))
    return tap.percepts


def _timed_step(agent: EfeGleanAgent, percept: Percept) -> tuple[float, int, int]:
    """(ms, error-regression iterations, plan-generation iterations) of one step."""
    t0 = time.perf_counter()
    agent.step(percept)
    ms = (time.perf_counter() - t0) * 1e3
    return ms, len(agent.terms.er_losses), len(agent.terms.plan_losses)


def bench_plan(exp: int, samples: int = 100, iterations: int = 100, repeats: int = 3,
               threads: int = 1, device: str = "cpu", seed: int = 0, tol: float = 0.0,
               fused: bool = True) -> dict:
    """Time agent steps at three points of a trial; see the module docstring. fused=False
    times the plain autograd reference."""
    agent = load_agent(exp, "efe-glean", samples=samples, er_iterations=iterations,
                       plan_iterations=iterations, threads=threads, device=device, seed=seed,
                       convergence_tol=tol, fused=fused)
    full = agent.config
    quick = replace(full, er_iterations=1, plan_iterations=1)
    percepts = teacher_percepts(exp, seed)[:full.steps]
    points = {"early": 2, "mid": len(percepts) // 2, "full": len(percepts) - 1}
    per_point: dict[str, list[tuple[float, int, int]]] = {}
    agent.config = quick
    for k, percept in enumerate(percepts):
        names = [name for name, at in points.items() if at == k]
        if names:
            trial = copy.deepcopy(agent)
            trial.config = full
            _timed_step(copy.deepcopy(trial), percept)  # warm-up at this window size
            per_point[names[0]] = [_timed_step(copy.deepcopy(trial), percept)
                                   for _ in range(repeats)]
        agent.step(percept)
    model = agent.model.config
    per_step = flops_per_sample_step(model) * samples
    width = full.steps  # plan generation covers past + future = the trial length
    times = np.array([ms for runs in per_point.values() for ms, _, _ in runs])
    flops = np.array([per_step * (er * (points[p] + 1) + plan * width)
                      for p, runs in per_point.items() for _, er, plan in runs])
    torch.set_num_threads(threads)  # the roofline: torch's matmul on all `threads`, while
    roofline = matmul_roofline(samples, model.layers[0].d)  # the step's native loops ran
    native_kernel.use_threads(threads)  # on them and torch's ops on one (use_threads)
    rates = flops / (times / 1e3) / 1e9
    gflops = float(np.median(rates))
    at = np.array([p for p, runs in per_point.items() for _ in runs])
    gflops_full = float(np.median(rates[at == max(per_point, key=points.get)]))
    ran = np.array([er + plan for runs in per_point.values() for _, er, plan in runs])
    return {
        "exp": exp, "samples": samples, "iterations": iterations, "threads": threads,
        "device": device, "repeats": repeats, "points": points, "fused": fused,
        "tol": tol, "step_ms": {p: float(np.median([r[0] for r in runs]))
                                for p, runs in per_point.items()},
        "step_ms_median": float(np.median(times)), "step_ms_p90": float(np.quantile(times, 0.9)),
        "iterations_run_median": float(np.median(ran)),
        "iterations_per_s": float(np.median(ran / (times / 1e3))),
        "gflop_per_step_full": float(per_step * iterations * (len(percepts) + width) / 1e9),
        "gflops": gflops, "roofline_gflops": roofline, "roofline_share": gflops / roofline,
        "gflops_full": gflops_full, "roofline_share_full": gflops_full / roofline,
        "tick_loops": native_kernel.status(),
    }


def format_bench(r: dict) -> str:
    points = ", ".join(f"{p} (step {r['points'][p]}) {ms:.0f} ms" for p, ms in r["step_ms"].items())
    kind = "" if r["fused"] else " (plain autograd)"
    profile = f"{r['profile']} profile, " if "profile" in r else ""
    tol = f", tol {r['tol']:g}" if r["tol"] > 0 else ""
    return (f"Exp. {r['exp']} EFE-GLean step{kind}, {profile}N {r['samples']}, "
            f"{r['iterations']} + {r['iterations']} iterations{tol}, {r['threads']} "
            f"thread(s), {r['device']}: median "
            f"{r['step_ms_median']:.0f} ms, p90 {r['step_ms_p90']:.0f} ms ({points}); "
            f"{r['iterations_run_median']:.0f} iterations run, {r['iterations_per_s']:.0f}/s; "
            f"{r['gflops']:.1f} GFLOP/s achieved "
            f"against a {r['roofline_gflops']:.1f} GFLOP/s matmul roofline "
            f"({100 * r['roofline_share']:.0f} %); full-window step "
            f"{r['gflop_per_step_full']:.2f} GFLOP at {r['gflops_full']:.1f} GFLOP/s "
            f"({100 * r['roofline_share_full']:.0f} % of the roofline); tick loops: "
            f"{r['tick_loops'].split(' ')[0]}")
