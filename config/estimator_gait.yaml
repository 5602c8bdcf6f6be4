# Estimator core overrides for a FOOT-MOUNTED sensor (walking), e.g. the x-io log
# test/data/ximu/straightLine.BIN. Use as a second params file, or with
#   imu-position process LOG -o OUT.csv --params config/estimator_gait.yaml
# Stance phases are short and never as still as a bench, the foot rotates a lot, and a stride
# is not a cruise: integrate freely, zero the velocity at every stance, no speed test.
# Measured on straightLine.BIN: 14 stance-to-stance corrections, 68 % of samples stationary,
# final position (18.5, 2.4, -0.7) m. Not scored against truth (the log has none).
estimator:
  ros__parameters:
    motion_model: "free"
    zupt_velocity_threshold: 0.0
    stationary_acc_threshold: 0.5
    stationary_gyro_threshold: 0.5
    stationary_min_duration: 0.05
