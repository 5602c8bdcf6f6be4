"""Message faults into the estimator and the calibrator, with real rclpy nodes: NaN/inf,
duplicated, out-of-order and zero stamps, time jumps forward and back, bursts at 10x the
nominal rate. Each node keeps running, counts the fault, and publishes every good sample;
best-effort losses are counted (never silent).

Samples come from the bench simulator (paper_bench, 512 Hz): its first 3 s, a rest and
the first 10 cm step. Except in the burst test, the node's input is made reliable through
the standard qos_overrides parameters and samples are fed in bursts below the input queue
depth, waiting until the node took each one, so delivery loses nothing even on a loaded
machine (best effort dropped a few in CI); the burst test keeps the default best effort.
"""
from __future__ import annotations

import time

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, MagneticField

from ros_helpers import Collector, Spinner, wait_for, wait_for_match

from imu_position.fusion.batch import run_batch
from imu_position.nodes.calibrator import CalibratorNode
from imu_position.nodes.estimator import EstimatorNode
from imu_position.simulation import simulate

STAMP0_NS = 1_700_000_000 * 1_000_000_000
N = 1536                       # 3 s at 512 Hz: a rest and the first step
BURST = 40                     # below the estimator's input depth (50)
DEEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20000,
                  reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture(scope='module')
def bench():
    res = simulate('paper_bench', seed=1, rate_hz=512)
    log = res.log
    moving = np.flatnonzero(np.linalg.norm(np.gradient(res.truth.position, axis=0), axis=1)
                            > 1e-6)
    moving = moving[(moving > 10) & (moving < N - 10)]
    assert len(moving) > 200                       # the slice holds a move
    clean = run_batch(_slice(log, N), mode='live')
    return log, moving, clean


def _slice(log, n):
    from imu_position.data import ImuLog
    return ImuLog(t=log.t[:n].copy(), gyro=log.gyro[:n].copy(), accel=log.accel[:n].copy(),
                  mag=np.full((n, 3), np.nan), sample_rate=log.sample_rate)


def imu_message(t_ns, gyro, accel):
    m = Imu()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(t_ns), 1_000_000_000)
    m.header.frame_id = 'imu_link'
    m.orientation_covariance[0] = -1.0
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = (float(v) for v in gyro)
    m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = (
        float(v) for v in accel)
    return m


class Rig:
    """A publisher, the node under test and a collector of its Imu output."""

    def __init__(self, ctx, node, out_topic, taken):
        self.ctx, self.node, self.taken = ctx, node, taken
        self.peer = Node('fault_source', context=ctx)
        self.imu_pub = self.peer.create_publisher(Imu, 'imu/data_raw', DEEP)
        self.mag_pub = self.peer.create_publisher(MagneticField, 'imu/mag', DEEP)
        self.out = Collector(self.peer, Imu, out_topic, DEEP)
        self.sent = 0
        self.spinner = Spinner(ctx, self.peer, node)

    def __enter__(self):
        self.spinner.__enter__()
        assert wait_for_match(self.imu_pub) and wait_for_match(self.out.sub)
        return self

    def __exit__(self, *exc):
        self.spinner.__exit__(*exc)
        self.node.destroy_node()
        self.peer.destroy_node()

    def send(self, msg, paced=True):
        self.imu_pub.publish(msg)
        self.sent += 1
        if paced and self.sent % BURST == 0:
            self.settle()

    def settle(self, timeout=10.0):
        assert wait_for(lambda: self.taken() >= self.sent, timeout=timeout, interval=0.0005), \
            f'node took {self.taken()} of {self.sent}'

    def wait_outputs(self, n):
        assert wait_for(lambda: len(self.out) >= n, timeout=10), f'{len(self.out)} of {n}'


RELIABLE_INPUT = {'qos_overrides./imu/data_raw.subscription.reliability': 'reliable',
                  'qos_overrides./imu/mag.subscription.reliability': 'reliable'}


def estimator_rig(ctx, reliable_input=True, **params):
    params = {**(RELIABLE_INPUT if reliable_input else {}), **params}
    node = EstimatorNode(context=ctx, parameter_overrides=[Parameter(k, value=v)
                                                           for k, v in params.items()])
    return Rig(ctx, node, 'imu/data', lambda: node.counters['imu_messages'])


def _ns(i, log):
    return STAMP0_NS + int(round(log.t[i] * 1e9))


def _out_ns(rig):
    return [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            for m in rig.out.messages]


def _end_position(node):
    return np.asarray(node._last_estimate.position, dtype=float)


def test_nan_and_inf_are_rejected_counted_and_every_good_sample_published(rclpy_context, bench):
    log, moving, clean = bench
    bad = set(moving[::40][:12].tolist())
    with estimator_rig(rclpy_context) as rig:
        for i in range(N):
            g, a = log.gyro[i].copy(), log.accel[i].copy()
            if i in bad:
                (g if i % 2 else a)[i % 3] = (np.nan, np.inf, -np.inf)[i % 3]
            rig.send(imu_message(_ns(i, log), g, a))
        bad_mag = MagneticField()
        bad_mag.magnetic_field.y = float('inf')
        rig.mag_pub.publish(bad_mag)
        rig.settle()
        assert wait_for(lambda: rig.node.counters['mag_rejected_nonfinite'] == 1)
        rig.wait_outputs(N - len(bad))
        stats = rig.node._pipeline.stats
        assert stats['rejected_nonfinite'] == len(bad)
        good = [_ns(i, log) for i in range(N) if i not in bad]
        assert _out_ns(rig) == good                     # every good sample, in order
        out = rig.out.messages
        assert all(np.isfinite([m.orientation.w, m.linear_acceleration.x]).all() for m in out)
        values = {kv.key: kv.value for kv in rig.node.diagnostics_status().values}
        assert values['pipeline.rejected_nonfinite'] == str(len(bad))


@pytest.mark.parametrize('fault', ['duplicated', 'out_of_order'])
def test_stale_stamps_are_dropped_not_a_reset_mid_move(rclpy_context, bench, fault):
    log, moving, clean = bench
    at = moving[::150][:6].tolist()
    order = list(range(N))
    if fault == 'duplicated':
        for i in reversed(at):
            order.insert(i + 1, i)
    else:
        for i in at:
            order[i], order[i + 1] = order[i + 1], order[i]
    # no periodic report: the one asked for below is the first, so it sees the drops
    with estimator_rig(rclpy_context, diagnostics_period=3600.0) as rig:
        for i in order:
            rig.send(imu_message(_ns(i, log), log.gyro[i], log.accel[i]))
        rig.settle()
        node = rig.node
        assert node.counters['stale_stamps_dropped'] == len(at)
        assert node._pipeline.stats['dt_resets'] == 0 and node._pipeline.stats['realigns'] == 0
        end = _end_position(node)
        if fault == 'duplicated':       # a repeat carries no new data: the result is exact
            np.testing.assert_allclose(end, clean.position[-1], atol=1e-6)
        else:                           # each late sample is lost (counted), nothing else
            assert np.linalg.norm(end - clean.position[-1]) < 0.005
            assert node.counters['input_samples_missed'] == len(at)
        status = node.diagnostics_status()
        assert 'stale_stamps_dropped' in status.message


def test_zero_stamps_are_good_samples_with_a_fallback_time(rclpy_context, bench):
    log, moving, clean = bench
    zero = set(moving[::100][:8].tolist())
    with estimator_rig(rclpy_context) as rig:
        for i in range(N):
            rig.send(imu_message(0 if i in zero else _ns(i, log), log.gyro[i], log.accel[i]))
        rig.settle()
        rig.wait_outputs(N)
        assert rig.node.counters['stamp_fallbacks'] == len(zero)
        assert rig.node.counters['estimates'] == N          # every sample published
        assert np.linalg.norm(_end_position(rig.node) - clean.position[-1]) < 0.005


@pytest.mark.parametrize('jump_s', [3, 5])
def test_time_jumps_forward_and_back_are_survived_and_counted(rclpy_context, bench, jump_s):
    """A forward step within max_stamp_jump (5 s) is a gap whose samples are counted
    missing; beyond it, and every step back as far, it is a time jump, counted once."""
    log, moving, clean = bench
    jump_ns = jump_s * 1_000_000_000
    with estimator_rig(rclpy_context) as rig:
        # forward 5 s after 1/3 of the data, back by 10 s (behind the start) after 2/3
        def stamp(i):
            ns = _ns(i, log)
            if i >= N // 3:
                ns += jump_ns
            if i >= 2 * N // 3:
                ns -= 2 * jump_ns
            return ns
        for i in range(N):
            rig.send(imu_message(stamp(i), log.gyro[i], log.accel[i]))
        rig.settle()
        rig.wait_outputs(N)
        stats = rig.node._pipeline.stats
        assert stats['gaps'] >= 1 and stats['dt_resets'] == 1 and stats['realigns'] == 2
        assert rig.node.counters['estimates'] == N          # nothing dropped
        counters = rig.node.counters
        if jump_s < 5:
            assert counters['input_samples_missed'] == round(jump_ns * 1e-9 * 512)
            assert counters['time_jumps'] == 1                     # the step back
        else:
            assert counters['input_samples_missed'] == 0
            assert counters['time_jumps'] == 2
        assert np.isfinite(_end_position(rig.node)).all()


def test_bursts_at_ten_times_the_rate_lose_nothing_uncounted(rclpy_context, bench):
    """Half a second at the nominal rate, then 256 samples back to back (a flushed buffer,
    at least 10x the rate), repeated. The best-effort input (depth 50) may drop part of a
    burst; every dropped sample must be counted from the stamps."""
    log, moving, clean = bench
    with estimator_rig(rclpy_context, reliable_input=False) as rig:
        i = 0
        while i < N - 1:
            for _ in range(256):                       # nominal: the node takes each one
                if i < N - 1:
                    rig.send(imu_message(_ns(i, log), log.gyro[i], log.accel[i]))
                    i += 1
            rig.settle()
            for _ in range(256):                       # burst
                if i < N - 1:
                    rig.send(imu_message(_ns(i, log), log.gyro[i], log.accel[i]), paced=False)
                    i += 1
            assert wait_for(lambda: _quiet(rig), timeout=20)
            rig.sent = rig.taken()
        # the last sample after the node drained, so a loss at the end is visible too
        rig.send(imu_message(_ns(N - 1, log), log.gyro[N - 1], log.accel[N - 1]), paced=False)
        assert wait_for(lambda: rig.node._stamps.last_ns == _ns(N - 1, log), timeout=10)
        c = rig.node.counters
        received = c['imu_messages']
        print(f"burst: sent {N}, received {received}, missed {c['input_samples_missed']}")
        assert received + c['input_samples_missed'] == N       # every loss is counted
        assert c['estimates'] == received
        rig.wait_outputs(received)


def _quiet(rig, window=0.3):
    """No new message for `window` s: the input queue is drained."""
    before = rig.taken()
    time.sleep(window)
    return rig.taken() == before


def test_calibrator_passes_faulty_messages_on_unchanged_and_keeps_running(rclpy_context, bench):
    log, moving, clean = bench
    node = CalibratorNode(context=rclpy_context,
                          # no periodic report: the one asked for below sees every fault
                          parameter_overrides=[Parameter('calibration_file', value=''),
                                               Parameter('diagnostics_period', value=3600.0)]
                          + [Parameter(k, value=v) for k, v in RELIABLE_INPUT.items()])
    rig = Rig(rclpy_context, node, 'imu/calibrated/data_raw', lambda: node.received_imu)
    with rig:
        stamps = []
        for i in range(600):
            g, a = log.gyro[i].copy(), log.accel[i].copy()
            ns = _ns(i, log)
            if i % 50 == 7:
                a[i % 3] = np.nan
            if i % 50 == 13:
                ns = 0
            if i % 50 == 21:
                ns = stamps[-1]                                    # duplicate stamp
            stamps.append(ns)
            rig.imu_pub.publish(imu_message(ns, g, a))
            rig.sent += 1
            if rig.sent % 4 == 0:        # well below the calibrator's input depth
                rig.settle()
        rig.settle()
        rig.wait_outputs(600)
        out = rig.out.messages
        assert [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
                for m in out] == stamps
        nan_rows = [i for i in range(600) if i % 50 == 7]
        for i, m in enumerate(out):
            a = (m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z)
            # NaN stays NaN (never turned into a finite wrong number); the rest is finite
            assert np.isnan(a).any() == (i in nan_rows)
        bad_mag = MagneticField()
        bad_mag.magnetic_field.x = float('nan')
        rig.mag_pub.publish(bad_mag)
        assert wait_for(lambda: node.received_mag == 1)
        assert node.nonfinite_imu == len(nan_rows) and node.nonfinite_mag == 1
        status = node.diagnostics_status()
        values = {kv.key: kv.value for kv in status.values}
        assert status.level == status.WARN and f'{len(nan_rows) + 1} non-finite' in status.message
        assert values['imu_nonfinite'] == str(len(nan_rows)) and values['mag_nonfinite'] == '1'
        assert values['imu_messages'] == '600'
        # counted once: the next report has nothing new (identity is the only warning left)
        assert 'non-finite' not in node.diagnostics_status().message
