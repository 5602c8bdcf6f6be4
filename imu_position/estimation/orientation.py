"""Orientation filters on quaternions: the paper's complementary filter, Mahony, Madgwick.

All filters work internally in ENU (x East, y North, z Up): gravity's specific
force points along +z and magnetic north along +y. NED output is the fixed
rotation C_ENU_TO_NED applied on the left (q_ned = c ⊗ q_enu, v_ned = C v_enu);
C maps East→y, North→x, Up→−z and keeps the "sensor x projects onto world +x"
heading convention, so both frames share the same yaw-zero start.

Each filter gets bias-corrected body rates, the accelerometer (any scale) and
an optional magnetometer, plus per-sample correction weights in [0, 1] that the
pipeline uses to gate the accelerometer while the sensor accelerates.
"""
from __future__ import annotations

import math
from enum import Enum

import numpy as np

from imu_position.estimation import quaternion as Q


class WorldFrame(str, Enum):
    ENU = 'enu'
    NED = 'ned'


C_ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
Q_ENU_TO_NED = Q.from_matrix(C_ENU_TO_NED)


def vector_to_frame(v, frame: WorldFrame):
    """An ENU vector (tuple of 3) expressed in `frame`."""
    if frame is WorldFrame.NED:
        return (v[1], v[0], -v[2])
    return (v[0], v[1], v[2])


def orientation_to_frame(q, frame: WorldFrame):
    if frame is WorldFrame.NED:
        return Q.normalize(Q.multiply(Q_ENU_TO_NED, q))
    return q


def orientation_from_frame(q, frame: WorldFrame):
    """Inverse of orientation_to_frame: a `frame` quaternion back to ENU."""
    if frame is WorldFrame.NED:
        return Q.normalize(Q.multiply(Q.conjugate(Q_ENU_TO_NED), q))
    return q


def initial_attitude(accel, mag=None):
    """ENU orientation whose world +z matches the measured specific force.

    Without a magnetometer, heading follows the project convention (ZYX yaw 0:
    the horizontal projection of sensor x points along world +x). With one, the
    horizontal part of the field points along world +y (magnetic north).
    """
    a = np.asarray(accel, float)
    na = np.linalg.norm(a)
    if not np.isfinite(na) or na < 1e-6:
        return Q.IDENTITY
    up = a / na
    rows = None
    if mag is not None:
        m = np.asarray(mag, float)
        north = m - np.dot(m, up) * up
        nn = np.linalg.norm(north)
        if np.isfinite(nn) and nn > 1e-3 * max(np.linalg.norm(m), 1e-30):
            north /= nn
            east = np.cross(north, up)
            rows = (east, north, up)
    if rows is None:
        ex = np.array([1.0, 0.0, 0.0])
        if abs(up[0]) > 0.99:  # sensor x near vertical: yaw is undefined, use sensor y instead
            ey = np.array([0.0, 1.0, 0.0])
            y_h = ey - np.dot(ey, up) * up
            y_h /= np.linalg.norm(y_h)
            rows = (np.cross(y_h, up), y_h, up)
        else:
            x_h = ex - np.dot(ex, up) * up
            x_h /= np.linalg.norm(x_h)
            rows = (x_h, np.cross(up, x_h), up)
    # Rows are the world axes expressed in the sensor frame: R (sensor -> world) has them as rows.
    return Q.from_matrix(np.vstack(rows))


def _heading_error(q, mx, my, mz):
    """Rotation about world +z (rad) that turns the field's horizontal part to north (+y)."""
    wx, wy, _ = Q.rotate(q, (mx, my, mz))
    if wx == 0.0 and wy == 0.0:
        return 0.0
    return math.atan2(wx, wy)


class ComplementaryFilter:
    """θ = α(θ + ω·Δt) + (1 − α)·θ_acc, done on quaternions.

    The gyro step is the rectangle rule. The accelerometer step rotates the
    estimate, about a horizontal world axis, by (1 − α)·weight of the angle
    between the measured and the expected up direction; for small angles this
    is exactly the paper's per-angle blend, and it has no Euler wrap or gimbal
    lock. The magnetometer step does the same about world +z for heading only,
    so it cannot disturb tilt.
    """

    name = 'complementary'

    def __init__(self, alpha: float = 0.98, time_constant: float = 0.0):
        self.alpha = alpha
        self.time_constant = time_constant
        self.q = Q.IDENTITY

    def reset(self, q=Q.IDENTITY):
        self.q = q

    def gain(self, dt: float) -> float:
        if self.time_constant > 0.0:
            return dt / (self.time_constant + dt)   # 1 - α with α = τ / (τ + Δt)
        return 1.0 - self.alpha

    def update(self, gx, gy, gz, ax, ay, az, mag, dt, accel_weight=1.0, mag_weight=1.0):
        q = Q.integrate_rectangle(self.q, gx, gy, gz, dt)
        k = self.gain(dt)
        if accel_weight > 0.0 and k > 0.0:
            vx, vy, vz = Q.rotate(q, (ax, ay, az))
            s = math.sqrt(vx * vx + vy * vy)
            if s > 1e-12:
                angle = math.atan2(s, vz) * k * accel_weight
                # axis (v × up)/|v × up| = (vy, -vx, 0)/s
                corr = Q.from_rotation_vector(vy / s * angle, -vx / s * angle, 0.0)
                q = Q.multiply(corr, q)
        if mag is not None and mag_weight > 0.0 and k > 0.0:
            psi = _heading_error(q, *mag) * k * mag_weight
            q = Q.multiply((math.cos(0.5 * psi), 0.0, 0.0, math.sin(0.5 * psi)), q)
        self.q = Q.normalize(q)
        return self.q


class MahonyFilter:
    """Mahony's explicit complementary filter (proportional + integral feedback)."""

    name = 'mahony'

    def __init__(self, kp: float = 1.0, ki: float = 0.0):
        self.kp = kp
        self.ki = ki
        self.q = Q.IDENTITY
        self.integral = (0.0, 0.0, 0.0)

    def reset(self, q=Q.IDENTITY):
        self.q = q
        self.integral = (0.0, 0.0, 0.0)

    def update(self, gx, gy, gz, ax, ay, az, mag, dt, accel_weight=1.0, mag_weight=1.0):
        q = self.q
        ex = ey = ez = 0.0
        na = math.sqrt(ax * ax + ay * ay + az * az)
        if accel_weight > 0.0 and na > 0.0:
            vx, vy, vz = Q.rotate_inverse(q, (0.0, 0.0, 1.0))   # expected up, sensor frame
            ux, uy, uz = ax / na, ay / na, az / na
            ex += accel_weight * (uy * vz - uz * vy)
            ey += accel_weight * (uz * vx - ux * vz)
            ez += accel_weight * (ux * vy - uy * vx)
        if mag is not None and mag_weight > 0.0:
            mx, my, mz = mag
            nm = math.sqrt(mx * mx + my * my + mz * mz)
            if nm > 0.0:
                mx, my, mz = mx / nm, my / nm, mz / nm
                hx, hy, hz = Q.rotate(q, (mx, my, mz))
                bx, by, bz = Q.rotate_inverse(q, (0.0, math.hypot(hx, hy), hz))
                ex += mag_weight * (my * bz - mz * by)
                ey += mag_weight * (mz * bx - mx * bz)
                ez += mag_weight * (mx * by - my * bx)
        if self.ki > 0.0 and (ex or ey or ez):
            ix, iy, iz = self.integral
            self.integral = (ix + self.ki * ex * dt, iy + self.ki * ey * dt, iz + self.ki * ez * dt)
        ix, iy, iz = self.integral
        self.q = Q.integrate_rectangle(q, gx + self.kp * ex + ix, gy + self.kp * ey + iy,
                                       gz + self.kp * ez + iz, dt)
        return self.q


class MadgwickFilter:
    """Madgwick's gradient-descent filter for gravity; heading by a decoupled yaw step."""

    name = 'madgwick'

    def __init__(self, beta: float = 0.1):
        self.beta = beta
        self.q = Q.IDENTITY

    def reset(self, q=Q.IDENTITY):
        self.q = q

    def update(self, gx, gy, gz, ax, ay, az, mag, dt, accel_weight=1.0, mag_weight=1.0):
        w, x, y, z = self.q
        dw = 0.5 * (-x * gx - y * gy - z * gz)
        dx = 0.5 * (w * gx + y * gz - z * gy)
        dy = 0.5 * (w * gy - x * gz + z * gx)
        dz = 0.5 * (w * gz + x * gy - y * gx)
        na = math.sqrt(ax * ax + ay * ay + az * az)
        if accel_weight > 0.0 and na > 0.0:
            ax, ay, az = ax / na, ay / na, az / na
            f1 = 2.0 * (x * z - w * y) - ax
            f2 = 2.0 * (w * x + y * z) - ay
            f3 = 2.0 * (0.5 - x * x - y * y) - az
            sw = -2.0 * y * f1 + 2.0 * x * f2
            sx = 2.0 * z * f1 + 2.0 * w * f2 - 4.0 * x * f3
            sy = -2.0 * w * f1 + 2.0 * z * f2 - 4.0 * y * f3
            sz = 2.0 * x * f1 + 2.0 * y * f2
            ns = math.sqrt(sw * sw + sx * sx + sy * sy + sz * sz)
            if ns > 0.0:
                b = self.beta * accel_weight / ns
                dw -= b * sw
                dx -= b * sx
                dy -= b * sy
                dz -= b * sz
        q = Q.normalize((w + dw * dt, x + dx * dt, y + dy * dt, z + dz * dt))
        if mag is not None and mag_weight > 0.0:
            psi = _heading_error(q, *mag)
            # yaw rate limited by β like the gravity step: |ψ̇| ≤ β·weight (rad/s)
            step = max(-self.beta * mag_weight * dt, min(self.beta * mag_weight * dt, psi))
            q = Q.normalize(Q.multiply((math.cos(0.5 * step), 0.0, 0.0, math.sin(0.5 * step)), q))
        self.q = q
        return q


def make_filter(kind: str, params: dict):
    if kind == 'complementary':
        return ComplementaryFilter(params['alpha'], params['time_constant'])
    if kind == 'mahony':
        return MahonyFilter(params['mahony_kp'], params['mahony_ki'])
    if kind == 'madgwick':
        return MadgwickFilter(params['madgwick_beta'])
    raise ValueError(f'unknown filter type {kind!r}')
