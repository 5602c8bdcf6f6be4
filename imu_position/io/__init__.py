"""Byte sources (serial port, .BIN file) and log loading into ImuLog arrays. ROS-free."""
