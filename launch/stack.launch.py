"""`ros2 launch efe_glean_ros stack.launch.py exp:=2 policy:=efe-glean seed:=7 samples:=100 ...`

The same stack as launch_scripts/start_stack.sh, for users of a ROS 2 Jazzy install: recorder,
simulator, controller and agent, with the same launch arguments. Shutting down the launch
(Ctrl-C) stops every node; the recorder finalises its bag on SIGINT.
"""

from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription

ARGUMENTS = {
    "exp": ("2", "experiment: 2 or 3"),
    "policy": ("efe-glean", "agent type: efe-glean, habituation, t-glean or teacher"),
    "pattern": ("cs-goal", "teacher pattern"),
    "seed": ("0", "run seed"),
    "step_mode": ("lockstep", "lockstep or realtime"),
    "goal_side": ("random", "random, left or right"),
    "obstacle": ("default", "default, present, absent or random"),
    "profile": ("paper", "planner: paper (N 100, 100 + 100 iterations) or realtime"),
    "samples": ("0", "planner: N samples (0: the profile's)"),
    "iterations": ("0", "planner: Adam iterations of error regression and plan generation "
                   "(0: the profile's)"),
    "selection": ("auto", "planner: auto, follow, softmax, argmin or sticky"),
    "beta": ("100.0", "planner: softmax inverse temperature"),
    "bag_dir": ("runs", "where bags go, one directory per run"),
    "record": ("true", "start the recorder"),
}


def generate_launch_description() -> LaunchDescription:
    arg = {name: LaunchConfiguration(name) for name in ARGUMENTS}
    common = {"exp": arg["exp"], "step_mode": arg["step_mode"]}
    record = IfCondition(arg["record"])
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=text)
          for name, (default, text) in ARGUMENTS.items()),
        Node(package="efe_glean_ros", executable="recorder", name="recorder", condition=record,
             parameters=[{"bag_dir": arg["bag_dir"]}]),
        Node(package="efe_glean_ros", executable="maze_sim", name="maze_sim",
             parameters=[common | {"seed": arg["seed"], "goal_side": arg["goal_side"],
                                   "obstacle": arg["obstacle"]}]),
        Node(package="efe_glean_ros", executable="controller", name="controller",
             parameters=[{"exp": arg["exp"], "step_mode": arg["step_mode"]}]),
        Node(package="efe_glean_ros", executable="agent", name="agent",
             parameters=[common | {"policy": arg["policy"], "pattern": arg["pattern"],
                                   "seed": arg["seed"],
                                   **{k: arg[k] for k in ("profile", "samples", "iterations",
                                                          "selection", "beta")}}]),
    ])
