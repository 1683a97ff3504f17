"""`/diagnostics` as ROS tools expect it (`diagnostic_msgs/DiagnosticArray`, 1 Hz): one
status per node, named after the node, with what the node reports of itself: message rates
over the last period and, for the agent, its step time against the control period.
`ros2 topic echo /diagnostics` and rqt's runtime monitor read it."""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Header

from msg_defs import contract as c
from msg_defs.conversions import status_msg

PERIOD_S = 1.0
OK, WARN = DiagnosticStatus.OK[0], DiagnosticStatus.WARN[0]


class Diagnostics:
    """Counts what a node does and publishes it once a period; `report` gives the node's own
    (level, message, values) beside the rates."""

    def __init__(self, node: Node,
                 report: Callable[[], tuple[int, str, Mapping[str, object]]]) -> None:
        self.node = node
        self.report = report
        self.counts: Counter[str] = Counter()
        self.known: set[str] = set()
        self.since = time.monotonic()
        self.pub = node.create_publisher(DiagnosticArray, c.DIAGNOSTICS.ros_name,
                                         c.DIAGNOSTICS.qos.profile())
        node.create_timer(PERIOD_S, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def count(self, what: str) -> None:
        self.counts[what] += 1
        self.known.add(what)

    def publish(self) -> None:
        now = time.monotonic()
        span = max(now - self.since, 1e-9)
        level, message, values = self.report()
        # every rate once counted, 0 included: a reader sees the same keys in every report
        rates = {f"{what} per s": round(self.counts[what] / span, 2)
                 for what in sorted(self.known)}
        self.counts.clear()
        self.since = now
        status = status_msg(self.node.get_fully_qualified_name(), message, {**rates, **values},
                            level=level, hardware_id="efe_glean_ros")
        header = Header(stamp=self.node.get_clock().now().to_msg())
        self.pub.publish(DiagnosticArray(header=header, status=[status]))
