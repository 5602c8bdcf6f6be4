# Parameters of the estimator node and of `imu-position process --params`.
# Core keys first (imu_position/estimation/config.py; test/test_estimation_config.py
# checks they agree): the paper's values for alpha, deadband, lowpass_hz and g.
# Node-only keys (frames, TF, path length, constant_dt, topics) follow below them.
estimator:
  ros__parameters:
    # --- estimation core
    # how the per-sample chain (estimation/kernel/) runs: compiled (numba; the first start after
    # an install or a kernel change compiles it into numba's cache, about two minutes, and says
    # so), python (the same functions interpreted by CPython, about 100x slower: installs
    # without numba, or NUMBA_DISABLE_JIT=1), or auto (compiled when numba imports with JIT on,
    # else python; logged). Both give the same numbers. Start-up only one of auto, compiled,
    # python
    engine: "auto"
    # world frame of the outputs: enu (REP 103) or ned one of enu, ned
    world_frame: "enu"
    # orientation filter: complementary (the paper, on quaternions), mahony or madgwick one of
    # complementary, mahony, madgwick
    filter_type: "complementary"
    # complementary filter weight of the gyro path per sample (the paper: 0.98); used when
    # time_constant is 0 [0, 1]
    alpha: 0.98
    # complementary filter time constant in s; > 0 overrides alpha with alpha = tau / (tau + dt),
    # so it does not depend on the rate [0, 1000]
    time_constant: 0.0
    # Mahony proportional gain (rad/s per unit error) [0, 100]
    mahony_kp: 1.0
    # Mahony integral gain [0, 100]
    mahony_ki: 0.0
    # Madgwick gradient step (rad/s) [0, 100]
    madgwick_beta: 0.1
    # correct heading with the magnetometer (needs a calibrated field); off: heading starts at yaw
    # 0 and follows the gyro
    use_magnetometer: false
    # ignore the accelerometer for tilt when | |a| - g | exceeds this fraction of g [0, 10]
    accel_rejection: 0.1
    # weight of the accelerometer tilt correction while moving (1 = the paper, every sample; 0 =
    # only when stationary) [0, 1]
    moving_accel_weight: 0.0
    # level at rest with a small Kalman filter that also estimates the accelerometer bias, which
    # becomes observable when the sensor turns between rests; false: level on the at-rest mean
    # (the bias stays in the tilt)
    accel_bias_estimation: true
    # accelerometer bias expected before any turn, 1 sigma per axis (m/s^2) [0, 10]
    accel_bias_prior: 0.2
    # accelerometer errors a bias cannot describe (scale, cross-axis): how much the apparent bias
    # may change per radian that gravity moves in the sensor frame, 1 sigma per axis (m/s^2/rad)
    # [0, 10]
    accel_model_error: 0.1
    # estimate the gyro bias while stationary
    gyro_bias_estimation: true
    # also average the gyro bias while moving without turning (rms angular rate below 1.1 deg/s
    # for 0.5 s)
    gyro_bias_while_moving: true
    # after 0.5 s of a quiet angular rate (rms below 1.1 deg/s) do not integrate the gyro at all,
    # so its residual bias cannot turn the estimate; the held-back rate is applied when a turn
    # starts
    zero_rate_update: true
    # averaging horizon of the gyro bias (s of stationary data) [0.01, 1e+06]
    gyro_bias_time_constant: 3.0
    # gravity removed from the world-frame acceleration (m/s^2) [1, 20]
    g: 9.80665
    # estimate the world-frame acceleration offset (accelerometer bias, tilt leakage) while
    # stationary and remove it in motion
    acc_offset_estimation: true
    # averaging horizon (s) of the at-rest accelerometer mean that gives the tilt reference and
    # that offset [0.01, 1e+06]
    acc_offset_time_constant: 10.0
    # initial (and re-)alignment: average this long (s), assumed at rest, for the first attitude,
    # gyro bias and offset [0, 100]
    alignment_time: 0.25
    # acceleration (m/s^2) below which it counts as zero: cruise model: on the detector-window
    # mean |a| (velocity held below it); free model and paper mode: on each sample and axis, as in
    # the paper [0, 100]
    deadband: 0.1
    # causal Butterworth low-pass cutoff (Hz; 0 = off) of the published acceleration (and of the
    # integrated one if integrate_filtered) [0, 10000]
    lowpass_hz: 1.0
    # order of that low-pass [1, 8]
    lowpass_order: 2
    # integrate the low-passed acceleration (the paper); false integrates the deadbanded one,
    # because the causal low-pass delays the signal and the zero-velocity update would cut its
    # tail
    integrate_filtered: false
    # detector window (s) [0.001, 100]
    stationary_window: 0.1
    # detector: max |window mean linear acceleration| (m/s^2) [0, 100]
    stationary_acc_threshold: 0.15
    # detector: max rms angular rate over the window (rad/s) [0, 100]
    stationary_gyro_threshold: 0.05
    # detector: quiet this long (s) before stationary is declared [0, 100]
    stationary_min_duration: 0.15
    # detector: stationary needs the speed gained in acceleration pulses below this (m/s), or
    # below zupt_speed_ratio times the highest such speed of this motion; this tells a pause from
    # a cruise. 0 = no test [0, 100]
    zupt_velocity_threshold: 0.025
    # detector: see zupt_velocity_threshold (a stop pulse removes most of the speed; drift adds
    # about equally to both sides) [0, 1]
    zupt_speed_ratio: 0.5
    # keep averaging the at-rest accelerometer mean across a motion when the sensor turned less
    # than this (deg) in between [0, 180]
    rest_memory_angle: 2.0
    # detector: quiet this long (s) counts as stationary whatever the speed estimate; 0 = never
    # [0, 1e+06]
    stationary_timeout: 10.0
    # zero the velocity while stationary
    zupt: true
    # when a motion ends, remove its residual velocity over the segment and correct the segment
    # positions
    drift_correction: true
    # cruise: where the acceleration is inside the deadband hold the velocity (a linear unit or
    # gantry cruises between pulses); free: integrate every sample one of free, cruise
    motion_model: "cruise"
    # cruise model: once the pulses agree on a line (a linear unit), keep only the component along
    # it of a pulse within 20 deg of it
    rail_constraint: true
    # cruise model: a pulse whose largest velocity change stays below this (m/s) is noise or drift
    # crossing the deadband and is undone [0, 100]
    cruise_min_pulse: 0.02
    # a step longer than this many nominal sample periods is a gap (counted; integrated with the
    # nominal period) [1.5, 1e+06]
    gap_factor: 5.0
    # a gap longer than this (s) re-aligns the orientation and zeroes the velocity [0, 1e+06]
    realign_gap: 1.0
    # --- node only (imu_position/estimator/config.py; test/test_estimator_node_config.py
    # checks they agree; the offline command line ignores them)
    # frame of pose, odom and path: the fixed world frame
    world_frame_id: "odom"
    # sensor frame (odom child_frame_id, TF child); empty = the Imu message's frame_id
    # ('imu_link' when that is empty too)
    child_frame_id: ""
    # broadcast world_frame_id -> child frame on /tf (needs tf2_ros; else one warning)
    publish_tf: false
    # most poses kept in the published path [1, 1e+06]
    path_max_length: 5000
    # keep every N-th estimate in the path [1, 100000]
    path_stride: 8
    # s between routine path republications (also at once after each correction); 0 = only
    # on corrections [0, 3600]
    path_publish_period: 1.0
    # sample period (s) used when an Imu header stamp is zero; 0 = infer from earlier stamps,
    # else from arrival times [0, 10]
    constant_dt: 0.0
    # a stamp this many s away from the previous one (either way) is a time jump, counted
    # once (time_jumps), not as missed samples [0.01, 1e+06]
    max_stamp_jump: 5.0
    # s between /diagnostics messages [0.05, 3600]
    diagnostics_period: 1.0
    # diagnostics turn WARN after this many s without imu/data_raw [0, 3600]
    input_timeout: 1.0
    # history depth of the imu/data_raw and imu/mag subscriptions (best effort); start-up
    # only [1, 100000]
    input_queue_depth: 50
    # executor of the console script: events (EventsExecutor, about half the CPU per
    # message) or single_threaded (read-only)
    executor: "events"
