"""Small synthetic IMU generators with exact truth for the fusion tests.

(The bench simulator in imu_position.simulation is the realistic one; these are
minimal and self-contained so the fusion tests do not depend on it.)
"""
from __future__ import annotations

import math

import numpy as np

from imu_position.data import ImuLog
from imu_position import quaternion as Q

G = 9.80665


def raised_cosine_pulse(t, t0, duration, peak):
    """Acceleration pulse of area peak*duration/2 starting at t0."""
    x = (t - t0) / duration
    inside = (x >= 0) & (x < 1)
    return np.where(inside, 0.5 * peak * (1 - np.cos(2 * math.pi * x)), 0.0)


def linear_moves(displacements, direction=(0.0, 1.0, 0.0), speed=0.1, peak_acc=1.0, pause=1.0,
                 lead=1.0, rate=512.0, q_sensor=Q.IDENTITY, accel_noise=0.0, gyro_noise=0.0,
                 accel_bias=(0.0, 0.0, 0.0), gyro_bias=(0.0, 0.0, 0.0), seed=0):
    """Straight moves along a world direction with a fixed sensor attitude (ENU truth).

    Each move: raised-cosine acceleration pulse to `speed`, cruise, symmetric
    deceleration, then `pause` s at rest. Returns (ImuLog, truth dict).
    Noise values are per-sample standard deviations.
    """
    u = np.asarray(direction, float)
    u /= np.linalg.norm(u)
    t_pulse = 2 * speed / peak_acc
    events = []
    t_cursor = lead
    for d in displacements:
        sign = math.copysign(1.0, d)
        cruise = abs(d) / speed - t_pulse
        assert cruise >= 0, 'move too short for this speed/acceleration'
        events.append((t_cursor, sign))
        events.append((t_cursor + t_pulse + cruise, -sign))
        t_cursor += 2 * t_pulse + cruise + pause
    n = int(round(t_cursor * rate)) + 1
    t = np.arange(n) / rate
    a_along = np.zeros(n)
    for t0, s in events:
        a_along += s * raised_cosine_pulse(t, t0, t_pulse, peak_acc)
    dt = 1.0 / rate
    # exact-enough truth by fine trapezoid integration of the analytic acceleration
    v_along = np.concatenate([[0.0], np.cumsum(0.5 * (a_along[1:] + a_along[:-1]) * dt)])
    p_along = np.concatenate([[0.0], np.cumsum(0.5 * (v_along[1:] + v_along[:-1]) * dt)])
    acc_w = a_along[:, None] * u[None, :]
    pos_w = p_along[:, None] * u[None, :]
    vel_w = v_along[:, None] * u[None, :]
    q = np.tile(np.array(q_sensor, float), (n, 1))
    f_world = acc_w + np.array([0.0, 0.0, G])
    q_inv = q * np.array([1, -1, -1, -1])
    f_sensor = Q.rotate_array(q_inv, f_world)
    rng = np.random.default_rng(seed)
    accel = f_sensor + np.asarray(accel_bias) + accel_noise * rng.standard_normal((n, 3))
    gyro = np.asarray(gyro_bias) + gyro_noise * rng.standard_normal((n, 3)) + np.zeros((n, 3))
    log = ImuLog(t=t, gyro=gyro, accel=accel, mag=np.full((n, 3), np.nan), sample_rate=rate,
                 source='synthetic linear_moves')
    ends = []
    for k in range(0, len(events), 2):
        t_end = events[k + 1][0] + t_pulse
        ends.append(t_end)
    return log, {'t': t, 'position': pos_w, 'velocity': vel_w, 'orientation': q,
                 'move_ends': ends, 'pause': pause}


def constant_rotation(rate_vec, duration=2.0, rate=512.0, q0=Q.IDENTITY, lead=0.5):
    """Rest for `lead` s, then a constant body rate (rad/s). Exact truth orientation."""
    n = int(round((lead + duration) * rate)) + 1
    t = np.arange(n) / rate
    w = np.asarray(rate_vec, float)
    moving = t > lead
    gyro = np.where(moving[:, None], w[None, :], 0.0)
    q = np.empty((n, 4))
    for i in range(n):
        ang = max(t[i] - lead, 0.0)
        # with the samples' rectangle rule, rate w applies from the first sample after lead
        q[i] = Q.multiply(q0, Q.from_rotation_vector(*(w * ang)))
    q_inv = q * np.array([1, -1, -1, -1])
    accel = Q.rotate_array(q_inv, np.tile([0.0, 0.0, G], (n, 1)))
    log = ImuLog(t=t, gyro=gyro, accel=accel, mag=np.full((n, 3), np.nan), sample_rate=rate,
                 source='synthetic constant_rotation')
    return log, {'t': t, 'orientation': q}


def test_generator_truth_consistent():
    log, truth = linear_moves([0.1, -0.1], accel_noise=0.0)
    # the move returns to start and the end velocity is zero
    assert abs(truth['position'][-1]).max() < 1e-6
    i_end = np.searchsorted(truth['t'], truth['move_ends'][0]) + 5
    assert abs(truth['position'][i_end, 1] - 0.1) < 1e-4
    # at rest the accelerometer reads +g along the sensor's up
    assert np.allclose(log.accel[0], [0.0, 0.0, G])
