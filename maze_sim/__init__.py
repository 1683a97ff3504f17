"""The T-maze worlds of the paper, free of ROS: geometry, the pymunk world (Exp. 2, 3: its
settings `world_params`, its walls and disc `world_space`, the trial `world`), the discrete
maze (Exp. 1) and the scripted teacher. Its simulator node is `efe_glean_ros.nodes.sim_node`."""
