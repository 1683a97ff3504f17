"""The proportional waypoint controller, as a pure function (no ROS).

    v = Kp (w − p) / Δt,   |v| ≤ max_step / Δt

Kp = 0.85 moves the disc 85 % of the way to the waypoint in one interval; the cap keeps one
step no longer than the teacher's maximum stride (0.5 m in Exp. 2, 0.2 m in Exp. 3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

KP_REFERENCE = 0.85  # proportional gain of the reference controller


@dataclass(frozen=True)
class ControlLaw:
    """Gain, stride cap and interval of the P controller."""

    kp: float = KP_REFERENCE
    max_step: float = 0.5  # m per interval
    interval: float = 0.5  # s per step

    def __post_init__(self) -> None:
        for name in ("kp", "max_step", "interval"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"ControlLaw.{name} must be finite and > 0, got {value}")

    def velocity(self, position: np.ndarray, waypoint: np.ndarray) -> np.ndarray:
        """Velocity (2,) in m/s that drives `position` (2,) toward `waypoint` (2,)."""
        step = self.kp * (np.asarray(waypoint, float) - np.asarray(position, float))  # (2,) m
        length = float(np.hypot(*step))
        if length > self.max_step:
            step *= self.max_step / length
        return step / self.interval
