"""Six-orientation accelerometer calibration: bias, scale and misalignment.

The sensor rests in turn with each of its axes pointing up and down (+x, -x, +y,
-y, +z, -z up), a few seconds each, in any order and with motion in between.
The stationary windows are found automatically and labelled by the axis that
is closest to vertical. At rest the accelerometer reads r = K f + b with the
specific force f = +g along the up axis, so the six mean readings give 18
linear equations in the 12 unknowns of K (scale and misalignment) and b. The
correction is a = M (r - b) with M = K^-1.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from imu_position.calibration.model import CalibrationError, check_matrix
from imu_position.calibration.stationary import MIN_DURATION, find_stationary_windows
from imu_position.units import STANDARD_GRAVITY

ORIENTATIONS = ('+x', '-x', '+y', '-y', '+z', '-z')
MAX_TILT_DEG = 25.0          # a window further than this from axis-up is not one of the six


@dataclass
class AccelCalibration:
    matrix: np.ndarray        # M (3, 3)
    bias: np.ndarray          # b (3,) m/s^2
    residual_rms: float       # m/s^2, RMS of |M (r - b)| - g over all stationary windows
    windows: dict = field(default_factory=dict)   # orientation label -> list of (start, stop)

    def correct(self, accel: np.ndarray) -> np.ndarray:
        return (np.asarray(accel, dtype=float) - self.bias) @ self.matrix.T


def orientation_label(mean_reading: np.ndarray, max_tilt_deg: float = MAX_TILT_DEG):
    """'+x' ... '-z' for a reading within max_tilt_deg of an axis pointing up, else None."""
    norm = np.linalg.norm(mean_reading)
    if not norm > 0:
        return None
    axis = int(np.argmax(np.abs(mean_reading)))
    if abs(mean_reading[axis]) / norm < np.cos(np.radians(max_tilt_deg)):
        return None
    return ('+' if mean_reading[axis] > 0 else '-') + 'xyz'[axis]


def fit_six_orientations(means: dict, gravity: float = STANDARD_GRAVITY) -> tuple[np.ndarray, np.ndarray]:
    """K-inverse M and bias b from mean readings per orientation label ('+x' -> (3,) reading)."""
    missing = [o for o in ORIENTATIONS if o not in means]
    if missing:
        raise CalibrationError('accelerometer calibration needs all six orientations; missing '
                               + ', '.join(f'{o} up' for o in missing))
    truth = np.array([gravity * (1.0 if o[0] == '+' else -1.0) * np.eye(3)['xyz'.index(o[1])]
                      for o in ORIENTATIONS])
    readings = np.array([means[o] for o in ORIENTATIONS])
    design = np.column_stack([truth, np.ones(len(truth))])
    sol, *_ = np.linalg.lstsq(design, readings, rcond=None)
    k, bias = sol[:3].T, sol[3]
    reason = check_matrix(k)
    if reason:
        raise CalibrationError(f'accelerometer fit failed: {reason}')
    return np.linalg.inv(k), bias


def calibrate_accelerometer(gyro: np.ndarray, accel: np.ndarray, sample_rate: float,
                            min_duration: float = MIN_DURATION, max_tilt_deg: float = MAX_TILT_DEG,
                            gravity: float = STANDARD_GRAVITY) -> AccelCalibration:
    """Find stationary windows in a recording, label them, and fit the six-orientation model."""
    accel = np.asarray(accel, dtype=float)
    windows = find_stationary_windows(gyro, accel, sample_rate, min_duration=min_duration)
    if not windows:
        raise CalibrationError(f'no stationary period of at least {min_duration:g} s found for the '
                               'accelerometer; rest the sensor on each of its six faces')
    sums, counts, by_label, all_means = {}, {}, {}, []
    for start, stop in windows:
        mean = accel[start:stop].mean(axis=0)
        all_means.append(mean)
        label = orientation_label(mean, max_tilt_deg)
        if label is None:
            continue
        n = stop - start
        sums[label] = sums.get(label, 0.0) + mean * n
        counts[label] = counts.get(label, 0) + n
        by_label.setdefault(label, []).append((start, stop))
    means = {k: sums[k] / counts[k] for k in sums}
    matrix, bias = fit_six_orientations(means, gravity)
    corrected = (np.array(all_means) - bias) @ matrix.T
    residual = float(np.sqrt(np.mean((np.linalg.norm(corrected, axis=1) - gravity) ** 2)))
    return AccelCalibration(matrix, bias, residual, by_label)
