"""The live loop of the driver, device-independent. ROS-free.

    run_session(connect, device, sink, status, values, stop, reconnect, log, now_ns)

Transport and decoding stay apart (as in nmea_navsat_driver): `connect()` makes a byte
source (serial, TCP, UDP: imu_position.io), `device` is the plug-in of one device type
(a decoder per connection, the queries sent on connect, and `process(records, arrival_ns)`
turning decoded records into (item, stamp_ns) pairs, e.g. Ximu3Device). `sink(items)`
hands them to the publisher (the node's executor).

* A source that cannot be opened, or fails while reading, is closed and made again with
  exponential backoff (ReconnectBackoff: reconnect_backoff_min doubling up to _max); a
  `reconnect` event (a changed port/address) retries at once. The state changes are
  logged once each and shown in diagnostics.
* Every connection gets a fresh decoder, so a message cut by a disconnect cannot damage
  the first one of the next connection; the cut is counted (disconnect_partial_frames).
* Sources whose reads end on message boundaries (UDP datagrams) end an unfinished message
  after every read: a truncated datagram loses only itself.
* `device=None` (device: auto on a serial port): the first bytes decide. The session
  asks as an x-IMU3 would answer (ping), reads for up to `detect_timeout` s and runs the
  x-IMU3 plug-in on the same connection, keeping the bytes read so far, when they are an
  x-IMU3's. Otherwise (an x-IMU, or silence: the x-IMU answers nothing to that ping) it
  closes the port and returns 'ximu', and the caller runs the x-IMU's own loop.
"""
from __future__ import annotations

import time
from typing import Callable, Optional

from imu_position.driver import status as st
from imu_position.driver.backoff import ReconnectBackoff
from imu_position.io.sources import SourceClosed, SourceDisconnected
from imu_position.protocol.detect import XIMU, XIMU3, detect_device
from imu_position.protocol.ximu3 import command_message

DETECT_BYTES = 1 << 16
# x-IMU3 ping, then a byte >= 0x80: to an x-IMU the burst is one over-long frame that it
# rejects whole, so its next (register) packet arrives clean
DETECT_QUERY = b'\n' + command_message('ping') + b'\x80'


def source_from_parameters(v: dict):
    """The byte source the driver's parameters describe (serial, tcp or udp)."""
    if v['source'] == 'tcp':
        from imu_position.io.network import TcpSource
        return TcpSource(v['host'], v['tcp_port'])
    if v['source'] == 'udp':
        from imu_position.io.network import UdpSource
        return UdpSource(v['udp_bind_address'], v['udp_port'], v['host'], v['udp_device_port'])
    from imu_position.io.sources import SerialSource
    # the x-IMU3's flow control (off by default): with RTS/CTS on and CTS not driven, the
    # first command would block; an x-IMU found by auto-detection is reopened with its own
    return SerialSource(v['port'], baudrate=v['baudrate'], rtscts=v['ximu3_rtscts'],
                        xonxoff=v['xonxoff'], timeout=0.05)


def source_name(v: dict) -> str:
    """How diagnostics and the log name that source (its hardware_id)."""
    if v['source'] == 'tcp':
        return f"tcp://{v['host']}:{v['tcp_port']}"
    if v['source'] == 'udp':
        return f"udp://{v['udp_bind_address']}:{v['udp_port']}"
    return v['port']


def _detect(source, timeout: float, stop) -> tuple:
    """(device or None, bytes read) from the first bytes of a fresh connection."""
    try:
        source.write(DETECT_QUERY)
    except SourceClosed:                # a source that cannot send: just listen
        pass
    data = bytearray()
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and len(data) < DETECT_BYTES and not stop.is_set():
        data += source.read(4096)
        kind = detect_device(bytes(data))
        if kind is not None:
            return kind, bytes(data)
    return detect_device(bytes(data), min_messages=1), bytes(data)


def run_session(connect: Callable[[], object], device, sink: Callable[[list], None], status,
                values: Callable[[], dict], stop, reconnect, log,
                now_ns: Callable[[], int], describe: Callable[[], str] = lambda: '',
                detect_timeout: float = 1.0, make_device: Optional[Callable[[], object]] = None
                ) -> Optional[str]:
    """Run until `stop` is set. Returns 'ximu' when auto-detection (device None) found an
    x-IMU (or nothing), else None. `make_device()` builds the x-IMU3 plug-in then."""
    v = values()
    backoff = ReconnectBackoff(v['reconnect_backoff_min'], v['reconnect_backoff_max'])
    connected_before = False
    while not stop.is_set():
        v = values()
        reconnect.clear()
        name = describe()
        status.hardware_id = name
        try:
            source = connect()
        except SourceDisconnected as exc:
            status.count('open_failures')
            backoff.configure(v['reconnect_backoff_min'], v['reconnect_backoff_max'])
            delay = backoff.next_delay()
            if status.set_state(st.DISCONNECTED, str(exc)):
                log.warning(f'{exc}; retrying with backoff {v["reconnect_backoff_min"]:g}..'
                            f'{v["reconnect_backoff_max"]:g} s')
            reconnect.wait(delay)
            continue
        prefix = b''
        try:
            if device is None:
                kind, prefix = _detect(source, detect_timeout, stop)
                if kind != XIMU3:
                    log.info(f'{name}: ' + ('an x-IMU' if kind == XIMU else
                                            f'no x-IMU3 answer in {detect_timeout:g} s') +
                             '; running the x-IMU driver')
                    source.close()
                    return XIMU
                log.info(f'{name}: an x-IMU3 (detected from its first bytes)')
                device = make_device()
        except SourceDisconnected as exc:
            source.close()
            status.set_state(st.DISCONNECTED, str(exc))
            reconnect.wait(backoff.next_delay())
            continue
        backoff.reset()
        if connected_before:
            status.count('reconnects')
        connected_before = True
        decoder = device.new_decoder()
        status.attach_decoder(decoder.stats)
        status.set_state(st.STREAMING, '')
        status.data_seen(time.monotonic())
        log.info(f'connected to {name} ({device.name})')
        boundaries = getattr(source, 'message_boundaries', False)
        try:
            device.on_connect(source)
            if prefix:
                _feed(prefix, decoder, device, sink, status, now_ns(), False, log)
            while not stop.is_set() and not reconnect.is_set():
                data = source.read(4096)
                if data:
                    _feed(data, decoder, device, sink, status, now_ns(), boundaries, log)
        except SourceDisconnected as exc:
            if status.set_state(st.DISCONNECTED, str(exc)):
                log.warning(f'{name}: disconnected ({exc}); reconnecting')
        finally:
            pending = decoder.stats.bytes_pending
            if pending:
                status.count('disconnect_partial_frames')
                log.warning(f'an incomplete message ({pending} bytes) was cut off by the '
                            'disconnect')
            decoder.reset_stream()
            device.on_disconnect()
            source.close()
            status.sync()
        if reconnect.is_set() and not stop.is_set():
            log.info('connection settings changed; reconnecting')
    return None


def _feed(data: bytes, decoder, device, sink, status, arrival_ns: int, boundaries: bool,
          log=None) -> None:
    try:
        records = decoder.feed(data)
        if boundaries and not data.endswith(b'\n'):
            decoder.finish()            # a truncated datagram: drop its unfinished message
        if not records:
            return
        status.data_seen(time.monotonic())
        items = device.process(records, arrival_ns)
    except (SourceClosed, SourceDisconnected):
        raise
    except Exception as exc:  # noqa: BLE001 - one bad read must not end the worker for good
        status.count('processing_errors')
        if log is not None and status.counts['processing_errors'] == 1:
            log.warning(f'a read of {len(data)} bytes could not be processed '
                        f'({type(exc).__name__}: {exc}); dropped, counted as processing_errors '
                        '(shown once), reading on')
        return
    if items:
        sink(items)
