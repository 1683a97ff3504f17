"""The agent's contract with the rest of the package: observation rows and constants that
match the simulator's side, a planning core free of rclpy and maze_sim, the checks of its
settings and profiles, and the shipped models (a short in-process trial in the real maze,
loading, one Exp. 3 step)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from planning_agent_helpers import percepts, tiny_model
from repo_paths import REPO

from efe_glean_ros.control.decision import Percept
from efe_glean_ros.planning import agent_config, observation_rows
from efe_glean_ros.planning.agent import EfeGleanAgent
from efe_glean_ros.planning.agent_config import AgentConfig
from efe_glean_ros.planning.observation_rows import observation_row

ROOT = REPO


def test_observation_rows_and_constants_match_the_simulator_side():
    from maze_sim import geometry as g
    from maze_sim.world_params import TRIAL_STEPS
    from msg_defs.observation import goal_vector, sensed_vector

    assert observation_rows.COLOUR_NAMES == g.COLOUR_NAMES
    assert agent_config.TRIAL_STEPS == TRIAL_STEPS
    for name, rgb in g.COLOUR_RGB.items():
        assert tuple(observation_rows.COLOUR_RGB[g.COLOUR_NAMES.index(name)]) == rgb
    for exp in (2, 3):
        for percept in percepts(6):
            want = np.concatenate([sensed_vector(exp, percept.position, percept.rgb,
                                                 percept.ranges), goal_vector(exp, "red")])
            np.testing.assert_array_equal(observation_row(exp, percept), want)


def test_planning_core_imports_neither_rclpy_nor_maze_sim():
    code = ("import sys, efe_glean_ros.planning.loading; "
            "bad = [m for m in ('rclpy', 'maze_sim', 'msg_defs') if m in sys.modules]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120, cwd=ROOT)


def test_config_is_validated():
    with pytest.raises(ValueError, match="agent must be"):
        AgentConfig(agent="greedy")
    with pytest.raises(ValueError, match="selection must be"):
        AgentConfig(selection="best")
    with pytest.raises(ValueError, match="past_window"):
        AgentConfig(past_window=0)
    with pytest.raises(ValueError, match="channels"):
        EfeGleanAgent(tiny_model(), AgentConfig(exp=3))


def test_profiles_fill_only_the_settings_left_unset():
    from efe_glean_ros.planning.profiles import PROFILES, resolve_profile

    assert resolve_profile({"samples": -1, "iterations": None, "convergence_tol": -1.0}, 3) == {
        "samples": 100, "iterations": 100, "convergence_tol": 0.0}
    realtime = resolve_profile({"profile": "realtime", "samples": 7, "iterations": -1,
                                "convergence_tol": 0.0}, 3)
    assert realtime == {"profile": "realtime", "samples": 7,
                        "iterations": PROFILES["realtime"][3]["iterations"],
                        "convergence_tol": 0.0}
    with pytest.raises(ValueError, match="profile must be one of"):
        resolve_profile({"profile": "fast"}, 2)


def test_a_short_trial_with_the_shipped_exp2_model_stays_in_the_maze():
    from efe_glean_ros.rollout.inprocess import run_trial
    from maze_sim import geometry as g

    result = run_trial(2, "efe-glean", seed=0, samples=6, er_iterations=8, plan_iterations=8)
    assert result["steps"] == len(result["waypoints"]) >= 5
    for x, y in result["waypoints"]:
        # the corridor floor: the stem x ∈ [1, 2] below y = 2, the whole bar above (10 cm slack)
        assert -0.1 <= x <= g.MAZE_WIDTH + 0.1 and -0.1 <= y <= g.BAR_Y1 + 0.1
        assert y >= g.BAR_Y0 - 0.1 or g.STEM_X0 - 0.1 <= x <= g.STEM_X1 + 0.1, (x, y)
    assert all(np.isfinite(result["efe"])) and isinstance(result["success"], bool)


def test_a_seeded_trial_gives_bit_identical_waypoints_in_two_inprocess_runs():
    from efe_glean_ros.rollout.inprocess import run_trial

    runs = [run_trial(2, "efe-glean", seed=7, samples=6, er_iterations=6, plan_iterations=6)
            for _ in range(2)]
    assert runs[0]["waypoints"] == runs[1]["waypoints"]  # exact floats, not a tolerance
    for key in ("efe", "selected", "success", "cs_seen", "steps"):
        assert runs[0][key] == runs[1][key], key


def test_load_agent_refuses_a_missing_or_mismatched_model(tmp_path: Path):
    from efe_glean_ros.planning.loading import default_model_path, load_agent

    with pytest.raises(ValueError, match="no such checkpoint"):
        load_agent(2, model_path=tmp_path / "absent.pt")
    with pytest.raises(ValueError, match=r"exp3\.pt: .*12 channels, Exp\. 2"):
        load_agent(2, model_path=default_model_path(3))


def test_one_exp3_step_with_the_shipped_model():
    from efe_glean_ros.planning.loading import load_agent

    agent = load_agent(3, "efe-glean", samples=4, er_iterations=2, plan_iterations=2)
    start = Percept(step=0, position=np.array([1.5, 1.5]), rgb=np.ones(3),
                    ranges=np.full(4, 0.7))
    decision = agent.step(start)
    assert decision.candidates.shape == (4, 59, 2)  # Exp. 3: model steps 1 … 59
    assert np.all(np.abs(decision.waypoint - 1.5) < 0.5)  # one stride of 0.2 m, give or take


PLANNER_SOURCES = sorted((ROOT / "efe_glean_ros" / "planning").glob("*.py")) + [
    ROOT / "efe_glean_ros" / "experiments" / "exp1_lookahead.py"]


def test_the_planner_and_its_extensions_know_nothing_of_the_maze() -> None:
    """No maze coordinate, transition table or goal position in the planner's code: no
    identifier of `maze_sim.geometry`'s places and sizes or of the discrete maze's table is
    used there, and importing the planner loads no module of the simulator."""
    import ast
    import numbers
    import subprocess
    import sys

    from maze_sim import discrete_env
    from maze_sim import geometry as g

    def is_place(value) -> bool:
        return isinstance(value, numbers.Real) or isinstance(value, tuple) and all(
            is_place(v) for v in value)

    vocabulary = {"COLOUR_NAMES", "COLOUR_RGB"}  # the colour sensor's, not the maze's
    maze = ({n for n in dir(g) if n.isupper() and is_place(getattr(g, n))}
            | {n for n in dir(discrete_env) if n.isupper()} | {"CS_COLOURS"}) - vocabulary
    assert {"CS_POINT", "STEM_X", "BAR_Y0", "LEFT_GOAL", "TRANSITIONS"} <= maze
    for path in PLANNER_SOURCES:
        tree = ast.parse(path.read_text())
        used = {node.id for node in ast.walk(tree) if isinstance(node, ast.Name)} | {
            node.attr for node in ast.walk(tree) if isinstance(node, ast.Attribute)} | {
            node.name for node in ast.walk(tree) if isinstance(node, ast.alias)}
        assert not used & maze, f"{path.name} uses {sorted(used & maze)}"
    modules = ", ".join(f"efe_glean_ros.planning.{p.stem}" for p in PLANNER_SOURCES[:-1]
                        if p.stem != "__init__")
    code = (f"import sys, {modules}, efe_glean_ros.experiments.exp1_lookahead; "
            "assert not [m for m in sys.modules if m.startswith('maze_sim')], 'maze_sim'")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120, cwd=ROOT)
