"""Sample messages of every contract type and a bag written from them, for the bag tests.

Real CDR bytes come from rclpy's serializer for every message type of the interface contract,
so a bag written from `_schedule` is what the recorder node writes. Shared by the
`test_bag_*` modules.
"""

from __future__ import annotations

from pathlib import Path

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PointStamped, PoseStamped, Twist
from nav_msgs.msg import Path as PathMsg
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from efe_glean_ros.recording.bag_qos import qos_profile_yaml
from efe_glean_ros.recording.bag_writer import BagWriter

# --------------------------------------------------------------------------------------------
# Sample messages: one of each contract type, with content that exercises arrays and strings


def _header(step: int) -> Header:
    return Header(stamp=Time(sec=step // 2, nanosec=(step % 2) * 500_000_000), frame_id="maze")


def _sample(topic: str, step: int) -> object:
    """A message for `topic` at `step`, different at every step."""
    x = 0.1 * step
    if topic in ("/maze/position", "/agent/waypoint"):
        return PointStamped(header=_header(step), point=Point(x=x, y=2.0 * x, z=0.0))
    if topic == "/maze/colour":
        return ColorRGBA(r=0.5, g=x % 1.0, b=0.25, a=1.0)
    if topic == "/maze/range":
        return LaserScan(
            header=_header(step), angle_min=0.785, angle_increment=1.571, range_max=0.7,
            ranges=[0.1 * i + x for i in range(4)],
        )
    if topic in ("/maze/world", "/agent/candidates"):
        markers = [
            Marker(
                header=_header(step), ns="walls", id=i, type=Marker.LINE_STRIP,
                points=[Point(x=float(i), y=x), Point(x=x, y=float(i))],
                color=ColorRGBA(r=1.0, a=1.0), lifetime=Duration(sec=1), text=f"m{i}",
            )
            for i in range(3)
        ]
        return MarkerArray(markers=markers)
    if topic in ("/agent/status", "/maze/trial"):
        return DiagnosticStatus(
            level=DiagnosticStatus.OK, name="efe", message=f"step {step}", hardware_id="sim",
            values=[KeyValue(key="step", value=str(step)), KeyValue(key="efe", value=f"{x:.3f}")],
        )
    if topic == "/clock":
        return Clock(clock=_header(step).stamp)
    if topic == "/cmd_vel":
        twist = Twist()
        twist.linear.x, twist.angular.z = x, -x
        return twist
    if topic == "/agent/plan":
        poses = [PoseStamped(header=_header(step)) for _ in range(3)]
        for i, pose in enumerate(poses):
            pose.pose.position.x = x + i
        return PathMsg(header=_header(step), poses=poses)
    raise KeyError(topic)


TOPICS = {
    "/maze/position": "geometry_msgs/msg/PointStamped",
    "/maze/colour": "std_msgs/msg/ColorRGBA",
    "/maze/range": "sensor_msgs/msg/LaserScan",
    "/maze/world": "visualization_msgs/msg/MarkerArray",
    "/clock": "rosgraph_msgs/msg/Clock",
    "/agent/waypoint": "geometry_msgs/msg/PointStamped",
    "/agent/plan": "nav_msgs/msg/Path",
    "/agent/status": "diagnostic_msgs/msg/DiagnosticStatus",
    "/cmd_vel": "geometry_msgs/msg/Twist",
}
QOS = {topic: qos_profile_yaml(depth=1 if topic == "/maze/world" else 10,
                               transient_local=topic == "/maze/world") for topic in TOPICS}
EXTRA = {"seed": 7, "params": {"kp": 0.85, "mode": "lockstep"}, "note": "test"}


def _schedule(steps: int) -> list[tuple[str, int, bytes, object]]:
    """(topic, log time ns, CDR bytes, message) for `steps` steps of every topic.

    The world is published once (latched); times interleave topics within a step, and
    /cmd_vel is logged slightly out of order to check that readers sort by log time.
    """
    out = []
    base = 1_700_000_000_000_000_000
    for step in range(steps):
        for k, topic in enumerate(TOPICS):
            if topic == "/maze/world" and step:
                continue
            t = base + step * 500_000_000 + k * 1000
            if topic == "/cmd_vel":
                t -= 5000
            msg = _sample(topic, step)
            out.append((topic, t, serialize_message(msg), msg))
    return out


def _write_bag(bag_dir: Path, steps: int = 20, **kwargs) -> list[tuple[str, int, bytes, object]]:
    schedule = _schedule(steps)
    kwargs.setdefault("chunk_size", 2048)
    kwargs.setdefault("background_flush", False)
    with BagWriter(bag_dir, metadata_extra=EXTRA, **kwargs) as bag:
        for topic, type_name in TOPICS.items():
            bag.add_topic(topic, type_name, QOS[topic])
        for topic, t, data, _ in schedule:
            bag.write(topic, data, t)
    return schedule
