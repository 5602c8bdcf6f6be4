# Motion profile "oscillating": continuous motion about a fixed centre.
estimator:
  ros__parameters:
    motion_profile: "oscillating"
    motion_model: "free"
    zupt_velocity_threshold: 0.0
