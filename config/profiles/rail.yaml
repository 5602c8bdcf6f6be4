# Motion profile "rail": a linear unit or gantry (the paper's bench). The carriage cruises at
# a constant speed between its acceleration pulses and stays on one line: the velocity is held
# between pulses (cruise), pulses off the learnt line are projected onto it, and a stop is told
# from a cruise by the speed test. The accelerometer levels only at rest (a pulse of 1 m/s^2
# would tilt the estimate by 6 degrees), and a plain rest needs 10 s (a cruise looks like one).
estimator:
  ros__parameters:
    motion_profile: "rail"
    motion_model: "cruise"
    rail_constraint: true
    zupt_velocity_threshold: 0.025
    stationary_timeout: 10.0
    moving_accel_time_constant: 0.0
    zero_rate_update: true
    stationary_gyro_threshold: 0.05
