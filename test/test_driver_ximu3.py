"""The driver node on a simulated x-IMU3 (test/ximu3_simulator.py): over a pseudo-terminal
(USB / serial), a TCP server and UDP datagrams on 127.0.0.1, ASCII and binary, with garbage,
a disconnect and a reconnect. Every good inertial message is published on imu/data_raw in
order with its exact values in SI units; every magnetometer reading on imu/mag in tesla;
every AHRS quaternion on imu/device_orientation converted from the device's Earth axes to
ENU; stamps follow the device's timestamps; rejections, reconnects and the device's
notifications and errors appear in /diagnostics. Real rclpy nodes, real sockets."""
import math
import socket

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, MagneticField

from ros_helpers import Spinner, wait_for, wait_for_match
from ximu3_simulator import LOOPBACK, Event, SimulatedXimu3, make_stream

from imu_position.nodes.driver import DriverNode
from imu_position.protocol.ximu3 import Ximu3Decoder, to_enu
from imu_position.units import DEG_TO_RAD, STANDARD_GRAVITY

RATE = 200.0


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


class Listener:
    def __init__(self, context):
        self.node = Node('listener', context=context, start_parameter_services=False,
                         enable_rosout=False)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)
        self.imu, self.mag, self.orientation, self.diags = [], [], [], []
        self.node.create_subscription(Imu, 'imu/data_raw', lambda m: self.imu.append(
            (_ns(m.header.stamp), m.angular_velocity.x, m.angular_velocity.y,
             m.angular_velocity.z, m.linear_acceleration.x, m.linear_acceleration.y,
             m.linear_acceleration.z, m.header.frame_id,
             tuple(m.angular_velocity_covariance), m.orientation_covariance[0])), qos)
        self.node.create_subscription(MagneticField, 'imu/mag', lambda m: self.mag.append(
            (_ns(m.header.stamp), m.magnetic_field.x, m.magnetic_field.y,
             m.magnetic_field.z)), qos)
        self.node.create_subscription(QuaternionStamped, 'imu/device_orientation',
                                      lambda m: self.orientation.append(
                                          (_ns(m.header.stamp), m.quaternion.w, m.quaternion.x,
                                           m.quaternion.y, m.quaternion.z)), qos)
        self.node.create_subscription(DiagnosticArray, '/diagnostics',
                                      lambda m: self.diags.append(m.status[0]), 10)

    def diag_values(self):
        return {kv.key: kv.value for kv in self.diags[-1].values} if self.diags else {}


def _run(rclpy_context, sim, overrides, before_start=None):
    """Start the driver, then the device; wait until everything sent was published."""
    listener = Listener(rclpy_context)
    driver = DriverNode(context=rclpy_context, parameter_overrides=[
        Parameter('reconnect_backoff_min', value=0.02),
        Parameter('reconnect_backoff_max', value=0.2),
        Parameter('diagnostics_period', value=0.2)] + overrides)
    sim.host_progress = lambda: driver.status.packets['inertial']
    with Spinner(rclpy_context, listener.node, driver, executor='single'):
        assert wait_for_match(driver.imu_pub, 1) and wait_for_match(driver.mag_pub, 1)
        assert wait_for_match(driver.orientation_pub, 1)
        if before_start is not None:
            before_start(driver)
        with sim:
            assert sim.finished.wait(timeout=90)
            assert wait_for(lambda: len(listener.imu) >= len(sim.sent), timeout=20), \
                (len(listener.imu), len(sim.sent), dict(driver.status.counts))
            assert wait_for(lambda: listener.diag_values().get('published_imu')
                            == str(len(sim.sent)), timeout=10)
            assert wait_for(lambda: len(listener.mag) >= len(sim.sent_mag), timeout=10)
            status = driver.status
            result = dict(counts=dict(status.counts), rejected=dict(status.rejected),
                          packets=dict(status.packets), diag=listener.diag_values(),
                          texts=dict(status.texts),
                          rates=[float(kv.value) for d in listener.diags
                                 for kv in d.values if kv.key == 'rate inertial (Hz)'])
    driver.destroy_node()
    listener.node.destroy_node()
    return listener, result


def _check_published(listener, sim, axes='NWU'):
    # every good inertial message, in order, values exact (float32 / 4-decimal text -> SI)
    expected = np.array([tuple(v * DEG_TO_RAD for v in r.values[0:3])
                         + tuple(v * STANDARD_GRAVITY for v in r.values[3:6])
                         for r in sim.sent])
    got = np.array([m[1:7] for m in listener.imu])
    assert got.shape == expected.shape
    np.testing.assert_array_equal(got, expected)
    assert {m[7] for m in listener.imu} == {'imu_link'}
    assert listener.imu[0][8][0] == pytest.approx(0.0035 ** 2) and listener.imu[0][9] == -1.0
    # stamps: strictly increasing and spaced as the device's timestamps (within 1 %)
    stamps = np.array([m[0] for m in listener.imu], dtype=np.int64)
    assert np.all(np.diff(stamps) > 0)
    device_us = np.array([r.timestamp_us for r in sim.sent], dtype=np.int64)
    same_run = np.diff(device_us) > 0
    steps = np.diff(stamps)[same_run] * 1e-3 / np.diff(device_us)[same_run]
    assert np.median(steps) == pytest.approx(1.0, abs=0.01)
    # magnetometer: every reading, a.u. x 5e-5 T
    mag = np.array([m[1:4] for m in listener.mag])
    np.testing.assert_array_equal(mag, np.array([r.values for r in sim.sent_mag]) * 5e-5)
    # device orientation: every quaternion, in ENU
    q = np.array([m[1:5] for m in listener.orientation])
    assert len(q) == len(sim.sent_ahrs)
    want = np.array([to_enu(r.quaternion, axes) for r in sim.sent_ahrs])
    np.testing.assert_allclose(q, want, atol=1e-12)


@pytest.mark.parametrize('binary', [True, False])
def test_pty_garbage_unplug_replug(rclpy_context, tmp_path, binary):
    """USB / serial: the port appears late, garbage twice, one unplug mid-message and one
    between messages; device: auto detects the x-IMU3 from its first bytes."""
    messages = make_stream(4.0, rate=RATE, binary=binary)
    events = [Event(100, 'garbage', size=300), Event(250, 'unplug', downtime=0.3),
              Event(450, 'garbage', size=80), Event(550, 'unplug', downtime=0.4,
                                                    mid_message=True)]
    sim = SimulatedXimu3(messages, 'pty', rate=RATE, events=events, directory=str(tmp_path),
                         axes_convention=2)
    listener, r = _run(rclpy_context, sim, [Parameter('source', value='serial'),
                                            Parameter('port', value=sim.port)])
    _check_published(listener, sim, axes='NED')          # the device said NED
    assert len(sim.sent) == 4 * RATE - 1                  # one message lost mid-message
    counts = r['counts']
    assert sim.unplugs == 2 and counts['reconnects'] == 2
    assert counts['open_failures'] >= 1
    reference = Ximu3Decoder()
    reference.feed(bytes(sim.garbage))
    assert {k: v for k, v in r['rejected'].items() if v} == dict(reference.stats.rejected)
    assert counts.get('disconnect_partial_frames', 0) <= 1
    assert counts['implausible_samples'] == 0 if 'implausible_samples' in counts else True
    # the device's texts reach diagnostics, counted
    notes = [m for m in sim.sent_text if m.kind == 'notification']
    errors = [m for m in sim.sent_text if m.kind == 'error']
    diag = r['diag']
    assert diag['device notifications'] == str(len(notes))
    assert diag['device error messages'] == str(len(errors))
    assert diag['last device error'] == errors[-1].text
    assert diag['device axes convention'] == 'NED'
    assert diag['device'] == 'x-IMU3 0123-4567 USB'
    assert diag['battery (%)'] == '87' and diag['temperature (degC)'] == '31.5'
    # diagnostics' message rate (median over the reports while streaming)
    assert np.median([x for x in r['rates'] if x > 0]) == pytest.approx(RATE, rel=0.2)
    assert r['packets']['inertial'] == len(sim.sent)


@pytest.mark.parametrize('binary', [True, False])
def test_tcp_garbage_disconnect_reconnect(rclpy_context, binary):
    """Wi-Fi TCP: the driver connects to the device's server on 127.0.0.1; the device drops
    the connection (once mid-message) and the driver reconnects with backoff."""
    messages = make_stream(4.0, rate=RATE, binary=binary)
    events = [Event(150, 'garbage', size=200), Event(300, 'unplug', downtime=0.3,
                                                     mid_message=True),
              Event(500, 'garbage', size=60), Event(600, 'unplug', downtime=0.2)]
    sim = SimulatedXimu3(messages, 'tcp', rate=RATE, events=events, axes_convention=1,
                         interface='TCP')
    listener, r = _run(rclpy_context, sim, [
        Parameter('source', value='tcp'), Parameter('host', value=LOOPBACK),
        Parameter('tcp_port', value=sim.tcp_port)])
    _check_published(listener, sim, axes='ENU')
    assert len(sim.sent) == 4 * RATE - 1
    assert sim.unplugs == 2 and r['counts']['reconnects'] == 2
    reference = Ximu3Decoder()
    reference.feed(bytes(sim.garbage))
    assert {k: v for k, v in r['rejected'].items() if v} == dict(reference.stats.rejected)
    assert r['counts']['disconnect_partial_frames'] == 1       # the cut message
    assert r['diag']['device'] == 'x-IMU3 0123-4567 TCP'
    assert r['diag']['hardware_id'] == f'tcp://{LOOPBACK}:{sim.tcp_port}'


@pytest.mark.parametrize('binary', [True, False])
def test_udp_garbage_truncated_datagram_and_device_restart(rclpy_context, binary):
    """Wi-Fi UDP: datagrams to the driver's port on 127.0.0.1. A garbage datagram, a
    datagram cut mid-message (only that message is lost, not the next datagram's first),
    and the device switched off and on: silence, then its timestamps start again near zero
    (the clock mapping restarts; the stamps stay monotonic)."""
    port = _free_udp_port()
    messages = make_stream(4.0, rate=RATE, binary=binary, restart_at=500)
    events = [Event(100, 'garbage', size=200), Event(300, 'truncate'),
              Event(500, 'pause', downtime=0.5), Event(650, 'garbage', size=60)]
    sim = SimulatedXimu3(messages, 'udp', rate=RATE, events=events,
                         udp_target=(LOOPBACK, port), axes_convention=1, interface='UDP')

    def started(driver):
        assert wait_for(lambda: driver.status.state == 'streaming', timeout=10)
    listener, r = _run(rclpy_context, sim, [
        Parameter('source', value='udp'), Parameter('udp_bind_address', value=LOOPBACK),
        Parameter('udp_port', value=port)], before_start=started)
    _check_published(listener, sim, axes='ENU')          # asked once the device spoke
    assert len(sim.sent) == 4 * RATE - 1                  # the truncated message
    counts = r['counts']
    assert counts['device_restarts'] == 1
    reference = Ximu3Decoder()
    reference.feed(bytes(sim.garbage))
    rejected = {k: v for k, v in r['rejected'].items() if v}
    expected = dict(reference.stats.rejected)
    expected['unterminated'] = expected.get('unterminated', 0) + 1   # the cut datagram
    assert rejected == expected
    # the pause shows as a gap; the driver answered through the sender's address
    stamps = np.array([m[0] for m in listener.imu], dtype=np.int64)
    assert np.max(np.diff(stamps)) * 1e-9 > 0.3
    assert r['diag']['device'] == 'x-IMU3 0123-4567 UDP'
    assert any(c.key == 'ping' for c in sim.host_commands)


def test_euler_angles_output_and_ned_world(rclpy_context, tmp_path):
    """ahrs_message_type Euler angles, device Earth axes NWU (no answer to the question: the
    parameter), published in the node's NED world frame."""
    messages = make_stream(1.5, rate=RATE, binary=True, ahrs_letter='A', notes_every=0)
    sim = SimulatedXimu3(messages, 'pty', rate=RATE, directory=str(tmp_path),
                         axes_convention='"nonsense"')
    listener, r = _run(rclpy_context, sim, [
        Parameter('source', value='serial'), Parameter('port', value=sim.port),
        Parameter('device', value='ximu3'), Parameter('world_frame', value='ned'),
        Parameter('ximu3_axes_convention', value='NWU')])
    assert len(listener.orientation) == len(sim.sent_ahrs) > 50
    for (_, w, x, y, z), rec in zip(listener.orientation, sim.sent_ahrs):
        yaw = math.radians(rec.values[2])          # NWU: from north toward west, about up
        # the flat device's x axis points yaw west of north: in NED (north, east, down)
        assert _rotate((w, x, y, z), (1, 0, 0)) == pytest.approx(
            (math.cos(yaw), -math.sin(yaw), 0), abs=1e-6)
        assert _rotate((w, x, y, z), (0, 0, 1)) == pytest.approx((0, 0, -1), abs=1e-6)


def _rotate(q, v):
    w, x, y, z = q
    m = ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
         (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
         (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))
    return tuple(sum(m[i][j] * v[j] for j in range(3)) for i in range(3))


@pytest.mark.parametrize('form', ['ximu3_file', 'csv_folder'])
def test_replay_of_ximu3_logs(rclpy_context, tmp_path, form):
    """source:=file replays a .ximu3 logger file or an x-IMU3 CSV export folder: every
    sample, values as load_log reads them, magnetometer readings and AHRS (NED in the
    logger's settings) converted as for a live device, stamps 1/rate apart."""
    from imu_position.io.logs import load_log
    from imu_position.protocol.ximu3_files import write_ximu3_csv_folder
    messages = make_stream(2.0, rate=RATE, binary=True)
    inertial = [i for i, m in enumerate(messages) if m.is_sample]
    lost = set(inertial[200:210])                      # the device lost ten messages
    messages = [m for i, m in enumerate(messages) if i not in lost]
    path = tmp_path / 'Log_0001.ximu3'
    path.write_bytes(b'{"ahrs_axes_convention":2}\n' + b''.join(m.data for m in messages))
    if form == 'csv_folder':
        folder = tmp_path / 'x-IMU3 0001 (USB)'
        write_ximu3_csv_folder([m.record for m in messages], str(folder))
        (folder / 'Command.json').write_text('[{"ahrs_axes_convention": 2}]')
        path = folder
    log = load_log(str(path))
    from imu_position.driver.replay import orientation_changes
    # the latest quaternion per sample: two inside the hole become one
    n_orientation = int(orientation_changes(log.orientation).sum())
    assert 95 < n_orientation < 100
    listener = Listener(rclpy_context)
    driver = DriverNode(context=rclpy_context, parameter_overrides=[
        Parameter('source', value='file'), Parameter('log_file', value=str(path)),
        Parameter('rate_factor', value=0.0), Parameter('wait_for_subscribers', value=1)])
    with Spinner(rclpy_context, listener.node, driver, executor='single'):
        assert wait_for(driver.done.is_set, timeout=60)
        assert wait_for(lambda: len(listener.imu) >= len(log), timeout=10)
        assert wait_for(lambda: len(listener.orientation) >= n_orientation, timeout=10)
        counts, texts = dict(driver.status.counts), dict(driver.status.texts)
    driver.destroy_node()
    # the log's notifications and error messages, and its Earth axes, in diagnostics
    assert counts['device notifications'] == 2 and counts['device error messages'] == 1
    assert texts['last device error'] == 'error 200: buffer overrun'
    assert texts['device axes convention'] == 'NED (recording settings)'
    listener.node.destroy_node()
    got = np.array([m[1:7] for m in listener.imu])
    np.testing.assert_array_equal(got, np.hstack([log.gyro, log.accel]))
    # stamped from the log's own times: the lost messages stay a hole, as in `process`
    stamps = np.array([m[0] for m in listener.imu], dtype=np.int64)
    np.testing.assert_array_equal(stamps - stamps[0], np.round(log.t * 1e9).astype(np.int64))
    assert np.max(np.diff(stamps)) == 11 * 1e9 / RATE and len(log) == 390
    assert len(listener.mag) == int(np.isfinite(log.mag).all(axis=1).sum()) == 40
    assert len(listener.orientation) == n_orientation
    ahrs = [m.record for m in messages if m.record.kind == 'quaternion']
    np.testing.assert_allclose([m[1:5] for m in listener.orientation][3],
                               to_enu(ahrs[3].quaternion, 'NED'), atol=1e-6)
