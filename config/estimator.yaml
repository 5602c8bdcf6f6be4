# Parameters of the estimator node and of `imu-position process --params`.
# Core keys first (imu_position/fusion/config.py; test/test_fusion_config.py
# checks they agree): the paper's values for alpha, deadband, lowpass_hz and g.
# Node-only keys (frames, TF, path length, constant_dt, topics) follow below them.
estimator:
  ros__parameters:
    # --- fusion core
    # how the per-sample chain (fusion/kernel/) runs: compiled (numba; the first start after an
    # install or a kernel change compiles it into numba's cache, about two minutes, and says so),
    # python (the same functions interpreted by CPython, about 100x slower: installs without
    # numba, or NUMBA_DISABLE_JIT=1), or auto (compiled when numba imports with JIT on, else
    # python; logged). Both give the same numbers. Start-up only one of auto, compiled, python
    # (start-up only)
    engine: "auto"
    # preset for one kind of motion (config/profiles/NAME.yaml; values given explicitly override
    # it): rail (a linear unit or gantry: the paper's bench), foot (a sensor on a shoe),
    # oscillating (continuous motion about a fixed centre), free (hand-held or on a robot); empty:
    # the general defaults, which expect a rest now and then. Start-up only one of , rail, foot,
    # oscillating, free (start-up only)
    motion_profile: ""
    # reject a sample with any gyro axis beyond this (rad/s; the x-IMU's ±2000 °/s plus 10 %): a
    # reading no sensor of this range can give is a corrupt sample, never integrated. 0 = no check
    # [0, 1e+06]
    gyro_range: 38.4
    # reject a sample with any accelerometer axis beyond this (m/s²; the x-IMU's ±8 g plus 10 %).
    # 0 = no check [0, 1e+06]
    accel_range: 86.3
    # world frame of the outputs: enu (REP 103) or ned one of enu, ned
    world_frame: "enu"
    # orientation filter: vqf (Laidig and Seel's VQF, the vqf package: the accelerometer low-
    # passed in an almost inertial frame, gyro bias estimated in motion and at true rests,
    # magnetic disturbances rejected; best on the BROAD benchmark), complementary (the paper, on
    # quaternions), mahony or madgwick one of vqf, complementary, mahony, madgwick
    filter_type: "vqf"
    # vqf: time constant (s) of the accelerometer's low-pass in the almost inertial frame: linear
    # accelerations shorter than this barely tilt the estimate; longer ones are taken for gravity,
    # and a shorter one carries less of the gyro's error out of a fast rotation (2 s fits a sensor
    # turned about itself with little linear acceleration: docs/estimator.md) [0.01, 10000]
    vqf_tau_acc: 3.0
    # vqf: time constant (s) of the heading correction by the magnetometer (use_magnetometer)
    # [0.01, 10000]
    vqf_tau_mag: 9.0
    # vqf: also estimate the gyro bias while moving, from the inclination corrections (its
    # horizontal part only)
    vqf_motion_bias: true
    # a rest must hold this long (s) before its gyro mean is learnt as bias
    # (gyro_bias_estimation); the rest test averages over a third of it [0.05, 10000]
    bias_rest_time: 1.5
    # at a rest the gyro stays within this (rad/s rms, 2 deg/s) of its low-pass [0, 10]
    bias_rest_gyro_threshold: 0.0349
    # at a rest the accelerometer stays within this (m/s^2 rms) of its low-pass [0, 100]
    bias_rest_accel_threshold: 0.5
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
    # vqf with use_magnetometer: once the live check finds the readings on a sphere off zero (a
    # hard iron: an uncalibrated magnetometer, a magnet that moves with it), take its centre off
    # the readings the heading uses, from the next reading on, and say so; false: only say so.
    # Never acts on a calibrated magnetometer (the check finds nothing)
    mag_hard_iron_correction: true
    # ignore the accelerometer for tilt when | |a| - g | exceeds this fraction of g [0, 10]
    accel_rejection: 0.1
    # weight of the accelerometer tilt correction while moving (1 = the paper, every sample; 0 =
    # only when stationary) [0, 1]
    moving_accel_weight: 0.0
    # while moving, the accelerometer corrects the tilt with this time constant (s) on the samples
    # it can be trusted on (see accel_rejection_angle), so the tilt stays bounded when no rest is
    # found, as Fusion does. 0 = off (only moving_accel_weight) [0, 1e+06]
    moving_accel_time_constant: 2.0
    # while moving, a sample whose gravity direction is more than this (deg) off the estimate's is
    # not used for the tilt (linear acceleration) [0, 180]
    accel_rejection_angle: 15.0
    # after this long (s) with every moving sample rejected, the accelerometer is used again
    # whatever the angle (the estimate itself may be what is off); counted in accel_recoveries [0,
    # 1e+06]
    accel_recovery_time: 5.0
    # with use_magnetometer: ignore a reading whose magnitude is off the calibrated field by more
    # than this fraction (a nearby magnet, iron, a saturated sensor) [0, 10]
    mag_rejection: 0.15
    # with use_magnetometer: ignore a reading whose dip (angle to gravity) is off the reference by
    # more than this (deg) [0, 180]
    mag_dip_rejection: 10.0
    # after this long (s) with every plausible reading rejected, take the present field as the new
    # reference (the environment changed); counted in mag_recoveries [0, 1e+06]
    mag_recovery_time: 10.0
    # time constant (s) of the heading correction by the magnetometer (use_magnetometer): slower
    # than the tilt's, so the magnetometer's noise and short disturbances barely turn the heading
    # while the gyro carries it; 0 = as fast as the accelerometer corrects the tilt (the paper's
    # alpha) [0, 1e+06]
    mag_time_constant: 10.0
    # the calibrated field's magnitude (T); 0 = the mean at the alignment. Readings outside 15-100
    # µT (the Earth's field is 25-65 µT) are never used [0, 1]
    mag_field_strength: 0.0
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
    # learn the gyro bias at true rests (bias_rest_time of the gyro and accelerometer still and
    # gravity not turning; every filter)
    gyro_bias_estimation: true
    # the largest gyro bias the first rest teaches on its own (rad/s on any axis; 1.5 deg/s, three
    # times VQF's prior sigma): a steady rate beyond it is more likely a slow turn about the
    # vertical (6D cannot tell one from a bias) than a calibrated gyro's bias, so it is learnt
    # only if the magnetometer in the log shows the rest still (gravity and the field not turning,
    # calibrated or not) or vqf's estimate in motion agrees, and otherwise said. An uncalibrated
    # gyro without a magnetometer: calibrate it, or raise this (vqf then clips its own estimate
    # here, not at its 2 deg/s) [0.001, 10]
    gyro_bias_limit: 0.0262
    # after 0.5 s of a quiet angular rate (rms below 1.1 deg/s) do not integrate the gyro at all,
    # so its residual bias cannot turn the estimate; the held-back rate is applied when a turn
    # starts
    zero_rate_update: false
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
    # detector: max rms angular rate over the window (rad/s); the gyro bias is learnt only below
    # it [0, 100]
    stationary_gyro_threshold: 0.03
    # vqf: a sensor turned in place by hand has zero velocity too: while it turns (rate above
    # stationary_gyro_threshold), the magnitude of its specific force low-passed at 5 Hz within
    # this of g (m/s^2; 1.0 is 0.1 g: centripetal and tangential accelerations, or a move, change
    # it) counts as zero velocity (x-io's and Skog's magnitude test), not as a rest for the
    # accelerometer mean. A vehicle turning at a steady speed reads the same: 0 turns it off. Only
    # with vqf (the rail and foot profiles use the complementary filter) [0, 100]
    zupt_turning_mag_threshold: 1.0
    # detector: quiet this long (s) before stationary is declared [0, 100]
    stationary_min_duration: 0.15
    # detector: stationary needs the speed gained in acceleration pulses below this (m/s), or
    # below zupt_speed_ratio times the highest such speed of this motion; this tells a pause from
    # a cruise. 0 = no test [0, 100]
    zupt_velocity_threshold: 0.0
    # detector: see zupt_velocity_threshold (a stop pulse removes most of the speed; drift adds
    # about equally to both sides) [0, 1]
    zupt_speed_ratio: 0.5
    # keep averaging the at-rest accelerometer mean across a motion when the sensor turned less
    # than this (deg) in between [0, 180]
    rest_memory_angle: 2.0
    # detector: a plain rest keeps the accelerometer within this rms (m/s², over the window, all
    # axes) of its mean; about twice the x-IMU's noise [0, 100]
    stationary_acc_spread: 0.4
    # detector: a plain rest this long (s) is stationary whatever the speed estimate and the
    # attitude: rate quiet, accelerometer steady (stationary_acc_spread) and |a| at its rest
    # value. The cruise model needs it long (a cruise looks like a rest); 0 = never [0, 1e+06]
    stationary_timeout: 1.5
    # zero the velocity while stationary
    zupt: true
    # when a motion ends, remove its residual velocity over the segment and correct the segment
    # positions
    drift_correction: true
    # free: integrate every sample, zero velocity at rest; cruise: where the acceleration is
    # inside the deadband hold the velocity (a linear unit or gantry cruises between pulses);
    # highpass: position by a causal high-pass chain (velocity and position high-passed at
    # highpass_hz), for motion about a fixed centre one of free, cruise, highpass
    motion_model: "free"
    # motion_model highpass: cutoff (Hz) of the second-order Butterworth high-passes of velocity
    # and position; motion slower than about 5x this is lost [0.001, 1000]
    highpass_hz: 0.2
    # when a motion ends, a height change smaller than this (m) is taken as drift and removed over
    # the motion (a foot's stride on the level); a larger one (a stair) is kept. 0 = off [0, 100]
    level_stride_height: 0.0
    # a motion longer than this (s) without a rest is not drift-corrected at its end (logged): a
    # linear correction does not fit dead reckoning that long, and its history is not kept [1,
    # 100000]
    max_correction_time: 120.0
    # cruise model: once the pulses agree on a line (a linear unit), keep only the component along
    # it of a pulse within 20 deg of it
    rail_constraint: true
    # cruise model: a pulse whose largest velocity change stays below this (m/s) is noise or drift
    # crossing the deadband and is undone [0, 100]
    cruise_min_pulse: 0.02
    # warn (log and diagnostics) after this long (s) in motion without a rest: position is then
    # dead reckoning. 0 = never (motion without rests is expected) [0, 1e+06]
    max_time_without_rest: 30.0
    # warn when the position is further than this (m) from the start [0, 1e+09]
    max_plausible_distance: 1000.0
    # a step longer than this many nominal sample periods is a gap (counted; integrated with the
    # nominal period) [1.5, 1e+06]
    gap_factor: 5.0
    # a gap longer than this (s) re-aligns the orientation and zeroes the velocity [0, 1e+06]
    realign_gap: 1.0
    # --- node only (imu_position/estimator/config.py; test/test_estimator_node_config.py
    # checks they agree; the offline command line ignores them)
    # frame of odom and of the TF to the sensor (REP 105 odom: continuous, corrections never
    # jump it): the world frame the position is integrated in
    world_frame_id: "odom"
    # frame of pose and path, the corrected estimate (REP 105 map: it jumps at a correction);
    # with publish_tf also map_frame_id -> world_frame_id, the corrections' sum
    map_frame_id: "map"
    # sensor frame (odom child_frame_id, TF child); empty = the Imu message's frame_id
    # ('imu_link' when that is empty too)
    child_frame_id: ""
    # broadcast world_frame_id -> child (continuous) and map_frame_id -> world_frame_id (the
    # corrections) on /tf (needs tf2_ros; else one warning)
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
    # executor of the console script: auto (events, or single_threaded in a process that
    # drives a live device: rclpy 7.1.6's EventsExecutor has no guard conditions), events
    # (a third to a half of the CPU per message of single_threaded) or single_threaded
    # (start-up only)
    executor: "auto"
