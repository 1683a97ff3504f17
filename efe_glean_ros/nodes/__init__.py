"""ROS 2 adapters: each module holds one node class and its `main()`. They translate messages
into calls on the ROS-free cores and back; no science lives here."""
