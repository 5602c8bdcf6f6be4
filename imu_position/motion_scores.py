"""Scores for motions without a bench truth (ROS-free): walks, and orientation against a
reference such as the x-IMU's on-board AHRS.

Walk scores need no position truth. The stances are found offline from the raw log
(`reference_stances`: angular rate and | |a| - g | both small, smoothed over 40 ms, for at
least 80 ms); every estimate is read at the same stances, as the mean position over each:
* path: the sum of the horizontal distances between consecutive stances;
* height: z of the last stance minus z of the first (a level walk should read 0);
* lateral: the largest horizontal distance of a stance from the straight line through the
  first and the last stance, in % of the path (a straight walk should read 0);
* end angle: the direction from the first to the last stance against that of the first two
  strides (heading drift over the walk);
* detected: stances where the estimate's stationary flag is set for at least 30 % of the time.
"""
from __future__ import annotations

import math
from typing import List, Optional, Tuple

import numpy as np

from imu_position.evaluation import gravity_in_sensor, orientation_errors

STANDARD_GRAVITY = 9.80665


def _box(x: np.ndarray, width: int) -> np.ndarray:
    width = max(1, width)
    kernel = np.ones(width) / width
    return np.convolve(x, kernel, mode='same')


def intervals(flag: np.ndarray, min_len: int = 1) -> List[Tuple[int, int]]:
    """(start, end) index pairs (end exclusive) of the runs where `flag` is true."""
    edges = np.diff(np.concatenate([[0], np.asarray(flag, dtype=np.int8), [0]]))
    return [(int(a), int(b)) for a, b in zip(np.where(edges == 1)[0], np.where(edges == -1)[0])
            if b - a >= min_len]


def reference_stances(gyro: np.ndarray, accel: np.ndarray, rate: float,
                      max_rate: float = 0.8, max_accel: float = 0.8,
                      min_duration: float = 0.08) -> List[Tuple[int, int]]:
    """Stances of a foot-mounted log, offline: |ω| < max_rate (rad/s) and | |a| - g | <
    max_accel (m/s²), both box-smoothed over 40 ms, for at least `min_duration` s."""
    width = int(round(0.04 * rate))
    w = _box(np.linalg.norm(gyro, axis=1), width)
    a = _box(np.abs(np.linalg.norm(accel, axis=1) - STANDARD_GRAVITY), width)
    return intervals((w < max_rate) & (a < max_accel), int(round(min_duration * rate)))


def walk_score(position: np.ndarray, stances: List[Tuple[int, int]],
               stationary: Optional[np.ndarray] = None) -> dict:
    """Path, height, lateral deviation, end angle and detected stances of a walk (see the
    module docstring)."""
    if len(stances) < 4:
        raise ValueError(f'a walk needs at least 4 stances, got {len(stances)}')
    p = np.array([position[a:b].mean(axis=0) for a, b in stances])
    strides = np.diff(p, axis=0)
    path = float(np.linalg.norm(strides[:, :2], axis=1).sum())
    span = p[-1] - p[0]
    line = span[:2] / max(np.linalg.norm(span[:2]), 1e-12)
    rel = p[:, :2] - p[0, :2]
    lateral = float(np.abs(rel @ np.array([-line[1], line[0]])).max())
    first = p[2, :2] - p[0, :2]
    angle = math.degrees(math.atan2(span[1], span[0]) - math.atan2(first[1], first[0]))
    score = {
        'stances': len(stances), 'path_m': path, 'height_m': float(span[2]),
        'stance_height_range_m': float(np.ptp(p[:, 2])),
        'lateral_pct': 100.0 * lateral / max(path, 1e-12),
        'end_angle_deg': (angle + 180.0) % 360.0 - 180.0,
        'end_m': [float(v) for v in span],
    }
    if stationary is not None:
        flag = np.asarray(stationary, dtype=bool)
        score['detected'] = int(sum(flag[a:b].mean() >= 0.3 for a, b in stances))
    return score


def orientation_score(q_est: np.ndarray, q_ref: np.ndarray, skip: int = 0,
                      heading_from: int = 256) -> dict:
    """Tilt and heading errors (degrees) of q_est against q_ref (both sensor -> world, w first),
    after `skip` samples. The heading error is taken relative to its mean over the first
    `heading_from` samples (the two may use different heading references)."""
    n = min(len(q_est), len(q_ref))
    tilt, heading = orientation_errors(np.asarray(q_est[:n], float), np.asarray(q_ref[:n], float))
    heading = (heading - np.mean(heading[:heading_from]) + 180.0) % 360.0 - 180.0
    tilt, heading = tilt[skip:], heading[skip:]
    return {'tilt_rms_deg': float(np.sqrt(np.mean(tilt ** 2))), 'tilt_max_deg': float(tilt.max()),
            'heading_rms_deg': float(np.sqrt(np.mean(heading ** 2))),
            'heading_max_deg': float(np.abs(heading).max())}


def still_spans(gyro: np.ndarray, rate: float, max_rate: float = math.radians(3.0),
                window: float = 0.1, min_duration: float = 1.0) -> List[Tuple[int, int]]:
    """(start, end) of every stretch of at least `min_duration` s where |ω| stays below
    `max_rate` (rad/s) over each `window` s: where a log holds the sensor still, found from its
    gyro alone."""
    k = max(1, int(round(window * rate)))
    w = np.linalg.norm(gyro, axis=1)
    quiet = np.convolve((w >= max_rate).astype(float), np.ones(k), mode='full')[:len(w)] == 0
    quiet[:k - 1] = False                         # a full window is needed
    return intervals(quiet, int(round(min_duration * rate)))


def tilt_off_gravity(q_est: np.ndarray, accel: np.ndarray, start: int, stop: int,
                     at: Optional[int] = None) -> float:
    """Degrees between the estimate's up and the accelerometer's mean direction over samples
    [start, stop) of a still stretch. At rest the accelerometer shows gravity, so this is the
    estimate's tilt error there, truth without a reference, up to the accelerometer's own
    bias (the same for every estimate of one log). The estimate is its mean over the same
    samples, or its value at sample `at` (the first of a rest: the error the motion before it
    left, before the rest itself corrects it)."""
    q = np.asarray(q_est[start:stop] if at is None else q_est[at:at + 1], float)
    up = gravity_in_sensor(q).mean(axis=0)
    g = np.asarray(accel[start:stop], float).mean(axis=0)
    c = float(up @ g) / (np.linalg.norm(up) * np.linalg.norm(g))
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def position_score(position: np.ndarray, truth: np.ndarray) -> dict:
    err = np.linalg.norm(np.asarray(position) - np.asarray(truth), axis=1)
    return {'position_rms_m': float(np.sqrt(np.mean(err ** 2))), 'position_max_m': float(err.max())}


def xio_ahrs_reference(quaternion_csv: str) -> np.ndarray:
    """The x-IMU's on-board AHRS from x-io's *_Quaternion.csv, (N, 4) w-first sensor -> world
    (the export's quaternions rotate the earth into the sensor: conjugated)."""
    from imu_position.protocol.xio_csv import read_quaternion_csv
    q = np.asarray(read_quaternion_csv(quaternion_csv).quaternion, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])
