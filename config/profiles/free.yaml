# Motion profile "free": hand-held or on a robot, any motion. Orientation first (the
# accelerometer levels whenever it agrees with the attitude, the gyro bias is learnt where the
# rate is truly quiet); position by zero-velocity updates where rests exist, dead reckoning with
# a growing covariance where not (no warning: motion without rests is expected here).
estimator:
  ros__parameters:
    motion_profile: "free"
    max_time_without_rest: 0.0
