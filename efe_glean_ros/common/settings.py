"""One declaration per setting, from which the node parameters, the `efe-glean` options and
the launch arguments are all derived, so that the three cannot disagree.

A `Setting` holds its name, default, unit, choices or bounds and a one-line reason. It is
free of ROS and of argparse's state: `nodes.node_params` turns it into a declared parameter
with its descriptor, `add_options` into a command-line option (`--past-window` for
`past_window`), and `nodes.launch_arguments` into a launch argument.

One convention for "not given, take the variant's or the profile's value": a string setting
says `auto`, a numeric one `-1` (a ROS parameter always holds a value, so there is no None
to give). `given()` maps that spelling to None for the code that fills it in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

AUTO = "auto"  # a string setting not given
UNSET = -1  # a numeric setting not given


@dataclass(frozen=True)
class Setting:
    """One setting of a node or command, declared once."""

    name: str  # snake_case: the parameter's name; the option is --name-with-dashes
    default: bool | int | float | str
    reason: str  # one line: what it does, and what its special values mean
    unit: str = ""  # of a number: steps, m, nats, s, ...
    choices: tuple[str, ...] | None = None  # allowed values of a string setting
    low: float | None = None  # inclusive bounds of a numeric setting
    high: float | None = None
    read_only: bool = False  # a running node cannot change it (structure, the model, ...)
    inherits: str | None = None  # 'variant' or 'profile': AUTO / UNSET takes its value

    @property
    def option(self) -> str:
        return "--" + self.name.replace("_", "-")

    @property
    def description(self) -> str:
        """The reason with the unit and the meaning of the unset spelling."""
        text = self.reason + (f" [{self.unit}]" if self.unit else "")
        if self.inherits:
            text += f"; {self.default}: the {self.inherits}'s"
        return text

    def check(self, value: object) -> str | None:
        """The reason `value` is not acceptable, or None."""
        if isinstance(value, float) and not math.isfinite(value):
            return f"{self.name} must be finite, got {value}"
        if self.choices is not None and value not in self.choices:
            return f"{self.name} must be one of {', '.join(self.choices)}; got {value!r}"
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if self.inherits and value == UNSET:
                return None
            if self.low is not None and value < self.low:
                return f"{self.name} must be >= {self.low}, got {value}"
            if self.high is not None and value > self.high:
                return f"{self.name} must be <= {self.high}, got {value}"
        return None

    def given(self, value: object) -> object | None:
        """None where `value` is the unset spelling of an inheriting setting, else `value`."""
        if self.inherits and (value == AUTO or (not isinstance(value, str) and value == UNSET)):
            return None
        return value


def by_name(settings: tuple[Setting, ...], *names: str) -> tuple[Setting, ...]:
    """The settings called `names`, in that order (KeyError naming a missing one)."""
    table = {s.name: s for s in settings}
    return tuple(table[name] for name in names)


def add_options(group, settings: tuple[Setting, ...]) -> None:
    """One argparse option per setting, with its default, type, choices and description."""
    for s in settings:
        kind = type(s.default)
        if kind is bool:
            group.add_argument(s.option, type=_boolean, default=s.default,
                               metavar="true|false", help=f"{s.description} (default {s.default})")
        else:
            group.add_argument(s.option, type=kind, default=s.default, choices=s.choices,
                               help=f"{s.description} (default {s.default})")


def check_values(settings: tuple[Setting, ...], values: dict[str, object]) -> None:
    """ValueError naming the option and the reason, for the first value out of its bounds."""
    for s in settings:
        reason = s.check(values[s.name])
        if reason:
            raise ValueError(reason.replace(s.name, s.option, 1))


def _boolean(text: str) -> bool:
    if text.lower() in ("true", "1", "yes"):
        return True
    if text.lower() in ("false", "0", "no"):
        return False
    raise ValueError(f"not a boolean: {text!r}")
