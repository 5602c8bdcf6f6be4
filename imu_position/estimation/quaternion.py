"""Hamilton quaternions stored (w, x, y, z); q rotates sensor vectors into the world.

The scalar functions work on plain float tuples because the streaming pipeline
calls them once per sample, where numpy's per-call overhead dominates. The
array functions (suffix _array) are vectorised over rows for offline use.
"""
from __future__ import annotations

import math

import numpy as np

IDENTITY = (1.0, 0.0, 0.0, 0.0)


def multiply(p, q):
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return (pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw)


def conjugate(q):
    return (q[0], -q[1], -q[2], -q[3])


def normalize(q):
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n == 0.0:
        return IDENTITY
    if w < 0.0:  # keep w >= 0 so that outputs are continuous and comparable
        n = -n
    return (w / n, x / n, y / n, z / n)


def rotate(q, v):
    """q ⊗ v ⊗ q*, i.e. sensor -> world for our convention."""
    w, x, y, z = q
    vx, vy, vz = v
    # t = 2 q_vec × v ; v' = v + w t + q_vec × t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (vx + w * tx + (y * tz - z * ty),
            vy + w * ty + (z * tx - x * tz),
            vz + w * tz + (x * ty - y * tx))


def rotate_inverse(q, v):
    """q* ⊗ v ⊗ q, i.e. world -> sensor."""
    return rotate((q[0], -q[1], -q[2], -q[3]), v)


def from_rotation_vector(rx, ry, rz):
    """Quaternion of a rotation by |r| about r/|r| (exact exponential map)."""
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle < 1e-12:
        return normalize((1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz))
    s = math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), rx * s, ry * s, rz * s)


def to_rotation_vector(q):
    w, x, y, z = normalize(q)
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    angle = 2.0 * math.atan2(s, w)
    return (x * angle / s, y * angle / s, z * angle / s)


def integrate_rectangle(q, wx, wy, wz, dt):
    """One gyro step by the rectangle rule: q + ½ q ⊗ (0, ω) dt, renormalised.

    This is the quaternion form of the paper's θ + ω·Δt. At 512 Hz and 2000 °/s
    the first-order step differs from the exact exponential by < 1e-4 rad per step.
    """
    h = 0.5 * dt
    qw, qx, qy, qz = q
    return normalize((qw - h * (qx * wx + qy * wy + qz * wz),
                      qx + h * (qw * wx + qy * wz - qz * wy),
                      qy + h * (qw * wy - qx * wz + qz * wx),
                      qz + h * (qw * wz + qx * wy - qy * wx)))


def from_matrix(m) -> tuple:
    """Quaternion (w >= 0) of a proper rotation matrix (Shepperd's method)."""
    m = np.asarray(m, dtype=float)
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
    return normalize(tuple(float(v) for v in q))


def to_matrix(q) -> np.ndarray:
    w, x, y, z = normalize(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def from_euler_zyx(yaw, pitch, roll):
    """q = Rz(yaw) Ry(pitch) Rx(roll), the aerospace ZYX sequence."""
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    return normalize((cr * cp * cy + sr * sp * sy,
                      sr * cp * cy - cr * sp * sy,
                      cr * sp * cy + sr * cp * sy,
                      cr * cp * sy - sr * sp * cy))


def to_euler_zyx(q):
    """(yaw, pitch, roll) of q = Rz Ry Rx."""
    w, x, y, z = normalize(q)
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    return yaw, pitch, roll


def angle_between(p, q) -> float:
    """Smallest rotation angle (rad) taking p to q."""
    d = abs(p[0] * q[0] + p[1] * q[1] + p[2] * q[2] + p[3] * q[3])
    return 2.0 * math.acos(min(1.0, d))


# ---- vectorised, rows of (w, x, y, z) ----------------------------------------

def multiply_array(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    p = np.asarray(p, float)
    q = np.asarray(q, float)
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack([pw * qw - px * qx - py * qy - pz * qz,
                     pw * qx + px * qw + py * qz - pz * qy,
                     pw * qy - px * qz + py * qw + pz * qx,
                     pw * qz + px * qy - py * qx + pz * qw], axis=-1)


def rotate_array(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate rows of v by rows of q (sensor -> world)."""
    q = np.asarray(q, float)
    v = np.asarray(v, float)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def angle_between_array(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    d = np.abs(np.sum(np.asarray(p, float) * np.asarray(q, float), axis=-1))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))
