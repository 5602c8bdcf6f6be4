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
    from imu_position.simulation import motions
    walk = simulate(motions.walk(256.0, variant=0, kind='level'), seed=0, rate_hz=256.0)
    hand = simulate(motions.hand_held(256.0, variant=0), seed=0, rate_hz=256.0)
    assert run_batch(walk.log, {'motion_profile': 'foot'}).stats.get('rests_at_speed', 0) == 0
    assert run_batch(hand.log).stats.get('rests_at_speed', 0) < 3
