"""The `estimator` node's ROS-free part (the node, imu_position.nodes.estimator, converts
messages and publishes; the numbers come from imu_position.fusion).

config   the node's own parameters (not the fusion core's)
stream   input: stamps to pipeline times, repeated and missed stamps, magnetometer pairing,
         the core's log lines forwarded to another logger
outputs  the position covariance model, path corrections, velocity in the sensor frame,
         which outputs have subscribers
cdr      imu/data, pose and odom packed as serialised CDR bytes (publish(bytes))
health   whether the estimate can be trusted now (the /diagnostics level and reasons)
"""
