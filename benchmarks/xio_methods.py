"""x-io's two public position scripts, as simple peers, re-implemented from their published
descriptions (xioTechnologies/Gait-Tracking-With-x-IMU and Oscillatory-Motion-Tracking-With-x-IMU
describe the methods in their READMEs and video; no code of theirs is used here).

Both are offline: they filter forwards and backwards (zero phase) and remove drift with the
knowledge of where each motion ends, which a live estimator cannot. They run on an ImuLog
(rad/s, m/s^2) and return positions (N, 3) in an ENU-like world frame whose heading is the
sensor's at the start.

gait_tracking   foot-mounted: stationary where the high-passed, rectified, low-passed |a| is
                small; a Mahony AHRS with its accelerometer gain on only while stationary;
                velocity zeroed while stationary and its drift removed linearly over every
                non-stationary period; integrated to position.
oscillatory     continuous motion about a point: Mahony AHRS (gain 1); world acceleration
                integrated to velocity, high-passed; integrated to position, high-passed
                (first-order Butterworth, 0.1 Hz, forwards and backwards).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.signal import butter, filtfilt

G = 9.80665


def _multiply(p, q):
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return np.array([pw * qw - px * qx - py * qy - pz * qz, pw * qx + px * qw + py * qz - pz * qy,
                     pw * qy - px * qz + py * qw + pz * qx, pw * qz + px * qy - py * qx + pz * qw])


def _matrix(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _mahony(q, gyro, accel, kp, dt):
    """One Mahony step (proportional only) on the sensor -> world quaternion q."""
    n = np.linalg.norm(accel)
    if kp > 0.0 and n > 0.0:
        w, x, y, z = q
        up = np.array([2 * (x * z - w * y), 2 * (w * x + y * z), w * w - x * x - y * y + z * z])
        gyro = gyro + kp * np.cross(accel / n, up)
    q = q + 0.5 * _multiply(q, (0.0, *gyro)) * dt
    return q / np.linalg.norm(q)


def _converged_start(accel_mean, dt, kp=1.0, iterations=2000):
    q = np.array([1.0, 0.0, 0.0, 0.0])
    for _ in range(iterations):
        q = _mahony(q, np.zeros(3), accel_mean, kp, dt)
    return q


def _world_acceleration(log, kp_of_sample, init_s=2.0):
    dt = 1.0 / float(log.sample_rate)
    n0 = max(1, int(init_s * log.sample_rate))
    q = _converged_start(log.accel[:n0].mean(axis=0), dt)
    out = np.empty((len(log), 3))
    quats = np.empty((len(log), 4))
    for i in range(len(log)):
        q = _mahony(q, log.gyro[i], log.accel[i], kp_of_sample(i), dt)
        quats[i] = q
        out[i] = _matrix(q) @ log.accel[i]
    out[:, 2] -= G
    return out, quats


def xio_stationary(log, threshold_g: float = 0.05) -> np.ndarray:
    """|a| high-passed at 0.001 Hz, rectified, low-passed at 5 Hz (zero phase), below 0.05 g."""
    rate = float(log.sample_rate)
    mag = np.linalg.norm(log.accel, axis=1) / G
    b, a = butter(1, 2 * 0.001 / rate, 'high')
    mag = np.abs(filtfilt(b, a, mag))
    b, a = butter(1, 2 * 5.0 / rate, 'low')
    return filtfilt(b, a, mag) < threshold_g


def gait_tracking(log):
    """(position (N, 3), stationary (N,)) by x-io's gait-tracking method."""
    still = xio_stationary(log)
    acc, _ = _world_acceleration(log, lambda i: 0.5 if still[i] else 0.0)
    return _zupt_position(acc, still, 1.0 / float(log.sample_rate)), still


def gait_position(log, orientation):
    """(position (N, 3), stationary (N,)): x-io's gait-tracking position chain (its stationary
    detector, velocity zeroed while stationary and its drift removed linearly over every
    non-stationary period) on the given attitudes (N, 4, sensor -> ENU) instead of its AHRS."""
    from imu_position.quaternion import rotate_array
    acc = rotate_array(np.asarray(orientation, float), log.accel)
    acc[:, 2] -= G
    still = xio_stationary(log)
    return _zupt_position(acc, still, 1.0 / float(log.sample_rate)), still


def _zupt_position(acc, still, dt):
    vel = np.zeros_like(acc)
    for i in range(1, len(acc)):
        vel[i] = 0.0 if still[i] else vel[i - 1] + acc[i] * dt
    edges = np.diff(still.astype(int))
    starts = np.where(edges == -1)[0] + 1
    ends = np.where(edges == 1)[0] + 1
    for s in starts:
        later = ends[ends > s]
        if not len(later):
            break
        e = later[0]
        rate = vel[e - 1] / (e - s)
        vel[s:e] -= np.outer(np.arange(1, e - s + 1), rate)
    return np.cumsum(vel * dt, axis=0)


def oscillatory(log, cutoff_hz: float = 0.1):
    """(position (N, 3), orientation (N, 4)) by x-io's oscillatory-motion method."""
    dt = 1.0 / float(log.sample_rate)
    acc, quats = _world_acceleration(log, lambda i: 1.0)
    b, a = butter(1, 2 * cutoff_hz / float(log.sample_rate), 'high')
    vel = filtfilt(b, a, np.cumsum(acc * dt, axis=0), axis=0)
    pos = filtfilt(b, a, np.cumsum(vel * dt, axis=0), axis=0)
    return pos, quats


def heading_removed(q: np.ndarray) -> np.ndarray:
    """The same attitudes with the first sample's ZYX yaw removed (the package's convention)."""
    w, x, y, z = q[0]
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    turn = np.array([math.cos(-yaw / 2), 0.0, 0.0, math.sin(-yaw / 2)])
    return np.array([_multiply(turn, row) for row in q])
