"""Parameters of the `calibrator` node (ROS-free specs; see imu_position.parameters).

CALIBRATION_PARAMETERS are the calibration itself: a calibration file is a
`calibrator: ros__parameters:` file holding exactly these, so it can be given to
the node either as its `calibration_file` or with `--ros-args --params-file`.
"""
from __future__ import annotations

import math
from typing import Optional

from imu_position.calibration.model import check_matrix
from imu_position.parameters import EXECUTOR_PARAMETER, ParameterSpec

IDENTITY = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
DEFAULT_CALIBRATION_FILE = '~/.ros/imu_position/calibration.yaml'


def _vector_check(limit: float, unit: str):
    def check(value) -> Optional[str]:
        if len(value) != 3 or not all(isinstance(v, float) and math.isfinite(v) for v in value):
            return f'expected 3 finite numbers, got {value!r}'
        if max(abs(v) for v in value) > limit:
            return f'{max(abs(v) for v in value):g} is implausibly large (limit {limit:g} {unit}): wrong unit?'
        return None
    return check


def _matrix_check(value) -> Optional[str]:
    if len(value) != 9 or not all(isinstance(v, float) and math.isfinite(v) for v in value):
        return f'expected 9 finite numbers (3x3, row-major), got {value!r}'
    return check_matrix([value[0:3], value[3:6], value[6:9]])


# An accelerometer is made in SI by the driver; its calibration corrects scale errors of a few
# percent. A matrix that scales a reading by more than this either way is not a calibration of
# this sensor (1000 x identity made every sample 9800 m/s^2 at rest: all of them rejected).
ACCEL_SCALE_LIMITS = (0.8, 1.25)


def _accel_matrix_check(value) -> Optional[str]:
    import numpy as np
    reason = _matrix_check(value)
    if reason:
        return reason
    scales = np.linalg.svd(np.reshape(value, (3, 3)), compute_uv=False)
    lo, hi = ACCEL_SCALE_LIMITS
    if scales.min() < lo or scales.max() > hi:
        return (f'scales readings by {scales.min():.3g} to {scales.max():.3g}: a sensor at rest '
                f'would read {9.80665 * scales.min():.3g} to {9.80665 * scales.max():.3g} m/s^2, '
                f'not 9.8 (a calibration scales by {lo:g} to {hi:g})')
    return None


CALIBRATION_PARAMETERS = (
    ParameterSpec('calibration_date', '', 'UTC date and time of the fit (ISO 8601), empty for identity'),
    ParameterSpec('mag_calibrated', False, 'whether mag_offset/mag_soft_iron come from a fit'),
    ParameterSpec('mag_offset', [0.0, 0.0, 0.0], 'magnetometer hard-iron offset b (T), m_cal = A (m - b)',
                  check=_vector_check(1e-2, 'T')),
    ParameterSpec('mag_soft_iron', list(IDENTITY), 'magnetometer soft-iron matrix A, 3x3 row-major, symmetric',
                  check=_matrix_check),
    ParameterSpec('mag_field_magnitude', 0.0, 'radius of the calibrated sphere (T), 0 = unknown',
                  min=0.0, max=1e-2),
    ParameterSpec('mag_residual_rms', 0.0, 'fit quality: RMS radial residual relative to the radius',
                  min=0.0),
    ParameterSpec('mag_coverage', 0.0, 'fit quality: share of field directions sampled (0..1)',
                  min=0.0, max=1.0),
    ParameterSpec('mag_condition_number', 0.0, "fit quality: condition number of the fit's scaled Jacobian",
                  min=0.0),
    ParameterSpec('gyro_calibrated', False, 'whether gyro_bias comes from a stationary window'),
    ParameterSpec('gyro_bias', [0.0, 0.0, 0.0], 'gyroscope bias (rad/s), w_cal = w - bias',
                  check=_vector_check(0.5, 'rad/s')),
    ParameterSpec('gyro_noise_rms', 0.0, 'gyro noise (rad/s) in the stationary window used', min=0.0),
    ParameterSpec('accel_calibrated', False, 'whether accel_matrix/accel_bias come from a six-orientation fit'),
    ParameterSpec('accel_bias', [0.0, 0.0, 0.0], 'accelerometer bias b (m/s^2), a_cal = M (a - b)',
                  check=_vector_check(5.0, 'm/s^2')),
    ParameterSpec('accel_matrix', list(IDENTITY), 'accelerometer scale/misalignment M, 3x3 row-major; '
                  'scales by 0.8 to 1.25 at most', check=_accel_matrix_check),
    ParameterSpec('accel_residual_rms', 0.0, 'fit quality: RMS of |a| - g (m/s^2) over stationary windows',
                  min=0.0),
)

NODE_PARAMETERS = (
    ParameterSpec('calibration_file', DEFAULT_CALIBRATION_FILE,
                  'calibration YAML loaded at start-up (missing = identity) and written by '
                  '~/fit_and_save. Start-up only: a run-time path would let any parameter client '
                  "overwrite any file the node can write. Its folder must exist (only the default's "
                  'own folder is created).',
                  read_only=True),
    ParameterSpec('field_magnitude', 0.0,
                  'local magnetic field magnitude (T) = radius of the calibrated sphere; 0 = mean radius',
                  min=0.0, max=1e-3),
    ParameterSpec('min_coverage', 0.3, 'share of field directions a collection must cover to be fitted',
                  min=0.0, max=1.0),
    ParameterSpec('max_condition_number', 30.0,
                  "refuse fits whose scaled Jacobian's condition number is above this (poorly determined)",
                  min=1.0, max=1e9),
    ParameterSpec('min_points', 100, 'magnetometer readings a collection needs to be fitted',
                  min=10, max=10_000_000),
    ParameterSpec('max_points', 200_000, 'readings kept per stream while collecting (memory bound)',
                  min=100, max=10_000_000),
    ParameterSpec('coverage_period', 2.0, 'seconds between coverage reports while collecting',
                  min=0.1, max=60.0),
    ParameterSpec('diagnostics_period', 1.0, 'period of /diagnostics (s)', min=0.05, max=3600.0),
    ParameterSpec('wait_for_subscribers', 0,
                  'subscribe to imu/data_raw and imu/mag only once imu/calibrated/data_raw and '
                  'imu/calibrated/mag have each matched this many subscriptions (0: at once): a '
                  "replay's driver, which waits for this node's matched subscription, then waits "
                  'for the whole chain (start-up only)', min=0, max=1000, read_only=True),
    ParameterSpec('wait_for_subscribers_timeout', 10.0,
                  'subscribe anyway after this many seconds of waiting (start-up only)',
                  min=0.0, max=86400.0, read_only=True),
    EXECUTOR_PARAMETER,
)

CALIBRATOR_PARAMETERS = NODE_PARAMETERS + CALIBRATION_PARAMETERS
