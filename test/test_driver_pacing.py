"""Replay paced on a consumer's output (pace_topic): a slow default-depth subscriber that the
driver cannot serve itself (its own executor, as in another process) loses nothing at
rate_factor 0, and without the loop it does lose messages (so the test can fail)."""
import os
import threading
import time

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu

from ros_helpers import Spinner, wait_for

from imu_position.driver.replay import ConsumerGate
from imu_position.nodes.driver import DriverNode

HERE = os.path.dirname(os.path.abspath(__file__))
BIN = os.path.join(HERE, 'data', 'ximu', 'straightLine.BIN')
SECONDS = 2.0                    # of the log: 512 samples
N = 512
CONSUMER_COST = 0.003            # s per message: ~330 messages/s, far below the replay rate


def test_gate_window_progress_and_timeout():
    gate = ConsumerGate(window=3, timeout=1.0)
    assert all(gate.may_send(c, 0.0) for c in range(0, 3))   # done_count -1: counts 0..2 ahead
    assert not gate.may_send(3, 0.0) and not gate.ready(3, 0.5)
    gate.progress(start_ns=1000, period_ns=10.0, stamp_ns=1000 + 10 * 2, now=0.6)  # count 2 done
    assert gate.done_count == 2 and gate.may_send(5, 0.6) and not gate.may_send(6, 0.6)
    gate.progress(1000, 10.0, 1000 + 10 * 1, now=0.7)        # older output: no step back
    assert gate.done_count == 2
    assert not gate.ready(6, 1.5) and gate.ready(6, 1.7)     # a second without progress
    assert gate.may_send(6, 1.7) and gate.timeouts == 1
    assert not gate.may_send(7, 1.8)                          # and waits again after opening
    with pytest.raises(ValueError):
        ConsumerGate(window=0, timeout=1.0)


class SlowConsumer(Node):
    """Default reliable depth-10 subscriber of imu/data_raw that takes CONSUMER_COST per
    message and republishes it on imu/echo (its output, the driver's pace topic)."""

    def __init__(self, context):
        super().__init__('slow_consumer', context=context)
        self.stamps = []
        self._lock = threading.Lock()
        self.pub = self.create_publisher(Imu, 'imu/echo', 10)
        self.create_subscription(Imu, 'imu/data_raw', self._cb,
                                 QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))

    def _cb(self, msg):
        time.sleep(CONSUMER_COST)
        with self._lock:
            self.stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
        self.pub.publish(msg)

    def __len__(self):
        with self._lock:
            return len(self.stamps)


def _run(ctx, **params):
    consumer = SlowConsumer(ctx)
    values = dict(source='file', log_file=BIN, rate_factor=0.0, stop_offset=SECONDS,
                  wait_for_subscribers=1, **params)
    driver = DriverNode(context=ctx, parameter_overrides=[Parameter(k, value=v)
                                                          for k, v in values.items()])
    # Separate executors: the driver cannot serve the consumer between two samples.
    with Spinner(ctx, consumer, executor='single'), Spinner(ctx, driver, executor='single'):
        assert wait_for(driver.done.is_set, timeout=120)
        wait_for(lambda: len(consumer) >= N, timeout=5)
    return driver, consumer


def test_paced_replay_loses_nothing_at_a_slow_subscriber(rclpy_context):
    driver, consumer = _run(rclpy_context, pace_topic='imu/echo', pace_window=5)
    assert driver.status.counts['published_imu'] == N
    assert len(consumer) == N                                   # nothing lost
    assert consumer.stamps == sorted(consumer.stamps)           # in order
    assert driver.status.counts.get('pace_timeouts', 0) == 0


def test_unpaced_replay_overruns_the_same_subscriber(rclpy_context):
    driver, consumer = _run(rclpy_context)
    assert driver.status.counts['published_imu'] == N
    assert len(consumer) < N        # what the pacing prevents: depth 10 overwritten
