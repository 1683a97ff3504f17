"""`ros2 launch efe_glean_ros stack.launch.py exp:=2 policy:=efe-glean seed:=7 samples:=100 ...`

The same stack as launch_scripts/start_stack.sh, for users of a ROS 2 Jazzy install: recorder,
simulator, controller and agent. Every parameter of every node is a launch argument of the
same name, with the node's default (`ros2 launch efe_glean_ros stack.launch.py --show-args`
lists them); each node gets exactly the parameters it declares
(`efe_glean_ros.nodes.launch_arguments`). `record:=false` starts no recorder, `view:=true`
the live Foxglove view; `ns:=robot1` puts the stack in a namespace. A node that dies is
respawned after RESPAWN_DELAY_S.
Shutting down the launch (Ctrl-C) stops every node; the recorder finalises its bag on SIGINT.
"""

from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from efe_glean_ros.nodes.launch_arguments import NODE_PARAMS, launch_arguments, launch_text
from launch import LaunchDescription

OPTIONAL = {"recorder": "record", "view": "view"}  # node: the argument that starts it
RESPAWN_DELAY_S = 2.0  # a node that dies is started again after this long (launch logs it)


def generate_launch_description() -> LaunchDescription:
    arguments = launch_arguments()
    declared = [DeclareLaunchArgument(name, default_value=launch_text(s.default),
                                      description=s.description)
                for name, s in arguments.items()]
    nodes = [
        Node(package="efe_glean_ros", executable=node, name=node,
             namespace=LaunchConfiguration("ns"),
             respawn=True, respawn_delay=RESPAWN_DELAY_S,
             condition=IfCondition(LaunchConfiguration(OPTIONAL[node])) if node in OPTIONAL
             else None,
             parameters=[{s.name: ParameterValue(LaunchConfiguration(s.name),
                                                 value_type=type(s.default))
                          for s in params}])
        for node, params in NODE_PARAMS.items()
    ]
    return LaunchDescription([*declared, *nodes])
