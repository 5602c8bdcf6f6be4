"""Short soak: 8 s (and 5 s) of bench-simulator data through driver -> calibrator -> estimator, three
real processes (benchmarks/soak.py; the full hour is `python benchmarks/soak.py`).

The driver is paced on the estimator's imu/data (pace_topic, 25 samples in flight) and the
calibrator's and estimator's inputs are made reliable (qos_overrides), so at real time and as
fast as possible (rate_factor 0) every sample reaches the estimator across the three
processes, even on a loaded machine (with the default best-effort inputs, 25 of 4096 were
lost at real time while two other jobs ran here): asserted. Also asserted: the estimator publishes an estimate for every sample
it receives, nothing goes uncounted, and memory stays bounded. No timing is asserted."""
import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                'benchmarks'))
import soak  # noqa: E402

START_UP_SLACK = 256          # samples that may vanish before the first one arrives


@pytest.fixture(scope='module', params=[1.0, 0.0], ids=['real_time', 'fastest'])
def result(request, tmp_path_factory):
    return soak.run(minutes=8 / 60 if request.param else 5 / 60, rate_factor=request.param,
                    domain=int(os.environ['ROS_DOMAIN_ID']), estimator_depth=2000,
                    workdir=str(tmp_path_factory.mktemp('soak')), verbose=False,
                    reliable_inputs=True)


def test_short_soak_counts_every_loss_and_memory_stays_flat(result):
    n = result['samples']
    assert result['driver_published'] == n
    received = result['estimator_received']
    assert result['reliable_inputs']
    assert received == n, result                  # paced: nothing lost between the processes
    assert received == result['estimator_estimates'] == result['outputs_received_here']
    uncounted = n - received - result['estimator_counted_missing']
    assert 0 <= uncounted <= START_UP_SLACK, result
    for name, p in result['processes'].items():
        assert p['rss_growth_mib'] < 15.0, (name, p)
