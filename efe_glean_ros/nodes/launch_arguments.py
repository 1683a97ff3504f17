"""The launch file's arguments, made from the nodes' own parameter declarations: one launch
argument per parameter name, handed to every node that declares that name and to no other,
as `start_stack.sh` does with its `key:=value` arguments. So `stack.launch.py` passes every
setting of every node and nothing a node does not declare (no unknown-parameter warning).

A name that several nodes declare (exp, seed, step_mode, ...) must mean the same there and
have one default; `launch_arguments` refuses the table otherwise.
"""

from __future__ import annotations

from efe_glean_ros.common.settings import Setting
from efe_glean_ros.nodes import agent_node, controller_node, recorder_node, sim_node, view_node

NODE_PARAMS: dict[str, tuple[Setting, ...]] = {
    "recorder": recorder_node.PARAMS, "maze_sim": sim_node.PARAMS,
    "controller": controller_node.PARAMS, "agent": agent_node.PARAMS,
    "view": view_node.PARAMS,
}  # the nodes of the stack, in start order
STACK_SETTINGS = (  # the launch file's own
    Setting("record", True, "start the recorder"),
    Setting("view", False, "start the live Foxglove view (the view node)"),
    Setting("ns", "", "namespace of every node, topic and service but /clock and /diagnostics "
            "(two stacks in two namespaces share a domain)"),
)


def launch_arguments() -> dict[str, Setting]:
    """Every launch argument: the stack's own, then each node parameter name once."""
    table = {s.name: s for s in STACK_SETTINGS}
    for node, params in NODE_PARAMS.items():
        for setting in params:
            known = table.setdefault(setting.name, setting)
            if known.default != setting.default:
                raise ValueError(f"parameter {setting.name}: {node} defaults to "
                                 f"{setting.default!r}, another node to {known.default!r}")
    return table


def launch_text(value: object) -> str:
    """A default as launch's `name:=value` text."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)
