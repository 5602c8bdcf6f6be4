"""The accuracy benchmark's peers and shared position chain (benchmarks/peers.py)."""
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                'benchmarks'))

from imu_position.evaluation import orientation_errors  # noqa: E402
from imu_position.simulation import simulate  # noqa: E402

peers = pytest.importorskip('peers')
pytest.importorskip('imufusion')
pytest.importorskip('ahrs')


@pytest.fixture(scope='module')
def tilted_static():
    # 8 s of the long static scenario (tilt 4°, -3°) at 128 Hz keeps the pure-Python peers fast
    return simulate('long_static', seed=1, rate_hz=128.0)


@pytest.mark.parametrize('name', sorted(peers.PEERS))
def test_peer_convention_matches_truth(name, tilted_static):
    """Right convention: tilt error at rest near the accelerometer-bias floor, not ~7° or 180°."""
    log, truth = tilted_static.log, tilted_static.truth
    n = 8 * 128
    from imu_position.data import ImuLog
    short = ImuLog(log.t[:n], log.gyro[:n], log.accel[:n], log.mag[:n], log.sample_rate)
    q = peers.PEERS[name](short)
    assert q.shape == (n, 4)
    tilt, heading = orientation_errors(q[128:], truth.orientation[128:n])
    assert np.sqrt(np.mean(tilt ** 2)) < 2.5
    assert abs(heading[0]) < 1.0                       # initial yaw removed


def test_replayed_orientation_reproduces_the_live_pipeline():
    pytest.importorskip('imu_position.fusion.pipeline')
    from imu_position.fusion.batch import run_batch
    res = simulate('paper_bench', seed=0, rate_hz=128.0)
    live = run_batch(res.log, {}, mode='live')
    pos, quat, still = peers.position_chain(res.log, live.orientation)
    np.testing.assert_allclose(quat, live.orientation, atol=1e-12)
    np.testing.assert_allclose(pos, live.position, atol=1e-9)
    np.testing.assert_array_equal(still, live.stationary)
