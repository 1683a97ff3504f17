"""Declared parameters with descriptors, validated in one place.

Every node lists its parameters as `common.settings.Setting` records (the same declarations
the command line and the launch file are made from); `declare_params` declares them with a
`ParameterDescriptor` (description, ranges, allowed values) and installs an
`add_on_set_parameters_callback` that rejects wrong values with the reason, both at start-up
(from `--ros-args -p` or a params file) and at run time (`ros2 param set`). Overrides that
name no declared parameter (a typo in a YAML file) are reported in one warning line.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from efe_glean_ros.common.settings import UNSET, Setting


def descriptor(setting: Setting) -> ParameterDescriptor:
    """The parameter descriptor of a setting: its description, choices and range."""
    d = ParameterDescriptor(description=setting.description, read_only=setting.read_only)
    if setting.choices:
        d.additional_constraints = "one of: " + ", ".join(setting.choices)
    if (setting.low is not None or setting.high is not None) and \
            not isinstance(setting.default, bool):
        lo = -math.inf if setting.low is None else setting.low
        hi = math.inf if setting.high is None else setting.high
        if setting.inherits:  # the unset spelling -1 must pass the descriptor's range
            lo = min(lo, UNSET)
        if isinstance(setting.default, int):
            d.integer_range = [IntegerRange(from_value=int(max(lo, -(2**62))),
                                            to_value=int(min(hi, 2**62)), step=0)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                         to_value=float(hi), step=0.0)]
    return d


def declare_params(
    node: Node, params: Sequence[Setting], on_change: Callable[[dict[str, Any]], None] | None = None
) -> dict[str, Any]:
    """Declare `params` on `node`, validate them, and return their values by name.

    Raises ValueError (with every reason) when a start-up value is invalid, so `main()` can
    print one clear line and exit non-zero instead of running with a bad configuration.
    `on_change` receives the accepted new values of a run-time `ros2 param set`.
    """
    by_name = {p.name: p for p in params}

    def validate(changes: list[Parameter]) -> SetParametersResult:
        reasons = []
        for change in changes:
            spec = by_name.get(change.name)
            if spec is not None:
                reason = spec.check(change.value)
                if reason:
                    reasons.append(reason)
        if reasons:
            return SetParametersResult(successful=False, reason="; ".join(reasons))
        if on_change is not None:
            on_change({c.name: c.value for c in changes if c.name in by_name})
        return SetParametersResult(successful=True)

    values: dict[str, Any] = {}
    errors: list[str] = []
    for spec in params:
        try:
            declared = node.declare_parameter(spec.name, spec.default, descriptor(spec))
            values[spec.name] = declared.value
        except Exception as exc:  # wrong type or out of descriptor range, from rclpy
            errors.append(f"{spec.name}: {exc}")
            continue
        reason = spec.check(values[spec.name])
        if reason:
            errors.append(reason)
    if errors:
        raise ValueError("invalid parameters: " + "; ".join(errors))
    node.add_on_set_parameters_callback(validate)
    unknown = sorted(set(node._parameter_overrides) - set(by_name) - {"use_sim_time"})
    if unknown:
        node.get_logger().warning(
            "ignoring unknown parameters (not declared by this node): " + ", ".join(unknown)
        )
    return values
