"""Orientation on BROAD's real trials with optical truth (test/data/broad, CC BY 4.0): the
defaults against VQF 2.1 (the vqf package, online, its defaults) by BROAD's own error
definitions. benchmarks/broad_report.py prints the full table (docs/accuracy.md, "BROAD")."""
import logging
import math

import numpy as np
import pytest

from imu_position import broad
from imu_position.data import ImuLog
from imu_position.fusion.batch import run_batch


def _vqf(log, nine):
    from vqf import VQF
    v = VQF(1.0 / log.sample_rate)
    g, a = np.ascontiguousarray(log.gyro), np.ascontiguousarray(log.accel)
    if nine:
        return v.updateBatch(g, a, np.ascontiguousarray(log.mag * 1e6))['quat9D']
    return v.updateBatch(g, a)['quat6D']


def _without_magnetometer(log):
    """The trial's log for 6D estimation: its magnetometer readings left out (NaN)."""
    return ImuLog(log.t, log.gyro, log.accel, np.full_like(log.mag, np.nan), log.sample_rate)


@pytest.fixture(scope='module')
def figures():
    logging.disable(logging.WARNING)
    try:
        out = {}
        for path in broad.trial_paths():
            trial = broad.load_trial(path)
            log = trial.log
            six = _without_magnetometer(log)
            nine = [broad.errors(run_batch(t.log, {'use_magnetometer': True}).orientation, t)
                    ['total_rmse_deg'] for t in map(trial.starting_at, broad.STARTS)]
            six_run = run_batch(six)
            out[trial.name] = {
                'group': trial.group,
                'ours 6D': broad.errors(six_run.orientation, trial)['inclination_rmse_deg'],
                'profile hints': {k: six_run.stats.get(k, 0) for k in ('walks_seen',
                                                                       'rests_at_speed')},
                'ours 9D': nine[0], 'ours 9D over starts': float(np.mean(nine)),
                'vqf 6D': broad.errors(_vqf(log, False), trial)['inclination_rmse_deg'],
                'vqf 9D': broad.errors(_vqf(log, True), trial)['total_rmse_deg']}
        return out
    finally:
        logging.disable(logging.NOTSET)


def test_the_shipped_trials_are_all_there():
    names = [p.split('/')[-1][:2] for p in broad.trial_paths()]
    assert names == ['01', '04', '06', '08', '10', '14', '15', '21', '24', '26', '28', '32']


@pytest.mark.parametrize('group', ['rotation', 'translation', 'combined', 'disturbed'])
def test_group_means_are_at_vqfs_level(figures, group):
    """6D inclination no worse than VQF's (within 0.005 deg); 9D total, averaged over
    broad.STARTS, within 0.005 deg of VQF's: the start alone moves a group's mean by up to
    0.003 deg (0.007-0.025 until a rest's scatter had to be constant; benchmarks/broad_report.py
    prints both). Measured: rotation -0.002, translation -0.002, combined +0.0001, disturbed
    -0.07; translation was +0.006 while a rest's bias weighed its last few windows."""
    rows = [r for r in figures.values() if r['group'] == group]
    assert rows
    ours = np.mean([r['ours 6D'] for r in rows])
    vqf = np.mean([r['vqf 6D'] for r in rows])
    assert ours <= vqf + 0.005, (group, '6D', ours, vqf)
    ours = np.mean([r['ours 9D over starts'] for r in rows])
    vqf = np.mean([r['vqf 9D'] for r in rows])
    assert ours <= vqf + 0.005, (group, '9D', ours, vqf)


def test_no_trial_is_far_off_vqf(figures):
    """Per trial: 6D inclination within 2 x VQF + 1 deg (the issue's bound), and in fact within
    0.05 deg; the defaults were 13 deg off on the fast translation before VQF."""
    for name, r in figures.items():
        assert r['ours 6D'] <= 2 * r['vqf 6D'] + 1.0, name
        assert r['ours 6D'] <= r['vqf 6D'] + 0.05, name
        assert r['ours 9D'] <= r['vqf 9D'] + 0.1, name
    assert figures['15_undisturbed_fast_translation_A']['ours 6D'] < 0.6


def test_no_trial_is_told_to_use_a_profile(figures):
    """A hand turning a sensor is neither a linear unit (rests at speed) nor a foot (strides
    at a steady cadence): the defaults name no profile on any trial, the fast rotations with
    their brief pauses included."""
    from imu_position.fusion.kernel.step import RESTS_AT_SPEED_TO_SAY
    for name, f in figures.items():
        assert f['profile hints']['walks_seen'] == 0, name
        assert f['profile hints']['rests_at_speed'] < RESTS_AT_SPEED_TO_SAY, name


def test_the_error_definitions_on_known_rotations():
    """BROAD's definitions: a pure heading offset is all heading, a tilt all inclination."""
    n = 10
    log = ImuLog(np.arange(n) / 100.0, np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)), 100.0)
    trial = broad.BroadTrial('00_test', log, np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
                             np.zeros((n, 3)), np.ones(n, bool))
    c, s = np.cos(np.radians(5.0) / 2), np.sin(np.radians(5.0) / 2)
    yawed = broad.errors(np.tile([c, 0.0, 0.0, s], (n, 1)), trial)
    assert yawed['heading_rmse_deg'] == pytest.approx(5.0)
    assert yawed['inclination_rmse_deg'] == pytest.approx(0.0, abs=1e-6)
    tilted = broad.errors(np.tile([c, s, 0.0, 0.0], (n, 1)), trial)
    assert tilted['inclination_rmse_deg'] == pytest.approx(5.0)
    assert tilted['total_rmse_deg'] == pytest.approx(5.0)


@pytest.mark.parametrize('name', ['04_undisturbed_slow_rotation_with_breaks_A',
                                  '08_undisturbed_fast_rotation_with_breaks_A',
                                  '14_undisturbed_slow_translation_with_breaks_B'])
def test_live_position_at_the_rests_beats_xio_offline_on_vqf(name):
    """The trials with breaks: the live position at every rest after the first (after one
    fitted yaw) is no worse than x-io's offline gait-tracking chain on VQF's attitude; turning
    in place counts as zero velocity (zupt_turning_mag_threshold): without it the rotation
    trials drift 14-17 m."""
    import os
    import sys
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(__file__)), 'benchmarks'))
    import xio_methods
    trial = broad.load_trial(os.path.join(broad.DATA_DIR, name + '.npz'))
    log = trial.log
    six = _without_magnetometer(log)
    logging.disable(logging.WARNING)
    try:
        ours = broad.rest_position_errors(run_batch(six).position, trial)['rest_rms_m']
        off = broad.rest_position_errors(
            run_batch(six, {'zupt_turning_mag_threshold': 0.0}).position, trial)['rest_rms_m']
    finally:
        logging.disable(logging.NOTSET)
    xio = broad.rest_position_errors(xio_methods.gait_position(log, _vqf(log, False))[0],
                                     trial)['rest_rms_m']
    assert ours <= xio, (ours, xio)
    assert ours < off
    # the metric's premise (docs/accuracy.md): the IMU is back in its holder at every rest
    stay = broad.rest_position_errors(np.zeros_like(trial.position), trial)
    assert max(stay['truth_moved_m']) < 0.01 and stay['rest_rms_m'] < 0.01


def test_a_shorter_accelerometer_time_constant_takes_sustained_acceleration_for_gravity():
    """Why vqf_tau_acc stays at 3 s (docs/estimator.md, benchmarks/tau_acc_sweep.py): 1 s agrees
    better with a fixed-gain filter such as the x-IMU's on-board AHRS, and with gravity as the
    oscillatory log's final rest begins (test_fusion_motion.py), but against BROAD's truth it
    tilts the translation trials by several times more."""
    logging.disable(logging.WARNING)
    try:
        errors = {1.0: [], 3.0: []}
        for path in broad.trial_paths():
            trial = broad.load_trial(path)
            if trial.group != 'translation':
                continue
            log = trial.log
            six = _without_magnetometer(log)
            for tau in errors:
                q = run_batch(six, {'vqf_tau_acc': tau}).orientation
                errors[tau].append(broad.errors(q, trial)['inclination_rmse_deg'])
    finally:
        logging.disable(logging.NOTSET)
    assert len(errors[3.0]) >= 2
    assert np.mean(errors[1.0]) > 2.0 * np.mean(errors[3.0])


def _held(mag):
    """The latest reading held between readings (zeros before the first): how VQF is fed a
    slower magnetometer when the caller holds it."""
    out, last = np.zeros_like(mag), np.zeros(3)
    for i, m in enumerate(mag):
        if np.isfinite(m).all():
            last = m
        out[i] = last
    return out


def test_a_magnetometer_at_a_fourteenth_of_the_rate_costs_the_defaults_almost_nothing(figures):
    """The oscillatory x-IMU log's magnetometer comes every 14th sample. The trials recorded so
    (BroadTrial.perturbed, truth unchanged): each reading fed once, with VQF told its period,
    keeps the 9D mean within 0.05 deg of the full-rate one (measured +0.01) on the trials
    without an attached magnet; the same VQF fed the held reading every sample is 1.3 deg worse
    (stale while the sensor turns). Trial 32's magnet, attached for a minute, gives 1,200
    readings at this rate, too few for the live hard-iron check (found at 61-65 s at the full
    rate): there the sparse magnetometer costs what the check gains (7.81 deg, where VQF fed the
    same readings held is worse still)."""
    from vqf import VQF
    logging.disable(logging.WARNING)
    try:
        ours, held = {}, {}
        for path in broad.trial_paths():
            trial = broad.load_trial(path).perturbed(mag_every=14)
            log = trial.log
            q = run_batch(log, {'use_magnetometer': True}).orientation
            ours[trial.name] = broad.errors(q, trial)['total_rmse_deg']
            g, a = np.ascontiguousarray(log.gyro), np.ascontiguousarray(log.accel)
            m = np.ascontiguousarray(_held(log.mag) * 1e6)
            q = VQF(1.0 / log.sample_rate).updateBatch(g, a, m)['quat9D']
            held[trial.name] = broad.errors(q, trial)['total_rmse_deg']
    finally:
        logging.disable(logging.NOTSET)
    magnet = [name for name in ours if name.startswith('32')]
    others = [name for name in ours if name not in magnet]
    full = np.mean([figures[name]['ours 9D'] for name in others])
    sparse = np.mean([ours[name] for name in others])
    assert sparse <= full + 0.05, (sparse, full)
    assert np.mean(list(held.values())) > np.mean([r['ours 9D'] for r in figures.values()]) + 0.5
    for name in magnet:
        assert ours[name] < held[name], (ours[name], held[name])


def test_an_uncalibrated_gyro_is_learnt_across_gravity_and_said_about_the_vertical(
        figures):
    """The trials with a gyro (3, -2, 2.5) deg/s off, 6D without a magnetometer: with the
    defaults (gyro_bias_limit 1.5 deg/s) every run learns the part across gravity at its first
    rest (gravity did not turn: that part is bias whatever its size) and either learns the rest
    later, once VQF's estimate in motion agrees with a rest, or says what it could not learn;
    the tilt is well below VQF's with its defaults (which clip the bias at 2 deg/s). With the
    limit at 10 deg/s the figures are those of the trials as recorded, within 0.01 deg."""
    from vqf import VQF
    from imu_position.fusion.pipeline import PositionPipeline
    from imu_position.estimator import health
    off = tuple(np.radians([3.0, -2.0, 2.5]))
    logging.disable(logging.WARNING)
    try:
        ours, vqf, wide, said = [], [], [], 0
        for path in broad.trial_paths():
            trial = broad.load_trial(path).perturbed(gyro_offset=off)
            six = _without_magnetometer(trial.log)
            pipe = PositionPipeline()
            rows = pipe.run_rows(six.t, six.gyro, six.accel, six.mag)
            assert pipe.stats.get('rests_across_gravity', 0) >= 1, trial.name
            reasons = health.assess(pipe)[1]
            if not pipe.gyro_bias_learnt:
                said += 1
                assert any('not learnt about the vertical (its part across gravity' in r
                           and 'beyond gyro_bias_limit' in r for r in reasons), trial.name
            ours.append(broad.errors(rows[:, 3:7], trial)['inclination_rmse_deg'])
            out = VQF(1.0 / six.sample_rate).updateBatch(np.ascontiguousarray(six.gyro),
                                                         np.ascontiguousarray(six.accel))
            vqf.append(broad.errors(out['quat6D'], trial)['inclination_rmse_deg'])
            q = run_batch(six, {'gyro_bias_limit': math.radians(10.0)}).orientation
            wide.append(broad.errors(q, trial)['inclination_rmse_deg'])
    finally:
        logging.disable(logging.NOTSET)
    assert 0 < said < 12                 # some runs never see VQF agree: those say so
    assert np.mean(ours) < 0.7 * np.mean(vqf)        # measured 1.47 against 2.69
    assert np.mean(wide) <= np.mean([r['ours 6D'] for r in figures.values()]) + 0.01


def test_an_uncalibrated_gyro_is_learnt_by_the_defaults_where_the_log_has_a_magnetometer(
        figures):
    """The same gyro (3, -2, 2.5) deg/s off, the trials' magnetometer in the log: at the first
    rests gravity and the field stay put, so the rest detector takes the whole reading for bias
    beyond gyro_bias_limit (rests_field_still), with the attitude using the field (9D) or not
    (6D, the defaults). 6D: the figures of the trials as recorded within 0.01 deg on the mean,
    nothing said; 9D within 0.1 deg (measured +0.08: the heading turned before the bias is
    known, 4-5 s into the first rest, is taken back over VQF's 9 s magnetometer time constant),
    where VQF with its defaults is 20 deg off."""
    from imu_position.estimator import health
    from imu_position.fusion.pipeline import PositionPipeline
    off = tuple(np.radians([3.0, -2.0, 2.5]))
    logging.disable(logging.WARNING)
    try:
        six, nine = [], []
        for path in broad.trial_paths():
            trial = broad.load_trial(path).perturbed(gyro_offset=off)
            log = trial.log
            pipe = PositionPipeline()
            rows = pipe.run_rows(log.t, log.gyro, log.accel, log.mag)
            assert pipe.stats.get('rests_field_still', 0) >= 1, trial.name
            assert not any(r.startswith(health.UNLEARNT_BIAS_PREFIX)
                           for r in health.assess(pipe)[1]), trial.name
            six.append(broad.errors(rows[:, 3:7], trial)['inclination_rmse_deg'])
            q = run_batch(log, {'use_magnetometer': True}).orientation
            nine.append(broad.errors(q, trial)['total_rmse_deg'])
    finally:
        logging.disable(logging.NOTSET)
    assert np.mean(six) <= np.mean([r['ours 6D'] for r in figures.values()]) + 0.01
    assert np.mean(nine) <= np.mean([r['ours 9D'] for r in figures.values()]) + 0.1


def test_on_the_x_imus_accelerometer_noise_the_bias_is_still_learnt_where_vqfs_detector_fails(
        figures):
    """The trials with the x-IMU's accelerometer noise added (0.15 m/s² a sample): VQF's own
    rest detection compares single samples with 0.5 m/s² and stops firing, so its 9D mean goes
    2.86 -> 3.44 deg; the package's rest detector averages the noise and still learns the bias
    at every trial's rests (9D 2.84, as recorded)."""
    from vqf import VQF
    logging.disable(logging.WARNING)
    try:
        ours, vqf = [], []
        for path in broad.trial_paths():
            base = broad.load_trial(path)
            trial = base.perturbed(accel_noise=0.15, seed=base.number)
            log = trial.log
            r = run_batch(log, {'use_magnetometer': True})
            assert r.stats.get('rests_fused', 0) > 0, trial.name
            ours.append(broad.errors(r.orientation, trial)['total_rmse_deg'])
            g, a = np.ascontiguousarray(log.gyro), np.ascontiguousarray(log.accel)
            m = np.ascontiguousarray(log.mag * 1e6)
            vqf.append(broad.errors(VQF(1.0 / log.sample_rate).updateBatch(g, a, m)['quat9D'],
                                    trial)['total_rmse_deg'])
    finally:
        logging.disable(logging.NOTSET)
    full = np.mean([r['ours 9D'] for r in figures.values()])
    assert np.mean(ours) <= full + 0.05, (np.mean(ours), full)
    assert np.mean(ours) < np.mean(vqf) - 0.3, (np.mean(ours), np.mean(vqf))


def test_the_bias_after_each_rest_is_what_the_still_gyro_read():
    """Over a rest the sensor is still (the optical mask), so the gyro's mean over its middle
    half is the bias there (broad.bias_checkpoints). The defaults hold it 1 s after each of the
    21 rests within 0.012 deg/s, 0.0042 RMS, where VQF 2.1, whose rests are its own per-sample
    low-pass, is at 0.0096 and 0.0045 (benchmarks/broad_report.py). 0.0106 RMS until a rest's
    scatter had to be constant (a touch or a move's onset at a rest's end was learnt), 0.0062
    while a rest's bias weighed its last few windows (rest_bias.SETTLED_VAR_SECONDS)."""
    logging.disable(logging.WARNING)
    try:
        errors = [e for path in broad.trial_paths() for trial in [broad.load_trial(path)]
                  for e in broad.bias_errors_deg_s(trial, broad.defaults_bias_at(trial))]
    finally:
        logging.disable(logging.NOTSET)
    assert len(errors) == 21
    assert max(errors) < 0.012, max(errors)
    assert math.sqrt(float(np.mean(np.square(errors)))) < 0.0045


def test_a_gyro_warming_up_is_followed_as_vqf_follows_it():
    """The gyro's bias moving by (0.3, -0.3, 0.15) deg/s with a 30 s time constant from the
    first sample (a sensor warming up; broad_witnesses.py): a rest's bias is averaged over
    VQF's time constant, so a moving bias lags as it does in VQF. The defaults stay within
    0.005 deg of VQF's 6D mean (measured 0.871 against 0.869; 0.852 while a rest weighed its
    last few windows) and at or below its 9D (2.625 against 2.645; 2.655 then)."""
    logging.disable(logging.WARNING)
    try:
        six, nine, vqf6, vqf9 = [], [], [], []
        for path in broad.trial_paths():
            trial = broad.load_trial(path).perturbed(gyro_warmup=broad.WARMING_GYRO)
            log = trial.log
            six.append(broad.errors(run_batch(_without_magnetometer(log)).orientation,
                                    trial)['inclination_rmse_deg'])
            nine.append(broad.errors(run_batch(log, {'use_magnetometer': True}).orientation,
                                     trial)['total_rmse_deg'])
            vqf6.append(broad.errors(_vqf(log, False), trial)['inclination_rmse_deg'])
            vqf9.append(broad.errors(_vqf(log, True), trial)['total_rmse_deg'])
    finally:
        logging.disable(logging.NOTSET)
    assert np.mean(six) <= np.mean(vqf6) + 0.005, (np.mean(six), np.mean(vqf6))
    assert np.mean(nine) <= np.mean(vqf9), (np.mean(nine), np.mean(vqf9))
