"""Levelling at rest that estimates the accelerometer bias: a small Kalman filter.

At rest the accelerometer reads m = R^T·g·ẑ + b (sensor frame; R the true attitude, b the
accelerometer bias). At one attitude only m is seen, so a tilt error and the bias part
perpendicular to gravity cannot be told apart: every filter that levels on the
accelerometer ends up with a tilt error equal to that bias angle (about 1° for 15 mg).
When the sensor turns between two rests, the gyro carries the attitude across the turn
while the bias stays fixed in the sensor frame, so its world-frame projection moves and it
becomes observable (a yaw turn reveals the horizontal bias, a roll or pitch its other
components). This filter keeps that information.

State: u, the direction of gravity ("up") in the sensor frame, and b, the bias (sensor
frame, m/s²). The measurement is then exactly linear, m̄ = g·u + b + v, so the direction that
one attitude cannot resolve (u and b moving together) stays exactly unobservable; an
error-state formulation around the corrected attitude would make it look slightly observable
after every correction and let the bias wander. Between rests the gyro turns u (u ← C·u with
C the rotation the orientation filter integrated, sensor frame); b stays. The uncertainty of
u grows perpendicular to it with the residual gyro bias over time, with the gyro's
cross-axis errors in proportion to the angle turned, and with its scale error in proportion
to the angle turned about horizontal axes (about the vertical a scale error only turns the
heading). After each update the
orientation estimate is turned about a horizontal world axis so that its up is u.

Accelerometer scale and cross-axis errors are not a bias, but at one attitude they act like
one; what they add changes with the attitude. So b is the bias *at the current attitude*: it
is exact while the sensor only turns about gravity (a yaw turn leaves the sensor-frame
gravity where it was) and takes a random-walk step of accel_model_error per radian that the
sensor-frame gravity direction moved between two rests.

The measurement is the mean of a rest's trusted accelerometer samples; its noise is the
white noise of that mean, measured from the samples themselves. One rest is one measurement:
while the rest goes on, its mean is refined and the update is redone from the state at the
rest's start.
"""
from __future__ import annotations

import math

import numpy as np

from imu_position.estimation import quaternion as Q

# Prior and model errors (documented in docs/estimator.md).
TILT_PRIOR_STD = math.radians(10.0)       # before the first rest: attitude essentially unknown
GYRO_SCALE_UNCERTAINTY = 0.01             # gyro scale error: tilt error per rad turned about a
                                          # horizontal axis (a yaw turn's goes into heading)
GYRO_MISALIGNMENT = 0.005                 # cross-axis error: tilt error per rad turned, any axis
GYRO_BIAS_RESIDUAL = math.radians(0.01)   # rad/s left after the at-rest gyro bias estimation
UPDATE_INTERVAL = 0.05                    # s of trusted samples between updates within a rest
ACCEL_BIAS_RANDOM_WALK = 0.001            # m/s²/√s: slow bias drift (temperature)
MEAN_NOISE_FLOOR = 0.002                  # m/s²: below this a rest mean is not trusted more


class RestLevelling:
    """Tilt and accelerometer bias from the rest periods (see the module docstring)."""

    def __init__(self, g: float, bias_prior_std: float, model_error: float, horizon: float):
        self.g = g
        self.bias_prior_std = bias_prior_std
        self.model_error = model_error
        self.horizon = horizon
        self.bias = [0.0, 0.0, 0.0]
        self.updates = 0
        self.tilt_var = None            # rad², per horizontal axis, after the last update
        self.P = np.zeros((6, 6))
        self.P[3:, 3:] = np.eye(3) * bias_prior_std ** 2
        self._q_last = None             # attitude estimate at the end of the last rest
        self._unknown_tilt = True
        self._begin_rest_state()

    def configure(self, g: float, bias_prior_std: float, model_error: float,
                  horizon: float) -> None:
        if bias_prior_std != self.bias_prior_std:
            # a new prior: forget what was learnt about the bias
            self.P[3:, :] = 0.0
            self.P[:, 3:] = 0.0
            self.P[3:, 3:] = np.eye(3) * bias_prior_std ** 2
            self.bias = [0.0, 0.0, 0.0]
        self.g, self.bias_prior_std = g, bias_prior_std
        self.model_error, self.horizon = model_error, horizon

    def _begin_rest_state(self) -> None:
        self._in_rest = False
        self._w = 0.0
        self._mean = [0.0, 0.0, 0.0]
        self._sq = 0.0                  # weighted mean of |m - mean|² (noise power, 3 axes)
        self._since_update = 0.0
        self._P_start = None
        self._P_post = None
        self._up_start = None
        self._bias_start = None
        self._motion_time = 0.0
        self._turned_level = 0.0        # rad turned about the vertical
        self._turned_tilting = 0.0      # rad turned about horizontal axes

    # ---- between rests -----------------------------------------------------------------------
    def realign(self) -> None:
        """The attitude was re-initialised from the accelerometer: its error is unknown again."""
        self._begin_rest_state()
        self._unknown_tilt = True

    def moving(self, dt: float, q, wx: float, wy: float, wz: float) -> None:
        """Between rests: the rate (rad/s, sensor frame) the gyro integrated during dt, q the
        attitude estimate."""
        self._motion_time += dt
        w, x, y, z = q
        # rate about the vertical: sensor-frame up (third row of R) · ω
        vertical = (2.0 * (x * z - w * y) * wx + 2.0 * (y * z + w * x) * wy
                    + (1.0 - 2.0 * (x * x + y * y)) * wz)
        total2 = wx * wx + wy * wy + wz * wz
        self._turned_level += abs(vertical) * dt
        self._turned_tilting += math.sqrt(max(total2 - vertical * vertical, 0.0)) * dt

    def end_rest(self, q) -> None:
        """Motion started (q: the attitude estimate now): this rest's measurement is final."""
        if self._in_rest and self._P_post is not None:
            self.P = self._P_post
            self._q_last = q
            self._begin_rest_state()

    # ---- at rest -----------------------------------------------------------------------------
    def add_rest_sample(self, dt: float, ax: float, ay: float, az: float, q):
        """A trusted at-rest accelerometer sample. Returns the world rotation vector to apply to
        the orientation estimate (q ← exp(r) ⊗ q), or None when no update is due."""
        if not self._in_rest:
            self._start_rest(q)
        w = min(self._w + dt, self.horizon)
        k = dt / w
        m = self._mean
        dx, dy, dz = ax - m[0], ay - m[1], az - m[2]
        self._mean = [m[0] + k * dx, m[1] + k * dy, m[2] + k * dz]
        # exponentially weighted variance (West's recursion)
        self._sq = (1.0 - k) * (self._sq + k * (dx * dx + dy * dy + dz * dz))
        self._w = w
        self._since_update += dt
        if self._since_update < UPDATE_INTERVAL:
            return None
        self._since_update = 0.0
        return self._update(dt, q)

    def _start_rest(self, q) -> None:
        self._in_rest = True
        up = np.array(Q.rotate_inverse(q, (0.0, 0.0, 1.0)))
        across = np.eye(3) - np.outer(up, up)        # perpendicular to up
        P = self.P.copy()
        if self._unknown_tilt or self._q_last is None:
            P[:3, :] = 0.0
            P[:, :3] = 0.0
            P[:3, :3] = across * TILT_PRIOR_STD ** 2
            moved = 0.0
            self._unknown_tilt = False
        else:
            # carry u across the motion: C = R_now^T R_last (sensor frame, what the gyro turned)
            C = Q.to_matrix(q).T @ Q.to_matrix(self._q_last)
            F = np.eye(6)
            F[:3, :3] = C
            P = F @ P @ F.T
            grow = ((GYRO_BIAS_RESIDUAL * self._motion_time) ** 2
                    + (GYRO_SCALE_UNCERTAINTY * self._turned_tilting) ** 2
                    + (GYRO_MISALIGNMENT * (self._turned_tilting + self._turned_level)) ** 2)
            P[:3, :3] += across * grow
            up_last = np.array(Q.rotate_inverse(self._q_last, (0.0, 0.0, 1.0)))
            moved = math.acos(max(-1.0, min(1.0, float(up @ up_last))))
        # the bias at this attitude: scale and cross-axis errors move it as gravity moves
        walk = (self.model_error * moved) ** 2 + ACCEL_BIAS_RANDOM_WALK ** 2 * self._motion_time
        P[3:, 3:] += np.eye(3) * walk
        self._P_start = P
        self._up_start = up
        self._bias_start = list(self.bias)
        self._motion_time = 0.0
        self._turned_level = 0.0
        self._turned_tilting = 0.0

    def _update(self, dt: float, q):
        g = self.g
        u0 = self._up_start
        b0 = np.array(self._bias_start)
        y = np.array(self._mean) - g * u0 - b0
        # noise of the mean (≈ per-sample variance · dt / averaging span)
        noise = (self._sq / 3.0) * dt / max(self._w, dt) + MEAN_NOISE_FLOOR ** 2
        P = self._P_start
        # H = [g·I, I]: S = g²·Puu + g·(Pub + Pbu) + Pbb + R
        PHt = g * P[:, :3] + P[:, 3:]
        S = g * PHt[:3] + PHt[3:] + np.eye(3) * noise
        K = np.linalg.solve(S, PHt.T).T
        x = K @ y
        self._P_post = P - K @ PHt.T
        self.updates += 1
        self.tilt_var = float(np.trace(self._P_post[:3, :3])) / 2.0
        self.bias = [float(v) for v in b0 + x[3:]]
        u = u0 + x[:3]
        u /= np.linalg.norm(u)
        # turn the estimate (about a world horizontal axis) so that its up is u
        vx, vy, vz = Q.rotate(q, tuple(u))
        s = math.hypot(vx, vy)
        if s < 1e-15:
            return None
        angle = math.atan2(s, vz)
        return (vy / s * angle, -vx / s * angle, 0.0)

    # ---- helpers -----------------------------------------------------------------------------
    def corrected(self, ax: float, ay: float, az: float):
        b = self.bias
        return (ax - b[0], ay - b[1], az - b[2])

    @staticmethod
    def apply(q, r):
        """exp(r) ⊗ q: rotate the estimate about world axes by the rotation vector r."""
        return Q.normalize(Q.multiply(Q.from_rotation_vector(*r), q))
