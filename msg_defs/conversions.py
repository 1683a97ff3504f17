"""Conversions between ROS messages and the plain arrays the cores use.

Every stamp is simulation time in nanoseconds. The range scan is taken from the disc centre
with axes parallel to the maze frame (the disc never turns), hence its own frame id `disc`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PointStamped, Pose, PoseStamped, Twist, TwistStamped
from nav_msgs.msg import Path
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from msg_defs.contract import FRAME_ID

SENSOR_FRAME_ID = "disc"  # LaserScan origin: the disc centre, axes parallel to `maze`
BEAM_ANGLES = (math.pi / 4, 3 * math.pi / 4, 5 * math.pi / 4, 7 * math.pi / 4)  # rad: NE NW SW SE
RANGE_MAX = 0.7  # m, the sensors' reach


def time_msg(stamp_ns: int) -> Time:
    return Time(sec=int(stamp_ns // 1_000_000_000), nanosec=int(stamp_ns % 1_000_000_000))


def stamp_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def header(stamp: int, frame_id: str = FRAME_ID) -> Header:
    return Header(stamp=time_msg(stamp), frame_id=frame_id)


def clock_msg(stamp: int) -> Clock:
    return Clock(clock=time_msg(stamp))


def point_msg(stamp: int, xy: Sequence[float]) -> PointStamped:
    """Position or waypoint (x, y) in metres."""
    return PointStamped(header=header(stamp), point=Point(x=float(xy[0]), y=float(xy[1]), z=0.0))


def point_xy(msg: PointStamped) -> np.ndarray:
    """(2,) x, y of a PointStamped; may hold NaN or inf if the sender put them there."""
    return np.array([msg.point.x, msg.point.y], dtype=float)


def colour_msg(rgb: Sequence[float]) -> ColorRGBA:
    return ColorRGBA(r=float(rgb[0]), g=float(rgb[1]), b=float(rgb[2]), a=1.0)


def colour_rgb(msg: ColorRGBA) -> np.ndarray:
    return np.array([msg.r, msg.g, msg.b], dtype=float)


def range_msg(stamp: int, ranges: Sequence[float], scan_time: float) -> LaserScan:
    """The four beams as a LaserScan; a beam that sees nothing within reach (RANGE_MAX) goes
    out as +inf, as REP 117 asks."""
    return LaserScan(
        header=header(stamp, SENSOR_FRAME_ID),
        angle_min=BEAM_ANGLES[0],
        angle_max=BEAM_ANGLES[-1],
        angle_increment=math.pi / 2,
        time_increment=0.0,
        scan_time=float(scan_time),
        range_min=0.0,
        range_max=RANGE_MAX,
        ranges=[math.inf if r >= RANGE_MAX else float(r) for r in ranges],
        intensities=[],
    )


def scan_ranges(msg: LaserScan) -> np.ndarray:
    """(4,) beam distances as the sensor model has them (a beam that sees nothing within
    reach is RANGE_MAX); raises ValueError if the scan is not the contract's 4 beams.

    REP 117: +inf is no return within range_max, -inf a detection closer than range_min,
    NaN an invalid reading (kept NaN: the receiver refuses the scan)."""
    if len(msg.ranges) != len(BEAM_ANGLES):
        raise ValueError(f"range scan has {len(msg.ranges)} beams, the contract has 4")
    ranges = np.asarray(msg.ranges, dtype=float)
    return np.where(ranges == math.inf, RANGE_MAX,
                    np.where(ranges == -math.inf, msg.range_min, ranges))


def twist_msg(velocity: Sequence[float]) -> Twist:
    msg = Twist()
    msg.linear.x, msg.linear.y = float(velocity[0]), float(velocity[1])
    return msg


def twist_stamped_msg(stamp: int, velocity: Sequence[float]) -> TwistStamped:
    return TwistStamped(header=header(stamp), twist=twist_msg(velocity))


def twist_xy(msg: Twist | TwistStamped) -> np.ndarray:
    twist = msg.twist if isinstance(msg, TwistStamped) else msg
    return np.array([twist.linear.x, twist.linear.y], dtype=float)


def path_msg(stamp: int, points: Iterable[Sequence[float]]) -> Path:
    poses = []
    for xy in points:
        pose = Pose()
        pose.position.x, pose.position.y = float(xy[0]), float(xy[1])
        pose.orientation.w = 1.0
        poses.append(PoseStamped(header=header(stamp), pose=pose))
    return Path(header=header(stamp), poses=poses)


def status_msg(name: str, message: str, values: Mapping[str, Any], level: int = 0,
               hardware_id: str = "") -> DiagnosticStatus:
    """DiagnosticStatus whose values are `key: str(value)` (floats with repr precision)."""
    return DiagnosticStatus(
        level=bytes([level]), name=name, message=message, hardware_id=hardware_id,
        values=[KeyValue(key=k, value=_text(v)) for k, v in values.items()],
    )


def status_values(msg: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in msg.values}


TRIAL_SETUP_KEYS = ("seed", "exp", "goal_side", "obstacle", "interval", "trial_steps", "world",
                    "cue_side")


def trial_setup(start: Mapping[str, str]) -> dict[str, dict[str, str | None]]:
    """{'trial_<i>': set-up} from a `/maze/trial` start event's values: what a recorder
    keeps in metadata.yaml's custom_data to say how each recorded trial was seeded."""
    return {f"trial_{start['trial']}": {k: start.get(k) for k in TRIAL_SETUP_KEYS}}


def _text(value: Any) -> str:
    if isinstance(value, bool) or value is None:
        return json.dumps(value)
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, (list, tuple, dict)):
        return json.dumps(value)
    return str(value)


def box_marker(ns: str, marker_id: int, rect: Sequence[float], rgba: Sequence[float],
               height: float, stamp: int) -> Marker:
    """A CUBE marker covering rect (x0, y0, x1, y1) in metres, `height` tall."""
    x0, y0, x1, y1 = (float(v) for v in rect)
    m = Marker(header=header(stamp), ns=ns, id=marker_id, type=Marker.CUBE, action=Marker.ADD)
    m.pose.position.x, m.pose.position.y = (x0 + x1) / 2, (y0 + y1) / 2
    m.pose.position.z = height / 2
    m.pose.orientation.w = 1.0
    m.scale.x, m.scale.y, m.scale.z = x1 - x0, y1 - y0, height
    m.color = ColorRGBA(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))
    return m


def line_marker(ns: str, marker_id: int, points: Iterable[Sequence[float]],
                rgba: Sequence[float], width: float, stamp: int) -> Marker:
    """A LINE_STRIP marker through (x, y) points."""
    m = Marker(header=header(stamp), ns=ns, id=marker_id, type=Marker.LINE_STRIP,
               action=Marker.ADD)
    m.pose.orientation.w = 1.0
    m.scale.x = float(width)
    m.color = ColorRGBA(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))
    m.points = [Point(x=float(p[0]), y=float(p[1]), z=0.0) for p in points]
    return m


def delete_all_marker(stamp: int) -> Marker:
    return Marker(header=header(stamp), action=Marker.DELETEALL)


def marker_array(markers: Iterable[Marker]) -> MarkerArray:
    return MarkerArray(markers=list(markers))
