"""The interface contract of the stack: topic and service names, standard message types, QoS,
frames and units (`contract`), the observation-vector layouts the models see (`observation`),
and the conversions between ROS messages and those vectors (`conversions`).

Nodes take every name and type from here and nowhere else. `observation` is plain numpy, so
in-process experiments use exactly the same channel layout as the ROS path.
"""
