"""Each setting is declared once, and the node parameters, the `efe-glean` options and the
launch arguments made from the declarations agree: same names, defaults, choices and
bounds; and a node given every launch argument it receives starts without a warning about
a parameter it does not declare."""

from __future__ import annotations

import ast

import pytest
from repo_paths import REPO

from efe_glean_ros.common.settings import Setting
from efe_glean_ros.experiments.run import build_parser as experiment_parser
from efe_glean_ros.nodes.agent_node import PARAMS as AGENT_PARAMS
from efe_glean_ros.nodes.launch_arguments import NODE_PARAMS, launch_arguments, launch_text
from efe_glean_ros.planning.planner_settings import PLANNER_SETTINGS, agent_config_fields
from efe_glean_ros.rollout.trial_command import build_parser as trial_parser
from msg_defs import contract as c

ROOT = REPO


def _option(parser, setting: Setting):
    return next(a for a in parser._actions if setting.option in a.option_strings)


@pytest.mark.parametrize("parser", [trial_parser(), experiment_parser()],
                         ids=["trial", "experiment"])
def test_every_planner_setting_is_an_option_with_the_declared_default(parser) -> None:
    for setting in PLANNER_SETTINGS:
        action = _option(parser, setting)
        assert action.default == setting.default, setting.name
        assert (tuple(action.choices) if action.choices else None) == setting.choices
        assert type(action.default) is type(setting.default)


def test_every_planner_setting_is_an_agent_parameter() -> None:
    names = [p.name for p in AGENT_PARAMS]
    assert len(names) == len(set(names)), "a parameter declared twice"
    for setting in PLANNER_SETTINGS:
        assert setting in AGENT_PARAMS, setting.name


def test_the_launch_arguments_are_the_nodes_parameters_with_their_defaults() -> None:
    arguments = launch_arguments()
    for params in NODE_PARAMS.values():
        for setting in params:
            assert arguments[setting.name].default == setting.default, setting.name
    tree = ast.parse((ROOT / "launch" / "stack.launch.py").read_text())
    used = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    assert {"NODE_PARAMS", "launch_arguments"} <= used, "the launch file derives its arguments"


def test_the_unset_spelling_leaves_the_choice_to_the_variant_and_the_profile() -> None:
    defaults = {s.name: s.default for s in PLANNER_SETTINGS}
    fields = agent_config_fields(defaults, 3)
    assert (fields["samples"], fields["er_iterations"], fields["convergence_tol"]) == (
        100, 100, 0.0)
    assert fields["evidence_margin"] is None and fields["selection"] == "auto"
    realtime = agent_config_fields({**defaults, "profile": "realtime", "samples": 7}, 3)
    assert (realtime["samples"], realtime["er_iterations"]) == (7, 30)


@pytest.mark.parametrize("node", ["maze_sim", "controller", "agent", "recorder"])
def test_a_node_given_its_launch_arguments_warns_of_no_unknown_parameter(stack, node,
                                                                          tmp_path) -> None:
    params = {s.name: launch_text(s.default) or "''" for s in NODE_PARAMS[node]}
    if node == "recorder":
        params["bag_dir"] = str(tmp_path)
    proc = stack.start(node, **params)
    topic = {"maze_sim": c.CLOCK, "controller": c.WAYPOINT, "agent": c.POSITION,
             "recorder": c.CMD_VEL}[node]  # made after the parameters are declared
    graph = stack.probe.node
    stack.spin_until(lambda: graph.count_publishers(topic.name) + graph.count_subscribers(
        topic.name) >= 1 or proc.proc.poll() is not None, 60.0, f"{node} to start")
    assert proc.proc.poll() is None, proc.log()
    assert "unknown parameter" not in proc.log(), proc.log()
