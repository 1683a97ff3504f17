"""The one setting that decides the type of `/cmd_vel`, shared by every node that touches it
(controller, simulator, recorder): geometry_msgs/Twist by default, or TwistStamped, the
type ros2_controllers' drive controllers take since Jazzy. Publisher and subscribers must
agree, so the stack's scripts and launch file hand the same value to all three."""

from __future__ import annotations

from efe_glean_ros.common.settings import Setting

CMD_VEL_STAMPED = Setting(
    "cmd_vel_stamped", False, "/cmd_vel as geometry_msgs/TwistStamped (stamp of the position "
    "it answers, frame maze) instead of Twist; every node of the stack must agree",
    read_only=True)
