"""ROS-free parts of the live x-IMU3 path: device timestamps mapped onto the host clock
(against synthetic device clocks with known truth), the session loop over real loopback
sockets, and the network byte sources."""
import socket
import threading
import time

import numpy as np
import pytest

from imu_position.driver.clock import DeviceClockMapper
from imu_position.driver.session import run_session
from imu_position.driver.status import DriverStatus
from imu_position.driver.ximu3_live import TimestampClock, Ximu3Device
from imu_position.io.network import TcpSource, UdpSource
from imu_position.io.sources import SourceDisconnected
from imu_position.protocol.ximu3 import encode_binary

LOOPBACK = '127.0.0.1'


def _device(n, rate, drift, seed=0, chunk=4, latency=0.004, jitter=0.002, lost=()):
    """Device timestamps (us) of a clock running (1 + drift) fast, and host arrivals in
    chunks with a latency that is never negative. Returns (us, arrival, true host time)."""
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    true = 50.0 + k / rate                              # host time each sample was taken
    us = np.round(3_000_000 + (true - 50.0) * (1 + drift) * 1e6).astype(np.int64)
    arrival = np.empty(n)
    for start in range(0, n, chunk):
        end = min(n, start + chunk)
        arrival[start:end] = true[end - 1] + latency + abs(rng.normal(0, jitter))
    keep = np.ones(n, dtype=bool)
    keep[list(lost)] = False
    return us[keep], arrival[keep], true[keep]


def _run_clock(clock, us, arrival, chunk=4):
    stamps = []
    i = 0
    while i < len(us):
        j = i + 1
        while j < len(us) and arrival[j] == arrival[i]:
            j += 1
        stamps += clock.stamps(list(us[i:j]), float(arrival[i]))
        i = j
    return np.array(stamps, dtype=float)


@pytest.mark.parametrize('drift', [0.003, -0.02])
def test_device_time_follows_the_host_clock_without_drift(drift):
    """A device clock 0.3 % fast / 2 % slow: stamps keep the device's spacing scaled to the
    host clock, and stay within a few ms of the true sample times over 60 s."""
    rate = 400.0
    us, arrival, true = _device(int(60 * rate), rate, drift)
    clock = TimestampClock(256.0, 0.05, 0.01, 0.5)       # a wrong nominal rate at first
    stamps = _run_clock(clock, us, arrival)
    assert np.all(np.diff(stamps) > 0)
    # never later than the arrival (beyond the mapper's two-period tolerance)
    assert np.max(stamps - arrival) < 2.0 / 256.0
    # messages per device second (measured from the timestamps), and per host second (the
    # mapping's estimate of the device clock against the host's)
    assert clock.device_rate == pytest.approx(rate / (1 + drift), rel=1e-6)
    assert clock.device_rate / clock.host_seconds_per_device_second == pytest.approx(
        rate, rel=1e-3)
    tail = slice(len(stamps) // 2, None)
    error = stamps[tail] - true[tail]
    assert np.abs(error - np.median(error)).max() < 0.004
    assert abs(np.median(error)) < 0.01
    trend = np.polyfit(true[tail], error, 1)[0]
    assert abs(trend) < 2e-4                               # no drift (nominal: 0.3-2 %)


def test_lost_messages_leave_holes_instead_of_shifting_stamps():
    rate = 200.0
    lost = list(range(1000, 1040)) + [1500, 1501]
    us, arrival, true = _device(4000, rate, 0.0, lost=lost)
    stamps = _run_clock(TimestampClock(rate, 0.05, 0.01, 0.5), us, arrival)
    steps = np.diff(stamps) * rate
    hole = int(np.argmax(steps))
    assert steps[hole] == pytest.approx(41, rel=0.02)      # 40 missing: 41 periods
    assert np.abs(stamps[-500:] - true[-500:]).max() < 0.01
    assert sum(1 for s in steps if s > 2.5) == 2


def test_device_restart_and_out_of_order_timestamps():
    clock = TimestampClock(100.0, 0.05, 0.01, 0.5)
    first = clock.stamps([5_000_000 + 10_000 * k for k in range(50)], 10.0)
    again = clock.stamps([5_490_000, 5_480_000], 10.01)   # repeated and older: dropped
    assert again == [None, None] and clock.out_of_order == 2
    after = clock.stamps([1_000 + 10_000 * k for k in range(5)], 12.0)   # device restarted
    assert clock.restarts == 1 and all(s is not None for s in after)
    assert after[0] > first[-1] and np.all(np.diff(after) > 0)


def test_stamps_at_consecutive_positions_equals_stamps():
    """The timestamp entry point is the same mapping: for consecutive samples it gives the
    index-based stamps bit for bit."""
    rng = np.random.default_rng(1)
    a, b = DeviceClockMapper(256.0), DeviceClockMapper(256.0)
    index, t = 0, 100.0
    for _ in range(600):
        n = int(rng.integers(1, 6))
        t += n / 256.0 * (1 + rng.normal(0, 0.05))
        want = a.stamps(index, n, t)
        got = b.stamps_at([float(index + i) for i in range(n)], t)
        assert got == want
        index += n


def test_replay_stamps_follow_the_log_times_across_loops():
    from imu_position.data import ImuLog
    from imu_position.driver.replay import ReplayStamps, iterate
    t = np.array([0.0, 0.01, 0.02, 0.05, 0.06])          # two samples lost after 0.02
    z = np.zeros((5, 3))
    log = ImuLog(t=t, gyro=z, accel=z, mag=z, sample_rate=100.0,
                 meta={'timestamps_us': (t * 1e6).astype(np.int64)})
    rows = range(1, 5)
    stamps = ReplayStamps(log, rows)
    items = iterate(rows, loop=True)
    got = [stamps.offset_ns(next(items)) for _ in range(8)]
    assert got == [0, 10_000_000, 40_000_000, 50_000_000,         # the hole kept
                   60_000_000, 70_000_000, 100_000_000, 110_000_000]   # next pass
    plain = ReplayStamps(ImuLog(t=t, gyro=z, accel=z, mag=z, sample_rate=100.0), rows)
    assert [plain.offset_ns(i) for i in iterate(rows, loop=False)] == [
        0, 10_000_000, 20_000_000, 30_000_000]                       # count / rate


class _Log:
    def __init__(self):
        self.lines = []

    def info(self, m):
        self.lines.append(('info', m))

    def warning(self, m):
        self.lines.append(('warning', m))


def _session_values(**extra):
    v = {'reconnect_backoff_min': 0.01, 'reconnect_backoff_max': 0.05, 'sample_rate': 100.0,
         'max_rate_error': 0.05, 'max_clock_slew': 0.01, 'max_clock_lag': 0.5,
         'query_device': True, 'time_offset': 0.0, 'ximu3_axes_convention': 'NWU',
         'ximu3_mag_scale': 5e-5, 'max_plausible_rate': 36.65,
         'ximu3_max_plausible_accel': 247.1}
    v.update(extra)
    return v


def _start_session(connect, values):
    status = DriverStatus('test')
    stop, reconnect = threading.Event(), threading.Event()
    items = []
    log = _Log()
    device = Ximu3Device(lambda: values, status, log, 0)
    thread = threading.Thread(target=run_session, args=(
        connect, device, items.extend, status, lambda: values, stop, reconnect, log,
        time.monotonic_ns), daemon=True)
    thread.start()
    return status, stop, items, log, thread


def test_session_over_udp_loses_only_a_truncated_datagram():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind((LOOPBACK, 0))
        port = probe.getsockname()[1]
    values = _session_values()
    status, stop, items, log, thread = _start_session(
        lambda: UdpSource(LOOPBACK, port, timeout=0.02), values)
    try:
        assert _wait(lambda: status.state == 'streaming')
        sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        msgs = [encode_binary('I', 1_000_000 + 10_000 * k, (k, 0, 0, 0, 0, 1)) for k in range(9)]
        sender.sendto(msgs[0] + msgs[1], (LOOPBACK, port))
        sender.sendto(msgs[2] + msgs[3][:10], (LOOPBACK, port))      # cut in msgs[3]
        sender.sendto(msgs[4] + msgs[5], (LOOPBACK, port))
        sender.sendto(b''.join(msgs[6:]), (LOOPBACK, port))
        assert _wait(lambda: len(items) >= 8)
        got = [item.gyro[0] for item, _ in items]
        want = [k * np.pi / 180 for k in (0, 1, 2, 4, 5, 6, 7, 8)]
        assert got == pytest.approx(want)
        assert status.rejected == {'unterminated': 1}
        # the driver answered the sender: ping and the Earth-axes question
        sender.settimeout(2)
        assert b'"ping"' in sender.recv(4096)
        sender.close()
    finally:
        stop.set()
        thread.join(5)


def test_session_over_tcp_reconnects_with_backoff():
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind((LOOPBACK, 0))
    port = server.getsockname()[1]
    server.close()                           # nobody listens yet: connecting fails
    values = _session_values()
    status, stop, items, log, thread = _start_session(
        lambda: TcpSource(LOOPBACK, port, timeout=0.02), values)
    try:
        assert _wait(lambda: status.counts['open_failures'] >= 3)
        server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        server.bind((LOOPBACK, port))
        server.listen(1)
        for connection in range(2):
            client, _ = server.accept()
            base = 1_000_000 + 1_000_000 * connection
            client.sendall(b''.join(encode_binary('I', base + 10_000 * k, (1, 0, 0, 0, 0, 1))
                                    for k in range(20)) + encode_binary('I', 5, (0,) * 6)[:9])
            assert _wait(lambda: len(items) >= 20 * (connection + 1))
            if connection == 1:
                server.close()               # no third connection
            client.close()
        assert _wait(lambda: status.counts['disconnect_partial_frames'] == 2)
        assert status.counts['reconnects'] == 1
        stamps = [ns for _, ns in items]
        assert all(b > a for a, b in zip(stamps, stamps[1:]))
    finally:
        stop.set()
        thread.join(5)


def test_network_sources_report_failures_as_disconnects():
    with pytest.raises(SourceDisconnected, match='cannot connect'):
        TcpSource(LOOPBACK, 1, connect_timeout=0.5)
    udp = UdpSource(LOOPBACK, 0)
    with pytest.raises(SourceDisconnected, match='cannot bind'):
        UdpSource(LOOPBACK, 70000)                      # not a port
    assert udp.read() == b'' and udp.write(b'x') == 0      # nobody to answer yet
    udp.close()


def _wait(predicate, timeout=10.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


def _pty_device(data: bytes, stop, chunk=256, period=0.002):
    """A pty whose device side streams `data` in chunks until stopped (or done)."""
    import os
    import tty
    master, slave = os.openpty()
    tty.setraw(slave)

    def run():
        for i in range(0, len(data), chunk):
            if stop.is_set():
                break
            os.write(master, data[i:i + chunk])
            time.sleep(period)
    thread = threading.Thread(target=run, daemon=True)
    return os.ttyname(slave), (master, slave), thread


@pytest.mark.parametrize('device', ['ximu', 'ximu3'])
def test_auto_detection_from_the_first_bytes(device):
    """device auto on a serial port: a streaming x-IMU is handed to the x-IMU driver at
    once (no waiting for the timeout); an x-IMU3 is run on the same connection and the
    bytes read while detecting are decoded, not lost."""
    import os
    from imu_position.io.sources import SerialSource
    from imu_position.protocol.detect import detect_device
    here = os.path.dirname(os.path.abspath(__file__))
    if device == 'ximu':
        data = open(os.path.join(here, 'data', 'ximu', 'straightLine.BIN'), 'rb').read(20000)
    else:
        data = b''.join(encode_binary('I', 1_000_000 + 10_000 * k, (k, 0, 0, 0, 0, 1))
                        for k in range(300))
    assert detect_device(data) == device
    stop_device = threading.Event()
    name, fds, writer = _pty_device(data, stop_device)
    values = _session_values(ximu3_rtscts=False, port=name, baudrate=115200, xonxoff=False,
                             source='serial')
    status = DriverStatus(name)
    stop, reconnect = threading.Event(), threading.Event()
    items, log = [], _Log()
    result = []
    made = []

    def make_device():
        made.append(Ximu3Device(lambda: values, status, log, 0))
        return made[-1]
    session = threading.Thread(target=lambda: result.append(run_session(
        lambda: SerialSource(name, rtscts=False, timeout=0.02), None, items.extend, status,
        lambda: values, stop, reconnect, log, time.monotonic_ns, lambda: name,
        detect_timeout=5.0, make_device=make_device)), daemon=True)
    started = time.monotonic()
    session.start()
    time.sleep(0.05)                 # the port is open before the device talks
    writer.start()
    try:
        if device == 'ximu':
            session.join(10)
            assert result == ['ximu'] and time.monotonic() - started < 3.0
            assert not made
        else:
            assert _wait(lambda: len(items) >= 300)
            got = [item.gyro[0] for item, _ in items]
            assert got == pytest.approx([k * np.pi / 180 for k in range(300)])
            assert status.rejected == {} and len(made) == 1
    finally:
        stop.set()
        stop_device.set()
        session.join(5)
        writer.join(5)
        for fd in fds:
            os.close(fd)


def test_a_read_the_session_cannot_process_is_counted_and_the_session_reads_on():
    """Issue 22 item 1: one exception out of decoding or the plug-in stopped the driver's
    live worker for good ("driver worker stopped"), the node up and reading nothing. Here a
    plug-in that fails on one datagram (standing for any bug a message may trigger): that
    read is dropped and counted, the warning shown once, and the next datagrams come in."""
    class FailsOnce(Ximu3Device):
        calls = 0

        def process(self, records, arrival_ns):
            FailsOnce.calls += 1
            if FailsOnce.calls == 2:
                raise ValueError('chr() arg not in range(0x110000)')
            return super().process(records, arrival_ns)

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind((LOOPBACK, 0))
        port = probe.getsockname()[1]
    values = _session_values()
    status, stop = DriverStatus('test'), threading.Event()
    items, log = [], _Log()
    device = FailsOnce(lambda: values, status, log, 0)
    thread = threading.Thread(target=run_session, args=(
        lambda: UdpSource(LOOPBACK, port, timeout=0.02), device, items.extend, status,
        lambda: values, stop, threading.Event(), log, time.monotonic_ns), daemon=True)
    thread.start()
    try:
        assert _wait(lambda: status.state == 'streaming')
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
            for k in range(4):
                sender.sendto(encode_binary('I', 1_000_000 + 10_000 * k, (k, 0, 0, 0, 0, 1)),
                              (LOOPBACK, port))
                assert _wait(lambda k=k: FailsOnce.calls > k)
        assert _wait(lambda: len(items) == 3)
        assert [item.gyro[0] for item, _ in items] == pytest.approx(
            [k * np.pi / 180 for k in (0, 2, 3)])
        assert status.counts['processing_errors'] == 1 and thread.is_alive()
        warnings = [m for level, m in log.lines if level == 'warning']
        assert len(warnings) == 1 and 'processing_errors' in warnings[0]
    finally:
        stop.set()
        thread.join(5)
