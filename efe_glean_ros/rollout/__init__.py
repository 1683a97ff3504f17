"""Running trials: in-process (world + agent + controller in one loop) or through the whole
ROS 2 stack, and collecting training sets with the teacher.

    inprocess.py      one trial in-process, stepping the world like the simulator node
    bag.py            an in-process trial recorded as a bag, as the recorder would write it
    ros_stack.py      one trial through the real nodes (subprocesses over DDS)
    trial_command.py  `efe-glean trial`
    collect.py        `efe-glean collect`: training sets from the simulator and the teacher
    world_options.py  the world's command-line options (contact, colour sensing)
"""
