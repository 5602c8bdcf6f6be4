"""Driver node on a simulated x-IMU (pseudo-terminal, real packet bytes at 256 Hz): every
good sample is published in order with monotonic stamps, through garbage bursts, a port
that does not exist yet, and two unplug/replug cycles (one in the middle of a packet)."""
import os

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu, MagneticField

from ros_helpers import Spinner, wait_for, wait_for_match
from ximu_simulator import Event, SimulatedXimu, split_frames

from imu_position.nodes.driver import DriverNode
from imu_position.protocol.decoder import XimuDecoder
from imu_position.protocol.packets import ErrorPacket

HERE = os.path.dirname(os.path.abspath(__file__))
BIN = os.path.join(HERE, 'data', 'ximu', 'straightLine.BIN')
SECONDS = 5


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _frames(seconds: float):
    """The first `seconds` of the real log's byte stream, as frames."""
    frames = split_frames(open(BIN, 'rb').read())
    out, samples = [], 0
    for f in frames:
        out.append(f)
        if f[-1] & 0x80 and len(f) == 23:
            samples += 1
            if samples >= seconds * 256:
                break
    return out


@pytest.fixture
def listener(rclpy_context):
    node = Node('listener', context=rclpy_context, start_parameter_services=False,
                enable_rosout=False)
    yield node
    node.destroy_node()


def test_serial_garbage_unplug_replug(rclpy_context, listener, tmp_path):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     history=HistoryPolicy.KEEP_LAST)
    imu, mag, diags = [], [], []
    clock = listener.get_clock()
    listener.create_subscription(
        Imu, 'imu/data_raw', lambda m: imu.append(
            (_ns(m.header.stamp), clock.now().nanoseconds, m.angular_velocity.x,
             m.angular_velocity.y, m.angular_velocity.z, m.linear_acceleration.x,
             m.linear_acceleration.y, m.linear_acceleration.z)), qos)
    listener.create_subscription(MagneticField, 'imu/mag', lambda m: mag.append(
        (_ns(m.header.stamp), m.magnetic_field.x, m.magnetic_field.y, m.magnetic_field.z)), qos)
    listener.create_subscription(DiagnosticArray, '/diagnostics',
                                 lambda m: diags.append(m.status[0]), 10)
    events = [Event(200, 'garbage', size=60), Event(400, 'unplug', downtime=0.3),
              Event(600, 'garbage', size=200), Event(800, 'unplug', downtime=0.5, mid_frame=True),
              Event(1000, 'garbage', size=30)]
    sim = SimulatedXimu(_frames(SECONDS), events=events, directory=str(tmp_path))
    # The port does not exist yet: the driver must keep trying, with backoff.
    driver = DriverNode(context=rclpy_context, parameter_overrides=[
        Parameter('source', value='serial'), Parameter('port', value=sim.port),
        Parameter('reconnect_backoff_min', value=0.02), Parameter('reconnect_backoff_max', value=0.2),
        Parameter('diagnostics_period', value=0.2)])
    sim.host_progress = lambda: driver.status.packets['cal_inertial_mag']
    with Spinner(rclpy_context, listener, driver, executor='single'):
        assert wait_for(lambda: driver.status.counts['open_failures'] >= 2, timeout=10)
        assert wait_for_match(driver.imu_pub, 1) and wait_for_match(driver.mag_pub, 1)
        with sim:
            assert sim.finished.wait(timeout=60)
            assert wait_for(lambda: len(imu) >= len(sim.sent), timeout=20), \
                (len(imu), len(sim.sent), dict(driver.status.counts))

            def diag_values():
                return {kv.key: kv.value for kv in diags[-1].values} if diags else {}
            assert wait_for(lambda: diag_values().get('published_imu') == str(len(sim.sent)),
                            timeout=10), diag_values()
            last = diag_values()
        status = driver.status
        counts = dict(status.counts)
        rejected = dict(status.rejected)
    driver.destroy_node()

    # every good sample, in order, nothing else (values are compared exactly)
    expected = np.array([r.gyro + r.accel for r in sim.sent])
    got = np.array([r[2:] for r in imu])
    assert len(sim.sent) > SECONDS * 256 - 5          # one packet lost mid-frame by construction
    assert got.shape == expected.shape
    np.testing.assert_array_equal(got, expected)
    # stamps: strictly increasing, about 1/256 s apart, never later than the host clock at
    # reception (a stamp in the future would be wrong; how late delivery is depends on load)
    stamps = np.array([r[0] for r in imu], dtype=np.int64)
    received = np.array([r[1] for r in imu], dtype=np.int64)
    steps = np.diff(stamps) * 1e-9
    assert np.all(steps > 0)
    assert np.median(steps) == pytest.approx(1 / 256, rel=0.02)
    lag = (received - stamps) * 1e-9
    assert lag.min() > -0.05
    # reconnects and rejected frames are counted; the garbage rejections exactly
    assert sim.unplugs == 2 and counts['reconnects'] == 2
    assert counts['open_failures'] >= 3          # before the first plug and while unplugged
    reference = XimuDecoder()
    reference.feed(bytes(sim.garbage))
    assert sum(reference.stats.rejected.values()) > 10
    expected_rejected = dict(reference.stats.rejected)
    expected_rejected['too_short'] = expected_rejected.get('too_short', 0)
    assert {k: v for k, v in rejected.items() if v} == {k: v for k, v in expected_rejected.items() if v}
    # the packet cut by the second unplug (if the host read its first half before the cut)
    assert counts.get('disconnect_partial_frames', 0) <= 1
    # the driver asked the device for its registers on every connect, and used the answer
    assert sim.requests.count(69) == 3 and status.expected_rate == 256.0
    # magnetometer: only new readings, each at the stamp of an inertial sample
    stamp_set = set(stamps.tolist())
    assert 0 < len(mag) < len(imu) and all(m[0] in stamp_set for m in mag)
    # the log's own error packets (code 2, 45 of them in its first seconds) are counted
    n_errors = sum(isinstance(r, ErrorPacket)
                   for r in XimuDecoder().feed(b''.join(_frames(SECONDS))))
    assert n_errors > 0 and last['device error code 2'] == str(n_errors)
    # diagnostics name the rejections and reconnects
    assert last['reconnects'] == '2' and int(last['rejected total']) == sum(expected_rejected.values())


def test_port_change_at_run_time_reconnects(rclpy_context, listener, tmp_path):
    imu = []
    listener.create_subscription(Imu, 'imu/data_raw', lambda m: imu.append(m.angular_velocity.x),
                                 10)
    driver = DriverNode(context=rclpy_context, parameter_overrides=[
        Parameter('source', value='serial'), Parameter('port', value=str(tmp_path / 'nothing')),
        Parameter('reconnect_backoff_min', value=5.0), Parameter('reconnect_backoff_max', value=5.0)])
    sim = SimulatedXimu(_frames(1), directory=str(tmp_path))
    with Spinner(rclpy_context, listener, driver, executor='single'), sim:
        assert wait_for(lambda: driver.status.counts['open_failures'] >= 1, timeout=10)
        # a long backoff is pending; a new port is tried at once
        assert driver.set_parameters([Parameter('port', value=sim.port)])[0].successful
        assert wait_for(lambda: driver.status.state == 'streaming', timeout=3)
        assert wait_for(lambda: len(imu) > 50, timeout=10)
    driver.destroy_node()


def test_device_clock_slower_than_nominal_does_not_drift(rclpy_context, listener, tmp_path):
    """The device says 256 Hz (register 69) but its clock runs at about 240 Hz (6 % slow).
    Stamped at the nominal rate, the stamps would fall behind the host clock by 62 ms per
    second, 0.6 s in 10 s; the driver estimates the device's rate and keeps its stamps on
    the host clock. The truth is the time was due (the simulator's schedule; on a loaded host its writes are late and
    bursty), so the tolerances are loose, but far tighter than the drift they rule out."""
    stamps = []
    listener.create_subscription(Imu, 'imu/data_raw',
                                 lambda m: stamps.append(_ns(m.header.stamp)), 100)
    sim = SimulatedXimu(_frames(10), rate=240.0, directory=str(tmp_path))
    driver = DriverNode(context=rclpy_context, parameter_overrides=[
        Parameter('source', value='serial'), Parameter('port', value=sim.port),
        Parameter('max_rate_error', value=0.1), Parameter('max_clock_lag', value=2.0),
        Parameter('reconnect_backoff_min', value=0.02), Parameter('diagnostics_period', value=0.5)])
    sim.host_progress = lambda: driver.status.packets['cal_inertial_mag']
    with Spinner(rclpy_context, listener, driver, executor='single'):
        assert wait_for_match(driver.imu_pub, 1)
        with sim:
            assert sim.finished.wait(timeout=60)
            assert wait_for(lambda: len(stamps) >= len(sim.sent), timeout=20)
        rate = driver.status.clock_rate
    driver.destroy_node()
    assert len(sim.schedule) == 1
    due = sim.schedule[0][1] + np.arange(len(sim.sent)) / 240.0   # when each was taken
    assert rate == pytest.approx(240.0, rel=0.02)               # the device's rate, not 256
    stamps = np.array(stamps, dtype=np.int64)
    assert np.all(np.diff(stamps) > 0)
    # stamps against the time each sample was taken, over the last 4 s: a band, and no
    # trend behind (nominal stamping: -0.062 s per s)
    offset_to_truth = (stamps - np.round(due * 1e9).astype(np.int64)) * 1e-9
    last = offset_to_truth[-960:]
    trend = np.polyfit(np.arange(len(last)) / 240.0, last, 1)[0]
    assert trend > -0.015, trend
    assert np.abs(np.median(last)) < 0.3
