"""A sensor turned through many attitudes, with a magnetometer (ROS-free): what a hard-iron
check needs to see (calibration/field_check.py). Used by test/test_field_check.py and the node's
diagnostics test."""
from __future__ import annotations

import math

import numpy as np

from imu_position import quaternion as Q
from imu_position.data import ImuLog

G = 9.80665
FIELD_ENU = np.array([0.0, 19e-6, -44e-6])     # T: 48 µT, dipping 66.6° (central Europe)


def tumbling_log(seconds: float = 24.0, rate: float = 256.0, mag_offset=(0.0, 0.0, 0.0),
                 mag_every: int = 4, seed: int = 0, turning: bool = True,
                 deg_per_s: float = 90.0):
    """(log, truth q (N, 4) sensor -> world): 2 s of rest, then turns of deg_per_s about the
    sensor's x, y and z axes in turn (1.3 s each; turning False: still throughout); a reading
    of the magnetometer every mag_every-th sample with mag_offset (T) added and 0.2 µT of
    noise; the x-IMU's accelerometer noise (0.15 m/s²)."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate
    n = int(seconds * rate)
    rates = np.zeros((n, 3))
    if turning:
        for k, start in enumerate(range(int(2.0 * rate), n, int(1.3 * rate))):
            rates[start:start + int(1.3 * rate), k % 3] = (math.radians(deg_per_s)
                                                           * (1 - 2 * (k // 3 % 2)))
    q = (1.0, 0.0, 0.0, 0.0)
    qs = np.empty((n, 4))
    for i in range(n):
        qs[i] = q
        q = Q.normalize(Q.integrate_rectangle(q, *rates[i], dt))
    accel = np.array([Q.rotate_inverse(tuple(qi), (0.0, 0.0, G)) for qi in qs])
    accel += rng.normal(0.0, 0.15, accel.shape)
    mag = np.full((n, 3), np.nan)
    idx = np.arange(0, n, mag_every)
    mag[idx] = [Q.rotate_inverse(tuple(qs[i]), tuple(FIELD_ENU)) for i in idx]
    mag[idx] += np.asarray(mag_offset, float) + rng.normal(0.0, 0.2e-6, (len(idx), 3))
    gyro = rates + rng.normal(0.0, 0.002, (n, 3))
    return ImuLog(np.arange(n) * dt, gyro, accel, mag, rate), qs


def drifting_field(t: np.ndarray, amplitude: float, seed: int = 0,
                   start: float = 30.0) -> np.ndarray:
    """(N, 3) T, sensor frame: a disturbance that drifts with the sensor's place (steel in a
    building, carried past): amplitude on x and y, half on z, each a sine of 48-90 s period
    with a phase drawn from seed, zero before start (s)."""
    phase = np.random.default_rng(seed).uniform(0.0, 6.0, 3)
    drift = amplitude * np.stack([np.sin(0.1 * t + phase[0]), np.cos(0.13 * t + phase[1]),
                                  0.5 * np.sin(0.07 * t + phase[2])], axis=1)
    drift[t < start] = 0.0
    return drift
