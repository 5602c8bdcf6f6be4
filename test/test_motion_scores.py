"""Scores for motions without a bench truth (imu_position.motion_scores), on known answers."""
import math

import numpy as np
import pytest

from imu_position.motion_scores import (intervals, orientation_score, position_score,
                                        reference_stances, still_spans, tilt_off_gravity,
                                        walk_score)
from imu_position.simulation import motions
from imu_position.simulation.simulate import simulate


def test_intervals_of_a_flag():
    flag = np.array([0, 1, 1, 0, 0, 1, 0, 1, 1, 1], bool)
    assert intervals(flag) == [(1, 3), (5, 6), (7, 10)]
    assert intervals(flag, min_len=2) == [(1, 3), (7, 10)]


def test_walk_score_of_known_stance_positions():
    # five stances 1 m apart along +x, the fourth 0.1 m to the side, the last 0.2 m up
    stances = [(10 * k, 10 * k + 5) for k in range(5)]
    pos = np.zeros((50, 3))
    for k, (a, b) in enumerate(stances):
        pos[a:b] = (k, 0.1 if k == 3 else 0.0, 0.2 if k == 4 else 0.0)
    s = walk_score(pos, stances, stationary=np.arange(50) % 10 < 5)
    assert s['height_m'] == pytest.approx(0.2)
    assert s['path_m'] == pytest.approx(2 * math.hypot(1, 0.1) + 2.0)
    assert s['lateral_pct'] == pytest.approx(100 * 0.1 / s['path_m'])
    assert s['detected'] == 5
    assert abs(s['end_angle_deg']) < 1e-9       # the first two strides point the same way


def test_reference_stances_of_a_simulated_walk_are_its_stances():
    traj = motions.walk(256.0, kind='level')
    log = simulate(traj, seed=0, rate_hz=256.0).log
    stances = reference_stances(log.gyro, log.accel, log.sample_rate)
    assert len(stances) == len(traj.steps) + 1         # rest, a stance between strides, rest
    still = traj.stationary()
    for a, b in stances:
        assert still[a:b].mean() > 0.8
    # the truth itself scores as a straight level walk of 12 x 1.35 m
    s = walk_score(traj.position, stances)
    assert s['path_m'] == pytest.approx(12 * 1.35, abs=1e-6)
    assert abs(s['height_m']) < 1e-6 and s['lateral_pct'] < 1e-6


def test_orientation_and_position_scores():
    q = np.tile([1.0, 0.0, 0.0, 0.0], (10, 1))
    tilted = np.tile([math.cos(math.radians(1.0)), math.sin(math.radians(1.0)), 0.0, 0.0], (10, 1))
    s = orientation_score(tilted, q)
    assert s['tilt_rms_deg'] == pytest.approx(2.0) and s['heading_rms_deg'] == pytest.approx(0.0)
    p = position_score(np.ones((4, 3)), np.zeros((4, 3)))
    assert p['position_rms_m'] == pytest.approx(math.sqrt(3))


def test_still_spans_are_where_the_gyro_is_quiet_long_enough():
    rate = 100.0
    w = np.zeros((1000, 3))
    w[300:400, 0] = math.radians(10.0)          # a turn from 3 to 4 s
    w[650, 1] = math.radians(5.0)               # one jolt at 6.5 s
    w[900:, 2] = math.radians(1.0)              # below the 3 °/s threshold: still
    # a span starts once a whole 0.1 s window is quiet, and lasts at least 1 s
    assert still_spans(w, rate) == [(9, 300), (409, 650), (660, 1000)]
    assert still_spans(w, rate, min_duration=3.0) == [(660, 1000)]


def test_tilt_off_gravity_is_the_angle_to_the_accelerometers_mean():
    rng = np.random.default_rng(0)
    accel = np.array([0.0, 0.0, 9.81]) + rng.normal(0.0, 0.1, (2000, 3))
    half = math.radians(1.5) / 2.0               # tilted 1.5° about x
    q = np.tile([math.cos(half), math.sin(half), 0.0, 0.0], (2000, 1))
    assert tilt_off_gravity(q, accel, 0, 2000) == pytest.approx(1.5, abs=0.05)
    level = np.tile([1.0, 0.0, 0.0, 0.0], (2000, 1))
    assert tilt_off_gravity(level, accel, 0, 2000) < 0.05
    # at= reads the estimate at one sample against the whole stretch's accelerometer
    q[1500:] = level[1500:]
    assert tilt_off_gravity(q, accel, 0, 2000, at=1500) < 0.05
    assert tilt_off_gravity(q, accel, 0, 2000, at=0) == pytest.approx(1.5, abs=0.05)
