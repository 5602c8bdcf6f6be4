"""The live chain on the simulated paper bench (one seed), scored against exact truth.

A regression guard, not the benchmark: the accuracy report runs many seeds and scenarios.
"""
import numpy as np
import pytest

from imu_position import evaluation as ev
from imu_position.fusion.batch import run_batch
from imu_position.simulation import XimuSensorModel, simulate

# These are linear-unit moves (a cruise between pulses): the bench's motion profile.
RAIL = {'motion_profile': 'rail'}


@pytest.fixture(scope='module')
def bench():
    return simulate('paper_bench', seed=0)


def score(res, sim):
    return ev.score(ev.Estimate(res.t, res.position, res.orientation), sim.truth,
                    accel_noise_density=XimuSensorModel().accel_noise_density_si)


def test_live_defaults_meet_the_bench_targets(bench):
    sc = score(run_batch(bench.log, RAIL), bench)
    assert sc.mean_abs_step_error_pct < 3.5
    assert sc.worst_step_error_pct < 9.5
    assert sc.return_to_start_m < 0.045 and sc.end_error_m < 0.045
    assert sc.lateral_drift_m < 0.03 and sc.vertical_drift_m < 0.03
    assert sc.tilt_rms_deg < 1.5 and sc.heading_rms_deg < 0.5


def test_paper_mode_is_far_worse(bench):
    live = score(run_batch(bench.log, RAIL), bench)
    paper = score(run_batch(bench.log, mode='paper'), bench)
    assert paper.mean_abs_step_error_pct > 10 * live.mean_abs_step_error_pct


def test_rotations_alone_do_not_move_the_position():
    sim = simulate('rotation_sweep', seed=0)
    res = run_batch(sim.log, RAIL)
    assert np.linalg.norm(res.position[-1]) < 0.05


def test_without_a_profile_the_bench_says_to_use_rail(bench, caplog):
    """The defaults take the bench's cruises for rests (its mean step error is far off). They
    must not do so silently: the log names the profile that fits (and /diagnostics does too:
    estimator/health.py), while --profile rail and a hand-held or foot-mounted motion say
    nothing of it."""
    import logging
    from imu_position.estimator import health
    from imu_position.fusion.pipeline import PositionPipeline
    with caplog.at_level(logging.WARNING, logger='imu_position.fusion'):
        free = run_batch(bench.log)
    assert score(free, bench).mean_abs_step_error_pct > 1.5 * score(
        run_batch(bench.log, RAIL), bench).mean_abs_step_error_pct
    said = [r.getMessage() for r in caplog.records if 'motion_profile rail' in r.getMessage()]
    assert len(said) == 1 and 'cruise' in said[0]
    pipe = PositionPipeline()
    pipe.run_rows(bench.log.t, bench.log.gyro, bench.log.accel, bench.log.mag)
    level, reasons = health.assess(pipe)
    assert level == health.WARN and any('motion_profile rail' in r for r in reasons)
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger='imu_position.fusion'):
        rail = run_batch(bench.log, RAIL)
    assert 'rests_at_speed' not in rail.stats
    assert not any('motion_profile rail' in r.getMessage() for r in caplog.records)


def test_a_walk_and_a_hand_held_motion_do_not_ask_for_rail():
    """A rest at speed after a motion that turned (a foot's stride whose stance the defaults
    missed) is no sign of a cruise: before that was seen, the defaults told every simulated
    walk (16 of 16) to use rail."""
    from imu_position.simulation import motions
    for v, kind in ((0, 'level'), (1, 'stairs')):
        walk = simulate(motions.walk(256.0, variant=v, kind=kind), seed=v, rate_hz=256.0)
        assert run_batch(walk.log, {'motion_profile': 'foot'}).stats.get('rests_at_speed',
                                                                       0) == 0
        assert run_batch(walk.log).stats.get('rests_at_speed', 0) == 0
    hand = simulate(motions.hand_held(256.0, variant=0), seed=0, rate_hz=256.0)
    assert run_batch(hand.log).stats.get('rests_at_speed', 0) < 3


@pytest.fixture(scope='module')
def slow_unit():
    """A linear unit slower and gentler than the paper's (13 cm steps at 0.06 m/s, pulses of
    0.5 m/s², the bottom of the paper's useful range), 39 s: far beyond the rail profile's
    10 s plain-rest timeout. One of accuracy_report.py's random acceptance-style scenarios."""
    from imu_position.simulation.scenarios import linear_bench
    traj = linear_bench(512.0, step_m=0.13, forward_steps=3, cycles=2, speed=0.06,
                        accels=(0.5,), direction_deg=147.0, mount_rpy_deg=(-23.0, -13.0, 0.0),
                        pause=1.2, name='slow_unit')
    return simulate(traj, seed=106)


def test_rail_keeps_every_step_of_a_slow_unit_beyond_its_rest_timeout(slow_unit):
    """The plain-rest timer (stationary_timeout) counts one spell: a pulse of 0.5 m/s²
    across gravity changes |a| only to second order, so before the timer restarted at each
    departure it ran on from the first rest, took the third cruise (10 s in) for a rest and
    then held every later move stationary: all steps from the third read 0 (-100 %)."""
    sc = score(run_batch(slow_unit.log, RAIL), slow_unit)
    errors = [s.along_error_pct for s in sc.steps]
    assert len(errors) == 8
    assert max(abs(e) for e in errors) < 15, errors
    assert sc.mean_abs_step_error_pct < 2 * sc.floor_mean_step_pct
    assert sc.end_error_m < 2 * sc.floor_end_m


def test_without_a_profile_the_slow_unit_says_to_use_rail(slow_unit, caplog):
    """The defaults lose its cruises (their 1.5 s timeout), and must say so (this unit was
    silent while the latch above held its moves at rest)."""
    import logging
    with caplog.at_level(logging.WARNING, logger='imu_position.fusion'):
        free = run_batch(slow_unit.log)
    assert score(free, slow_unit).mean_abs_step_error_pct > 50
    assert free.stats.get('rests_at_speed', 0) >= 3
    assert sum('motion_profile rail' in r.getMessage() for r in caplog.records) == 1


def test_a_cruise_longer_than_the_rail_timeout_is_said_and_the_remedy_works(caplog):
    """A rail move of 1.2 m at 0.08 m/s cruises 15 s: longer than the rail profile's 10 s
    stationary_timeout, which then declares a rest the speed test refuses. The move's
    velocity is lost; that must be said (log and /diagnostics) with the remedy, and the
    remedy must keep the move."""
    import logging
    from imu_position.estimator import health
    from imu_position.fusion.pipeline import PositionPipeline
    from imu_position.simulation.scenarios import linear_bench
    traj = linear_bench(256.0, step_m=1.2, forward_steps=1, cycles=1, speed=0.08, accels=(1.0,),
                        pause=1.0, name='long_cruise')
    sim = simulate(traj, seed=3, rate_hz=256.0)
    with caplog.at_level(logging.WARNING, logger='imu_position.fusion'):
        short = run_batch(sim.log, RAIL)
    said = [r.getMessage() for r in caplog.records if 'stationary_timeout' in r.getMessage()]
    assert len(said) == 1 and 'raise stationary_timeout' in said[0]
    assert short.stats['cruises_timed_out'] >= 1
    assert abs(score(short, sim).steps[0].along_error_pct) > 30
    pipe = PositionPipeline(RAIL)
    pipe.run_rows(sim.log.t, sim.log.gyro, sim.log.accel, sim.log.mag)
    level, reasons = health.assess(pipe)
    assert level == health.WARN and any('raise stationary_timeout' in r for r in reasons)
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger='imu_position.fusion'):
        longer = run_batch(sim.log, dict(RAIL, stationary_timeout=20.0))
    assert 'cruises_timed_out' not in longer.stats
    assert not any('stationary_timeout' in r.getMessage() for r in caplog.records)
    assert all(abs(s.along_error_pct) < 5 for s in score(longer, sim).steps)


def _noisy(density_g: float):
    from dataclasses import replace
    return replace(XimuSensorModel(), accel_noise_density=density_g)


def _stress_score(res, sim, model):
    return ev.score(ev.Estimate(res.t, res.position, res.orientation), sim.truth,
                    accel_noise_density=model.accel_noise_density_si)


def test_a_start_at_rest_with_a_noisier_accelerometer_is_verified_by_its_mean(caplog):
    """The issue's 1 mg/√Hz stress: at rest the accelerometer's spread (0.39-0.42 m/s² rms)
    sits at stationary_acc_spread (0.4, set for the x-IMU), so the start-up alignment took
    seed 4's rest for motion, left the velocity unknown and found 2 of 10 rests (174 % mean
    step error). The sensor is still when the mean does not move between the alignment's
    halves beyond what its own spread allows. Its window means stay within
    stationary_acc_threshold, so nothing needs saying."""
    import logging
    model = _noisy(0.001)
    sim = simulate('paper_bench', seed=4, model=model)
    with caplog.at_level(logging.WARNING, logger='imu_position.fusion'):
        res = run_batch(sim.log, RAIL)
    assert 'alignments_unverified' not in res.stats
    assert 'noisy_alignments' not in res.stats
    assert not caplog.records
    sc = _stress_score(res, sim, model)
    assert sc.mean_abs_step_error_pct < 1.5 * sc.floor_mean_step_pct


@pytest.mark.parametrize('rate', [1024.0, 2048.0])
def test_the_bench_sampled_faster_keeps_its_rests(rate):
    """The x-IMU's noise per sample grows with the rate (0.41 m/s² rms at 1024 Hz, 0.58 at
    2048): beyond stationary_acc_spread, so the alignment took the still start for motion
    and the steady test never passed (40-396 % mean step error on 3 seeds). The alignment's
    mean test and a steady test that follows the noise measured there keep every rest."""
    sim = simulate('paper_bench', seed=1, rate_hz=rate)
    res = run_batch(sim.log, RAIL)
    assert 'alignments_unverified' not in res.stats and 'noisy_alignments' not in res.stats
    sc = score(res, sim)
    assert sc.mean_abs_step_error_pct < 1.5 * sc.floor_mean_step_pct


@pytest.mark.parametrize('density_g', [0.00075, 0.0015])
def test_a_start_in_motion_is_refused_whatever_the_accelerometer_noise(density_g):
    """The paper bench cut 1.6 s in (the carriage accelerating, then cruising): the mean
    moves between the alignment's halves, so a noisier sensor does not make it a rest."""
    from imu_position.data import ImuLog
    log = simulate('paper_bench', seed=0, model=_noisy(density_g)).log
    k = int(1.6 * log.sample_rate)
    cut = ImuLog(log.t[k:] - log.t[k], log.gyro[k:], log.accel[k:], log.mag[k:],
                 log.sample_rate)
    res = run_batch(cut, RAIL)
    assert res.stats['alignments_unverified'] == 1
    assert 'noisy_alignments' not in res.stats


def test_a_noisier_accelerometer_that_misses_its_rests_is_said(caplog):
    """At 1.5 mg/√Hz (twice the x-IMU's noise) a detector window's mean exceeds
    stationary_acc_threshold by noise alone, and the rail profile passes almost no rest (0-1
    of 10, 84-190 % mean step error on seeds 0-2). The log and /diagnostics say so, once,
    with the noise measured at the still start and the threshold noise alone exceeds in one
    window of 1,000, until the threshold is raised above that; the x-IMU's own noise says
    nothing."""
    import logging
    from imu_position.estimator import health
    from imu_position.fusion.pipeline import PositionPipeline
    model = _noisy(0.0015)
    sim = simulate('paper_bench', seed=1, model=model)
    with caplog.at_level(logging.WARNING, logger='imu_position.fusion'):
        res = run_batch(sim.log, RAIL)
    said = [r.getMessage() for r in caplog.records if 'noisier' in r.getMessage()]
    assert len(said) == 1 and 'stationary_acc_threshold' in said[0]
    assert int(np.count_nonzero(np.diff(res.stationary.astype(np.int8)) == 1)) <= 2
    sc = _stress_score(res, sim, model)
    assert sc.mean_abs_step_error_pct > 10 * sc.floor_mean_step_pct
    pipe = PositionPipeline(RAIL)
    pipe.run_rows(sim.log.t, sim.log.gyro, sim.log.accel, sim.log.mag)
    level, reasons = health.assess(pipe)
    assert level == health.WARN and any('noisier' in r for r in reasons)
    noise, threshold = pipe.accel_noise
    # the window mean of n = 51 samples: |mean|² is σ²/(3n) times χ² with 3 dof
    assert 0.5 < noise < 0.7
    assert threshold == pytest.approx(noise * (16.27 / (3 * 51.2)) ** 0.5, rel=0.01)
    assert threshold > 0.15
    # raised at run time (ros2 param set): the noise now fits the threshold, nothing to say
    pipe.set_parameters({'stationary_acc_threshold': 1.1 * threshold})
    assert pipe.accel_noise == (0.0, 0.0)
    assert not any('noisier' in r for r in health.assess(pipe)[1])
    quiet = PositionPipeline(RAIL)
    log = simulate('paper_bench', seed=1).log
    quiet.run_rows(log.t, log.gyro, log.accel, log.mag)
    assert quiet.accel_noise == (0.0, 0.0)
    assert not any('noisier' in r for r in health.assess(quiet)[1])


def test_a_gyro_bias_no_rest_can_teach_names_the_threshold_that_blocks_it():
    """Sampled at 2048 Hz the x-IMU's accelerometer reads 0.55 m/s² rms off its low-pass at
    its stillest, beyond bias_rest_accel_threshold (0.5): no rest can teach the gyro bias,
    and "hold the sensor still" would not help. The reason names the threshold and what the
    sensor reads; raised above that, the bias is learnt."""
    from imu_position.estimator import health
    from imu_position.fusion.pipeline import PositionPipeline
    sim = simulate('paper_bench', seed=1, rate_hz=2048.0)
    pipe = PositionPipeline(RAIL)
    pipe.run_rows(sim.log.t, sim.log.gyro, sim.log.accel, sim.log.mag)
    assert not pipe.gyro_bias_learnt
    quietest = pipe.stats['rest_accel_quietest_m_s2']
    assert 0.5 < quietest < 0.7
    level, reasons = health.assess(pipe)
    said = [r for r in reasons if r.startswith(health.UNLEARNT_BIAS_PREFIX)]
    assert level == health.WARN and len(said) == 1
    assert 'bias_rest_accel_threshold' in said[0] and f'{quietest:.2f}' in said[0]
    raised = PositionPipeline(dict(RAIL, bias_rest_accel_threshold=1.2 * quietest))
    raised.run_rows(sim.log.t, sim.log.gyro, sim.log.accel, sim.log.mag)
    assert raised.gyro_bias_learnt
    assert 'rest_accel_quietest_m_s2' not in raised.stats
    assert not any(r.startswith(health.UNLEARNT_BIAS_PREFIX) for r in health.assess(raised)[1])
    normal = PositionPipeline(RAIL)
    log = simulate('paper_bench', seed=1).log
    normal.run_rows(log.t, log.gyro, log.accel, log.mag)
    assert normal.gyro_bias_learnt and 'rest_accel_quietest_m_s2' not in normal.stats
