# Motion profile "rail": a linear unit or gantry (the paper's bench). The carriage cruises at
# a constant speed between its acceleration pulses and stays on one line: the velocity is held
# between pulses (cruise), pulses off the learnt line are projected onto it, and a stop is told
# from a cruise by the speed test. The accelerometer levels only at rest (a pulse of 1 m/s^2
# would tilt the estimate by 6 degrees), and a plain rest needs 10 s (a cruise looks like one):
# a cruise longer than that is taken for a rest and the log says so; raise stationary_timeout
# above the longest move.
# The attitude is the complementary filter's, not VQF's: a carriage on a rail does not turn, so
# the gyro alone carries the attitude through a move and the zero-rate update holds the
# heading (simulated bench: 1.95 % mean step error against 13.6 % with VQF, whose rests need
# 1.5 s and whose accelerometer correction runs through the pulses). The bench's pauses last
# 0.5 s: a rest of 0.4 s (the gyro and accelerometer still, gravity not turning) is learnt.
estimator:
  ros__parameters:
    motion_profile: "rail"
    filter_type: "complementary"
    motion_model: "cruise"
    rail_constraint: true
    zupt_velocity_threshold: 0.025
    stationary_timeout: 10.0
    moving_accel_time_constant: 0.0
    zero_rate_update: true
    bias_rest_time: 0.4
    stationary_gyro_threshold: 0.05
