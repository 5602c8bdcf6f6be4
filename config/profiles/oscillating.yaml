# Motion profile "oscillating": continuous motion about a fixed centre (vibration, a pendulum, a
# shaker, a hand waving). Position by a causal high-pass chain (velocity and position high-passed
# at highpass_hz; motion slower than about 5x that is lost), which needs no rest. Over whole
# periods the linear acceleration averages out, so the accelerometer levels through the motion
# (slowly, without rejecting the oscillation's own accelerations). No zero velocity while
# turning: an oscillation turns while it moves (simulated ±5 cm: 1.8 cm RMS with it, 1.2 without).
estimator:
  ros__parameters:
    motion_profile: "oscillating"
    motion_model: "highpass"
    highpass_hz: 0.2
    moving_accel_time_constant: 5.0
    accel_rejection_angle: 180.0
    accel_rejection: 1.0
    max_time_without_rest: 0.0
    zupt_turning_mag_threshold: 0.0
