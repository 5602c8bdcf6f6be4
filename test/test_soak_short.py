"""Short soak: 20 s of bench-simulator data through driver -> calibrator -> estimator, three
real processes (benchmarks/soak.py; the full hour is `python benchmarks/soak.py`).

Asserted: the driver publishes every sample, the estimator publishes an estimate for every
sample it receives, every sample lost on the way is counted by the estimator from the
stamps (except at start-up, before its first sample, where nothing can tell), memory stays
bounded. Zero loss is NOT yet true on this machine: the calibrator's best-effort input
(depth 5) drops samples even at real time when the cores are busy (docs/reliability.md),
so that check is an expected failure until the calibrator's input queue is deepened.
No timing is asserted."""
import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                'benchmarks'))
import soak  # noqa: E402

START_UP_SLACK = 256          # samples that may vanish before the first one arrives


@pytest.fixture(scope='module')
def result(tmp_path_factory):
    return soak.run(minutes=20 / 60, rate_factor=1.0,
                    domain=int(os.environ['ROS_DOMAIN_ID']),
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


@pytest.mark.xfail(reason='calibrator best-effort input depth 5 drops samples under load',
                   strict=False)
def test_short_soak_loses_nothing(result):
    assert result['lost_messages'] == 0, result
