"""The paper's figures: Fig. 6, 8, 9 from a bag, Fig. A2–A5 from a traced in-process trial.

Small planners on the shipped Exp. 3 model: these check what is drawn and from what, not
the agent's skill. The obstacle geometry (which step a beam first reaches it) is checked
against the simulator's own beams.
"""

from __future__ import annotations

import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
from ros_harness import VENV_BIN

from efe_glean_ros.figures.internals import TracingAgent, arm_candidates, cs_steps
from efe_glean_ros.figures.paper import first_obstacle_step, ray_box_distance, unscaled_efe
from efe_glean_ros.figures.run_record import RunRecord, read_run

TINY = ["--samples", "4", "--iterations", "3"]


def efe_glean(args: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run([str(VENV_BIN / "efe-glean"), *args], capture_output=True,
                          text=True, timeout=600)


@pytest.fixture(scope="module")
def internals(tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    out = tmp_path_factory.mktemp("figures") / "seed0"
    return out, efe_glean(["report", "--internals", str(out), "--exp", "3", "--seed", "0",
                           "--trial-index", "1", *TINY])


def test_the_internals_run_writes_every_figure_it_can(internals) -> None:
    out, done = internals
    assert done.returncode == 0, done.stderr[-3000:]
    for name in ("fig6.png", "fig8.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG", name
    run = read_run(out / "trial", trial=1)
    drawn = {p.name for p in out.glob("*.png")}
    # Fig. 9 and A4–A5 exactly when a beam reached the obstacle; A2–A3 when the CS was seen
    met = first_obstacle_step(run) is not None
    assert ("fig9.png" in drawn) == met and ("figA4_A5.png" in drawn) == met
    cs = run.outcome["cs_seen"].lower() == "true"
    assert ("figA2_A3.png" in drawn) == cs
    for missing, why in (("figA2_A3.png", "never saw the CS"),
                         ("figA4_A5.png", "no obstacle came into range")):
        assert (missing in drawn) != (why in done.stderr), done.stderr


def test_the_bag_alone_gives_the_same_trial_figures(internals, tmp_path: Path) -> None:
    out, _ = internals
    done = efe_glean(["report", str(out / "trial"), "--trial", "1", "--figures",
                      str(tmp_path)])
    assert done.returncode == 0, done.stderr
    assert {p.name for p in tmp_path.glob("fig*.png")} == \
        {p.name for p in out.glob("fig[0-9]*.png")}


def test_report_options_are_checked_in_one_line(tmp_path: Path) -> None:
    for args in (["report", str(tmp_path)], ["report", "--internals", str(tmp_path), "x"]):
        done = efe_glean(args)
        assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr


def test_rays_and_the_first_obstacle_step_match_the_simulators_beams() -> None:
    from maze_sim import geometry as g
    from maze_sim.world import TMazeWorld
    from maze_sim.world_params import WorldParams

    box = (1.0, 2.0, 2.0, 3.0)
    assert ray_box_distance(np.array([0.5, 2.5]), 0.0, box) == pytest.approx(0.5)
    assert ray_box_distance(np.array([0.5, 2.5]), math.pi, box) == math.inf
    assert ray_box_distance(np.array([1.5, 2.5]), 1.0, box) == 0.0  # inside
    world = TMazeWorld(WorldParams(exp=3))
    world.reset(seed=0, obstacle=g.obstacle_rect(0.6))
    run = RunRecord(start={"obstacle": str(list(world.obstacle_rect.as_tuple()))})
    from efe_glean_ros.nodes.sim_messages import world_markers

    run.world = list(world_markers(world, 0).markers)
    ys = np.linspace(1.5, 2.5, 21)
    run.path = np.stack([np.full_like(ys, 1.5), ys], 1)
    run.path_steps = list(range(len(ys)))
    free = TMazeWorld(WorldParams(exp=3))
    free.reset(seed=0, obstacle=False)
    sees = []
    for xy in run.path:  # the simulator's beams with and without the obstacle
        for w in (world, free):
            w.body.position = tuple(xy)
        sees.append(bool(np.any(world.true_ranges() < free.true_ranges() - 1e-6)))
    assert first_obstacle_step(run) == sees.index(True)


def test_fig8_undoes_the_precision_of_the_extrinsic_term() -> None:
    run = RunRecord(steps=[0, 1])
    run.series = {"efe": [0.0, 0.0], "extrinsic": [4.0, 10.0], "epistemic": [1.0, 0.5],
                  "preference_variance": [0.5, 0.1]}
    np.testing.assert_allclose(unscaled_efe(run), [4.0 * 0.5 - 1.0, 10.0 * 0.1 - 0.5])


def test_a_rerun_with_the_full_count_repeats_the_traced_step() -> None:
    from efe_glean_ros.planning.loading import load_agent
    from efe_glean_ros.rollout.inprocess import run_trial
    from maze_sim.world_params import WorldParams

    tracer = TracingAgent(load_agent(3, "efe-glean", samples=4, er_iterations=3,
                                     plan_iterations=3, trial_steps=8))
    trial = run_trial(3, "efe-glean", seed=1, policy=tracer,
                      world=WorldParams(exp=3, trial_steps=8))
    assert len(tracer.trace) == trial["steps"]
    again = tracer.rerun(5, 3)
    np.testing.assert_array_equal(again.decision.candidates,
                                  tracer.trace[5].decision.candidates)
    fewer = tracer.rerun(5, 1)
    assert not np.array_equal(fewer.a_mu[0], again.a_mu[0])
    arms = arm_candidates(again)
    assert arms and all(0 <= i < 4 for i in arms.values())
    assert cs_steps(["white", "white", "green", "green"]) == (1, 3)
    assert cs_steps(["white"] * 5) is None
