"""ROS-free parts of the x-IMU driver node: parameters (config), the device-clock to
host-clock mapper (clock), replay timing (replay), reconnect backoff (backoff), live
record handling (stream), the serial read loop (serial_loop) and the diagnostic counters
(status)."""
