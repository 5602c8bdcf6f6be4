"""Serial byte-stream faults on the real x-IMU log: bit flips at 1e-4, 1e-3 and 1e-2 per
byte, garbage bursts, a cut stream (unplug mid-packet). Good samples are the inertial
packets whose frame bytes were not touched; the streaming decoder (the driver's, fed in
serial-sized chunks) and the bulk decoder (load_log's) must return every one of them,
and count the damage by reason.

The one loss the protocol itself imposes is kept apart: an intact frame right after a
damaged terminator (or after garbage without one) runs on from the damage, and spec A4
(vectors X3/X4, x-io's own reader) drops it with the damage. Those are counted as
`merged`, and the decoder must lose nothing beyond them.

The driver node itself is tested on a pseudo-terminal with the driver's x-IMU simulator
(test/ximu_simulator.py, used unchanged): a bit-flipped stream, then a device that stops
sending (diagnostics ERROR "no valid packet", the node keeps waiting), then unplug and
replug. Garbage bursts and unplug/replug mid-frame are in test/test_driver_serial.py.
"""
import os

import numpy as np
import pytest

from imu_position.protocol.bulk import decode_bulk
from imu_position.protocol.decoder import XimuDecoder
from imu_position.protocol.packets import InertialMagPacket
from imu_position.testing import faults

BIN = os.path.join(os.path.dirname(__file__), 'data', 'ximu', 'straightLine.BIN')
with open(BIN, 'rb') as _f:
    REAL = _f.read()
INERTIAL = faults.inertial_frames(REAL)


def _streaming(data, rng):
    dec = XimuDecoder()
    out, pos = [], 0
    while pos < len(data):
        n = int(rng.integers(1, 4097))             # serial reads of any size
        out += dec.feed(data[pos:pos + n])
        pos += n
    dec.finish()
    return [tuple(r.raw) for r in out if type(r) is InertialMagPacket], dec.stats


def _bulk(data):
    b = decode_bulk(data)
    return [tuple(int(v) for v in row) for row in b.inertial_raw], b.stats


def _check(injected, seed):
    good = [raw for i, raw in INERTIAL if injected.good[i]]
    merged = sum(1 for i, _ in INERTIAL if injected.merged[i])
    got, stats = _streaming(injected.data, np.random.default_rng(seed))
    assert faults.count_lost(good, got) == 0, 'the streaming decoder lost a good sample'
    got_bulk, stats_bulk = _bulk(injected.data)
    assert got_bulk == got and stats_bulk == stats          # both decoders agree
    assert stats.bytes_in == stats.bytes_accepted + stats.bytes_rejected
    # Accepted samples that are no original one: corruptions the 8-bit additive checksum
    # cannot see (two flips that cancel in one frame). A protocol limit, bounded here and
    # reported; a touched frame may also decode to its own values (a flipped padding bit).
    corrupted = faults.count_lost(got, [raw for _, raw in INERTIAL])
    assert corrupted <= max(1, injected.count // 200), f'{corrupted} corrupted samples accepted'
    return len(good), merged, stats


@pytest.mark.parametrize('rate', [1e-4, 1e-3, 1e-2])
def test_bit_flips_lose_no_good_sample(rate):
    injected = faults.flip_bits(REAL, rate, np.random.default_rng(int(rate * 1e6)))
    assert injected.count > 0
    good, merged, stats = _check(injected, seed=1)
    touched = int(np.count_nonzero(injected.touched))
    assert stats.rejected_frames >= touched // 2 > 0          # the damage is counted
    assert merged <= touched                                  # runs on only from damage
    assert good >= len(INERTIAL) * (1 - 60 * rate)


@pytest.mark.parametrize('at_boundaries', [False, True])
def test_garbage_bursts_lose_no_good_sample(at_boundaries):
    injected = faults.insert_garbage(REAL, 300, 64, np.random.default_rng(7), at_boundaries)
    good, merged, stats = _check(injected, seed=2)
    assert stats.rejected_frames >= 300 * 0.5
    if at_boundaries:
        assert not injected.touched.any()          # no frame damaged, only run-ons
        assert good + merged == len(INERTIAL)


def test_a_cut_stream_loses_only_the_cut_packet():
    for keep in (len(REAL) // 3 + 5, len(REAL) - 3):
        injected = faults.truncate(REAL, keep)
        good, merged, stats = _check(injected, seed=3)
        assert merged == 0
        assert stats.rejected['unterminated'] == 1
        assert good == sum(1 for _, e in faults.frame_spans(REAL)
                           if e <= keep) - (len(faults.frame_spans(REAL)) - len(INERTIAL)
                                            - sum(1 for i, (_, e) in
                                                  enumerate(faults.frame_spans(REAL))
                                                  if e > keep and i not in
                                                  {j for j, _ in INERTIAL}))


def test_helpers_know_the_clean_stream():
    clean = faults.flip_bits(REAL, 0.0, np.random.default_rng(0))
    assert clean.count == 0 and clean.good.all() and clean.data == REAL
    assert len(INERTIAL) == 9963


# ------------------------------------------------------------------ the driver node on a pty
def _corrupted_frames(seconds, seed=5):
    """The first `seconds` of the real stream, bit-flipped at 1e-4, 1e-3 then 1e-2 per byte
    (a third each), cut into frames as a device would send them."""
    from ximu_simulator import split_frames
    spans = faults.frame_spans(REAL)
    end = spans[int(len(spans) * seconds / 38.9)][1]
    data = REAL[:end]
    thirds = [0, len(data) // 3, 2 * len(data) // 3, len(data)]
    rng = np.random.default_rng(seed)
    pieces, flips = [], 0
    for rate, a, b in zip((1e-4, 1e-3, 1e-2), thirds[:-1], thirds[1:]):
        injected = faults.flip_bits(data[a:b], rate, rng)
        pieces.append(injected.data)
        flips += injected.count
    return split_frames(b''.join(pieces)), flips


def test_driver_on_a_pty_survives_bit_flips_and_a_silent_device(rclpy_context, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu

    from ros_helpers import Spinner, wait_for, wait_for_match
    from ximu_simulator import SimulatedXimu

    from imu_position.nodes.driver import DriverNode

    frames, flips = _corrupted_frames(3.0)
    listener = Node('fault_listener', context=rclpy_context)
    # a deep reliable queue: this measures the driver, not the listener's executor
    qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE,
                     history=HistoryPolicy.KEEP_LAST)
    imu, diagnostics = [], []
    listener.create_subscription(Imu, 'imu/data_raw', lambda m: imu.append(
        (m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z,
         m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z)), qos)
    listener.create_subscription(DiagnosticArray, '/diagnostics',
                                 lambda m: diagnostics.append(m.status[0]), 50)
    first = SimulatedXimu(frames, directory=str(tmp_path))
    driver = DriverNode(context=rclpy_context, parameter_overrides=[
        Parameter('source', value='serial'), Parameter('port', value=first.port),
        Parameter('reconnect_backoff_min', value=0.02), Parameter('reconnect_backoff_max', value=0.1),
        Parameter('diagnostics_period', value=0.1), Parameter('data_timeout', value=0.3)])
    try:
        with Spinner(rclpy_context, listener, driver):
            assert wait_for_match(driver.imu_pub, 1)
            first.start()
            assert first.finished.wait(timeout=60)
            assert wait_for(lambda: len(imu) >= len(first.sent), timeout=20), (
                len(imu), len(first.sent), str(dict(driver.status.counts)))
            # the device stops sending but stays plugged: diagnostics say so, the node waits
            assert wait_for(lambda: diagnostics and diagnostics[-1].level == b'\x02'
                            and 'no valid packet' in diagnostics[-1].message, timeout=10)
            assert driver._worker.is_alive()
            silent_published = driver.status.counts['published_imu']
            first.stop()                      # ... then vanishes and comes back
            second = SimulatedXimu(split_frames_clean(1.0), directory=str(tmp_path))
            with second:
                assert second.finished.wait(timeout=60)
                assert wait_for(lambda: len(imu) >= len(first.sent) + len(second.sent),
                                timeout=20)
            assert wait_for(lambda: diagnostics[-1].level != b'\x02' or
                            'no valid packet' in diagnostics[-1].message, timeout=5)
            counts, rejected = dict(driver.status.counts), dict(driver.status.rejected)
    finally:
        driver.destroy_node()
        listener.destroy_node()
    # every sample in order, except corrupted frames beyond the sensor range (the checksum
    # let them through; the driver's plausibility gate counts them and does not publish)
    limits = driver._values['max_plausible_rate'], driver._values['max_plausible_accel']
    sent = first.sent + second.sent
    implausible = [r for r in sent if max(map(abs, r.gyro)) > limits[0]
                   or max(map(abs, r.accel)) > limits[1]]
    expected = [r.gyro + r.accel for r in sent if r not in implausible]
    assert imu == expected
    assert counts.get('implausible_samples', 0) == len(implausible)
    assert silent_published == len(first.sent)
    assert counts['reconnects'] == 1
    reference = XimuDecoder()
    reference.feed(b''.join(frames))
    assert sum(rejected.values()) == sum(reference.stats.rejected.values()) > flips // 3


def split_frames_clean(seconds):
    from ximu_simulator import split_frames
    spans = faults.frame_spans(REAL)
    return split_frames(REAL[:spans[int(len(spans) * seconds / 38.9)][1]])
