"""imu_position: x-IMU orientation and position.

Layout (ROS-free unless noted):
  protocol/     x-IMU and x-IMU3 byte protocols, x-io CSV export format
  io/           byte sources (serial, .BIN) and log loading into ImuLog arrays
  calibration/  magnetometer ellipsoid fit, gyro bias, accelerometer six-position
  estimation/   orientation filters, conditioning, stationary detection, position
  simulation/   the paper's linear-unit bench and an x-IMU sensor model
  bag/          rosbag2 (MCAP) reading and writing without rosbag2
  nodes/        the three ROS 2 nodes (rclpy): driver, calibrator, estimator
  cli/          the `imu-position` command line
"""
__version__ = '0.1.0'
