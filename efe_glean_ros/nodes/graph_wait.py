"""A helper node for command-line tools: wait on the ROS graph, watch the agent's status.

Used by `efe-glean wait-topic` (scripts wait until the recorder listens) and by
`efe-glean trial --ros` (the same wait, then one progress line per planned step).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node

from msg_defs import contract as c
from msg_defs.conversions import status_values


class StatusWatcher(Node):
    """Counts subscribers of topics; with `progress`, reports each `/agent/status`."""

    def __init__(self, progress: Callable[[str], None] | None = None) -> None:
        super().__init__("efe_glean_watcher")
        self.progress = progress
        if progress is not None:
            self.create_subscription(DiagnosticStatus, c.STATUS.ros_name, self._on_status,
                                     c.STATUS.qos.profile())

    def _on_status(self, msg: DiagnosticStatus) -> None:
        v = status_values(msg)
        line = f"step {v.get('step')}: planned in {float(v.get('planning_ms', 'nan')):.0f} ms"
        if v.get("efe", "nan") != "nan":
            line += (f", selected {v.get('selected')} G {float(v['efe']):.3f} (extrinsic "
                     f"{float(v['extrinsic']):.3f}, epistemic {float(v['epistemic']):.3f}), "
                     f"preference variance {float(v['preference_variance']):.4f}")
        self.progress(line)

    def spin(self, seconds: float) -> None:
        """Handle callbacks for up to `seconds` (returns early after one)."""
        rclpy.spin_once(self, timeout_sec=seconds)

    def wait_for_subscribers(self, topic: str, count: int, timeout_s: float,
                             alive: Callable[[], bool] = lambda: True) -> bool:
        """True once the graph shows `count` subscribers of `topic`; False after
        `timeout_s` wall seconds or as soon as `alive()` is False."""
        deadline = time.monotonic() + timeout_s
        while self.count_subscribers(topic) < count:
            if time.monotonic() > deadline or not alive():
                return False
            self.spin(0.05)  # graph events wake it early
        return True
