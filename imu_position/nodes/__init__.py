"""ROS 2 nodes. Thin: declare parameters, convert messages, publish. All maths lives in the ROS-free core."""
