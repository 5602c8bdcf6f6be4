"""The estimator on motions unlike the bench (issue 10): the real walk with --profile foot, the
real oscillatory log with its saturated magnetometer, simulated calibration dances, oscillations
and a start in motion; a sample beyond the sensor's range; the no-rest warning. Each against a
known answer (the stances, the on-board AHRS, the simulator's truth)."""
import logging
import os

import numpy as np
import pytest

from imu_position.data import ImuLog
from imu_position.fusion.batch import run_batch
from imu_position.io.logs import load_log
from imu_position.motion_scores import (intervals, orientation_score, position_score,
                                        reference_stances, still_spans, tilt_off_gravity,
                                        walk_score, xio_ahrs_reference)
from imu_position.simulation import motions
from imu_position.simulation.simulate import simulate

G = 9.80665
HERE = os.path.dirname(os.path.abspath(__file__))
XIMU = os.path.join(HERE, 'data', 'ximu')


@pytest.fixture(scope='module')
def walk():
    return load_log(os.path.join(XIMU, 'straightLine.BIN'))


@pytest.fixture(scope='module')
def oscillatory():
    folder = os.path.join(XIMU, 'oscillatory')
    log = load_log(os.path.join(folder, 'LoggedData_CalInertialAndMag.csv'), 256.0)
    return log, xio_ahrs_reference(os.path.join(folder, 'LoggedData_Quaternion.csv'))


def test_foot_profile_keeps_the_real_walk_level_and_sees_every_stance(walk):
    stances = reference_stances(walk.gyro, walk.accel, walk.sample_rate)
    assert len(stances) == 14
    r = run_batch(walk, {'motion_profile': 'foot'}, corrected=True)
    s = walk_score(r.position, stances, r.stationary)
    assert s['detected'] == 14
    assert abs(s['height_m']) <= 0.15
    assert s['lateral_pct'] <= 2.5
    assert 18.2 <= s['path_m'] <= 19.2


def test_the_defaults_on_the_real_walk_name_the_foot_profile(walk, caplog):
    """straightLine is a foot-mounted walk: its strides (fast turns between stances shorter
    than a second, at a steady cadence) make the defaults name motion_profile foot, once, in
    the log and in /diagnostics; the foot profile itself says nothing of it, and neither do
    the simulated hand-held turns."""
    from imu_position.estimator import health
    from imu_position.fusion.pipeline import PositionPipeline
    with caplog.at_level(logging.WARNING, logger='imu_position.fusion'):
        res = run_batch(walk)
    said = [r.getMessage() for r in caplog.records if 'motion_profile foot' in r.getMessage()]
    assert len(said) == 1 and 'foot-mounted walk' in said[0]
    assert res.stats['walks_seen'] == 1
    pipe = PositionPipeline()
    pipe.run_rows(walk.t, walk.gyro, walk.accel, walk.mag)
    level, reasons = health.assess(pipe)
    assert level == health.WARN and any('motion_profile foot' in r for r in reasons)
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger='imu_position.fusion'):
        foot = run_batch(walk, {'motion_profile': 'foot'})
    assert 'walks_seen' not in foot.stats
    assert not any('motion_profile foot' in r.getMessage() for r in caplog.records)
    for v in range(4):
        for make in (motions.hand_held, motions.calibration_dance):
            sim = simulate(make(256.0, variant=v), seed=v, rate_hz=256.0)
            assert 'walks_seen' not in run_batch(sim.log).stats


def _rest_spells(stationary) -> int:
    return int(np.count_nonzero(np.diff(stationary.astype(np.int8)) == 1) + stationary[0])


@pytest.mark.parametrize('rate', [256.0, 100.0, 512.0, 1024.0])
def test_the_defaults_name_foot_on_random_walks_whose_stances_their_rest_test_misses(rate):
    """Walks drawn at random (motions.random_gait): the tilt a swing leaves (a degree reads
    0.17 m/s²) hides stances from the defaults' rest test, which reads the world-frame
    acceleration, so too few rests came in a row to show a cadence and 5 of these 6 walks at
    256 Hz said nothing. The detector's steady test (rate quiet, accelerometer steady, |a|
    at rest) does not depend on the attitude: every walk names foot, once. (At 1024 Hz the
    x-IMU's noise per sample is beyond stationary_acc_spread: the steady test follows the
    noise measured at the still start, else 4 of 6 walks said nothing.)"""
    rng = np.random.default_rng(1)
    missed = 0
    for k in range(6 if rate in (256.0, 1024.0) else 2):
        traj = motions.walk(rate, variant=k, kind='level' if k % 2 == 0 else 'stairs',
                            **motions.random_gait(rng))
        res = run_batch(simulate(traj, seed=500 + k, rate_hz=rate).log)
        missed += _rest_spells(res.stationary) < len(traj.steps)
        assert res.stats.get('walks_seen') == 1, k
    assert missed >= 1      # the premise: the rest test misses stances on these walks


@pytest.mark.parametrize('profile', ['', 'foot'])
def test_one_sample_beyond_the_range_is_rejected_and_changes_nothing(walk, profile):
    spiked = ImuLog(walk.t.copy(), walk.gyro.copy(), walk.accel.copy(), walk.mag.copy(),
                    walk.sample_rate)
    spiked.accel[len(walk) // 2] = (1e30 * G, 0.0, 0.0)
    params = {'motion_profile': profile}
    clean, dirty = run_batch(walk, params), run_batch(spiked, params)
    assert dirty.stats['rejected_out_of_range'] == 1
    assert np.linalg.norm(dirty.position[-1] - clean.position[-1]) <= 0.05
    assert np.all(np.isfinite(dirty.position))


def test_real_oscillatory_log_orientation_and_saturated_magnetometer(oscillatory):
    log, ahrs = oscillatory
    six = run_batch(log)
    s6 = orientation_score(six.orientation, ahrs)
    # VQF (measured 0.68 deg tilt, 0.20 deg heading against the on-board AHRS; the complementary
    # filter 0.54 / 0.22): the on-board AHRS is itself a filter that follows the accelerometer
    # more closely through the oscillation's accelerations, as imufusion and Madgwick do (0.54).
    assert s6['tilt_rms_deg'] <= 0.75 and s6['heading_rms_deg'] <= 0.25
    assert six.stationary[log.t > log.t[-1] - 3.0].mean() > 0.5       # the final rest
    nine = run_batch(log, {'use_magnetometer': True})
    s9 = orientation_score(nine.orientation, ahrs)
    assert s9['heading_rms_deg'] <= 0.5                 # the saturated field is not used
    assert abs(s9['heading_rms_deg'] - s6['heading_rms_deg']) < 0.1


def test_the_oscillatory_logs_rests_show_gravity_and_the_error_its_motion_left(oscillatory):
    """Where the sensor is still the accelerometer shows gravity: truth without the reference.
    The on-board AHRS is off it by 0.23° over the first rest and 0.27° over the final rest's
    last 3 s (a constant part of every tilt figure against it); the defaults settle within
    0.1° of it. As the final rest begins the estimate
    still holds the error the fast motion left (0.55° measured): VQF's 3 s accelerometer time
    constant carries the gyro's error out of the motion, and 2 s halves it. That is the trade
    docs/estimator.md measures against BROAD's translation trials, where 2 s is worse."""
    log, ahrs = oscillatory
    spans = still_spans(log.gyro, log.sample_rate)
    assert len(spans) == 2 and spans[0][0] < 64 and spans[1][1] == len(log)
    (first_a, first_b), (last_a, last_b) = spans
    second = int(log.sample_rate)
    ours = run_batch(log).orientation
    assert tilt_off_gravity(ours, log.accel, last_b - 3 * second, last_b) < 0.1
    for a, b in ((first_a, first_b), (last_b - 3 * second, last_b)):
        assert 0.2 < tilt_off_gravity(ahrs, log.accel, a, b) < 0.35
    left = tilt_off_gravity(ours, log.accel, last_a, last_a + second, at=last_a)
    shorter = run_batch(log, {'vqf_tau_acc': 2.0}).orientation
    assert 0.3 < left <= 0.6
    assert tilt_off_gravity(shorter, log.accel, last_a, last_a + second, at=last_a) < 0.6 * left


@pytest.mark.parametrize('variant', [0, 1])
def test_calibration_dance_never_tilts_more_than_5_degrees(variant):
    sim = simulate(motions.calibration_dance(256.0, variant=variant), seed=variant,
                   rate_hz=256.0)
    s = orientation_score(run_batch(sim.log).orientation, sim.truth.orientation)
    assert s['tilt_max_deg'] < 5.0
    assert s['tilt_rms_deg'] < 1.5


def test_oscillating_profile_tracks_an_oscillation_without_rests():
    sim = simulate(motions.oscillation(256.0, variant=0), seed=0, rate_hz=256.0)
    live = run_batch(sim.log, {'motion_profile': 'oscillating'})
    s = position_score(live.position, sim.truth.position)
    assert s['position_rms_m'] <= 0.02 and s['position_max_m'] <= 0.04


def test_a_start_in_motion_finds_every_later_rest():
    """The paper bench from 1.6 s on: the carriage cruises at the first sample."""
    sim = simulate('paper_bench', seed=2, rate_hz=512.0)
    k = int(1.6 * sim.log.sample_rate)
    cut = ImuLog(sim.log.t[k:] - sim.log.t[k], sim.log.gyro[k:], sim.log.accel[k:],
                 sim.log.mag[k:], sim.log.sample_rate)
    r = run_batch(cut, {'motion_profile': 'rail'}, corrected=True)
    assert r.stats['alignments_unverified'] == 1
    rests = intervals(sim.truth.stationary[k:], int(0.3 * cut.sample_rate))
    assert len(rests) == 10
    assert all(r.stationary[a:b].mean() > 0.3 for a, b in rests)
    truth_end = sim.truth.position[-1] - sim.truth.position[k]
    assert np.linalg.norm(r.position[-1] - truth_end) < 0.10


def test_no_rest_for_long_is_said_once(caplog):
    rate, n = 256.0, int(12 * 256)
    t = np.arange(n) / rate
    gyro = np.zeros((n, 3))
    gyro[int(rate):, 2] = 1.0                                 # turning after 1 s, never stops
    accel = np.tile([0.0, 0.0, G], (n, 1))
    log = ImuLog(t, gyro, accel, np.full((n, 3), np.nan), rate)
    with caplog.at_level(logging.WARNING, logger='imu_position'):
        # (turning with |a| = g is turning in place, zero velocity, unless that test is off)
        run_batch(log, {'max_time_without_rest': 5.0, 'zupt_turning_mag_threshold': 0.0})
    said = [r.getMessage() for r in caplog.records if 'no rest for' in r.getMessage()]
    assert len(said) == 1 and 'dead reckoning' in said[0]
