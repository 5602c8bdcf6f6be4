"""Streaming in blocks: PositionPipeline.run_rows over successive blocks of a log gives the
same rows as run_batch over the whole log, on either engine, faults included."""
import numpy as np
import pytest

from imu_position.data import ImuLog
from imu_position.fusion.batch import run_batch
from imu_position.fusion.pipeline import PositionPipeline
from imu_position.simulation.simulate import simulate
from kernel_helpers import ENGINES


def faulty_bench() -> ImuLog:
    """8 s of the paper bench with NaN/inf samples, a gap and time going back."""
    log = simulate('paper_bench', seed=3).log
    n = int(8 * log.sample_rate)
    t, g, a, m = (x[:n].copy() for x in (log.t, log.gyro, log.accel, log.mag))
    g[700] = np.nan            # rejected: its row repeats the previous one
    a[1500, 2] = np.inf
    t[2500:] += 0.05           # a gap
    t[3000:] -= 0.3            # time going back: re-align
    return ImuLog(t, g, a, m, log.sample_rate)


def batch_rows(result) -> np.ndarray:
    return np.column_stack([result.position, result.orientation, result.velocity,
                            result.linear_acceleration, result.stationary.astype(float)])


@pytest.mark.parametrize('engine', ENGINES)
@pytest.mark.parametrize('params', [{}, {'world_frame': 'ned', 'motion_model': 'free'}])
def test_blocks_equal_one_whole_run(engine, params):
    log = faulty_bench()
    params = dict(params, engine=engine)
    whole = batch_rows(run_batch(log, params))
    pipe = PositionPipeline(params, history_limit=0)
    rng = np.random.default_rng(0)
    # block edges at random, including blocks of one sample and the faulty samples' edges
    edges = np.unique(np.concatenate([[0, 700, 701, 1500, 2500, 3000, len(log)],
                                      rng.integers(1, len(log), 40)]))
    blocks = [pipe.run_rows(log.t[i:j], log.gyro[i:j], log.accel[i:j], log.mag[i:j])
              for i, j in zip(edges[:-1], edges[1:])]
    rows = np.concatenate(blocks)
    assert rows.shape == whole.shape
    np.testing.assert_array_equal(rows, whole)
    # the rejected samples did repeat the previous row, and the record is not all rest
    np.testing.assert_array_equal(rows[700], rows[699])
    assert 0 < rows[:, 13].mean() < 1
    assert pipe.stats['rejected_nonfinite'] == 2 and pipe.stats['dt_resets'] == 1


@pytest.mark.parametrize('engine', ENGINES)
def test_rows_before_the_first_accepted_sample_are_nan(engine):
    log = faulty_bench()
    g = log.gyro.copy()
    g[:3] = np.nan
    pipe = PositionPipeline({'engine': engine}, history_limit=0)
    rows = pipe.run_rows(log.t[:10], g[:10], log.accel[:10], log.mag[:10])
    assert np.isnan(rows[:3, :13]).all() and not np.isnan(rows[3:, :13]).any()
