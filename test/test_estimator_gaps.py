"""Gaps in the input (best-effort samples dropped by a loaded machine): the core's "gap of ... s"
warning reaches the log at most once per 5 s, with the count of the lines it stands for, and
/diagnostics counts the gaps and turns WARN."""
from __future__ import annotations

import logging
import re
import time

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from rcl_interfaces.msg import Log  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

from ros_helpers import wait_for, wait_for_match  # noqa: E402
from test_estimator_node import STAMP0_NS, Collector, Rig, imu_message, stationary_log  # noqa: E402

from imu_position.estimator.stream import CoreLogBridge  # noqa: E402


class _Lines:
    def __init__(self):
        self.lines = []

    def warning(self, text):
        self.lines.append(('warning', text))

    info = error = warning


def _record(msg, *args, level=logging.WARNING):
    return logging.LogRecord('imu_position.fusion', level, __file__, 1, msg, args, None)


def test_bridge_throttles_per_template_and_never_loses_a_count():
    now = [0.0]
    target = _Lines()
    bridge = CoreLogBridge(target, throttle_s=5.0, clock=lambda: now[0])
    for i in range(10):                        # 10 gaps within one second
        now[0] = i * 0.1
        bridge.emit(_record('gap of %.3f s', 0.02 + i))
    bridge.emit(_record('time did not advance'))  # another template: its own window
    assert [t for _, t in target.lines] == ['gap of 0.020 s', 'time did not advance']
    bridge.flush()                             # window not over: nothing yet
    assert len(target.lines) == 2 and bridge.suppressed == 9
    now[0] = 5.5
    bridge.flush()                             # the last suppressed line, with the rest counted
    assert target.lines[-1] == ('warning', 'gap of 9.020 s (8 similar lines suppressed)')
    assert bridge.suppressed == 8
    bridge.flush()
    assert len(target.lines) == 3              # reported once
    now[0] = 11.0
    bridge.emit(_record('gap of %.3f s', 1.0))
    assert target.lines[-1] == ('warning', 'gap of 1.000 s')


def test_gap_warnings_are_throttled_and_counted_in_diagnostics(rclpy_context):
    log, _ = stationary_log(8.0)
    dropped = np.zeros(len(log), dtype=bool)
    # after 2 s of rest, every 32nd step loses 7 samples (8 periods > gap_factor 5)
    for start in range(512, len(log) - 8, 32):
        dropped[start:start + 7] = True
    with Rig(rclpy_context, {'diagnostics_period': 0.2}) as rig:
        rosout = Collector(rig.peer, Log, '/rosout', QoSProfile(
            depth=1000, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE))
        # the estimator's /rosout publisher and the peer's own
        assert wait_for_match(rosout.sub, 2, timeout=20)
        t0 = time.monotonic()
        for i in np.flatnonzero(~dropped):
            rig.publish(imu_message(STAMP0_NS + int(round(log.t[i] * 1e9)),
                                    log.gyro[i], log.accel[i]))
        assert wait_for(lambda: rig.taken() >= rig.sent, timeout=20)
        feed_seconds = time.monotonic() - t0
        gaps = rig.node._pipeline.stats['gaps']
        assert gaps == (len(range(512, len(log) - 8, 32)))

        def ours(text):       # this log's times (another node on the domain may log too)
            found = re.search(r'before t = (-?[\d.]+) s', text)
            return found is not None and 2.0 <= float(found[1]) <= log.t[-1]

        def gap_lines():
            return [m.msg for m in list(rosout.messages)
                    if m.name == 'estimator' and m.msg.startswith('gap of') and ours(m.msg)]

        def accounted():
            return sum(1 + int((re.search(r'\((\d+) similar lines suppressed\)', line)
                                or [0, 0])[1]) for line in gap_lines())

        # every gap is in the log, shown or counted, once the last window is over
        assert wait_for(lambda: accounted() == gaps, timeout=30), gap_lines()
        lines = gap_lines()
        assert len(lines) < gaps
        # at most one line per 5 s window while feeding, plus the final count
        assert len(lines) <= 2 + int(feed_seconds / 5.0), lines

        def gap_diagnostics():
            for array in list(rig.diagnostics.messages):
                for status in array.status:
                    values = {kv.key: kv.value for kv in status.values}
                    if status.name.startswith('estimator') and \
                            values.get('pipeline.gaps') == str(gaps):
                        return values
            return None
        assert wait_for(lambda: gap_diagnostics() is not None, timeout=10)
        warned = [s.message for a in rig.diagnostics.messages for s in a.status
                  if 'gaps in the input since the last report' in s.message]
        assert warned
