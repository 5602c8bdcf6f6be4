"""The x-IMU serial loop of the driver node, ROS-free: open the port (reopened with
exponential backoff whenever it fails or vanishes), ask for the registers the scaling needs,
read and decode, stamp each sample with the device clock mapped onto the host's (clock.py),
and hand each sample and device orientation on, with its stamp, to the caller (the node
queues them for its executor). Runs in a thread of its own; logs once per change of state.
"""
from __future__ import annotations

import threading
import time
from typing import Callable

from imu_position.driver import status as st
from imu_position.driver.backoff import ReconnectBackoff
from imu_position.driver.clock import DeviceClockMapper
from imu_position.driver.config import raw_scaling
from imu_position.driver.status import DriverStatus
from imu_position.driver.stream import (DeviceError, DeviceOrientation, DeviceRate, InertialSample,
                                       LiveStream)

# Registers asked for on every connect: inertial data rate, then the raw-packet scaling
# (gyro sensitivity 9-11, bias 18-20; accel 33-38; mag 46-54; spec A8).
QUERY_REGISTERS = (69,) + tuple(range(9, 12)) + tuple(range(18, 21)) + tuple(range(33, 39)) \
    + tuple(range(46, 55))


class SerialReader:
    """values(): the driver's current parameters (they may change while it runs: a change of
    port or serial settings sets `reconnect`); status: the DriverStatus it counts into; log:
    a logger with info and warning (one string each); now_ns(): the host clock (ns);
    emit((item, stamp_ns)): an InertialSample or a device orientation (w, x, y, z); wake():
    after a read that emitted something."""

    def __init__(self, values: Callable[[], dict], status: DriverStatus, log,
                 now_ns: Callable[[], int], emit: Callable[[tuple], None],
                 wake: Callable[[], None], stop: threading.Event, reconnect: threading.Event):
        self.values = values
        self.status = status
        self.log = log
        self.now_ns = now_ns
        self.emit = emit
        self.wake = wake
        self.stop = stop
        self.reconnect = reconnect
        self.mapper = None

    def run(self) -> None:
        """Until stop is set: connect (with backoff), stream, reconnect."""
        from imu_position.io.sources import SerialSource, SourceDisconnected
        from imu_position.protocol.decoder import XimuDecoder
        from imu_position.protocol.encoder import read_register

        log = self.log
        v = self.values()
        backoff = ReconnectBackoff(v['reconnect_backoff_min'], v['reconnect_backoff_max'])
        self.mapper = mapper = DeviceClockMapper(
            v['sample_rate'], max_rate_error=v['max_rate_error'], max_slew=v['max_clock_slew'],
            max_lag=v['max_clock_lag'])
        stream = LiveStream(v['max_plausible_rate'], v['max_plausible_accel'])
        base_ns = self.now_ns()       # the mapper works in s since here
        connected_before = False
        while not self.stop.is_set():
            v = self.values()
            port = v['port']
            self.reconnect.clear()
            self.status.hardware_id = port
            try:
                source = SerialSource(port, baudrate=v['baudrate'], rtscts=v['rtscts'],
                                      xonxoff=v['xonxoff'], timeout=0.05)
            except SourceDisconnected as exc:
                self.status.count('open_failures')
                backoff.configure(v['reconnect_backoff_min'], v['reconnect_backoff_max'])
                delay = backoff.next_delay()
                if self.status.set_state(st.DISCONNECTED, str(exc)):
                    log.warning(f'{exc}; retrying with backoff {v["reconnect_backoff_min"]:g}'
                                f'..{v["reconnect_backoff_max"]:g} s')
                self.reconnect.wait(delay)          # a port change retries at once
                continue
            backoff.reset()
            if connected_before:
                self.status.count('reconnects')
            connected_before = True
            decoder = XimuDecoder(scaling=raw_scaling(v))
            self.status.attach_decoder(decoder.stats)
            stream.restart()
            mapper.restart()
            self.status.set_state(st.STREAMING, '')
            self.status.data_seen(time.monotonic())
            log.info(f'connected to {port} ({v["baudrate"]} baud, rtscts '
                     f'{"on" if v["rtscts"] else "off"})')
            try:
                if v['query_device']:
                    source.write(b''.join(read_register(a) for a in QUERY_REGISTERS))
                self._stream(source, decoder, stream, mapper, base_ns)
            except SourceDisconnected as exc:
                if self.status.set_state(st.DISCONNECTED, str(exc)):
                    log.warning(f'device disconnected ({exc}); reconnecting')
            finally:
                if decoder.stats.bytes_pending:
                    self.status.count('disconnect_partial_frames')
                    log.warning(f'an incomplete packet ({decoder.stats.bytes_pending} bytes) '
                                'was cut off by the disconnect')
                decoder.reset_stream()
                source.close()
                self.status.sync()
            if self.reconnect.is_set() and not self.stop.is_set():
                log.info('serial settings changed; reconnecting')

    def _stream(self, source, decoder, stream: LiveStream, mapper: DeviceClockMapper,
                base_ns: int) -> None:
        """Read, decode and stamp until a disconnect, a settings change or stop."""
        stamps = {}                 # index -> stamp_ns of the samples of the current chunk
        last_index, last_ns = -1, None
        while not self.stop.is_set() and not self.reconnect.is_set():
            data = source.read(4096)
            arrival_ns = self.now_ns()
            now = time.monotonic()
            if not data:
                continue                # silence is reported by diagnostics (data_timeout)
            records = decoder.feed(data)
            if not records:
                continue
            self.status.data_seen(now)
            events = stream.process(records)
            samples = [e for e in events if type(e) is InertialSample]
            if samples:
                offset_ns = int(round(self.values()['time_offset'] * 1e9))
                arrival = (arrival_ns - base_ns) * 1e-9
                gaps = mapper.gaps
                times = mapper.stamps(samples[0].index, len(samples), arrival)
                if mapper.gaps != gaps:
                    self.status.count('sample_gaps', mapper.gaps - gaps)
                stamps = {s.index: base_ns + int(round(t * 1e9)) + offset_ns
                          for s, t in zip(samples, times)}
                self.status.clock_rate = mapper.rate
                self.status.clock_offset = arrival - times[-1]
            queued = 0
            for e in events:
                kind = type(e)
                if kind is InertialSample:
                    stamp_ns = stamps[e.index]
                    if not e.plausible:       # a corrupted frame the checksum let through
                        if stream.counts['implausible_samples'] == 1:
                            self.log.warning(
                                f'sample {e.index} is beyond the sensor range (gyro {e.gyro}, '
                                f'accel {e.accel}): a corrupted frame; not published, counted '
                                'as implausible_samples (this warning is shown once)')
                        last_index, last_ns = e.index, stamp_ns
                        continue
                    self.emit((e, stamp_ns))
                    queued += 1
                    last_index, last_ns = e.index, stamp_ns
                elif kind is DeviceOrientation:
                    ns = stamps.get(e.after_index, last_ns if e.after_index == last_index else None)
                    if ns is not None:
                        self.emit((e.orientation, ns))
                        queued += 1
                elif kind is DeviceError:
                    if e.first:
                        self.log.warning(
                            f'the device reports error code {e.code} ("{e.message}" in firmware '
                            '>= 6; older firmware numbers differ); counted in diagnostics')
                elif kind is DeviceRate:
                    if self.status.expected_rate != e.rate:
                        self.log.info(f'device reports an inertial rate of {e.rate:g} Hz')
                    self.status.expected_rate = e.rate
                    mapper.set_nominal_rate(e.rate)
            counts = {key: stream.counts[key]
                      for key in ('mag_repeated', 'mag_saturated', 'implausible_samples')}
            counts.update({f'device error code {code}': n
                           for code, n in stream.device_errors.items()})
            self.status.set_counts(counts)
            if queued:
                self.wake()
