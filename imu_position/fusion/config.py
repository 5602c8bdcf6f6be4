"""Every parameter of the fusion core, once, as ParameterSpecs.

Defaults: the paper's values where the paper gives one (α = 0.98, deadband
0.1 m/s², 1 Hz low-pass, g), and for the rest the values that the accuracy
benchmark supports (see docs/estimator.md for the reasons). The node declares
these with their descriptions and ranges; config/estimator.yaml mirrors them.
"""
from __future__ import annotations

from typing import Optional

from imu_position.fusion.kernel.choices import (FILTER_TYPES, MOTION_MODELS, MOTION_PROFILES,
                                                WORLD_FRAMES)
from imu_position.parameters import ParameterSpec
from imu_position.units import STANDARD_GRAVITY

ENGINES = ('auto', 'compiled', 'python')

ESTIMATOR_PARAMETERS: tuple[ParameterSpec, ...] = (
    # --- engine ---
    ParameterSpec('engine', 'auto', 'how the per-sample chain (fusion/kernel/) runs: compiled '
                  '(numba; the first start after an install or a kernel change compiles it into '
                  'numba\'s cache, about two minutes, and says so), python (the same functions '
                  'interpreted by CPython, about 100x slower: installs without numba, or '
                  'NUMBA_DISABLE_JIT=1), or auto (compiled when numba imports with JIT on, else '
                  'python; logged). Both give the same numbers. Start-up only',
                  choices=ENGINES, read_only=True),
    ParameterSpec('motion_profile', '', 'preset for one kind of motion (config/profiles/NAME.yaml; '
                  'values given explicitly override it): rail (a linear unit or gantry: the '
                  'paper\'s bench), foot (a sensor on a shoe), oscillating (continuous motion about '
                  'a fixed centre), free (hand-held or on a robot); empty: the general defaults, '
                  'which expect a rest now and then. Start-up only',
                  choices=MOTION_PROFILES, read_only=True),
    # --- input checks ---
    ParameterSpec('gyro_range', 38.4, 'reject a sample with any gyro axis beyond this (rad/s; the '
                  'x-IMU\'s ±2000 °/s plus 10 %): a reading no sensor of this range can give is a '
                  'corrupt sample, never integrated. 0 = no check', min=0.0, max=1.0e6),
    ParameterSpec('accel_range', 86.3, 'reject a sample with any accelerometer axis beyond this '
                  '(m/s²; the x-IMU\'s ±8 g plus 10 %). 0 = no check', min=0.0, max=1.0e6),
    # --- orientation ---
    ParameterSpec('world_frame', 'enu', 'world frame of the outputs: enu (REP 103) or ned',
                  choices=WORLD_FRAMES),
    ParameterSpec('filter_type', 'vqf',
                  'orientation filter: vqf (Laidig and Seel\'s VQF, the vqf package: the '
                  'accelerometer low-passed in an almost inertial frame, gyro bias estimated in '
                  'motion and at true rests, magnetic disturbances rejected; best on the BROAD '
                  'benchmark), complementary (the paper, on quaternions), mahony or madgwick',
                  choices=FILTER_TYPES),
    ParameterSpec('vqf_tau_acc', 3.0, 'vqf: time constant (s) of the accelerometer\'s low-pass '
                  'in the almost inertial frame: linear accelerations shorter than this barely '
                  'tilt the estimate; longer ones are taken for gravity, and a shorter one '
                  'carries less of the gyro\'s error out of a fast rotation (2 s fits a sensor '
                  'turned about itself with little linear acceleration: docs/estimator.md)',
                  min=0.01, max=1.0e4),
    ParameterSpec('vqf_tau_mag', 9.0, 'vqf: time constant (s) of the heading correction by the '
                  'magnetometer (use_magnetometer)', min=0.01, max=1.0e4),
    ParameterSpec('vqf_motion_bias', True, 'vqf: also estimate the gyro bias while moving, from '
                  'the inclination corrections (its horizontal part only)'),
    ParameterSpec('bias_rest_time', 1.5, 'a rest must hold this long (s) before its gyro mean is '
                  'learnt as bias (gyro_bias_estimation); the rest test averages over a third of '
                  'it', min=0.05, max=1.0e4),
    ParameterSpec('bias_rest_gyro_threshold', 0.0349, 'at a rest the gyro stays within this '
                  '(rad/s rms, 2 deg/s) of its low-pass', min=0.0, max=10.0),
    ParameterSpec('bias_rest_accel_threshold', 0.5, 'at a rest the accelerometer stays within '
                  'this (m/s^2 rms) of its low-pass', min=0.0, max=100.0),
    ParameterSpec('alpha', 0.98, 'complementary filter weight of the gyro path per sample '
                  '(the paper: 0.98); used when time_constant is 0', min=0.0, max=1.0),
    ParameterSpec('time_constant', 0.0, 'complementary filter time constant in s; > 0 overrides '
                  'alpha with alpha = tau / (tau + dt), so it does not depend on the rate',
                  min=0.0, max=1000.0),
    ParameterSpec('mahony_kp', 1.0, 'Mahony proportional gain (rad/s per unit error)',
                  min=0.0, max=100.0),
    ParameterSpec('mahony_ki', 0.0, 'Mahony integral gain', min=0.0, max=100.0),
    ParameterSpec('madgwick_beta', 0.1, 'Madgwick gradient step (rad/s)', min=0.0, max=100.0),
    ParameterSpec('use_magnetometer', False, 'correct heading with the magnetometer (needs a '
                  'calibrated field); off: heading starts at yaw 0 and follows the gyro'),
    ParameterSpec('mag_hard_iron_correction', True, 'vqf with use_magnetometer: once the live '
                  'check finds the readings on a sphere off zero (a hard iron: an uncalibrated '
                  'magnetometer, a magnet that moves with it), take its centre off the readings '
                  'the heading uses, from the next reading on, and say so; false: only say so. '
                  'Never acts on a calibrated magnetometer (the check finds nothing)'),
    ParameterSpec('accel_rejection', 0.1, 'ignore the accelerometer for tilt when | |a| - g | '
                  'exceeds this fraction of g', min=0.0, max=10.0),
    ParameterSpec('moving_accel_weight', 0.0, 'weight of the accelerometer tilt correction while '
                  'moving (1 = the paper, every sample; 0 = only when stationary)',
                  min=0.0, max=1.0),
    ParameterSpec('moving_accel_time_constant', 2.0, 'while moving, the accelerometer corrects '
                  'the tilt with this time constant (s) on the samples it can be trusted on (see '
                  'accel_rejection_angle), so the tilt stays bounded when no rest is found, as '
                  'Fusion does. 0 = off (only moving_accel_weight)', min=0.0, max=1.0e6),
    ParameterSpec('accel_rejection_angle', 15.0, 'while moving, a sample whose gravity direction '
                  'is more than this (deg) off the estimate\'s is not used for the tilt (linear '
                  'acceleration)', min=0.0, max=180.0),
    ParameterSpec('accel_recovery_time', 5.0, 'after this long (s) with every moving sample '
                  'rejected, the accelerometer is used again whatever the angle (the estimate '
                  'itself may be what is off); counted in accel_recoveries', min=0.0, max=1.0e6),
    ParameterSpec('mag_rejection', 0.15, 'with use_magnetometer: ignore a reading whose magnitude '
                  'is off the calibrated field by more than this fraction (a nearby magnet, '
                  'iron, a saturated sensor)', min=0.0, max=10.0),
    ParameterSpec('mag_dip_rejection', 10.0, 'with use_magnetometer: ignore a reading whose dip '
                  '(angle to gravity) is off the reference by more than this (deg)',
                  min=0.0, max=180.0),
    ParameterSpec('mag_recovery_time', 10.0, 'after this long (s) with every plausible reading '
                  'rejected, take the present field as the new reference (the environment '
                  'changed); counted in mag_recoveries', min=0.0, max=1.0e6),
    ParameterSpec('mag_time_constant', 10.0, 'time constant (s) of the heading correction by the '
                  'magnetometer (use_magnetometer): slower than the tilt\'s, so the '
                  'magnetometer\'s noise and short disturbances barely turn the heading while '
                  'the gyro carries it; 0 = as fast as the accelerometer corrects the tilt (the '
                  'paper\'s alpha)', min=0.0, max=1.0e6),
    ParameterSpec('mag_field_strength', 0.0, 'the calibrated field\'s magnitude (T); 0 = the '
                  'mean at the alignment. Readings outside 15-100 µT (the Earth\'s field is '
                  '25-65 µT) are never used', min=0.0, max=1.0),
    ParameterSpec('accel_bias_estimation', True, 'level at rest with a small Kalman filter that '
                  'also estimates the accelerometer bias, which becomes observable when the '
                  'sensor turns between rests; false: level on the at-rest mean (the bias stays '
                  'in the tilt)'),
    ParameterSpec('accel_bias_prior', 0.2, 'accelerometer bias expected before any turn, 1 sigma '
                  'per axis (m/s^2)', min=0.0, max=10.0),
    ParameterSpec('accel_model_error', 0.1, 'accelerometer errors a bias cannot describe (scale, '
                  'cross-axis): how much the apparent bias may change per radian that gravity '
                  'moves in the sensor frame, 1 sigma per axis (m/s^2/rad)', min=0.0, max=10.0),
    ParameterSpec('gyro_bias_estimation', True, 'learn the gyro bias at true rests (bias_rest_time '
                  'of the gyro and accelerometer still and gravity not turning; every filter)'),
    ParameterSpec('gyro_bias_limit', 0.0262, 'the largest gyro bias the first rest teaches on '
                  'its own (rad/s on any axis; 1.5 deg/s, three times VQF\'s prior sigma): a '
                  'steady rate beyond it is more likely a slow turn about the vertical (6D cannot '
                  'tell one from a bias) than a calibrated gyro\'s bias, so it is learnt only if '
                  'the magnetometer in the log shows the rest still (gravity and the field not '
                  'turning, calibrated or not) or vqf\'s estimate in motion agrees, and '
                  'otherwise said. An uncalibrated gyro without a magnetometer: calibrate it, or '
                  'raise this (vqf then clips its own estimate here, not at its 2 deg/s)',
                  min=0.001, max=10.0),
    ParameterSpec('zero_rate_update', False, 'after 0.5 s of a quiet angular rate (rms below '
                  '1.1 deg/s) do not integrate the gyro at all, so its residual bias cannot turn '
                  'the estimate; the held-back rate is applied when a turn starts'),
    ParameterSpec('g', STANDARD_GRAVITY, 'gravity removed from the world-frame acceleration (m/s^2)',
                  min=1.0, max=20.0),
    ParameterSpec('acc_offset_estimation', True, 'estimate the world-frame acceleration offset '
                  '(accelerometer bias, tilt leakage) while stationary and remove it in motion'),
    ParameterSpec('acc_offset_time_constant', 10.0, 'averaging horizon (s) of the at-rest '
                  'accelerometer mean that gives the tilt reference and that offset',
                  min=0.01, max=1.0e6),
    ParameterSpec('alignment_time', 0.25, 'initial (and re-)alignment: average this long (s), '
                  'assumed at rest, for the first attitude, gyro bias and offset',
                  min=0.0, max=100.0),
    ParameterSpec('deadband', 0.1, 'acceleration (m/s^2) below which it counts as zero: '
                  'cruise model: on the detector-window mean |a| (velocity held below it); free '
                  'model and paper mode: on each sample and axis, as in the paper',
                  min=0.0, max=100.0),
    ParameterSpec('lowpass_hz', 1.0, 'causal Butterworth low-pass cutoff (Hz; 0 = off) of the '
                  'published acceleration (and of the integrated one if integrate_filtered)',
                  min=0.0, max=10000.0),
    ParameterSpec('lowpass_order', 2, 'order of that low-pass', min=1, max=8),
    ParameterSpec('integrate_filtered', False, 'integrate the low-passed acceleration (the paper); '
                  'false integrates the deadbanded one, because the causal low-pass delays the '
                  'signal and the zero-velocity update would cut its tail'),
    ParameterSpec('stationary_window', 0.1, 'detector window (s)', min=0.001, max=100.0),
    ParameterSpec('stationary_acc_threshold', 0.15, 'detector: max |window mean linear '
                  'acceleration| (m/s^2)', min=0.0, max=100.0),
    ParameterSpec('stationary_gyro_threshold', 0.03, 'detector: max rms angular rate over the '
                  'window (rad/s); the gyro bias is learnt only below it', min=0.0, max=100.0),
    ParameterSpec('zupt_turning_mag_threshold', 1.0, 'vqf: a sensor turned in place by hand has '
                  'zero velocity too: while it turns (rate above stationary_gyro_threshold), '
                  'the magnitude of its specific force low-passed at 5 Hz within this of g '
                  '(m/s^2; 1.0 is 0.1 g: centripetal and tangential accelerations, or a move, '
                  'change it) counts as zero velocity (x-io\'s and Skog\'s magnitude test), '
                  'not as a rest for the accelerometer mean. A vehicle turning at a steady '
                  'speed reads the same: 0 turns it off. Only with vqf (the rail and foot '
                  'profiles use the complementary filter)',
                  min=0.0, max=100.0),
    ParameterSpec('stationary_min_duration', 0.15, 'detector: quiet this long (s) before '
                  'stationary is declared', min=0.0, max=100.0),
    ParameterSpec('zupt_velocity_threshold', 0.0, 'detector: stationary needs the speed '
                  'gained in acceleration pulses below this (m/s), or below zupt_speed_ratio '
                  'times the highest such speed of this motion; this tells a pause from a '
                  'cruise. 0 = no test',
                  min=0.0, max=100.0),
    ParameterSpec('zupt_speed_ratio', 0.5, 'detector: see zupt_velocity_threshold (a stop '
                  'pulse removes most of the speed; drift adds about equally to both sides)',
                  min=0.0, max=1.0),
    ParameterSpec('rest_memory_angle', 2.0, 'keep averaging the at-rest accelerometer mean '
                  'across a motion when the sensor turned less than this (deg) in between',
                  min=0.0, max=180.0),
    ParameterSpec('stationary_acc_spread', 0.4, 'detector: a plain rest keeps the accelerometer '
                  'within this rms (m/s², over the window, all axes) of its mean; about twice '
                  'the x-IMU\'s noise', min=0.0, max=100.0),
    ParameterSpec('stationary_timeout', 1.5, 'detector: a plain rest this long (s) is '
                  'stationary whatever the speed estimate and the attitude: rate quiet, '
                  'accelerometer steady (stationary_acc_spread) and |a| at its rest value. The '
                  'cruise model needs it long (a cruise looks like a rest); 0 = never',
                  min=0.0, max=1.0e6),
    ParameterSpec('zupt', True, 'zero the velocity while stationary'),
    ParameterSpec('drift_correction', True, 'when a motion ends, remove its residual velocity '
                  'over the segment and correct the segment positions'),
    ParameterSpec('motion_model', 'free', 'free: integrate every sample, zero velocity at rest; '
                  'cruise: where the acceleration is inside the deadband hold the velocity (a '
                  'linear unit or gantry cruises between pulses); highpass: position by a causal '
                  'high-pass chain (velocity and position high-passed at highpass_hz), for motion '
                  'about a fixed centre', choices=MOTION_MODELS),
    ParameterSpec('highpass_hz', 0.2, 'motion_model highpass: cutoff (Hz) of the second-order '
                  'Butterworth high-passes of velocity and position; motion slower than about '
                  '5x this is lost', min=0.001, max=1000.0),
    ParameterSpec('level_stride_height', 0.0, 'when a motion ends, a height change smaller '
                  'than this (m) is taken as drift and removed over the motion (a foot\'s stride '
                  'on the level); a larger one (a stair) is kept. 0 = off', min=0.0, max=100.0),
    ParameterSpec('max_correction_time', 120.0, 'a motion longer than this (s) without a rest '
                  'is not drift-corrected at its end (logged): a linear correction does not fit '
                  'dead reckoning that long, and its history is not kept', min=1.0, max=1.0e5),
    ParameterSpec('rail_constraint', True, 'cruise model: once the pulses agree on a line '
                  '(a linear unit), keep only the component along it of a pulse within 20 deg '
                  'of it'),
    ParameterSpec('cruise_min_pulse', 0.02, 'cruise model: a pulse whose largest velocity '
                  'change stays below this (m/s) is noise or drift crossing the deadband and is '
                  'undone',
                  min=0.0, max=100.0),
    # --- health ---
    ParameterSpec('max_time_without_rest', 30.0, 'warn (log and diagnostics) after this long (s) '
                  'in motion without a rest: position is then dead reckoning. 0 = never (motion '
                  'without rests is expected)', min=0.0, max=1.0e6),
    ParameterSpec('max_plausible_distance', 1000.0, 'warn when the position is further than this '
                  '(m) from the start', min=0.0, max=1.0e9),
    # --- time ---
    ParameterSpec('gap_factor', 5.0, 'a step longer than this many nominal sample periods is '
                  'a gap (counted; integrated with the nominal period)', min=1.5, max=1.0e6),
    ParameterSpec('realign_gap', 1.0, 'a gap longer than this (s) re-aligns the orientation and '
                  'zeroes the velocity', min=0.0, max=1.0e6),
)

PARAMETER_NAMES = tuple(s.name for s in ESTIMATOR_PARAMETERS)


def cross_check(values: dict) -> Optional[str]:
    """Reasons why a full parameter set is inconsistent, or None."""
    get = values.get
    if get('drift_correction', True) and not get('zupt', True):
        return 'drift_correction needs zupt (the residual velocity is measured at rest)'
    if get('motion_model', 'free') == 'cruise' and not get('zupt', True):
        return 'motion_model cruise needs zupt (the held velocity is only re-anchored at rest)'
    timeout = get('stationary_timeout', 0.0)
    if 0.0 < timeout < get('stationary_min_duration', 0.0):
        return 'stationary_timeout must be 0 or at least stationary_min_duration'
    if get('integrate_filtered', False) and get('lowpass_hz', 1.0) <= 0.0:
        return 'integrate_filtered needs lowpass_hz > 0'
    return None
