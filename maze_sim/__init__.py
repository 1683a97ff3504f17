"""The T-maze worlds of the paper, free of ROS: geometry, the pymunk world (Exp. 2, 3), the
discrete maze (Exp. 1) and the scripted teacher. The simulator node lives in `sim_node`."""
