"""A hand turning the sensor slowly and never putting it down (ROS-free): the motion a gyro-bias
learner must not take for bias. Used by test/test_attitude.py and benchmarks/motion_report.py
(case slow_hand)."""
from __future__ import annotations

import math

import numpy as np

from imu_position import quaternion as Q
from imu_position.data import ImuLog

G = 9.80665
BIAS = np.radians([0.25, -0.2, 0.15])          # rad/s, a plausible x-IMU residual bias
FIELD_ENU = np.array([0.0, 21e-6, -43e-6])      # T: Earth's field in Hungary (48 µT, dip 64°)
FIELD_NOISE = 0.4e-6                            # T a reading (two of the x-IMU's 0.2 µT steps)


def slow_hand_turn(mean_dps: float, swing_dps: float, seed: int, seconds: float = 27.0,
                   rate: float = 256.0, bias=BIAS, mag_every: int = 0):
    """(log, truth q (N, 4) sensor -> world): from the first sample a rate about the vertical of
    mean_dps ± swing_dps (a sine of 2.5-10 s period), a third of the swing about the horizontal
    axes, hand tremor (0.3 °/s and 0.1 m/s², white) on top of the x-IMU's noise (0.15 m/s² a
    sample) and a constant gyro bias. mag_every > 0: a magnetometer reading (FIELD_ENU, with
    FIELD_NOISE) every that many samples, NaN between (0: none)."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate
    n = int(seconds * rate)
    t = np.arange(n) * dt
    f1, f2 = rng.uniform(0.1, 0.4, 2)
    ph = rng.uniform(0.0, 2.0 * math.pi, 3)
    w = np.radians(np.stack([swing_dps / 3.0 * np.sin(2 * math.pi * f2 * t + ph[1]),
                             swing_dps / 3.0 * np.sin(2.6 * math.pi * f2 * t + ph[2]),
                             mean_dps + swing_dps * np.sin(2 * math.pi * f1 * t + ph[0])], 1))
    w += np.radians(0.3) * rng.normal(0.0, 1.0, (n, 3))
    q = Q.from_euler_zyx(0.0, math.radians(3.0), math.radians(-2.0))
    qs = []
    for i in range(n):
        qs.append(q)
        q = Q.normalize(Q.integrate_rectangle(q, *w[i], dt))
    qs = np.array(qs)
    accel = np.array([Q.rotate_inverse(tuple(qi), (0.0, 0.0, G)) for qi in qs])
    accel += rng.normal(0.0, 0.15, (n, 3)) + rng.normal(0.0, 0.1, (n, 3))
    gyro = w + np.asarray(bias, float) + rng.normal(0.0, 0.002, (n, 3))
    mag = np.full((n, 3), np.nan)
    if mag_every > 0:
        field_rng = np.random.default_rng(seed + 1000)     # the motion stays the same
        for i in range(0, n, mag_every):
            mag[i] = Q.rotate_inverse(tuple(qs[i]), tuple(FIELD_ENU))
        mag[::mag_every] += field_rng.normal(0.0, FIELD_NOISE, mag[::mag_every].shape)
    return ImuLog(t, gyro, accel, mag, rate), qs
