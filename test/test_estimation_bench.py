"""The live chain on the simulated paper bench (one seed), scored against exact truth.

A regression guard, not the benchmark: the accuracy report runs many seeds and scenarios.
"""
import numpy as np
import pytest

from imu_position import evaluation as ev
from imu_position.estimation.batch import run_batch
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
