"""Hamilton quaternions (w, x, y, z) as tuples; q rotates sensor vectors into the world.

The scalar algebra is the kernel's (kernel/quaternion.py), run interpreted here with a
tuple-argument API for nodes, tests and offline tools; the array functions (suffix _array)
are vectorised over rows for offline use. Not the per-sample chain.
"""
from __future__ import annotations

import math

import numpy as np

from imu_position.fusion.kernel import quaternion as _kq
from imu_position.fusion.kernel.jit import interpreted

IDENTITY = _kq.IDENTITY
_mul, _normalize = interpreted(_kq.q_mul), interpreted(_kq.q_normalize)
_rotate, _rotate_inverse = interpreted(_kq.q_rotate), interpreted(_kq.q_rotate_inverse)
_from_rotvec, _integrate = interpreted(_kq.q_from_rotvec), interpreted(_kq.q_integrate)
_from_matrix, _to_matrix = interpreted(_kq.q_from_matrix), interpreted(_kq.q_to_matrix)


def multiply(p, q):
    return _mul(*p, *q)


def conjugate(q):
    return (q[0], -q[1], -q[2], -q[3])


def normalize(q):
    """Unit quaternion with w >= 0."""
    return _normalize(*q)


def rotate(q, v):
    """q ⊗ v ⊗ q*, i.e. sensor -> world for our convention."""
    return _rotate(*q, *v)


def rotate_inverse(q, v):
    """q* ⊗ v ⊗ q, i.e. world -> sensor."""
    return _rotate_inverse(*q, *v)


def from_rotation_vector(rx, ry, rz):
    """Quaternion of a rotation by |r| about r/|r| (exact exponential map)."""
    return _from_rotvec(rx, ry, rz)


def integrate_rectangle(q, wx, wy, wz, dt):
    """One gyro step by the rectangle rule: q + ½ q ⊗ (0, ω) dt, renormalised."""
    return _integrate(*q, wx, wy, wz, dt)


def from_matrix(m) -> tuple:
    """Quaternion (w >= 0) of a proper rotation matrix (Shepperd's method)."""
    return tuple(float(v) for v in _from_matrix(np.asarray(m, dtype=float)))


def to_matrix(q) -> np.ndarray:
    return _to_matrix(*q)


def to_rotation_vector(q):
    w, x, y, z = normalize(q)
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    angle = 2.0 * math.atan2(s, w)
    return (x * angle / s, y * angle / s, z * angle / s)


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
