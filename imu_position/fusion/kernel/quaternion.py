"""Hamilton quaternions (w, x, y, z) on scalars; q rotates sensor vectors into the world.

Functions take and return plain tuples of floats (what numba keeps in registers).
imu_position/quaternion.py offers them with a tuple-argument API, plus vectorised helpers.
"""
from __future__ import annotations

import math

import numpy as np

from imu_position.fusion.kernel.jit import njit, py_max

IDENTITY = (1.0, 0.0, 0.0, 0.0)


@njit
def q_mul(pw, px, py, pz, qw, qx, qy, qz):
    return (pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw)


@njit
def q_normalize(w, x, y, z):
    """Unit quaternion with w >= 0 (outputs stay continuous and comparable)."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n == 0.0:
        return (1.0, 0.0, 0.0, 0.0)
    if w < 0.0:
        n = -n
    return (w / n, x / n, y / n, z / n)


@njit
def q_rotate(w, x, y, z, vx, vy, vz):
    """q ⊗ v ⊗ q*: sensor -> world. t = 2 q_vec × v; v' = v + w t + q_vec × t."""
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (vx + w * tx + (y * tz - z * ty),
            vy + w * ty + (z * tx - x * tz),
            vz + w * tz + (x * ty - y * tx))


@njit
def q_rotate_inverse(w, x, y, z, vx, vy, vz):
    """q* ⊗ v ⊗ q: world -> sensor."""
    return q_rotate(w, -x, -y, -z, vx, vy, vz)


@njit
def rotate_rows(q, v, out):
    """Rows of v (N, 3) rotated by the rows of q (N, 4) into out (N, 3)."""
    for i in range(q.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = q_rotate(q[i, 0], q[i, 1], q[i, 2], q[i, 3], v[i, 0],
                                                   v[i, 1], v[i, 2])


@njit
def q_from_rotvec(rx, ry, rz):
    """Rotation by |r| about r/|r| (the exact exponential map)."""
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle < 1e-12:
        return q_normalize(1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz)
    s = math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), rx * s, ry * s, rz * s)


@njit
def q_integrate(qw, qx, qy, qz, wx, wy, wz, dt):
    """One gyro step by the rectangle rule, q + ½ q ⊗ (0, ω) dt, renormalised: the quaternion
    form of the paper's θ + ω·Δt (at 512 Hz and 2000 °/s < 1e-4 rad per step from exact)."""
    h = 0.5 * dt
    return q_normalize(qw - h * (qx * wx + qy * wy + qz * wz),
                       qx + h * (qw * wx + qy * wz - qz * wy),
                       qy + h * (qw * wy - qx * wz + qz * wx),
                       qz + h * (qw * wz + qx * wy - qy * wx))


@njit
def q_from_matrix(m):
    """Quaternion (w >= 0) of a proper rotation matrix (Shepperd's method)."""
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = ((m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s)
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = ((m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s)
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = ((m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s)
    return q_normalize(q[0], q[1], q[2], q[3])


@njit
def q_to_matrix(qw, qx, qy, qz):
    w, x, y, z = q_normalize(qw, qx, qy, qz)
    m = np.empty((3, 3))
    m[0, 0] = 1 - 2 * (y * y + z * z)
    m[0, 1] = 2 * (x * y - w * z)
    m[0, 2] = 2 * (x * z + w * y)
    m[1, 0] = 2 * (x * y + w * z)
    m[1, 1] = 1 - 2 * (x * x + z * z)
    m[1, 2] = 2 * (y * z - w * x)
    m[2, 0] = 2 * (x * z - w * y)
    m[2, 1] = 2 * (y * z + w * x)
    m[2, 2] = 1 - 2 * (x * x + y * y)
    return m


@njit
def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


@njit
def initial_attitude(ax, ay, az, has_mag, mx, my, mz):
    """ENU attitude whose world +z is the measured specific force. Heading: with a magnetometer
    the field's horizontal part along world +y (magnetic north); without, the project's
    convention (ZYX yaw 0: sensor x's horizontal projection along world +x; sensor y's when x
    is near vertical). The rows of R (sensor -> world) are the world axes in the sensor frame."""
    a = np.array([ax, ay, az])
    na = math.sqrt(np.dot(a, a))
    if not math.isfinite(na) or na < 1e-6:
        return (1.0, 0.0, 0.0, 0.0)
    up = a / na
    rows = np.empty((3, 3))
    done = False
    if has_mag:
        m = np.array([mx, my, mz])
        north = m - np.dot(m, up) * up
        nn = math.sqrt(np.dot(north, north))
        if math.isfinite(nn) and nn > 1e-3 * py_max(math.sqrt(np.dot(m, m)), 1e-30):
            north /= nn
            rows[0] = _cross(north, up)
            rows[1] = north
            rows[2] = up
            done = True
    if not done:
        if abs(up[0]) > 0.99:
            ey = np.array([0.0, 1.0, 0.0])
            y_h = ey - np.dot(ey, up) * up
            y_h /= math.sqrt(np.dot(y_h, y_h))
            rows[0] = _cross(y_h, up)
            rows[1] = y_h
            rows[2] = up
        else:
            ex = np.array([1.0, 0.0, 0.0])
            x_h = ex - np.dot(ex, up) * up
            x_h /= math.sqrt(np.dot(x_h, x_h))
            rows[0] = x_h
            rows[1] = _cross(up, x_h)
            rows[2] = up
    return q_from_matrix(rows)
