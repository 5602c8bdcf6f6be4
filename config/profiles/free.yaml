# Motion profile "free": hand-held or on a robot, any motion.
estimator:
  ros__parameters:
    motion_profile: "free"
    motion_model: "free"
    zupt_velocity_threshold: 0.0
