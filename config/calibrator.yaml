# Parameters of the calibrator node (defaults). Mirrors imu_position/calibration/config.py;
# test/test_calibration_file.py checks that they agree.
# The calibration values below are the identity; a calibration file written by
# ~/fit_and_save or `imu-position calibrate` has the same keys and overrides them
# (as calibration_file, or as a second --params-file).
calibrator:
  ros__parameters:
    # --- node
    # calibration YAML loaded at start-up (missing = identity) and written by ~/fit_and_save
    calibration_file: "~/.ros/imu_position/calibration.yaml"
    # local magnetic field magnitude (T) = radius of the calibrated sphere; 0 = mean radius [0, 0.001]
    field_magnitude: 0.0
    # share of field directions a collection must cover to be fitted [0, 1]
    min_coverage: 0.3
    # refuse fits whose scaled Jacobian's condition number is above this (poorly determined) [1, 1e+09]
    max_condition_number: 30.0
    # magnetometer readings a collection needs to be fitted [10, 1e+07]
    min_points: 100
    # readings kept per stream while collecting (memory bound) [100, 1e+07]
    max_points: 200000
    # seconds between coverage reports while collecting [0.1, 60]
    coverage_period: 2.0
    # period of /diagnostics (s) [0.05, 3600]
    diagnostics_period: 1.0
    # subscribe to imu/data_raw and imu/mag only once imu/calibrated/data_raw and
    # imu/calibrated/mag have each matched this many subscriptions (0: at once): a replay's
    # driver, which waits for this node's matched subscription, then waits for the whole
    # chain [0, 1000] (start-up only)
    wait_for_subscribers: 0
    # subscribe anyway after this many seconds of waiting [0, 86400] (start-up only)
    wait_for_subscribers_timeout: 10.0
    # executor of the console script: auto (events, or single_threaded in a process that
    # drives a live device: rclpy 7.1.6's EventsExecutor has no guard conditions), events
    # (a third to a half of the CPU per message of single_threaded) or single_threaded
    # (start-up only)
    executor: "auto"
    # --- calibration (identity)
    # UTC date and time of the fit (ISO 8601), empty for identity
    calibration_date: ""
    # whether mag_offset/mag_soft_iron come from a fit
    mag_calibrated: false
    # magnetometer hard-iron offset b (T), m_cal = A (m - b)
    mag_offset: [0.0, 0.0, 0.0]
    # magnetometer soft-iron matrix A, 3x3 row-major, symmetric
    mag_soft_iron: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    # radius of the calibrated sphere (T), 0 = unknown [0, 0.01]
    mag_field_magnitude: 0.0
    # fit quality: RMS radial residual relative to the radius [0, inf]
    mag_residual_rms: 0.0
    # fit quality: share of field directions sampled (0..1) [0, 1]
    mag_coverage: 0.0
    # fit quality: condition number of the fit's scaled Jacobian [0, inf]
    mag_condition_number: 0.0
    # whether gyro_bias comes from a stationary window
    gyro_calibrated: false
    # gyroscope bias (rad/s), w_cal = w - bias
    gyro_bias: [0.0, 0.0, 0.0]
    # gyro noise (rad/s) in the stationary window used [0, inf]
    gyro_noise_rms: 0.0
    # whether accel_matrix/accel_bias come from a six-orientation fit
    accel_calibrated: false
    # accelerometer bias b (m/s^2), a_cal = M (a - b)
    accel_bias: [0.0, 0.0, 0.0]
    # accelerometer scale/misalignment M, 3x3 row-major
    accel_matrix: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    # fit quality: RMS of |a| - g (m/s^2) over stationary windows [0, inf]
    accel_residual_rms: 0.0
