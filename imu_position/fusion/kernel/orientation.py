"""Orientation filters on quaternions (ENU), with per-sample accelerometer and magnetometer
weights in [0, 1] by which the step gates them.

complementary: the paper's θ = α(θ + ω·Δt) + (1 − α)·θ_acc: the rectangle-rule gyro step, then
a rotation about a horizontal world axis by (1 − α)·weight of the angle between measured and
expected up (no Euler angles), and the same about world +z for the magnetometer's heading;
time_constant τ > 0 makes 1 − α = Δt / (τ + Δt). mahony: proportional + integral feedback.
madgwick: gradient descent for gravity, a decoupled yaw step limited by β. REPLAY: the given
orientation of the sample (replayed_q), for comparing filters (benchmarks/peers.py).
"""
from __future__ import annotations

import math

import numpy as np

from imu_position.fusion.kernel.choices import COMPLEMENTARY, MAHONY, REPLAY
from imu_position.fusion.kernel.jit import njit, py_hypot, py_max, py_min
from imu_position.fusion.kernel.quaternion import (q_from_rotvec, q_integrate, q_mul,
                                                   q_normalize, q_rotate, q_rotate_inverse)

FILTER_FIELDS = [
    ('kind', np.int64),              # a choices code (FILTER_TYPES, or REPLAY)
    ('q', np.float64, 4),            # the attitude, sensor -> world (ENU)
    ('integral', np.float64, 3),     # Mahony's integral term
    ('replayed_q', np.float64, 4),   # REPLAY: this sample's given orientation
]


@njit
def heading_error(w, x, y, z, mx, my, mz):
    """Rotation about world +z (rad) that turns the field's horizontal part to north (+y)."""
    wx, wy, _ = q_rotate(w, x, y, z, mx, my, mz)
    if wx == 0.0 and wy == 0.0:
        return 0.0
    return math.atan2(wx, wy)


@njit
def complementary_gain(p, dt):
    """1 − α of the complementary filter at this step."""
    if p.time_constant > 0.0:
        return dt / (p.time_constant + dt)   # α = τ / (τ + Δt)
    return 1.0 - p.alpha


@njit
def weight_for(f, p, dt, tau):
    """The accelerometer weight in [0, 1] at which the filter corrects the tilt with the time
    constant tau (s): its correction rate is (1 − α)/Δt, k_P or β."""
    if f.kind == COMPLEMENTARY:
        rate = complementary_gain(p, dt) / dt
    elif f.kind == MAHONY:
        rate = p.mahony_kp
    else:
        rate = p.madgwick_beta
    if rate <= 0.0 or tau <= 0.0:
        return 0.0
    return py_min(1.0, 1.0 / (tau * rate))


@njit
def filter_update(f, p, gx, gy, gz, ax, ay, az, has_mag, mx, my, mz, dt, accel_weight,
                  mag_weight):
    """The filter's update (p: the parameters record); the new q in f.q and returned."""
    qw, qx, qy, qz = f.q[0], f.q[1], f.q[2], f.q[3]
    if f.kind == COMPLEMENTARY:
        q = q_integrate(qw, qx, qy, qz, gx, gy, gz, dt)
        k = complementary_gain(p, dt)
        if accel_weight > 0.0 and k > 0.0:
            vx, vy, vz = q_rotate(q[0], q[1], q[2], q[3], ax, ay, az)
            s = math.sqrt(vx * vx + vy * vy)
            if s > 1e-12:
                angle = math.atan2(s, vz) * k * accel_weight
                # axis (v × up)/|v × up| = (vy, -vx, 0)/s
                c = q_from_rotvec(vy / s * angle, -vx / s * angle, 0.0)
                q = q_mul(c[0], c[1], c[2], c[3], q[0], q[1], q[2], q[3])
        if has_mag and mag_weight > 0.0 and k > 0.0:
            psi = heading_error(q[0], q[1], q[2], q[3], mx, my, mz) * k * mag_weight
            q = q_mul(math.cos(0.5 * psi), 0.0, 0.0, math.sin(0.5 * psi),
                      q[0], q[1], q[2], q[3])
        q = q_normalize(q[0], q[1], q[2], q[3])
    elif f.kind == MAHONY:
        ex = ey = ez = 0.0
        na = math.sqrt(ax * ax + ay * ay + az * az)
        if accel_weight > 0.0 and na > 0.0:
            vx, vy, vz = q_rotate_inverse(qw, qx, qy, qz, 0.0, 0.0, 1.0)   # expected up
            ux, uy, uz = ax / na, ay / na, az / na
            ex += accel_weight * (uy * vz - uz * vy)
            ey += accel_weight * (uz * vx - ux * vz)
            ez += accel_weight * (ux * vy - uy * vx)
        if has_mag and mag_weight > 0.0:
            nm = math.sqrt(mx * mx + my * my + mz * mz)
            if nm > 0.0:
                mx, my, mz = mx / nm, my / nm, mz / nm
                hx, hy, hz = q_rotate(qw, qx, qy, qz, mx, my, mz)
                bx, by, bz = q_rotate_inverse(qw, qx, qy, qz, 0.0, py_hypot(hx, hy), hz)
                ex += mag_weight * (my * bz - mz * by)
                ey += mag_weight * (mz * bx - mx * bz)
                ez += mag_weight * (mx * by - my * bx)
        ki = p.mahony_ki
        if ki > 0.0 and (ex != 0.0 or ey != 0.0 or ez != 0.0):
            f.integral[0] = f.integral[0] + ki * ex * dt
            f.integral[1] = f.integral[1] + ki * ey * dt
            f.integral[2] = f.integral[2] + ki * ez * dt
        ix, iy, iz = f.integral[0], f.integral[1], f.integral[2]
        kp = p.mahony_kp
        q = q_integrate(qw, qx, qy, qz, gx + kp * ex + ix, gy + kp * ey + iy,
                        gz + kp * ez + iz, dt)
    elif f.kind == REPLAY:
        q = (f.replayed_q[0], f.replayed_q[1], f.replayed_q[2], f.replayed_q[3])
    else:                  # madgwick
        w, x, y, z = qw, qx, qy, qz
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
                b = p.madgwick_beta * accel_weight / ns
                dw -= b * sw
                dx -= b * sx
                dy -= b * sy
                dz -= b * sz
        q = q_normalize(w + dw * dt, x + dx * dt, y + dy * dt, z + dz * dt)
        if has_mag and mag_weight > 0.0:
            psi = heading_error(q[0], q[1], q[2], q[3], mx, my, mz)
            # yaw rate limited by β like the gravity step: |ψ̇| ≤ β·weight (rad/s)
            lim = p.madgwick_beta * mag_weight * dt
            step = py_max(-p.madgwick_beta * mag_weight * dt, py_min(lim, psi))
            c = q_mul(math.cos(0.5 * step), 0.0, 0.0, math.sin(0.5 * step),
                      q[0], q[1], q[2], q[3])
            q = q_normalize(c[0], c[1], c[2], c[3])
    set_q(f, q)
    return q


@njit
def set_q(f, q):
    f.q[0] = q[0]
    f.q[1] = q[1]
    f.q[2] = q[2]
    f.q[3] = q[3]


@njit
def filter_reset(f, q):
    """A new attitude (alignment); a replayed orientation stays what it is."""
    if f.kind == REPLAY:
        return
    set_q(f, q)
    f.integral[:] = 0.0


@njit
def run_filter(filter_arg, params_arg, t, gyro, accel, mag, use_mag, start, stop, q_out):
    """Samples max(start, 1)..stop-1 of a log through the filter, without gating or bias
    (paper mode), into q_out: sample i uses Δt = t[i] - t[i-1] (0 when not positive) and its
    magnetometer row when use_mag and the row is finite. (An entry point: records in [0].)"""
    f, p = filter_arg[0], params_arg[0]
    for i in range(max(start, 1), stop):
        dt = t[i] - t[i - 1]
        d = dt if dt > 0 else 0.0
        m0, m1, m2 = mag[i, 0], mag[i, 1], mag[i, 2]
        has_mag = use_mag and math.isfinite(m0) and math.isfinite(m1) and math.isfinite(m2)
        q = filter_update(f, p, gyro[i, 0], gyro[i, 1], gyro[i, 2], accel[i, 0], accel[i, 1],
                          accel[i, 2], has_mag, m0, m1, m2, d, 1.0, 1.0)
        q_out[i, 0], q_out[i, 1], q_out[i, 2], q_out[i, 3] = q
