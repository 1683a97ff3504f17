"""Declared parameters with descriptors, validated in one place.

Every node lists its parameters as `Param` records; `declare_params` declares them with a
`ParameterDescriptor` (description, ranges, allowed values) and installs an
`add_on_set_parameters_callback` that rejects wrong values with the reason, both at start-up
(from `--ros-args -p` or a params file) and at run time (`ros2 param set`). Overrides that
name no declared parameter (a typo in a YAML file) are reported in one warning line.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter


@dataclass(frozen=True)
class Param:
    """One declared parameter."""

    name: str
    default: Any
    description: str
    choices: tuple[str, ...] | None = None  # allowed values of a string parameter
    low: float | None = None  # inclusive bounds of a numeric parameter
    high: float | None = None
    read_only: bool = False  # structural values (exp, step mode) that a running node cannot change

    def descriptor(self) -> ParameterDescriptor:
        d = ParameterDescriptor(description=self.description, read_only=self.read_only)
        if self.choices:
            d.additional_constraints = "one of: " + ", ".join(self.choices)
        if self.low is not None or self.high is not None:
            lo = -math.inf if self.low is None else self.low
            hi = math.inf if self.high is None else self.high
            if isinstance(self.default, bool):
                pass
            elif isinstance(self.default, int):
                d.integer_range = [IntegerRange(from_value=int(max(lo, -(2**62))),
                                                to_value=int(min(hi, 2**62)), step=0)]
            else:
                d.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                             to_value=float(hi), step=0.0)]
        return d

    def check(self, value: Any) -> str | None:
        """The reason `value` is not acceptable, or None."""
        if isinstance(value, float) and not math.isfinite(value):
            return f"{self.name} must be finite, got {value}"
        if self.choices is not None and value not in self.choices:
            return f"{self.name} must be one of {', '.join(self.choices)}; got {value!r}"
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if self.low is not None and value < self.low:
                return f"{self.name} must be >= {self.low}, got {value}"
            if self.high is not None and value > self.high:
                return f"{self.name} must be <= {self.high}, got {value}"
        return None


def declare_params(
    node: Node, params: Sequence[Param], on_change: Callable[[dict[str, Any]], None] | None = None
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
            declared = node.declare_parameter(spec.name, spec.default, spec.descriptor())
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
