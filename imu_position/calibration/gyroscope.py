"""Gyroscope bias from a stationary window, with a check that it really was stationary."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from imu_position.calibration.model import CalibrationError
from imu_position.calibration.stationary import (ACCEL_STD_MAX, GYRO_MEAN_MAX, GYRO_STD_MAX,
                                                 MIN_DURATION, find_stationary_windows)
from imu_position.units import RAD_TO_DEG


@dataclass
class GyroBias:
    bias: np.ndarray          # (3,) rad/s
    noise_rms: float          # rad/s, RMS over axes of the per-axis standard deviation
    samples: int
    window: Optional[tuple[int, int]] = None   # index range used, when found automatically


def gyro_bias_from_window(gyro: np.ndarray, accel: Optional[np.ndarray] = None,
                          gyro_std_max: float = GYRO_STD_MAX, accel_std_max: float = ACCEL_STD_MAX,
                          gyro_mean_max: float = GYRO_MEAN_MAX, min_samples: int = 20) -> GyroBias:
    """Mean rate of a window the caller says was stationary; raises CalibrationError if it was not.

    The check: every gyro axis (and accelerometer axis, when given) varies less than
    its threshold, and the mean rate is small enough to be a bias.
    """
    g = np.asarray(gyro, dtype=float)
    if g.ndim != 2 or g.shape[1] != 3:
        raise CalibrationError(f'gyro readings must be an (N, 3) array, got shape {g.shape}')
    keep = np.isfinite(g).all(axis=1)
    if accel is not None:
        a = np.asarray(accel, dtype=float)
        keep &= np.isfinite(a).all(axis=1)
        a = a[keep]
    g = g[keep]
    if len(g) < min_samples:
        raise CalibrationError(f'too few gyro samples for a bias: {len(g)} (need {min_samples})')
    std = g.std(axis=0)
    if std.max() > gyro_std_max:
        raise CalibrationError(f'the sensor was not stationary: gyro varies by {std.max() * RAD_TO_DEG:.2f}'
                               f' deg/s (limit {gyro_std_max * RAD_TO_DEG:.2f}); keep it still')
    if accel is not None and a.std(axis=0).max() > accel_std_max:
        raise CalibrationError(f'the sensor was not stationary: accelerometer varies by '
                               f'{a.std(axis=0).max():.3f} m/s^2 (limit {accel_std_max:.3f}); keep it still')
    bias = g.mean(axis=0)
    if np.linalg.norm(bias) > gyro_mean_max:
        raise CalibrationError(f'mean rate {np.linalg.norm(bias) * RAD_TO_DEG:.1f} deg/s is too large for a '
                               f'bias (limit {gyro_mean_max * RAD_TO_DEG:.1f}): the sensor was turning')
    return GyroBias(bias, float(np.sqrt(np.mean(std ** 2))), len(g))


def estimate_gyro_bias(gyro: np.ndarray, accel: np.ndarray, sample_rate: float,
                       min_duration: float = MIN_DURATION) -> GyroBias:
    """Bias from the longest stationary window found automatically in a recording."""
    windows = find_stationary_windows(gyro, accel, sample_rate, min_duration=min_duration)
    if not windows:
        raise CalibrationError(f'no stationary period of at least {min_duration:g} s found for the '
                               'gyro bias; leave the sensor still for a few seconds')
    start, stop = max(windows, key=lambda w: w[1] - w[0])
    result = gyro_bias_from_window(gyro[start:stop], accel[start:stop])
    result.window = (start, stop)
    return result
