"""End to end: the shipped bench bag played through the real estimator node; the final pose
is compared with the truth stored in the same bag (/ground_truth/pose)."""
import os

import numpy as np
import pytest

from imu_position.bag import read_imu_bag, read_pose_topic
from imu_position.evaluation import orientation_errors

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BENCH_BAG = os.path.join(REPO, 'bags', 'paper_bench')


@pytest.fixture(scope='module')
def bench_run():
    import rclpy
    from rclpy.context import Context
    from imu_position.cli.demo import BENCH_PROFILE, run_pipeline
    ctx = Context()
    rclpy.init(context=ctx)
    try:   # a linear unit: the rail profile, as the demo runs it
        yield run_pipeline(BENCH_BAG, kind='bag', estimator_params=BENCH_PROFILE, context=ctx,
                           timeout=300.0)
    finally:
        ctx.try_shutdown()


def test_nothing_lost_between_player_and_estimator(bench_run):
    n = len(read_imu_bag(BENCH_BAG))
    assert n == 6592
    assert bench_run.sent == n and bench_run.received == n
    assert bench_run.gate_timeouts == 0
    assert len(bench_run.pose_t) == bench_run.estimates > n - 256   # all but the alignment


def test_final_pose_matches_truth(bench_run):
    stamps, truth_pos, truth_q = read_pose_topic(BENCH_BAG)
    t_truth = (stamps - stamps[0]) * 1e-9
    # same clock: the pose stamps are the bag's sample stamps
    assert bench_run.pose_t[-1] == pytest.approx(t_truth[-1], abs=1e-6)
    final = bench_run.path_position[-1]
    truth_final = truth_pos[-1]
    # the bench returns to its start; a broken chain ends decimetres away
    assert np.linalg.norm(final - truth_final) < 0.05
    # and it did travel: the estimate spans the 0.4 m of the rail
    assert np.ptp(bench_run.pose_position, axis=0).max() == pytest.approx(0.4, abs=0.06)
    tilt, heading = orientation_errors(bench_run.pose_orientation[-1:], truth_q[-1:])
    assert tilt[0] < 2.0 and abs(heading[0]) < 5.0


def test_trajectory_follows_truth(bench_run):
    stamps, truth_pos, _ = read_pose_topic(BENCH_BAG)
    t_truth = (stamps - stamps[0]) * 1e-9
    est = np.column_stack([np.interp(t_truth, bench_run.path_t, bench_run.path_position[:, i])
                           for i in range(3)])
    error = np.linalg.norm(est - truth_pos, axis=1)
    assert np.sqrt(np.mean(error ** 2)) < 0.05
