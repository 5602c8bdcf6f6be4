# Motion profile "foot": a sensor on a shoe, walking, running or climbing stairs. Every stance
# (the foot flat on the ground for a few tenths of a second, never as still as a bench) is a
# zero-velocity update; each stride's drift is removed at the next stance, and a stride that
# rises or falls less than level_stride_height is taken as level (a stair step is 15-20 cm).
# No levelling filter: between stances the gyro carries the attitude through fast rotations,
# whose scale errors it would take for accelerometer bias. The attitude is the complementary
# filter's, levelled at every stance, not VQF's, whose 3 s accelerometer low-pass lets the tilt
# error of a fast swing outlive the stance (simulated walks: end error 0.17 m against 1.02 m,
# stairs height 0.04 m against 0.09 m; the real straightLine walk is the same with either).
# The gyro bias is learnt at every stance of 0.3 s where gravity does not turn in the sensor
# frame: a stance that rolls is not a rest (simulated walks: 0.07 m end error with it, 0.40 m
# when only rests of 1.5 s count).
estimator:
  ros__parameters:
    motion_profile: "foot"
    filter_type: "complementary"
    stationary_acc_threshold: 0.5
    stationary_gyro_threshold: 0.5
    stationary_min_duration: 0.05
    accel_bias_estimation: false
    level_stride_height: 0.08
    bias_rest_time: 0.3
