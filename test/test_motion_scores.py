"""Scores for motions without a bench truth (imu_position.motion_scores), on known answers."""
import math

import numpy as np
import pytest

from imu_position.motion_scores import (intervals, orientation_score, position_score,
                                        reference_stances, walk_score)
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
