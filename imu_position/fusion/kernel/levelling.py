"""Levelling at rest that estimates the accelerometer bias: a small Kalman filter.

At one attitude a tilt error and the accelerometer bias across gravity look the same; when the
sensor turns between two rests the gyro carries the attitude across the turn while the bias
stays in the sensor frame, so the bias becomes observable. State: u, gravity's direction in
the sensor frame, and b, the bias (m/s²); measurement m̄ = g·u + b (a rest's trusted mean,
exactly linear, so what one attitude cannot resolve stays exactly unobservable). Between rests
u turns with the gyro and its uncertainty grows with the residual gyro bias, the gyro's
cross-axis and scale errors; b takes a random-walk step of accel_model_error per radian that
gravity moved in the sensor frame (scale and cross-axis errors act as a bias at one attitude).
One rest is one measurement, re-solved from its start as its mean is refined; after each
update the estimate is turned about a horizontal world axis so that its up is u. An update
whose innovation is outside its covariance (χ² above CHI2_GATE) is rejected (a "rest" that
was not one, a model that does not fit), and no update turns the estimate further than the
measurement itself supports: beyond the angle between the estimate's up and the rest's mean
gravity direction (plus LIMIT_MARGIN), it is cut short.
docs/estimator.md explains it at length. Parameters: g, accel_bias_prior, accel_model_error,
acc_offset_time_constant (the averaging horizon).
"""
from __future__ import annotations

import math

import numpy as np

from imu_position.fusion.kernel.jit import njit, py_hypot, py_max, py_min, py_pow
from imu_position.fusion.kernel.quaternion import (initial_attitude, q_from_rotvec, q_mul,
                                                   q_normalize, q_rotate, q_rotate_inverse,
                                                   q_to_matrix)

# Prior and model errors (documented in docs/estimator.md).
TILT_PRIOR_STD = math.radians(10.0)       # before the first rest: attitude essentially unknown
GYRO_SCALE_UNCERTAINTY = 0.01             # gyro scale error: tilt error per rad turned about a
                                          # horizontal axis (a yaw turn's goes into heading)
GYRO_MISALIGNMENT = 0.005                 # cross-axis error: tilt error per rad turned, any axis
GYRO_BIAS_RESIDUAL = math.radians(0.01)   # rad/s left after the at-rest gyro bias estimation
UPDATE_INTERVAL = 0.05                    # s of trusted samples between updates within a rest
ACCEL_BIAS_RANDOM_WALK = 0.001            # m/s²/√s: slow bias drift (temperature)
MEAN_NOISE_FLOOR = 0.002                  # m/s²: below this a rest mean is not trusted more
TILT_PRIOR_VAR = TILT_PRIOR_STD ** 2
CHI2_GATE = 16.27                         # χ², 3 degrees of freedom, 99.9 %
LIMIT_MARGIN = math.radians(0.5)

LEVELLING_FIELDS = [
    ('active', np.bool_),            # accel_bias_estimation: kept across resets while on
    ('bias', np.float64, 3),         # b, sensor frame (m/s²)
    ('tilt_var', np.float64),        # rad² per horizontal axis after the last update (NaN: none)
    ('updates', np.int64),
    ('P', np.float64, (6, 6)),       # covariance of (u, b) after the last rest
    ('q_last', np.float64, 4),       # attitude estimate when the last rest ended
    ('has_q_last', np.bool_),
    ('unknown_tilt', np.bool_),      # after an alignment: the tilt prior applies again
    # this rest
    ('in_rest', np.bool_),
    ('w', np.float64),               # averaging weight (s)
    ('rest_mean', np.float64, 3),    # m̄
    ('sq', np.float64),              # weighted mean of |m - mean|² (noise power, 3 axes)
    ('since_update', np.float64),
    ('P_start', np.float64, (6, 6)),
    ('P_post', np.float64, (6, 6)),
    ('has_P_post', np.bool_),
    ('up_start', np.float64, 3),
    ('bias_start', np.float64, 3),
    # since the last rest
    ('motion_time', np.float64),
    ('turned_level', np.float64),    # rad turned about the vertical
    ('turned_tilting', np.float64),  # rad turned about horizontal axes
    # the update due at the next sample (a world rotation vector)
    ('step', np.float64, 3),
    ('has_step', np.bool_),
    ('rejected', np.int64),          # updates outside their covariance
    ('limited', np.int64),           # updates cut to what the measurement supports
]


@njit
def begin_rest_state(lev):
    lev.in_rest = False
    lev.w = 0.0
    lev.rest_mean[:] = 0.0
    lev.sq = 0.0
    lev.since_update = 0.0
    lev.has_P_post = False
    lev.motion_time = 0.0
    lev.turned_level = 0.0
    lev.turned_tilting = 0.0


@njit
def init(lev, p):
    """A fresh filter: no bias, the prior."""
    lev.bias[:] = 0.0
    lev.updates = 0
    lev.tilt_var = math.nan
    lev.P[:, :] = 0.0
    lev.P[3:, 3:] = np.eye(3) * py_pow(p.accel_bias_prior, 2.0)
    lev.has_q_last = False
    lev.unknown_tilt = True
    begin_rest_state(lev)


@njit
def new_prior(lev, p):
    """accel_bias_prior changed: forget what was learnt about the bias."""
    lev.P[3:, :] = 0.0
    lev.P[:, 3:] = 0.0
    lev.P[3:, 3:] = np.eye(3) * py_pow(p.accel_bias_prior, 2.0)
    lev.bias[:] = 0.0


@njit
def realign(lev):
    """The attitude was re-initialised from the accelerometer: its error is unknown again."""
    begin_rest_state(lev)
    lev.unknown_tilt = True


@njit
def moving(lev, dt, w, x, y, z, wx, wy, wz):
    """Between rests: the rate (rad/s, sensor frame) the gyro integrated during dt; q = (w, x,
    y, z) the attitude estimate."""
    lev.motion_time += dt
    # rate about the vertical: sensor-frame up (third row of R) · ω
    vertical = (2.0 * (x * z - w * y) * wx + 2.0 * (y * z + w * x) * wy
                + (1.0 - 2.0 * (x * x + y * y)) * wz)
    total2 = wx * wx + wy * wy + wz * wz
    lev.turned_level += abs(vertical) * dt
    lev.turned_tilting += math.sqrt(py_max(total2 - vertical * vertical, 0.0)) * dt


@njit
def end_rest(lev, qw, qx, qy, qz):
    """Motion started (q: the attitude estimate now): this rest's measurement is final. (A
    rest too short for an update ends too: its mean must not run on into the next rest, at
    another attitude.)"""
    if lev.in_rest:
        if lev.has_P_post:
            lev.P[:, :] = lev.P_post
            lev.q_last[0] = qw
            lev.q_last[1] = qx
            lev.q_last[2] = qy
            lev.q_last[3] = qz
            lev.has_q_last = True
        begin_rest_state(lev)


@njit
def start_rest(lev, p, qw, qx, qy, qz):
    lev.in_rest = True
    u = q_rotate_inverse(qw, qx, qy, qz, 0.0, 0.0, 1.0)
    up = np.array([u[0], u[1], u[2]])
    across = np.eye(3) - np.outer(up, up)        # perpendicular to up
    P = lev.P.copy()
    if lev.unknown_tilt or not lev.has_q_last:
        P[:3, :] = 0.0
        P[:, :3] = 0.0
        P[:3, :3] = across * TILT_PRIOR_VAR
        moved = 0.0
        lev.unknown_tilt = False
    else:
        # carry u across the motion: C = R_now^T R_last (sensor frame, what the gyro turned)
        ql = lev.q_last
        C = q_to_matrix(qw, qx, qy, qz).T @ q_to_matrix(ql[0], ql[1], ql[2], ql[3])
        Fm = np.eye(6)
        Fm[:3, :3] = C
        P = Fm @ P @ Fm.T
        grow = (py_pow(GYRO_BIAS_RESIDUAL * lev.motion_time, 2.0)
                + py_pow(GYRO_SCALE_UNCERTAINTY * lev.turned_tilting, 2.0)
                + py_pow(GYRO_MISALIGNMENT * (lev.turned_tilting + lev.turned_level), 2.0))
        P[:3, :3] += across * grow
        v = q_rotate_inverse(ql[0], ql[1], ql[2], ql[3], 0.0, 0.0, 1.0)
        up_last = np.array([v[0], v[1], v[2]])
        moved = math.acos(py_max(-1.0, py_min(1.0, np.dot(up, up_last))))
    # the bias at this attitude: scale and cross-axis errors move it as gravity moves
    walk = (py_pow(p.accel_model_error * moved, 2.0)
            + py_pow(ACCEL_BIAS_RANDOM_WALK, 2.0) * lev.motion_time)
    P[3:, 3:] += np.eye(3) * walk
    lev.P_start[:, :] = P
    lev.up_start[:] = up
    lev.bias_start[:] = lev.bias
    lev.motion_time = 0.0
    lev.turned_level = 0.0
    lev.turned_tilting = 0.0


@njit
def update(lev, p, dt, qw, qx, qy, qz):
    """The Kalman update of this rest; returns (has_step, rx, ry, rz): the world rotation that
    turns the estimate's up to u."""
    g = p.g
    u0 = lev.up_start.copy()
    b0 = lev.bias_start.copy()
    y = lev.rest_mean - g * u0 - b0
    # noise of the mean (≈ per-sample variance · dt / averaging span)
    noise = (lev.sq / 3.0) * dt / py_max(lev.w, dt) + py_pow(MEAN_NOISE_FLOOR, 2.0)
    P = lev.P_start.copy()
    # H = [g·I, I]: S = g²·Puu + g·(Pub + Pbu) + Pbb + R
    PHt = g * P[:, :3] + P[:, 3:]
    S = g * PHt[:3] + PHt[3:] + np.eye(3) * noise
    if np.dot(y, np.linalg.solve(S, y)) > CHI2_GATE:
        lev.rejected += 1                # not a rest of this model: no update
        return False, 0.0, 0.0, 0.0
    # K is the F-ordered transpose of solve's result; K @ y is then BLAS's gemv on that
    # layout (another layout is another gemv kernel, with other roundings)
    K = np.asfortranarray(np.linalg.solve(S, np.ascontiguousarray(PHt.T)).T)
    x = K @ y
    P_post = P - K @ np.ascontiguousarray(PHt.T)
    lev.P_post[:, :] = P_post
    lev.has_P_post = True
    lev.updates += 1
    lev.tilt_var = np.trace(P_post[:3, :3]) / 2.0
    lev.bias[:] = b0 + x[3:]
    u = u0 + x[:3]
    u /= math.sqrt(np.dot(u, u))
    vx, vy, vz = q_rotate(qw, qx, qy, qz, u[0], u[1], u[2])
    s = py_hypot(vx, vy)
    if s < 1e-15:
        return False, 0.0, 0.0, 0.0
    angle = math.atan2(s, vz)
    # what the measurement supports: the angle to the rest's own gravity direction
    mb = lev.rest_mean - lev.bias
    wx, wy, wz = q_rotate(qw, qx, qy, qz, mb[0], mb[1], mb[2])
    supported = math.atan2(py_hypot(wx, wy), wz) + LIMIT_MARGIN
    if angle > supported:
        lev.limited += 1
        angle = supported
    return True, vy / s * angle, -vx / s * angle, 0.0


@njit
def add_rest_sample(lev, p, dt, ax, ay, az, qw, qx, qy, qz):
    """A trusted at-rest accelerometer sample; an update every UPDATE_INTERVAL goes into
    lev.step (applied at the next sample)."""
    if not lev.in_rest:
        start_rest(lev, p, qw, qx, qy, qz)
    w = py_min(lev.w + dt, p.acc_offset_time_constant)
    k = dt / w
    m0, m1, m2 = lev.rest_mean[0], lev.rest_mean[1], lev.rest_mean[2]
    dx, dy, dz = ax - m0, ay - m1, az - m2
    lev.rest_mean[0] = m0 + k * dx
    lev.rest_mean[1] = m1 + k * dy
    lev.rest_mean[2] = m2 + k * dz
    # exponentially weighted variance (West's recursion)
    lev.sq = (1.0 - k) * (lev.sq + k * (dx * dx + dy * dy + dz * dz))
    lev.w = w
    lev.since_update += dt
    if lev.since_update < UPDATE_INTERVAL:
        has, rx, ry, rz = False, 0.0, 0.0, 0.0
    else:
        lev.since_update = 0.0
        has, rx, ry, rz = update(lev, p, dt, qw, qx, qy, qz)
    lev.has_step = has
    lev.step[0] = rx
    lev.step[1] = ry
    lev.step[2] = rz


@njit
def apply_step(lev, align, use_mag, qw, qx, qy, qz):
    """q tilted by the pending update, exp(step) ⊗ q. Without a magnetometer the heading is
    the alignment's (yaw 0: sensor x's horizontal projection along world +x), computed from the
    up the estimate had then; a better up moves that reference too, so the estimate becomes
    the alignment attitude from the better up (carried back through what the gyro turned
    since) followed by that same turn: the tilt is corrected the same way, and the heading
    the alignment got wrong with it. Updates align.q."""
    r = lev.step
    c = q_from_rotvec(r[0], r[1], r[2])
    m = q_mul(c[0], c[1], c[2], c[3], qw, qx, qy, qz)
    qt = q_normalize(m[0], m[1], m[2], m[3])
    if use_mag or not align.has_q:
        return qt
    a = align.q
    turned = q_mul(a[0], -a[1], -a[2], -a[3], qw, qx, qy, qz)     # q = q_align ⊗ turned
    u = q_rotate_inverse(qt[0], qt[1], qt[2], qt[3], 0.0, 0.0, 1.0)
    up = q_rotate(turned[0], turned[1], turned[2], turned[3], u[0], u[1], u[2])
    qa = initial_attitude(up[0], up[1], up[2], False, 0.0, 0.0, 0.0)
    a[0] = qa[0]
    a[1] = qa[1]
    a[2] = qa[2]
    a[3] = qa[3]
    m = q_mul(qa[0], qa[1], qa[2], qa[3], turned[0], turned[1], turned[2], turned[3])
    return q_normalize(m[0], m[1], m[2], m[3])
