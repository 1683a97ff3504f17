"""What the agent and the teacher decide, and how the disc follows it: ROS-free.

    decision.py        one step's decision (waypoint, policy, status) shared by every path
    law.py             the proportional controller that turns a waypoint into a velocity
    teacher_policy.py  the scripted teacher as an agent (the demonstrator of the training sets)
"""
