"""Topic and service names, standard message types, QoS profiles, frames and units.

Only types from common_interfaces / rcl_interfaces are used, so a stock `ros2 topic echo`,
`ros2 bag`, RViz or Foxglove understands every topic. QoS is kept as plain data here and
turned into an `rclpy.qos.QoSProfile` lazily, so that importing the contract never loads rclpy.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

FRAME_ID = "maze"  # every stamped message is in the maze frame: metres, origin at the
# lower-left corner of the maze's bounds (3 x 3 m in the paper's maze), x to the right, y up.


@dataclass(frozen=True)
class Qos:
    """A QoS profile as data (reliable + keep-last unless stated)."""

    depth: int = 10  # bounded: a flood never grows a queue past this many messages
    reliable: bool = True
    transient_local: bool = False  # "latched": late joiners get the last `depth` messages

    def profile(self) -> Any:
        """The equivalent `rclpy.qos.QoSProfile` (imports rclpy on first use)."""
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.depth,
            reliability=(
                ReliabilityPolicy.RELIABLE if self.reliable else ReliabilityPolicy.BEST_EFFORT
            ),
            durability=(
                DurabilityPolicy.TRANSIENT_LOCAL
                if self.transient_local
                else DurabilityPolicy.VOLATILE
            ),
        )

    def deeper(self, depth: int) -> Qos:
        """The same policies with another history depth (depth is not part of QoS matching)."""
        return Qos(depth=depth, reliable=self.reliable, transient_local=self.transient_local)

    def as_yaml(self) -> str:
        """The `offered_qos_profiles` text rosbag2 stores with a topic in metadata.yaml / MCAP."""
        return (
            "- history: 1\n"
            f"  depth: {self.depth}\n"
            f"  reliability: {1 if self.reliable else 2}\n"
            f"  durability: {1 if self.transient_local else 2}\n"
            "  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n"
            "  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n"
            "  liveliness: 1\n"
            "  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n"
            "  avoid_ros_namespace_conventions: false"
        )


# Sensor and command streams: reliable, and a history deep enough that a reader which lags
# (a recorder on a loaded machine) gets every message rather than the newest 10; still bounded.
STREAM = Qos(depth=100)
LATCHED = Qos(depth=10, transient_local=True)  # the world description, one per trial: a
# history of 10, not 1, so that a listener (the recorder) whose subscription matches late
# still gets every trial's world — each array starts with DELETEALL, so a viewer ends on
# the newest
EVENTS = Qos(depth=10, transient_local=True)  # trial events: a late joiner learns the trial
VIEW = Qos(depth=10)  # visualisation; deep enough that a recorder that lags a little keeps all


@dataclass(frozen=True)
class Topic:
    """One topic of the contract."""

    name: str
    type_name: str  # ROS 2 type, e.g. "geometry_msgs/msg/PointStamped"
    qos: Qos
    units: str
    meaning: str
    global_name: bool = False  # the same for every namespace (/clock, /diagnostics)

    @property
    def ros_name(self) -> str:
        """The name a node publishes or subscribes: relative to the node's namespace, so that
        `--ros-args -r __ns:=/robot1` moves the whole stack; the global ones absolute. In
        the root namespace it resolves to `name`, under which bags store the topic."""
        return self.name if self.global_name else self.name.lstrip("/")

    @property
    def msg_class(self) -> type:
        """The Python message class (e.g. geometry_msgs.msg.PointStamped)."""
        return message_class(self.type_name)


def message_class(type_name: str) -> type:
    """Import a message or service class from its "pkg/msg/Type" (or "pkg/srv/Type") name."""
    try:
        pkg, kind, cls = type_name.split("/")
    except ValueError:
        raise ValueError(f"not a ROS 2 type name (want pkg/msg/Type): {type_name!r}") from None
    return getattr(importlib.import_module(f"{pkg}.{kind}"), cls)


POSITION = Topic(
    "/maze/position", "geometry_msgs/msg/PointStamped", STREAM, "m",
    "disc centre (x, y) in the maze frame, with sensor noise; z = 0; stamp = sim time of the step",
)
COLOUR = Topic(
    "/maze/colour", "std_msgs/msg/ColorRGBA", STREAM, "1",
    "floor colour under the disc: r, g, b in [0, 1], a = 1 (no header: see agent pairing)",
)
RANGE = Topic(
    "/maze/range", "sensor_msgs/msg/LaserScan", STREAM, "m",
    "4 beams at 45, 135, 225, 315 deg from the disc centre; range_max 0.7",
)
WORLD = Topic(
    "/maze/world", "visualization_msgs/msg/MarkerArray", LATCHED, "m",
    "walls, coloured floors and the obstacle (latched)",
)
CLOCK = Topic("/clock", "rosgraph_msgs/msg/Clock", STREAM, "s", "simulation time",
              global_name=True)  # what use_sim_time listens to, namespace or not
TRIAL = Topic(
    "/maze/trial", "diagnostic_msgs/msg/DiagnosticStatus", EVENTS, "-",
    "trial events: start (goal side, obstacle), cs_seen, goal_reached, end",
)
WAYPOINT = Topic(
    "/agent/waypoint", "geometry_msgs/msg/PointStamped", STREAM, "m",
    "next planned position; stamp = stamp of the observation it answers",
)
PLAN = Topic("/agent/plan", "nav_msgs/msg/Path", VIEW, "m", "the selected plan's future positions")
CANDIDATES = Topic(
    "/agent/candidates", "visualization_msgs/msg/MarkerArray", VIEW, "m",
    "all N candidate trajectories, the chosen one highlighted",
)
STATUS = Topic(
    "/agent/status", "diagnostic_msgs/msg/DiagnosticStatus", STREAM, "-",
    "step, selected candidate, EFE, extrinsic, epistemic, prior-preference variance, planning ms",
)
CMD_VEL = Topic("/cmd_vel", "geometry_msgs/msg/Twist", STREAM, "m/s", "velocity command")
CMD_VEL_STAMPED = Topic(  # the same command as ros2_controllers take it since Jazzy
    "/cmd_vel", "geometry_msgs/msg/TwistStamped", STREAM, "m/s",
    "velocity command; stamp = stamp of the position it answers, frame maze")

TOPICS: tuple[Topic, ...] = (
    POSITION, COLOUR, RANGE, WORLD, CLOCK, TRIAL, WAYPOINT, PLAN, CANDIDATES, STATUS, CMD_VEL,
)
TOPIC_BY_NAME: dict[str, Topic] = {t.name: t for t in TOPICS}


def cmd_vel_topic(stamped: bool) -> Topic:
    """/cmd_vel as the stack is set (the nodes' `cmd_vel_stamped`)."""
    return CMD_VEL_STAMPED if stamped else CMD_VEL


def topics(cmd_vel_stamped: bool = False) -> tuple[Topic, ...]:
    """The stack's topics, with /cmd_vel of the type the stack is set to."""
    return tuple(cmd_vel_topic(cmd_vel_stamped) if t is CMD_VEL else t for t in TOPICS)
DIAGNOSTICS = Topic(
    "/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", VIEW, "-",
    "1 Hz from every node: its rates, and the agent's step time against the control period, "
    "overruns, model and tick loops",
    global_name=True,  # the aggregator's topic; each status names its node
)
MONITORING: tuple[Topic, ...] = (DIAGNOSTICS,)  # the ROS convention's topics; not recorded


@dataclass(frozen=True)
class Service:
    """One service of the contract."""

    name: str
    type_name: str
    meaning: str

    @property
    def ros_name(self) -> str:
        """Relative to the serving node's namespace, as the topics (`Topic.ros_name`)."""
        return self.name.lstrip("/")

    @property
    def srv_class(self) -> type:
        return message_class(self.type_name)


RESET = Service(
    "/maze/reset", "std_srvs/srv/Trigger",
    "start a new trial with the simulator's parameters (goal side, obstacle, seed)",
)
SERVICES: tuple[Service, ...] = (RESET,)

# Keys of the DiagnosticStatus messages, so publishers and readers agree on spelling.
TRIAL_EVENTS = ("start", "cs_seen", "goal_reached", "end")
STATUS_KEYS = (
    "step", "selected", "efe", "extrinsic", "epistemic", "preference_variance", "planning_ms",
    "period_ms", "overrun",
)

# Node names (also the executables registered in setup.py).
NODE_NAMES = ("maze_sim", "controller", "agent", "recorder", "replay", "view")
