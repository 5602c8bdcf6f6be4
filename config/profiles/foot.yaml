# Motion profile "foot": a sensor on a shoe, walking, running or climbing stairs.
estimator:
  ros__parameters:
    motion_profile: "foot"
    motion_model: "free"
    zupt_velocity_threshold: 0.0
    stationary_acc_threshold: 0.5
    stationary_gyro_threshold: 0.5
    stationary_min_duration: 0.05
    accel_bias_estimation: false
    gyro_bias_estimation: false
