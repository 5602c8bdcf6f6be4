"""World frames: everything is computed in ENU (x East, y North, z Up); NED outputs are
converted here, the only place: v_ned = C v_enu, q_ned = c ⊗ q_enu (c the quaternion of C),
C mapping East -> y, North -> x, Up -> -z (both frames share the yaw-zero start).
"""
from __future__ import annotations

from imu_position.fusion.kernel.choices import NED
from imu_position.fusion.kernel.jit import njit
from imu_position.fusion.kernel.quaternion import q_mul, q_normalize

C_ENU_TO_NED = ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0))
# its quaternion (q_from_matrix, as computed)
Q_ENU_TO_NED = (0.0, 0.7071067811865475, 0.7071067811865476, 0.0)


@njit
def vector_to_frame(frame, x, y, z):
    """An ENU vector in `frame` (a WORLD_FRAMES code)."""
    if frame == NED:
        return y, x, -z
    return x, y, z


@njit
def orientation_to_frame(frame, w, x, y, z):
    if frame == NED:
        c = Q_ENU_TO_NED
        m = q_mul(c[0], c[1], c[2], c[3], w, x, y, z)
        return q_normalize(m[0], m[1], m[2], m[3])
    return w, x, y, z


@njit
def rows_to_frame(frame, rows, out):
    """(K, 3) ENU rows into out (K, 3) in `frame`."""
    for k in range(rows.shape[0]):
        out[k, 0], out[k, 1], out[k, 2] = vector_to_frame(frame, rows[k, 0], rows[k, 1],
                                                          rows[k, 2])


@njit
def orientations_to_frame(frame, rows, out):
    """(K, 4) ENU orientations into out (K, 4) in `frame`."""
    for k in range(rows.shape[0]):
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = orientation_to_frame(
            frame, rows[k, 0], rows[k, 1], rows[k, 2], rows[k, 3])
