"""What the node publishes beyond the pipeline's numbers: covariances, the corrected path,
and whether an output has subscribers."""
from __future__ import annotations

import time
from typing import Callable, Optional, Sequence

import numpy as np

from imu_position import quaternion as Q


def rotate_into_sensor(q, v):
    """v_sensor = q* ⊗ v_world ⊗ q for q = (w, x, y, z) rotating sensor -> world (the
    odometry twist's frame), on plain floats."""
    return Q.rotate_inverse([float(c) for c in q], [float(c) for c in v])


# 1σ of what gravity removal leaves in the world-frame acceleration between rests: a 0.3°
# tilt error (g·sin 0.3° = 0.05 m/s²), the accelerometer's residual bias and scale errors.
RESIDUAL_ACCEL_STD = 0.05


class PositionCovariance:
    """Position and velocity variance per axis, grown between rests.

    Two parts, added: the input's white accelerometer noise (the mean of the
    linear_acceleration_covariance diagonal: isotropic, so the world rotation keeps it),
    integrated by the same rectangle rule as the position (var_v += σ² dt², then into the
    position); and a constant residual acceleration of 1σ RESIDUAL_ACCEL_STD since the last
    rest (velocity error σ·T, position error σ·T²/2), the error that dominates dead reckoning.
    While stationary (ZUPT) the velocity variance drops to 0 and the position keeps what it
    gathered (a correction does not make it exact); everything restarts at 0 on reset."""

    def __init__(self, residual_accel_std: float = RESIDUAL_ACCEL_STD):
        self.residual_accel_std = residual_accel_std
        self.reset()

    def reset(self) -> None:
        self.var_p = 0.0    # position variance per axis, m^2
        self.cov_pv = 0.0   # position-velocity covariance per axis (white part)
        self.var_v = 0.0    # velocity variance per axis, (m/s)^2
        self._white_p = 0.0     # white-noise part of var_p
        self._white_v = 0.0
        self._rest_p = 0.0      # var_p at the end of the last rest
        self._moving = 0.0      # s since the last rest
        self._last_t: Optional[float] = None

    def grow(self, t: float, stationary: bool, accel_covariance) -> None:
        """An estimate at t; accel_covariance: the input's 3x3 covariance, row-major (9)."""
        dt = 0.0 if self._last_t is None else t - self._last_t
        self._last_t = t
        if stationary:
            self.var_v = 0.0
            self._white_v = 0.0
            self.cov_pv = 0.0
            self._white_p = 0.0
            self._rest_p = self.var_p
            self._moving = 0.0
            return
        if not (0.0 < dt < 1.0):
            return
        self._moving += dt
        c = accel_covariance
        accel_var = (c[0] + c[4] + c[8]) / 3.0
        if accel_var > 0.0:
            # Rectangle rule, like the position: v += a dt, p += v dt.
            self._white_v += accel_var * dt * dt
            self.cov_pv += self._white_v * dt
            self._white_p += 2.0 * self.cov_pv * dt - self._white_v * dt * dt
        s, T = self.residual_accel_std, self._moving
        self.var_v = self._white_v + (s * T) ** 2
        self.var_p = self._rest_p + self._white_p + (0.5 * s * T * T) ** 2


def apply_correction(path, correction, set_position: Callable) -> bool:
    """Move the kept path entries ((t, entry), oldest first) that a SegmentCorrection covers
    to their corrected positions: set_position(entry, x, y, z). False for an empty one."""
    ts = np.asarray(correction.t, dtype=float)
    positions = np.asarray(correction.position, dtype=float)
    if ts.size == 0:
        return False
    first, last = ts[0], ts[-1]
    tol = 1e-9 + 1e-12 * abs(last)
    for t, entry in reversed(path):
        if t > last + tol:
            continue
        if t < first - tol:
            break
        i = int(np.searchsorted(ts, t - tol))
        if i < ts.size and abs(ts[i] - t) <= tol:
            set_position(entry, *(float(v) for v in positions[i]))
    return True


class SubscribedOutputs:
    """Whether each output publisher has a subscriber, asked of rclpy at most every `period`
    s, not per estimate: a get_subscription_count() costs about 2.5 us, and the estimator asks
    for three outputs 512 times a second. A subscriber that matches gets its first message at
    most `period` later (discovery itself takes 0.1 s or more); one that leaves is sent to at
    most `period` longer. publishers() returns the current publishers (the one-process
    pipeline wraps some after the node is made)."""

    def __init__(self, publishers: Callable[[], Sequence], period: float = 0.05,
                 clock: Callable[[], float] = time.monotonic):
        self._publishers = publishers
        self.period = period
        self._clock = clock
        self._next = float('-inf')
        self._subscribed: tuple = ()

    def __call__(self) -> tuple:
        now = self._clock()
        if now >= self._next:
            self._next = now + self.period
            self._subscribed = tuple(p.get_subscription_count() > 0 for p in self._publishers())
        return self._subscribed
