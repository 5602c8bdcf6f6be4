"""Finding the periods in which the sensor lay still, for gyro-bias and accelerometer fits.

A sample is quiet when, over a short window around it, every gyro and accelerometer
axis varies less than a noise threshold and the angular rate stays small. Runs of
quiet samples longer than a minimum duration are stationary windows.
"""
from __future__ import annotations

import numpy as np

from imu_position.units import DEG_TO_RAD, STANDARD_GRAVITY

WINDOW = 0.25                          # s, the moving-statistics window
MIN_DURATION = 1.0                     # s
GYRO_STD_MAX = 1.0 * DEG_TO_RAD        # rad/s, x-IMU gyro noise is ~0.1-0.3 deg/s
ACCEL_STD_MAX = 0.02 * STANDARD_GRAVITY  # m/s^2
# A true bias is a few deg/s at most; a steady rate above this is a turn, not a bias.
GYRO_MEAN_MAX = 10.0 * DEG_TO_RAD      # rad/s


def moving_std(x: np.ndarray, width: int) -> np.ndarray:
    """Centred moving standard deviation per column of x (N, k); edges use shorter windows."""
    x = np.asarray(x, dtype=float)
    n = len(x)
    half = max(width // 2, 1)
    c1 = np.vstack([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0)])
    c2 = np.vstack([np.zeros((1, x.shape[1])), np.cumsum(x * x, axis=0)])
    lo = np.clip(np.arange(n) - half, 0, n)
    hi = np.clip(np.arange(n) + half + 1, 0, n)
    count = (hi - lo)[:, None]
    mean = (c1[hi] - c1[lo]) / count
    var = (c2[hi] - c2[lo]) / count - mean ** 2
    return np.sqrt(np.clip(var, 0.0, None))


def find_stationary_windows(gyro: np.ndarray, accel: np.ndarray, sample_rate: float,
                            min_duration: float = MIN_DURATION, gyro_std_max: float = GYRO_STD_MAX,
                            accel_std_max: float = ACCEL_STD_MAX,
                            gyro_mean_max: float = GYRO_MEAN_MAX) -> list[tuple[int, int]]:
    """Index ranges [start, stop) of stationary periods, longest first is NOT implied (time order)."""
    gyro = np.asarray(gyro, dtype=float)
    accel = np.asarray(accel, dtype=float)
    n = len(gyro)
    if n == 0 or sample_rate <= 0:
        return []
    width = max(int(round(WINDOW * sample_rate)), 3)
    finite = np.isfinite(gyro).all(axis=1) & np.isfinite(accel).all(axis=1)
    g = np.where(finite[:, None], gyro, 0.0)
    a = np.where(finite[:, None], accel, 0.0)
    quiet = (finite
             & (moving_std(g, width) < gyro_std_max).all(axis=1)
             & (moving_std(a, width) < accel_std_max).all(axis=1)
             & (np.linalg.norm(g, axis=1) < gyro_mean_max + 3 * gyro_std_max))
    # A non-finite sample inside a window poisons its neighbours' statistics: keep them out.
    if not finite.all():
        bad = np.convolve(~finite, np.ones(width), mode='same') > 0
        quiet &= ~bad
    windows = []
    min_len = max(int(np.ceil(min_duration * sample_rate)), 2)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], quiet.astype(np.int8), [0]])))
    for start, stop in zip(edges[::2], edges[1::2]):
        # Trim half a window at each end: the moving statistics smear motion onsets.
        start, stop = start + width // 2, stop - width // 2
        if stop - start >= min_len and np.linalg.norm(gyro[start:stop].mean(axis=0)) < gyro_mean_max:
            windows.append((int(start), int(stop)))
    return windows
