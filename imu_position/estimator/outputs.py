"""What the node publishes beyond the pipeline's numbers: covariances, the corrected path."""
from __future__ import annotations

from typing import Callable, Optional

import numpy as np

from imu_position import quaternion as Q


def rotate_into_sensor(q, v):
    """v_sensor = q* ⊗ v_world ⊗ q for q = (w, x, y, z) rotating sensor -> world (the
    odometry twist's frame), on plain floats."""
    return Q.rotate_inverse([float(c) for c in q], [float(c) for c in v])


class PositionCovariance:
    """Position and velocity variance per axis, grown from the input's accelerometer variance.

    The per-sample variance (the mean of the linear_acceleration_covariance diagonal: isotropic,
    so the world rotation keeps it) is integrated by the same rectangle rule as the position
    (var_v += σ² dt², then into the position); the velocity variance drops to 0 while
    stationary (ZUPT), and everything restarts at 0 on reset. White accelerometer noise only,
    no bias; an unknown input covariance (all zeros) leaves them 0."""

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        self.var_p = 0.0    # position variance per axis, m^2
        self.cov_pv = 0.0   # position-velocity covariance per axis
        self.var_v = 0.0    # velocity variance per axis, (m/s)^2
        self._last_t: Optional[float] = None

    def grow(self, t: float, stationary: bool, accel_covariance) -> None:
        """An estimate at t; accel_covariance: the input's 3x3 covariance, row-major (9)."""
        dt = 0.0 if self._last_t is None else t - self._last_t
        self._last_t = t
        if stationary:
            self.var_v = 0.0
            self.cov_pv = 0.0
            return
        if not (0.0 < dt < 1.0):
            return
        c = accel_covariance
        accel_var = (c[0] + c[4] + c[8]) / 3.0
        if not accel_var > 0.0:
            return
        # Rectangle rule, like the position: v += a dt, p += v dt.
        self.var_v += accel_var * dt * dt
        self.cov_pv += self.var_v * dt
        self.var_p += 2.0 * self.cov_pv * dt - self.var_v * dt * dt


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
