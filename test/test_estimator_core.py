"""The estimator node's ROS-free part (imu_position/estimator/): stale and missed stamps, the
magnetometer pairing, the position covariance model, path corrections."""
import math

import numpy as np
import pytest

from imu_position.fusion.results import SegmentCorrection
from imu_position.estimator.outputs import PositionCovariance, apply_correction
from imu_position.estimator.stream import MagnetometerPairing, SlidingMinimum, StampGate

MS = 1_000_000


def test_stamp_gate_drops_repeats_and_late_stamps_and_counts_missed_samples():
    gate = StampGate()
    stamps = [0, 1 * MS, 2 * MS, 2 * MS, 1 * MS, 3 * MS, 8 * MS, 9 * MS]
    dropped = [gate.stale(s, realign_gap_s=1.0) for s in stamps]
    assert dropped == [False, False, False, True, True, False, False, False]
    assert gate.dropped == 2
    assert gate.missed == 4               # 3 ms -> 8 ms at a 1 ms period: 4, 5, 6, 7 missing
    # a step back by more than realign_gap is a new time base: passed on
    assert not gate.stale(9 * MS - 2_000 * MS, realign_gap_s=1.0)
    gate.reset()
    assert gate.last_ns is None and not gate.stale(5 * MS, realign_gap_s=1.0)
    assert gate.dropped == 2              # the counts outlive a reset


def test_sliding_minimum_equals_min_of_the_last_window_values():
    rng = np.random.default_rng(3)
    values = rng.integers(0, 50, 3000)
    window = SlidingMinimum(64)
    assert window.minimum() == 0                   # empty
    for i, v in enumerate(values):
        window.append(int(v))
        assert window.minimum() == values[max(0, i - 63):i + 1].min()
    window.clear()
    assert window.minimum(empty=-1) == -1


def test_magnetometer_reading_waits_for_its_own_sample_and_goes_once():
    pairing = MagnetometerPairing()
    field = np.array([2e-5, 0.0, -4e-5])
    pairing.offer(field, 200 * MS)
    assert pairing.take(100 * MS) is None          # an older Imu sample: the reading waits
    assert pairing.take(200 * MS) is field         # its own sample takes it
    assert pairing.take(201 * MS) is None and pairing.attached == 1
    pairing.offer(field, 900 * MS)
    assert pairing.take(0) is field                # an unstamped sample takes it at once
    pairing.offer(field, 2_000 * MS)
    assert pairing.take(1_000 * MS) is field       # more than 0.5 s ahead: no later sample
    pairing.offer(field, 5 * MS)
    pairing.clear()
    assert pairing.take(5 * MS) is None and pairing.attached == 3


def test_position_covariance_is_integrated_white_noise():
    """v_n = Σ a_k dt, p_n = Σ v_j dt with white a_k (variance σ²): var v_n = n σ² dt² and
    var p_n = σ² dt⁴ n(n+1)(2n+1)/6 (without the residual-acceleration part)."""
    sigma2, dt, n = 0.04, 0.01, 200
    cov = PositionCovariance(residual_accel_std=0.0)
    c = np.zeros(9)
    c[[0, 4, 8]] = sigma2
    cov.grow(0.0, False, c)                        # the first estimate: no step yet
    for k in range(1, n + 1):
        cov.grow(k * dt, False, c)
    assert cov.var_v == pytest.approx(n * sigma2 * dt ** 2, rel=1e-12)
    assert cov.var_p == pytest.approx(sigma2 * dt ** 4 * n * (n + 1) * (2 * n + 1) / 6,
                                      rel=1e-12)
    var_p = cov.var_p
    cov.grow((n + 1) * dt, True, c)                # a rest: the velocity is known again
    assert cov.var_v == 0.0 and cov.cov_pv == 0.0 and cov.var_p == var_p
    cov.grow((n + 2) * dt, False, np.zeros(9))     # an unknown input covariance adds nothing
    assert cov.var_v == 0.0 and cov.var_p == var_p
    cov.reset()
    assert cov.var_p == 0.0


def test_position_covariance_grows_with_the_time_without_rest():
    """A constant residual acceleration σ since the last rest: position 1σ = σT²/2, velocity σT;
    a rest keeps the position variance and restarts the growth; it never shrinks in motion."""
    s, dt = 0.05, 0.01
    cov = PositionCovariance(residual_accel_std=s)
    cov.grow(0.0, False, np.zeros(9))
    seen = []
    for k in range(1, 1001):                       # 10 s without a rest
        cov.grow(k * dt, False, np.zeros(9))
        seen.append(cov.var_p)
    assert np.all(np.diff(seen) > 0.0)
    assert math.sqrt(cov.var_p) == pytest.approx(0.5 * s * 10.0 ** 2, rel=1e-9)
    assert math.sqrt(cov.var_v) == pytest.approx(s * 10.0, rel=1e-9)
    after_walk = cov.var_p
    cov.grow(10.01, True, np.zeros(9))             # a rest
    assert cov.var_v == 0.0 and cov.var_p == after_walk
    for t in (10.02, 10.52, 11.02):                # 1.01 s of the next motion
        cov.grow(t, False, np.zeros(9))
    assert cov.var_p == pytest.approx(after_walk + (0.5 * s * 1.01 ** 2) ** 2, rel=1e-9)


def test_a_correction_moves_the_path_poses_it_covers():
    path = [(float(t), [t, 0.0, 0.0]) for t in range(10)]
    moved = []

    def set_position(entry, x, y, z):
        entry[:] = [x, y, z]
        moved.append((x, y, z))
    correction = SegmentCorrection(t=np.array([3.0, 4.0, 5.0]),
                                   position=np.array([[3.0, 1.0, 0.0], [4.0, 1.0, 0.0],
                                                      [5.0, 1.0, 0.0]]))
    assert apply_correction(path, correction, set_position)
    assert [entry[1] for _, entry in path] == [0.0] * 3 + [1.0] * 3 + [0.0] * 4
    assert len(moved) == 3
    empty = SegmentCorrection(t=np.zeros(0), position=np.zeros((0, 3)))
    assert not apply_correction(path, empty, set_position)
