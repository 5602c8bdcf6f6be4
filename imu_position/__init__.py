"""imu_position: x-IMU orientation and position.

Layout (ROS-free unless noted):
  protocol/     x-IMU and x-IMU3 byte protocols, x-io CSV export format
  io/           byte sources (serial, .BIN) and log loading into ImuLog arrays
  calibration/  magnetometer ellipsoid fit, gyro bias, accelerometer six-position
  fusion/       attitude and position from the samples: PositionPipeline, run_batch, the
                VQF attitude engine, paper mode; kernel/ holds the per-sample chain (numba,
                one module per concern)
  estimator/    the estimator node's ROS-free part (stamps, covariances, path corrections)
  driver/       the driver node's ROS-free part (clock mapping, replay, the serial loop)
  quaternion.py quaternion helpers on tuples and arrays
  simulation/   the paper's linear-unit bench and an x-IMU sensor model
  bag/          rosbag2 (MCAP) reading and writing without rosbag2
  nodes/        the three ROS 2 nodes (rclpy): driver, calibrator, estimator
  cli/          the `imu-position` command line
"""
__version__ = '0.1.0'
