"""Short soak: 12 s (and 8 s) of bench-simulator data through driver -> calibrator -> estimator, three
real processes (benchmarks/soak.py; the full hour is `python benchmarks/soak.py`).

At real time, with the estimator's input_queue_depth raised to 2000 (the deployment
setting docs/reliability.md recommends for a loaded machine), nothing is lost. As fast as
possible (rate_factor 0) the best-effort inputs drop samples, and each one must be counted
by the estimator from the stamps (except before its first sample, where nothing can tell).
Memory stays bounded. No timing is asserted."""
import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                'benchmarks'))
import soak  # noqa: E402

START_UP_SLACK = 256          # samples that may vanish before the first one arrives


@pytest.fixture(scope='module', params=[1.0, 0.0], ids=['real_time', 'fastest'])
def result(request, tmp_path_factory):
    return soak.run(minutes=12 / 60 if request.param else 8 / 60, rate_factor=request.param,
                    domain=int(os.environ['ROS_DOMAIN_ID']), estimator_depth=2000,
                    workdir=str(tmp_path_factory.mktemp('soak')), verbose=False)


def test_short_soak_counts_every_loss_and_memory_stays_flat(result):
    n = result['samples']
    assert result['driver_published'] == n
    received = result['estimator_received']
    assert received > 0.5 * n
    assert received == result['estimator_estimates'] == result['outputs_received_here']
    uncounted = n - received - result['estimator_counted_missing']
    assert 0 <= uncounted <= START_UP_SLACK, result
    for name, p in result['processes'].items():
        assert p['rss_growth_mib'] < 15.0, (name, p)


def test_short_soak_at_real_time_loses_nothing(result):
    if result['rate_factor'] != 1.0:
        pytest.skip('as fast as possible, best-effort losses are allowed (and counted)')
    assert result['lost_messages'] == 0, result
