"""The VQF attitude engine (fusion/attitude.py) and its rest detector (kernel/rest_bias.py),
on synthetic truth: the gyro bias is learnt at true rests only, never from a slow turn, on a
noisy accelerometer too; a sample at a time and in blocks give the same numbers."""
import logging
import math

import numpy as np
import pytest

from imu_position import quaternion as Q
from imu_position.data import ImuLog
from imu_position.fusion.batch import run_batch
from imu_position.fusion.pipeline import PositionPipeline
from imu_position.evaluation import orientation_errors
from imu_position.testing.slow_turns import FIELD_ENU, FIELD_NOISE, slow_hand_turn
from kernel_helpers import ENGINES, kernel_fn, state_record

G = 9.80665
RATE = 256.0
BIAS = np.radians([0.25, -0.2, 0.15])          # rad/s, a plausible x-IMU residual bias


def rotating_log(segments, bias=BIAS, gyro_noise=0.002, accel_noise=0.15, seed=0,
                 tilt_deg=(4.0, -3.0), hard_iron=None):
    """(log, truth q (N, 4)): the sensor holds or turns at constant rates, segments of
    (seconds, rate vector in the sensor frame, rad/s); readings with bias and white noise (the
    x-IMU's accelerometer noise: 0.15 m/s² a sample). hard_iron (T, sensor frame): a
    magnetometer too, every second sample (FIELD_ENU with FIELD_NOISE, plus that offset);
    None: none."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / RATE
    q = Q.from_euler_zyx(0.0, math.radians(tilt_deg[0]), math.radians(tilt_deg[1]))
    qs, rates = [], []
    for seconds, w in segments:
        for _ in range(int(round(seconds * RATE))):
            qs.append(q)
            rates.append(w)
            q = Q.normalize(Q.integrate_rectangle(q, *w, dt))
    qs, rates = np.array(qs), np.array(rates, float)
    n = len(qs)
    accel = np.array([Q.rotate_inverse(tuple(qi), (0.0, 0.0, G)) for qi in qs])
    gyro = rates + bias + rng.normal(0.0, gyro_noise, (n, 3))
    accel = accel + rng.normal(0.0, accel_noise, (n, 3))
    mag = np.full((n, 3), np.nan)
    if hard_iron is not None:
        mag[::2] = [Q.rotate_inverse(tuple(qi), tuple(FIELD_ENU)) for qi in qs[::2]]
        mag[::2] += np.asarray(hard_iron, float) + rng.normal(0.0, FIELD_NOISE, mag[::2].shape)
    log = ImuLog(np.arange(n) * dt, gyro, accel, mag, RATE)
    return log, qs


def test_the_bias_is_learnt_at_rests_on_a_noisy_accelerometer():
    """Rests on the x-IMU's noisy accelerometer, where VQF's own rest detection (single samples
    against 0.5 m/s²) never fires: the rests' gyro mean becomes the bias."""
    from vqf import VQF
    log, _ = rotating_log([(4.0, (0, 0, 0)), (2.0, (0.0, 0.0, 0.5)), (4.0, (0, 0, 0))])
    pipe = PositionPipeline()
    pipe.run_rows(log.t, log.gyro, log.accel, log.mag)
    assert pipe.stats['rests_fused'] >= 2
    # 3 sigma of the fused means (a 3 s rest and the 0.7 s left at its end, weighted alike)
    assert np.abs(np.array(pipe.gyro_bias) - BIAS).max() < math.radians(0.015)
    own = VQF(1.0 / RATE)          # VQF with its own rest detection, for comparison
    rest = [own.update(g, a) or own.getRestDetected()
            for g, a in zip(np.ascontiguousarray(log.gyro), np.ascontiguousarray(log.accel))]
    assert not any(rest)


@pytest.mark.parametrize('axis', [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0)])
def test_a_slow_turn_about_a_horizontal_axis_is_never_learnt_as_bias(axis):
    """After a rest, a turn at 0.5 deg/s for 20 s: a gyro reading like a bias, but gravity
    turns in the sensor frame. It must not be learnt (VQF's own rest detection takes any turn
    below 2 deg/s for bias), and the tilt must follow it."""
    from vqf import VQF
    w = tuple(math.radians(0.5) * np.array(axis))
    log, truth = rotating_log([(3.0, (0, 0, 0)), (20.0, w)])
    r = run_batch(log)
    pipe = PositionPipeline()
    pipe.run_rows(log.t, log.gyro, log.accel, log.mag)
    assert np.abs(np.array(pipe.gyro_bias) - BIAS).max() < math.radians(0.02)
    tilt, _ = orientation_errors(r.orientation, truth)
    assert tilt[-int(RATE):].mean() < 0.3          # degrees, after 10 deg of turn
    own = VQF(1.0 / RATE, tauAcc=3.0)               # the failure this guards against
    own.updateBatch(np.ascontiguousarray(log.gyro), np.ascontiguousarray(log.accel))
    b_own, _ = own.getBiasEstimate()
    assert np.abs(b_own - BIAS).max() > math.radians(0.1)


def test_a_slow_turn_about_the_vertical_is_refused_once_the_bias_is_known():
    """Gravity cannot show a turn about the vertical: once the rests have pinned the bias, the
    innovation test refuses a 'rest' whose gyro mean is 1 deg/s off (and the heading follows
    the turn)."""
    w = (0.0, 0.0, math.radians(1.0))
    log, truth = rotating_log([(6.0, (0, 0, 0)), (20.0, w)], tilt_deg=(0.0, 0.0))
    pipe = PositionPipeline()
    rows = pipe.run_rows(log.t, log.gyro, log.accel, log.mag)
    assert pipe.stats['rests_refused'] >= 1
    assert np.abs(np.array(pipe.gyro_bias) - BIAS).max() < math.radians(0.02)
    _, heading = orientation_errors(rows[:, 3:7], truth)
    assert np.abs(heading[-1]) < 1.0                 # degrees, after a 20 deg turn


@pytest.mark.parametrize('deg_per_s', [2.0, 3.0])
def test_a_start_in_a_slow_turn_about_the_vertical_that_never_rests_is_not_learnt(deg_per_s):
    """Issue 20's hand-held log: moving slowly (about 2 deg/s) from the first sample, never at
    rest. A steady turn about the vertical passes every stillness test; before any rest
    gyro_bias_limit (1.5 deg/s, three sigmas of VQF's prior) is all that tells it from bias:
    refused, so the heading follows the turn and only the unknown bias (0.15 deg/s here) drifts
    it. Learnt, the heading would be 54-81 deg off after 27 s."""
    w = (0.0, 0.0, math.radians(deg_per_s))
    log, truth = rotating_log([(27.0, w)], tilt_deg=(0.0, 0.0))
    pipe = PositionPipeline()
    rows = pipe.run_rows(log.t, log.gyro, log.accel, log.mag)
    assert pipe.stats.get('rests_fused', 0) == 0
    assert pipe.stats.get('rests_beyond_limit', 0) >= 1
    _, heading = orientation_errors(rows[:, 3:7], truth)
    drift = math.degrees(BIAS[2]) * 27.0            # what the unknown bias alone turns: 4 deg
    assert np.abs(heading).max() < drift + 1.0


def test_the_slow_hand_turn_generator_is_its_own_truth():
    """benchmarks/motion_report.py --only slow_hand scores against this truth: the gyro minus
    its bias, integrated, follows it (0.1 deg after 27 s of turning), and gravity in the
    accelerometer is the truth's."""
    from imu_position.testing.slow_turns import BIAS as GEN_BIAS
    log, truth = slow_hand_turn(1.0, 0.5, 0)
    q = truth[0]
    dt = 1.0 / RATE
    qs = []
    for w in np.asarray(log.gyro) - GEN_BIAS:
        qs.append(q)
        q = Q.normalize(Q.integrate_rectangle(q, *w, dt))
    tilt, heading = orientation_errors(np.array(qs), truth)
    assert tilt.max() < 0.1 and np.abs(heading).max() < 0.1
    up = np.array([Q.rotate_inverse(tuple(qi), (0.0, 0.0, 1.0)) for qi in truth[::256]])
    measured = np.asarray(log.accel)[::256]
    cos = np.sum(up * measured, axis=1) / np.linalg.norm(measured, axis=1)
    assert np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))).max() < 5.0   # noise 0.18 m/s²
    turned = Q.to_euler_zyx(tuple(truth[-1]))[0] - Q.to_euler_zyx(tuple(truth[0]))[0]
    assert abs(np.degrees(turned)) > 10.0                                # it does turn
    with_mag, same = slow_hand_turn(1.0, 0.5, 0, mag_every=2)
    assert np.array_equal(same, truth) and np.array_equal(with_mag.gyro, log.gyro)
    field = np.array([Q.rotate_inverse(tuple(qi), tuple(FIELD_ENU)) for qi in truth[::2]])
    noise = np.asarray(with_mag.mag)[::2] - field
    assert np.std(noise) == pytest.approx(FIELD_NOISE, rel=0.05)
    assert np.isnan(np.asarray(with_mag.mag)[1::2]).all()


@pytest.mark.parametrize('mean_dps, swing_dps, seed', [(0.5, 0.5, 2), (0.5, 1.5, 1),
                                                       (1.0, 0.5, 1), (2.0, 1.5, 1)])
def test_slow_hand_held_motion_that_never_rests_is_not_learnt_as_bias(mean_dps, swing_dps, seed):
    """Issue 20's hand-held case, with a hand's varying rate: quiet spells of a slow turn pass
    the stillness tests, and one of them taken for bias turned the heading 7-11 deg RMS off in
    27 s in these four runs (before a rest's rate had to be constant and the first rest
    confirmed by a second). Now the heading stays where the unknown bias alone takes it
    (gyro_bias_estimation off). `benchmarks/motion_report.py --only slow_hand`: 24 runs, 16
    so before, 1 now (1 ± 0.5 deg/s, seed 3: 3.9 deg; a hand that steady is close to a
    constant turn, which 6D cannot tell from bias)."""
    log, truth = slow_hand_turn(mean_dps, swing_dps, seed)
    logging.disable(logging.WARNING)
    try:
        learnt = run_batch(log)
        unlearnt = run_batch(log, {'gyro_bias_estimation': False})
    finally:
        logging.disable(logging.NOTSET)
    _, h_learnt = orientation_errors(learnt.orientation, truth)
    _, h_unlearnt = orientation_errors(unlearnt.orientation, truth)
    rms = float(np.sqrt(np.mean(h_learnt ** 2)))
    assert rms <= float(np.sqrt(np.mean(h_unlearnt ** 2))) + 0.5, rms


def test_a_rest_whose_rate_drifts_is_motion_and_a_lone_rest_waits_for_a_second():
    """A 'rest' whose rate ramps by 0.5 deg/s over its 3 s (a hand's slow turn) is dropped as
    motion (rests_changing); a true rest's first window is kept back until the next one agrees,
    then both are fused; a lone window followed by motion is never fused."""
    ramp = [(3.0 / 24, (0.0, 0.0, math.radians(0.5) * k / 24)) for k in range(24)]
    log, _ = rotating_log(ramp + [(4.0, (0.0, 0.0, math.radians(20.0)))], tilt_deg=(0.0, 0.0))
    pipe = PositionPipeline()
    pipe.run_rows(log.t, log.gyro, log.accel, log.mag)
    assert pipe.stats.get('rests_changing', 0) >= 1
    assert pipe.stats.get('rests_fused', 0) == 0
    log, _ = rotating_log([(3.2, (0, 0, 0)), (2.0, (0.0, 0.0, 0.5)), (6.0, (0, 0, 0))])
    pipe = PositionPipeline()
    pipe.run_rows(log.t, log.gyro, log.accel, log.mag)
    assert pipe.stats['rests_unconfirmed'] == 1 and pipe.stats['rests_fused'] >= 2
    assert np.abs(np.array(pipe.gyro_bias) - BIAS).max() < math.radians(0.015)
    log, _ = rotating_log([(1.8, (0, 0, 0)), (6.0, (0.0, 0.0, 0.5))])
    pipe = PositionPipeline()
    pipe.run_rows(log.t, log.gyro, log.accel, log.mag)
    assert pipe.stats['rests_unconfirmed'] == 1 and pipe.stats.get('rests_fused', 0) == 0


def test_one_sample_at_a_time_equals_blocks_with_faults_and_a_rate_change():
    """update() (the node) and run_rows in blocks (the command line) agree exactly, with a
    non-finite sample, an accelerometer beyond its range, a magnetometer that is not an Earth
    field, and the rate doubling mid-run (the engine follows the measured period)."""
    log, _ = rotating_log([(3.0, (0, 0, 0)), (3.0, (0.3, -0.2, 0.5)), (3.0, (0, 0, 0))], seed=2)
    n = len(log)
    rng = np.random.default_rng(4)
    mag = np.full((n, 3), np.nan)
    mag[::4] = (2e-5, 0.0, -4e-5) + rng.normal(0.0, 1e-7, (len(mag[::4]), 3))
    mag[200] = (1e-3, 0.0, 0.0)                  # saturated: never fed
    t = log.t.copy()
    t[n // 2:] = t[n // 2] + (np.arange(n - n // 2) * 0.5 / RATE)     # 512 Hz from here
    accel = log.accel.copy()
    accel[500] = np.nan
    accel[900, 0] = 200.0                        # beyond accel_range
    bad = ImuLog(t, log.gyro, accel, mag, RATE)
    for params in ({}, {'use_magnetometer': True}):
        whole = run_batch(bad, params)
        pipe = PositionPipeline(params)
        one = []
        for s in bad.samples():
            e = pipe.update(s)
            one.append(np.concatenate([e.position, e.orientation]) if e is not None else one[-1])
        assert np.array_equal(np.array(one), np.hstack([whole.position, whole.orientation]))
        blocks = PositionPipeline(params)
        rows = np.concatenate([blocks.run_rows(t[a:a + 301], bad.gyro[a:a + 301],
                                               accel[a:a + 301], mag[a:a + 301])
                               for a in range(0, n, 301)])
        assert np.array_equal(rows[:, :7], np.hstack([whole.position, whole.orientation]))
        assert pipe._state.record.rest_bias.ts == pytest.approx(0.5 / RATE, rel=0.02)
        if params:
            assert whole.stats['mag_rejected'] == 1
            # a reading every 4th sample: VQF's magnetometer period follows it too (its EMA's
            # time constant is 100 readings; 290 since the change)
            assert pipe._state.record.rest_bias.mag_ts == pytest.approx(2.0 / RATE, rel=0.1)


def test_a_slower_magnetometer_is_fed_only_with_its_readings_at_its_own_period():
    """The x-IMU's magnetometer comes every 3-4 samples, irregularly: VQF is given the mean
    interval as its magnetometer period (not the gyro's), and each reading once, with the sample
    it came with, and the heading follows the turn. (What a held reading costs on real turns:
    test_broad.py, a reading every 14th sample.)"""
    log, truth = rotating_log([(3.0, (0, 0, 0)), (6.0, (0.0, 0.0, 1.0)), (3.0, (0, 0, 0))],
                              tilt_deg=(0.0, 0.0))
    n = len(log)
    every = np.cumsum(np.tile([4, 4, 4, 3, 4, 4], n // 20))     # 3.83 samples a reading
    every = every[every < n]
    mag = np.full((n, 3), np.nan)
    field_world = np.array([0.0, 2e-5, -4e-5])                  # north and down, ENU
    mag[every] = [Q.rotate_inverse(tuple(truth[i]), tuple(field_world)) for i in every]
    pipe = PositionPipeline({'use_magnetometer': True})
    rows = pipe.run_rows(log.t, log.gyro, log.accel, mag)
    rec = pipe._state.record.rest_bias
    assert rec.n_mag == len(every)
    assert rec.mag_ts == pytest.approx(np.mean(np.diff(every)) / RATE, rel=0.02)
    assert pipe._attitude._vqf.coeffs['magTs'] == rec.mag_ts
    _, heading = orientation_errors(rows[:, 3:7], truth)
    assert np.abs(heading[int(2 * RATE):]).max() < 1.0        # degrees, through a 344 deg turn


def test_the_heading_convention_and_the_first_sample():
    """6D: yaw 0 at the start (sensor x's horizontal projection along world +x), the first
    sample levelled by its accelerometer alone."""
    log, truth = rotating_log([(2.0, (0, 0, 0))], tilt_deg=(10.0, -20.0))
    rows = run_batch(log).orientation
    for row in rows[:2]:           # the held first sample, then VQF's first (its tilt moved)
        yaw, _, _ = Q.to_euler_zyx(tuple(row))
        assert abs(math.degrees(yaw)) < 0.1
    tilt, _ = orientation_errors(rows, truth)
    assert tilt[0] < 3.0 and tilt[-1] < 0.3


def test_a_long_batch_runs_on_two_threads_with_the_same_numbers():
    """run_batch of a log longer than two pipeline blocks computes VQF's next block in a worker
    thread while the kernel runs this one (pipeline.py): the same rows as update() a sample at a
    time, and an error in the worker reaches the caller."""
    from imu_position.fusion import pipeline as P
    log, _ = rotating_log([(5.0, (0, 0, 0)), (20.0, (0.2, 0.1, -0.3)), (5.0, (0, 0, 0))], seed=7)
    assert len(log) > 3 * P.PIPELINE_BLOCK
    whole = run_batch(log)
    pipe = PositionPipeline()
    one = np.array([np.concatenate([e.position, e.orientation])
                    for e in (pipe.update(s) for s in log.samples())])
    assert np.array_equal(one, np.hstack([whole.position, whole.orientation]))
    broken = PositionPipeline()

    def fail(*args):
        raise RuntimeError('attitude failed')
    broken._attitude.rows = fail
    with pytest.raises(RuntimeError, match='attitude failed'):
        broken.run_rows(log.t, log.gyro, log.accel, log.mag)


def test_a_run_that_never_learns_the_bias_says_so_and_a_rest_ends_it(tmp_path, capsys):
    """Hand-held motion that never rests leaves the gyro bias unlearnt: after
    health.BIAS_UNLEARNT_AFTER windows of bias_rest_time /diagnostics' reasons say so (the node
    reports assess()), and `imu-position process` warns at the end of the run; a still spell of
    2 x bias_rest_time afterwards learns it and the reason goes."""
    from imu_position.bag.conversions import write_log_bag
    from imu_position.cli import main
    from imu_position.estimator import health
    log, _ = slow_hand_turn(1.0, 1.5, 0, seconds=10.0)
    pipe = PositionPipeline()
    early = int(3.0 * RATE)                       # 3 s: too early to say anything
    pipe.run_rows(log.t[:early], log.gyro[:early], log.accel[:early], log.mag[:early])
    assert not any('gyro bias' in r for r in health.assess(pipe)[1])
    pipe.run_rows(log.t[early:], log.gyro[early:], log.accel[early:], log.mag[early:])
    level, reasons = health.assess(pipe)
    assert level == health.WARN and not pipe.gyro_bias_learnt
    [said] = [r for r in reasons if 'gyro bias is not learnt' in r]
    assert 'still for 3 s' in said
    write_log_bag(log, tmp_path / 'hand.mcap')
    assert main(['process', str(tmp_path / 'hand.mcap'), '-o', str(tmp_path / 'hand.csv'),
                 '--no-progress']) == 0
    assert 'warning: the gyro bias is not learnt' in capsys.readouterr().err
    n = int(4.0 * RATE)                           # then put down, still, for 4 s
    down = np.asarray(log.accel[-64:]).mean(axis=0)
    rng = np.random.default_rng(1)
    still = G * down / np.linalg.norm(down) + rng.normal(0.0, 0.15, (n, 3))
    t = log.t[-1] + (1 + np.arange(n)) / RATE
    pipe.run_rows(t, BIAS + rng.normal(0.0, 0.002, (n, 3)), still, np.full((n, 3), np.nan))
    assert pipe.gyro_bias_learnt
    assert np.abs(np.array(pipe.gyro_bias) - BIAS).max() < math.radians(0.02)
    assert not any('gyro bias' in r for r in health.assess(pipe)[1])
    off = PositionPipeline({'gyro_bias_estimation': False})     # nothing to learn, nothing said
    off.run_rows(log.t, log.gyro, log.accel, log.mag)
    assert not any('gyro bias' in r for r in health.assess(off)[1])


OFF_GYRO = np.radians([3.0, -2.0, 2.5])       # rad/s: an uncalibrated gyro, beyond VQF's 2 deg/s
WIDE_LIMIT = math.radians(10.0)


def _turn_and_rests(bias):
    """A rest, a 90 deg turn about the vertical, a long rest: 34 s."""
    turn = (0.0, 0.0, math.radians(20.0))
    return rotating_log([(4.0, (0, 0, 0)), (4.5, turn), (25.0, (0, 0, 0))], bias=bias,
                        tilt_deg=(0.0, 0.0))


@pytest.mark.parametrize('tilt_deg, vertical_learnt', [((0.0, 0.0), False),
                                                      ((-30.0, -30.0), False),
                                                      ((35.0, -25.0), True)])
def test_a_rest_beyond_the_limit_teaches_the_part_across_gravity_and_not_the_vertical(
        tilt_deg, vertical_learnt):
    """A gyro (3, -2, 2.5) deg/s off, still at a tilt: gravity shows the rate across it is bias,
    however large, so that part is learnt at the first rest; about the vertical a steady slow
    turn would read the same, so that part is left to the limit: beyond it (2.5 deg/s level,
    4.2 at the second tilt) it is not learnt and the warning stays; within it (0.8 deg/s at the
    third) the next rest agrees with the bias across gravity learnt and within three of VQF's
    prior sigmas about the vertical (the limit's 1.5 deg/s), and all is learnt. A sample at a
    time as in blocks."""
    from imu_position.estimator import health
    log, truth = rotating_log([(12.0, (0, 0, 0))], bias=OFF_GYRO, tilt_deg=tilt_deg)
    up = np.array(Q.rotate_inverse(tuple(truth[-1]), (0.0, 0.0, 1.0)))   # sensor frame
    blocks = PositionPipeline()
    blocks.run_rows(log.t, log.gyro, log.accel, log.mag)
    one = PositionPipeline()
    for s in log.samples():
        one.update(s)
    np.testing.assert_allclose(one.gyro_bias, blocks.gyro_bias, atol=1e-12)
    bias = np.array(blocks.gyro_bias)
    across = lambda v: v - up * float(up @ v)              # noqa: E731
    assert blocks.stats['rests_across_gravity'] >= 1
    assert np.abs(across(bias) - across(OFF_GYRO)).max() < math.radians(0.03)
    assert blocks.gyro_bias_learnt == vertical_learnt
    said = [r for r in health.assess(blocks)[1] if r.startswith(health.UNLEARNT_BIAS_PREFIX)]
    if vertical_learnt:
        assert np.abs(bias - OFF_GYRO).max() < math.radians(0.03) and not said
    else:
        assert abs(float(up @ (bias - OFF_GYRO))) > math.radians(1.0)      # the vertical: not
        assert 'not learnt about the vertical (its part across gravity' in said[0]
    off = PositionPipeline({'gyro_bias_estimation': False})
    rows_off = off.run_rows(log.t, log.gyro, log.accel, log.mag)
    rows = PositionPipeline().run_rows(log.t, log.gyro, log.accel, log.mag)
    tilt_off, _ = orientation_errors(rows_off[:, 3:7], truth)
    tilt, _ = orientation_errors(rows[:, 3:7], truth)
    assert tilt[-int(2 * RATE):].max() < 0.5 * tilt_off[-int(2 * RATE):].max()


@pytest.mark.parametrize('filter_type', ['vqf', 'complementary'])
def test_a_gyro_off_beyond_gyro_bias_limit_is_said_and_learnt_once_the_limit_is_raised(
        filter_type, tmp_path, capsys):
    """A gyro 3 deg/s off: with the defaults its rests are not learnt (the limit, 1.5 deg/s,
    is what keeps a slow turn about the vertical from being learnt; VQF's estimate in motion
    cannot see the vertical axis) and /diagnostics' reason
    and `imu-position process` say what the rests read and what to do. With gyro_bias_limit
    raised to 10 deg/s the bias is learnt and kept: VQF's own clip (2 deg/s) would take it back
    to 2 at the next sample and turn the heading by 1 deg/s."""
    from imu_position.bag.conversions import write_log_bag
    from imu_position.cli import main
    from imu_position.estimator import health
    log, truth = _turn_and_rests(OFF_GYRO)
    pipe = PositionPipeline({'filter_type': filter_type})
    pipe.run_rows(log.t, log.gyro, log.accel, log.mag)
    assert not pipe.gyro_bias_learnt and pipe.stats['rests_beyond_limit'] >= 2
    assert math.degrees(pipe.stats['rest_gyro_beyond_limit_rad_s']) == pytest.approx(3.0, abs=0.02)
    level, reasons = health.assess(pipe)
    [said] = [r for r in reasons if r.startswith(health.UNLEARNT_BIAS_PREFIX)]
    assert level == health.WARN
    assert 'a steady 3.0 deg/s, beyond gyro_bias_limit (1.5 deg/s)' in said
    assert 'calibrate it' in said and 'hold the sensor still' not in said
    write_log_bag(log, tmp_path / 'off.mcap')
    params = tmp_path / 'p.yaml'
    params.write_text(f'estimator:\n  ros__parameters:\n    filter_type: {filter_type}\n')
    assert main(['process', str(tmp_path / 'off.mcap'), '-o', str(tmp_path / 'off.csv'),
                 '--no-progress', '--params', str(params)]) == 0
    assert 'a steady 3.0 deg/s, beyond gyro_bias_limit' in capsys.readouterr().err
    wide = PositionPipeline({'filter_type': filter_type, 'gyro_bias_limit': WIDE_LIMIT})
    rows = wide.run_rows(log.t, log.gyro, log.accel, log.mag)
    assert wide.gyro_bias_learnt
    assert np.abs(np.array(wide.gyro_bias) - OFF_GYRO).max() < math.radians(0.02)
    _, heading = orientation_errors(rows[:, 3:7], truth)
    late = heading[-int(20 * RATE):]      # the last rest (its offset: the turn before learning)
    assert late.max() - late.min() < 0.1           # degrees over 20 s: the bias is held
    assert not any(r.startswith(health.UNLEARNT_BIAS_PREFIX) for r in health.assess(wide)[1])


def test_raising_gyro_bias_limit_at_run_time_learns_the_bias_and_vqf_keeps_it():
    """set_parameters (the node's parameter service) mid-run: the next rests are learnt, and
    VQF, rebuilt with the wider clip and its state kept, holds the 3 deg/s bias: the heading
    stops turning."""
    log, truth = _turn_and_rests(OFF_GYRO)
    pipe = PositionPipeline()
    half = int(12.0 * RATE)                       # 3.5 s into the last rest
    rows = [pipe.run_rows(log.t[:half], log.gyro[:half], log.accel[:half], log.mag[:half])]
    assert not pipe.gyro_bias_learnt
    pipe.set_parameters({'gyro_bias_limit': WIDE_LIMIT})
    rows.append(pipe.run_rows(log.t[half:], log.gyro[half:], log.accel[half:], log.mag[half:]))
    assert pipe.gyro_bias_learnt
    _, heading = orientation_errors(np.vstack(rows)[:, 3:7], truth)
    late = heading[-int(10 * RATE):]
    assert late.max() - late.min() < 0.1           # degrees over 10 s: the bias is held


HARD_IRON = np.array([15e-6, -10e-6, 8e-6])    # T: a magnetometer that is not calibrated


@pytest.mark.parametrize('use_magnetometer, hard_iron', [(False, HARD_IRON), (True, (0, 0, 0))])
def test_a_gyro_off_beyond_the_limit_is_learnt_where_the_magnetometer_shows_the_rest_still(
        use_magnetometer, hard_iron):
    """The gyro 3 deg/s off, a magnetometer in the log: at the rests gravity and the field do
    not turn in the sensor frame, so the whole gyro reading is bias, about the vertical too
    (gravity alone cannot show that axis): learnt with the defaults, whether the attitude uses
    the magnetometer or not, and uncalibrated (a hard iron shifts the field, it does not turn
    it). VQF's clip is widened so that it keeps the bias, and nothing warns. Sample at a time
    and in blocks agree."""
    from imu_position.estimator import health
    log, truth = rotating_log([(4.0, (0, 0, 0)), (4.5, (0.0, 0.0, math.radians(20.0))),
                               (25.0, (0, 0, 0))], bias=OFF_GYRO, tilt_deg=(0.0, 0.0),
                              hard_iron=hard_iron)
    params = {'use_magnetometer': use_magnetometer}
    pipe = PositionPipeline(params)
    rows = pipe.run_rows(log.t, log.gyro, log.accel, log.mag)
    assert pipe.gyro_bias_learnt and pipe.stats['rests_field_still'] == 1
    assert np.abs(np.array(pipe.gyro_bias) - OFF_GYRO).max() < math.radians(0.02)
    assert pipe._attitude._vqf.params['biasClip'] > 3.0
    _, heading = orientation_errors(rows[:, 3:7], truth)
    late = heading[-int(20 * RATE):]
    if use_magnetometer:     # the field takes back the turn made before the bias was known
        assert abs(late[-1]) < 0.5 * abs(late[0]) and abs(late[-1]) < 1.5
    else:
        assert late.max() - late.min() < 0.1      # degrees over 20 s: the bias is held
    assert not any(r.startswith(health.UNLEARNT_BIAS_PREFIX) for r in health.assess(pipe)[1])
    pipe.set_parameters({'gyro_bias_limit': 0.03})      # a change at run time keeps the clip
    assert pipe._attitude._vqf.params['biasClip'] > 3.0
    one = PositionPipeline(params)
    for s in log.samples():
        e = one.update(s)
    assert np.array_equal(e.orientation, rows[-1, 3:7])


ACROSS = np.array([21e-6, -21e-6, 0.0])     # T: turns the mean's horizontal part a quarter off
                                            # the Earth's (FIELD_ENU, at the start)


@pytest.mark.parametrize('deg_per_s, hard_iron, stuck', [
    (2.0, HARD_IRON, False), (3.0, HARD_IRON, False), (3.0, ACROSS, False),
    (3.0, HARD_IRON, True)])
def test_a_steady_turn_about_the_vertical_is_not_shown_still_by_the_magnetometer(
        deg_per_s, hard_iron, stuck):
    """The steady turn from the first sample that gravity cannot tell from bias (the test
    above without a magnetometer): the field turns in the sensor frame, hard iron or not, so
    it is not learnt beyond gyro_bias_limit; also when the hard iron puts the mean's part
    across gravity at right angles to the Earth's, so that the turn moves the reading along
    that part, not across it. A stuck magnetometer (one reading repeated) does not turn, but
    has no scatter either: it shows nothing."""
    w = (0.0, 0.0, math.radians(deg_per_s))
    log, truth = rotating_log([(27.0, w)], tilt_deg=(0.0, 0.0), hard_iron=hard_iron)
    if stuck:
        mag = np.asarray(log.mag).copy()
        mag[::2] = mag[0]
        log = ImuLog(log.t, log.gyro, log.accel, mag, RATE)
    pipe = PositionPipeline()
    rows = pipe.run_rows(log.t, log.gyro, log.accel, log.mag)
    assert pipe.stats.get('rests_fused', 0) == 0 and 'rests_field_still' not in pipe.stats
    assert pipe.stats.get('rests_beyond_limit', 0) >= 1
    _, heading = orientation_errors(rows[:, 3:7], truth)
    assert np.abs(heading).max() < math.degrees(BIAS[2]) * 27.0 + 1.0


@pytest.mark.parametrize('engine', ENGINES)
@pytest.mark.parametrize('moving', ['no', 'across', 'along'])
def test_field_still_needs_every_axis_of_the_reading_to_stay_put(engine, moving):
    """rest_bias.field_still on a rest's field sums (5 s of readings at 128 Hz with the noise of
    slow_turns, 50 draws): a turn about gravity moves an uncalibrated reading across the
    Earth's part, which a hard iron can put along the mean's part, so a reading moving either
    way at 0.5 deg/s is never still; one that stays put is (three sigma on each of three axes
    calls 1 % of them moving: those are left to gyro_bias_limit)."""
    from imu_position.fusion.kernel import rest_bias as rb
    r = state_record(engine).rest_bias
    still = kernel_fn(rb.field_still, engine)
    t = np.arange(0.0, 5.0, 1.0 / 128.0)
    mean = np.array([21e-6, 0.0, -43e-6])                 # its part across gravity: along x
    rate = math.radians(0.5) * 21e-6                      # T/s: a 0.5 deg/s turn of 21 uT
    slope = {'no': np.zeros(3), 'across': np.array([0.0, rate, 0.0]),
             'along': np.array([rate, 0.0, 0.0])}[moving]
    r.u0[:] = (0.0, 0.0, 1.0)
    r.field_n = len(t)
    r.field_t[:] = (t.sum(), (t * t).sum())
    calls = []
    for seed in range(50):
        m = mean + np.outer(t, slope) + np.random.default_rng(seed).normal(
            0.0, FIELD_NOISE, (len(t), 3))
        r.field_m[:] = m.sum(0)
        r.field_m2[:] = (m * m).sum(0)
        r.field_tm[:] = (t[:, None] * m).sum(0)
        calls.append(bool(still(r)))
    if moving == 'no':
        assert sum(calls) >= 47
    else:
        assert not any(calls)


def _rest_measurements(engine, gyro, accel, rate=RATE):
    """rest_bias.step over a still sensor's samples: every measurement it hands over (mean,
    rad/s), with confirmation off so that each one shows."""
    from imu_position.fusion.kernel import rest_bias as rb
    r = state_record(engine).rest_bias
    step = kernel_fn(rb.step, engine)
    r.confirmed = True
    out = []
    for g, a in zip(gyro, accel):
        if step(r, 1.5, 0.0349, 0.5, 1.0 / rate, g[0], g[1], g[2], a[0], a[1], a[2],
                False, 0.0, 0.0, 0.0):
            out.append(np.array(r.rest_mean))
    return out, r


@pytest.mark.parametrize('engine', ENGINES)
@pytest.mark.parametrize('rest_end', [4.4, 4.1])
def test_a_touch_at_the_end_of_a_rest_is_not_taken_for_bias(engine, rest_end):
    """BROAD trial 10: a rest's last window held a touch (the gyro's scatter 5-15 times its
    noise, its mean 0.04 deg/s off), too noisy for the quarters' means to show it, and it moved
    the bias by 0.01 deg/s, the 9D heading by 0.05 deg for the next 120 s. A still sensor's
    noise is stationary: the quarters whose scatter differs (Bartlett's test) are cut off. Here
    a 1.5 deg/s tremor with a 0.4 deg/s mean from 3.75 s to the rest's end, before a turn:
    what is handed over is the clean part, within five sigma of its noise (before, the
    touched window's mean was 0.1-0.2 deg/s off). Ended at 4.1 s, the piece left when the rest
    ends has an empty last quarter, which must not switch the test off."""
    G3 = np.array([0.0, 0.0, G])
    for seed in range(10):
        rng = np.random.default_rng(seed)
        n, a, b = int(5.4 * RATE), int(3.75 * RATE), int(rest_end * RATE)
        gyro = BIAS + rng.normal(0.0, 0.002, (n, 3))
        gyro[a:b, 0] += math.radians(0.4) + rng.normal(0.0, math.radians(1.5), b - a)
        gyro[b:, 2] += math.radians(20.0)
        accel = G3 + rng.normal(0.0, 0.15, (n, 3))
        means, r = _rest_measurements(engine, gyro, accel)
        # two clean windows, and the touched one's clean part (or nothing, where the touch
        # begins in its second quarter)
        assert len(means) in (2, 3), seed
        for m in means:
            # 5 sigma of half a window's mean (0.11 deg/s a sample, 190 samples)
            assert np.abs(np.degrees(m - BIAS)).max() < 0.04, (seed, np.degrees(m - BIAS))


@pytest.mark.parametrize('engine', ENGINES)
def test_a_still_sensors_quarters_rarely_read_a_change_of_scatter(engine):
    """The scatter test on white noise (2000 windows of four quarters, 96 samples each, on
    three axes): Bartlett's statistic beyond χ² 99.9 % cuts a window in about 0.3 % of them."""
    from imu_position.fusion.kernel import rest_bias as rb
    r = state_record(engine).rest_bias
    changes = kernel_fn(rb.scatter_changes, engine)
    rng = np.random.default_rng(0)
    cut = 0
    for _ in range(2000):
        g = BIAS + rng.normal(0.0, 0.002, (4, 96, 3))
        r.sub_g[:] = g.sum(1).ravel()
        r.sub_g2[:] = (g * g).sum(1).ravel()
        r.sub_n[:] = 96
        cut += any(changes(r, i, 4) for i in range(3))
    assert cut <= 20, cut
    # and a quarter with twice the noise is seen (the floor: 0.03 deg/s of excess RMS)
    g[3] = BIAS + rng.normal(0.0, 0.004, (96, 3))
    r.sub_g[:] = g.sum(1).ravel()
    r.sub_g2[:] = (g * g).sum(1).ravel()
    assert all(changes(r, i, 4) for i in range(3))


@pytest.mark.parametrize('engine', ENGINES)
@pytest.mark.parametrize('span', [0.75, 1.5, 3.0])
def test_a_long_rests_bias_uncertainty_settles_where_vqfs_does(engine, span):
    """VQF's design for a rest (its biasRestW): however the rest is cut into measurements, the
    bias variance settles at REST_SIGMA_FLOOR² against the drift BIAS_DRIFT between them. Each
    later measurement of span s gets SETTLED_VAR_SECONDS / span on top of its own variance."""
    from imu_position.fusion.kernel import rest_bias as rb
    fuse = kernel_fn(rb.fuse, engine)
    floor2 = rb.REST_SIGMA_FLOOR ** 2
    var = rb.BIAS_SIGMA_INIT ** 2
    bias = np.zeros(3)
    for _ in range(int(200 / span)):
        var = fuse(bias, var + rb.BIAS_DRIFT * span, np.zeros(3), np.full(3, floor2), span,
                   var, True, 1.0, False)
    assert var == pytest.approx(floor2, rel=1e-3)
    # the first measurement (only the prior, a bound, before it) replaces the prior
    first = np.array([0.01, -0.02, 0.03])
    assert fuse(bias, var, first, np.full(3, floor2), span, var, False, 1.0, False) \
        == pytest.approx(floor2 + rb.SETTLED_VAR_SECONDS / span)
    assert np.array_equal(bias, first)
    # span 0 (the kernel's own filters): the plain update on the measurement's own variance
    assert fuse(bias, 1.0, first, np.full(3, floor2), 0.0, 1.0, True, 1.0, False) \
        == pytest.approx(floor2 / (1.0 + floor2))


def test_a_long_rest_averages_its_gyro_over_vqfs_time_constant():
    """A 30 s rest after a turn, 16 seeds: the bias it teaches is the gyro averaged over about
    twice REST_SIGMA_FLOOR² / BIAS_DRIFT (9 s), as VQF's own rest does, so its noise is that
    of a mean over more than 14 s (measured: 23 s). When each 1.5 s window was fused with
    only its own variance, VQF's drift between windows made the bias the mean of the last few:
    10 s (BROAD's 21 rests: 0.0062 deg/s RMS off the still gyro's mean, now 0.0042)."""
    noise = 0.002
    errors = []
    for seed in range(16):
        log, _ = rotating_log([(4.0, (0, 0, 0)), (10.0, (0.0, 0.0, math.radians(20))),
                               (30.0, (0, 0, 0))], seed=seed, gyro_noise=noise)
        pipe = PositionPipeline()
        pipe.run_rows(log.t, log.gyro, log.accel, log.mag)
        errors.append(np.array(pipe.gyro_bias) - BIAS)
    rms = math.sqrt(float(np.mean(np.square(errors))))
    assert rms < noise / math.sqrt(14.0 * RATE), math.degrees(rms)


def test_a_bias_that_changed_between_rests_is_tracked_by_the_next_rest():
    """The cost of averaging a rest longer: a bias that moved between two rests (a gyro warming
    up) is followed more slowly. 0.1 deg/s off after a minute of turns, a 15 s rest takes it
    within 0.015 deg/s (measured 0.005-0.009; 0.004 when a rest weighed its last few windows;
    0.022 with the rest's mean fused once into the estimate of before the rest, tried and not
    kept: docs/estimator.md)."""
    step = math.radians(0.1) * np.array([1.0, -1.0, 0.5]) / 1.5
    for seed in range(4):
        log, _ = rotating_log([(6.0, (0, 0, 0)), (30.0, (0.0, 0.0, math.radians(10))),
                               (30.0, (0.0, 0.0, math.radians(-10))), (15.0, (0, 0, 0))],
                              seed=seed)
        log.gyro[int(66.0 * RATE):] += step
        pipe = PositionPipeline()
        pipe.run_rows(log.t, log.gyro, log.accel, log.mag)
        off = np.degrees(np.array(pipe.gyro_bias) - BIAS - step)
        assert np.abs(off).max() < 0.015, (seed, off)
