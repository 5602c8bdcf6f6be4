"""A live x-IMU3 connection: decoded messages -> what the driver publishes. ROS-free.

Ximu3Device is the x-IMU3 plug-in of imu_position.driver.session (one decoder, any byte
source). Per connection it turns messages into (item, stamp_ns) pairs, in stream order:

* InertialSample (imu/data_raw): gyro rad/s, accel m/s^2. Binary messages carry no
  checksum, so a sample with a non-finite value or one beyond the sensor's range
  (max_plausible_rate, ximu3_max_plausible_accel) is counted, not published.
* MagneticReading (imu/mag): the magnetometer's own messages (a.u. x ximu3_mag_scale, T).
* an orientation tuple (w, x, y, z) (imu/device_orientation): any AHRS message (Q, R, A,
  L or E), sensor -> ENU from the device's Earth axes: the stream's ahrs_axes_convention
  setting when it was seen (asked for on connect; the logger preamble has it too), else the
  ximu3_axes_convention parameter.

Stamps: the device timestamps its samples (microseconds since power-on), so the stamp of a
sample is its device time mapped onto the host clock by DeviceClockMapper.stamps_at, the
driver's drift-free mapping (rate from the lower envelope of arrivals, bounded slew,
monotonic, a step forward after a pause): position = device time x nominal rate, so lost
messages leave holes in the stamps instead of shifting later samples. The nominal rate is
measured from the timestamps. Other messages are stamped on the same mapping from their own
timestamps. A timestamp far behind the previous one (device restarted) restarts the
mapping; a slightly older or repeated one is a message out of order: counted, dropped.

Notifications (N), error messages (F) and error answers to commands go to diagnostics
(counted, the latest text shown) and to the log (the first ones, then every 100th).
"""
from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass
from typing import Callable, List, Optional, Tuple

import numpy as np

from imu_position.driver.clock import DeviceClockMapper
from imu_position.driver.stream import InertialSample
from imu_position.protocol.ximu3 import (
    AHRS_KINDS, AXES_SETTING_KEY, Ximu3Command, Ximu3Decoder, axes_convention_of,
    command_message, device_quaternion, to_enu)

Vec3 = Tuple[float, float, float]
RESTART_BACKWARDS_US = 1_000_000       # a timestamp this far back: the device restarted
RATE_SAMPLES = 32                      # inertial intervals that measure the message rate
LOGGED_TEXTS = 5                       # device texts logged in full before thinning out
AXES_ANSWER_WAIT = 1.0                 # s: AHRS messages wait this long for the axes setting


@dataclass(frozen=True)
class MagneticReading:
    field: Vec3                        # T, sensor frame


class TimestampClock:
    """Device microseconds -> host seconds (the node's base), one mapping per stream."""

    def __init__(self, nominal_rate: float, max_rate_error: float, max_slew: float,
                 max_lag: float):
        self.mapper = DeviceClockMapper(nominal_rate, max_rate_error=max_rate_error,
                                        max_slew=max_slew, max_lag=max_lag)
        self.rate_measured = False     # once per device lifetime of this clock
        self.restarts = 0
        self.out_of_order = 0
        self._origin_us: Optional[int] = None
        self._first_us: List[int] = []
        self.last_us: Optional[int] = None
        self.last_stamp: Optional[float] = None

    @property
    def gaps(self) -> int:
        return self.mapper.gaps

    @property
    def device_rate(self) -> float:
        """Messages per device second, as estimated (nominal until measured)."""
        return 1.0 / self.mapper.nominal_period

    @property
    def host_seconds_per_device_second(self) -> float:
        return self.mapper.period / self.mapper.nominal_period

    def restart(self) -> None:
        """A new connection or a restarted device: the timestamps start afresh."""
        self.mapper.restart()
        self._origin_us = None
        self._first_us = []
        self.last_us = None

    def stamps(self, timestamps_us: List[int], arrival: float) -> List[Optional[float]]:
        """Host stamps of inertial samples read together; None for a sample out of order."""
        out: List[Optional[float]] = [None] * len(timestamps_us)
        batch: List[Tuple[int, int]] = []               # (index in the call, device us)
        for i, us in enumerate(timestamps_us):
            last = self.last_us
            if last is not None and us <= last:
                if last - us <= RESTART_BACKWARDS_US:
                    self.out_of_order += 1
                    continue
                self._flush(batch, arrival, out)
                batch = []
                self.restarts += 1
                self.restart()
            rate = self._measured_rate(us)
            if rate is not None:                        # the unit of positions changes
                self._flush(batch, arrival, out)
                batch = []
                self.mapper.set_nominal_rate(rate)
                self._origin_us = us
            if self._origin_us is None:
                self._origin_us = us
            batch.append((i, us))
            self.last_us = us
        self._flush(batch, arrival, out)
        return out

    def stamp_of(self, us: int, arrival: float) -> float:
        """Stamp of another message (magnetometer, AHRS, ...) from its own timestamp."""
        if self.last_us is None or self.last_stamp is None:
            return arrival
        return self.last_stamp + (us - self.last_us) * 1e-6 * self.host_seconds_per_device_second

    def _measured_rate(self, us: int) -> Optional[float]:
        """The message rate once RATE_SAMPLES intervals were seen, if it is not the nominal."""
        if self.rate_measured:
            return None
        self._first_us.append(us)
        if len(self._first_us) <= RATE_SAMPLES:
            return None
        self.rate_measured = True
        interval = float(np.median(np.diff(self._first_us)))
        if interval <= 0:
            return None
        rate = 1e6 / interval
        return rate if abs(rate * self.mapper.nominal_period - 1.0) > 1e-3 else None

    def _flush(self, batch, arrival, out) -> None:
        if not batch:
            return
        rate = 1.0 / self.mapper.nominal_period
        origin = self._origin_us
        stamps = self.mapper.stamps_at([(us - origin) * 1e-6 * rate for _, us in batch],
                                       arrival)
        for (i, _), s in zip(batch, stamps):
            out[i] = s
        self.last_stamp = stamps[-1]


class Ximu3Device:
    """The x-IMU3 plug-in of the live session (see imu_position.driver.session)."""

    name = 'x-IMU3'

    def __init__(self, values: Callable[[], dict], status, log, base_ns: int):
        self._values = values
        self.status = status
        self.log = log
        self.base_ns = base_ns
        v = values()
        self.clock = TimestampClock(v['sample_rate'], v['max_rate_error'], v['max_clock_slew'],
                                    v['max_clock_lag'])
        self.counts = Counter()
        self.axes_convention: Optional[str] = None       # from the stream, when seen
        self.decoder: Optional[Ximu3Decoder] = None
        self._queries_pending = False
        self._source = None
        self._held: List[tuple] = []            # (device quaternion, stamp_ns) awaiting the axes
        self._hold_until: Optional[float] = None

    # ------------------------------------------------------------------ session hooks
    def new_decoder(self) -> Ximu3Decoder:
        self.decoder = Ximu3Decoder()
        return self.decoder

    def queries(self) -> bytes:
        """Sent on connect: a line break first (ends any partial line the device holds),
        then ping (name, serial number) and the Earth-axes setting."""
        return b'\n' + command_message('ping') + command_message('ahrs_axes_convention')

    def on_connect(self, source) -> None:
        self._source = source
        self.clock.restart()
        self._queries_pending = bool(self._values()['query_device'])
        self._send_queries()

    def _send_queries(self) -> None:
        if not self._queries_pending or self._source is None:
            return
        if not self._source.write(self.queries()):
            return                      # UDP: nowhere to send before the device has spoken
        self._queries_pending = False
        if self.axes_convention is None:
            # the orientation waits for the answer: converted with a wrong guess it would
            # be published in the wrong frame
            self._hold_until = time.monotonic() + AXES_ANSWER_WAIT

    def on_disconnect(self) -> None:
        self._source = None

    def process(self, records, arrival_ns: int) -> List[tuple]:
        self._send_queries()            # UDP: the device's address is known by now
        v = self._values()
        arrival = (arrival_ns - self.base_ns) * 1e-9
        offset_ns = int(round(v['time_offset'] * 1e9))
        inertial = [r for r in records if not isinstance(r, Ximu3Command)
                    and r.kind == 'inertial']
        gaps = self.clock.gaps
        stamps = self.clock.stamps([r.timestamp_us for r in inertial], arrival) if inertial else []
        if self.clock.gaps != gaps:
            self.status.count('sample_gaps', self.clock.gaps - gaps)
        stamp_of = {id(r): s for r, s in zip(inertial, stamps)}
        items: List[tuple] = []
        for r in records:
            if isinstance(r, Ximu3Command):
                self._command(r)
                if self._held and self.axes_convention is not None:
                    items.extend(self._release(v))
                continue
            kind = r.kind
            if kind == 'inertial':
                t = stamp_of[id(r)]
                if t is None:
                    continue                    # out of order (counted by the clock)
                sample = self._inertial(r, v)
                if sample is not None:
                    items.append((sample, self.base_ns + int(round(t * 1e9)) + offset_ns))
            elif kind == 'magnetometer':
                if not all(math.isfinite(x) for x in r.values):
                    self.counts['mag_not_finite'] += 1
                    continue
                scale = v['ximu3_mag_scale']
                t = self.clock.stamp_of(r.timestamp_us, arrival)
                items.append((MagneticReading((r.values[0] * scale, r.values[1] * scale,
                                               r.values[2] * scale)),
                              self.base_ns + int(round(t * 1e9)) + offset_ns))
            elif kind in AHRS_KINDS:
                q = device_quaternion(r)
                if q is None:
                    self.counts['orientation_invalid'] += 1
                    continue
                t = self.clock.stamp_of(r.timestamp_us, arrival)
                stamp_ns = self.base_ns + int(round(t * 1e9)) + offset_ns
                if self._holding():
                    self._held.append((q, stamp_ns))
                else:
                    if self._held:
                        items.extend(self._release(v))      # in order, before this one
                    items.append((to_enu(q, self.axes_convention or v['ximu3_axes_convention']),
                                  stamp_ns))
            elif kind == 'notification':
                self._text('device notifications', 'last device notification', r.text, 'info')
            elif kind == 'error':
                self._text('device error messages', 'last device error', r.text, 'warning')
            elif kind == 'battery':
                self.status.set_text('battery (%)', f'{r.values[0]:.0f}')
            elif kind == 'temperature':
                self.status.set_text('temperature (degC)', f'{r.values[0]:.1f}')
        if self._held and not self._holding():
            items.extend(self._release(v))
        self.counts['timestamps_out_of_order'] = self.clock.out_of_order
        self.counts['device_restarts'] = self.clock.restarts
        self.status.set_counts(dict(self.counts))
        if inertial:
            self.status.clock_rate = self.clock.device_rate / self.clock.host_seconds_per_device_second
            if self.clock.rate_measured and self.status.expected_rate != round(self.clock.device_rate, 3):
                self.status.expected_rate = round(self.clock.device_rate, 3)
            if self.clock.last_stamp is not None:
                self.status.clock_offset = arrival - self.clock.last_stamp
        return items

    def _holding(self) -> bool:
        if self._hold_until is None or self.axes_convention is not None:
            return False
        if time.monotonic() < self._hold_until:
            return True
        self._hold_until = None
        self.log.warning('the x-IMU3 did not tell its Earth axes (ahrs_axes_convention) '
                         f'within {AXES_ANSWER_WAIT:g} s; using ximu3_axes_convention '
                         f"{self._values()['ximu3_axes_convention']}")
        return False

    def _release(self, v) -> List[tuple]:
        convention = self.axes_convention or v['ximu3_axes_convention']
        held, self._held = self._held, []
        return [(to_enu(q, convention), stamp_ns) for q, stamp_ns in held]

    # ------------------------------------------------------------------ messages
    def _inertial(self, r, v) -> Optional[InertialSample]:
        gyro, accel = r.gyro, r.accel
        if not all(math.isfinite(x) for x in gyro + accel):
            self.counts['implausible_samples'] += 1
            return None
        max_rate, max_accel = v['max_plausible_rate'], v['ximu3_max_plausible_accel']
        if (max_rate > 0 and max(abs(x) for x in gyro) > max_rate) or \
                (max_accel > 0 and max(abs(x) for x in accel) > max_accel):
            self.counts['implausible_samples'] += 1
            if self.counts['implausible_samples'] == 1:
                self.log.warning(f'x-IMU3 sample at {r.timestamp_us} us is beyond the sensor '
                                 f'range (gyro {gyro}, accel {accel}): not published, counted '
                                 'as implausible_samples (shown once)')
            return None
        return InertialSample(-1, gyro, accel, None)

    def _command(self, c: Ximu3Command) -> None:
        if c.is_error:
            self._text('device command errors', 'last device command error',
                       f'{c.raw_key}: {c.value.get("error")}', 'warning')
            return
        if c.key == AXES_SETTING_KEY:
            convention = axes_convention_of(c.value)
            if convention is None:
                self.log.warning(f'x-IMU3 ahrs_axes_convention {c.value!r} is not understood; '
                                 'using the ximu3_axes_convention parameter')
            elif convention != self.axes_convention:
                self.axes_convention = convention
                self.log.info(f'x-IMU3 Earth axes (ahrs_axes_convention): {convention}; '
                              'device orientation is converted to ENU')
            if convention is not None:
                self.status.set_text('device axes convention', convention)
        elif c.key == 'ping' and isinstance(c.value, dict):
            parts = [str(c.value.get(k)) for k in ('name', 'sn', 'interface') if c.value.get(k)]
            if parts:
                self.status.set_text('device', ' '.join(parts))

    def _text(self, count_key: str, text_key: str, text: Optional[str], level: str) -> None:
        self.counts[count_key] += 1
        n = self.counts[count_key]
        self.status.set_text(text_key, text or '')
        if n <= LOGGED_TEXTS or n % 100 == 0:
            message = f'x-IMU3 {count_key[:-1]} #{n}: {text}'
            # rclpy: one severity per call site
            if level == 'info':
                self.log.info(message)
            else:
                self.log.warning(message)


_H = math.sqrt(0.5)
_ENU_TO_NED = (0.0, _H, _H, 0.0)        # swaps x and y, flips z (its own inverse)


def to_world_frame(q_enu, world_frame: str):
    """A sensor -> ENU orientation in the node's world axes ('enu' or 'ned')."""
    if world_frame == 'ned':
        aw, ax, ay, az = _ENU_TO_NED
        bw, bx, by, bz = q_enu
        return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)
    return q_enu


def replay_diagnostics(meta: dict, status) -> None:
    """A replayed x-IMU3 log's notifications and error messages in diagnostics."""
    for key, text_key, entries in (
            ('device notifications', 'last device notification', meta.get('notifications')),
            ('device error messages', 'last device error', meta.get('device_errors'))):
        if entries:
            status.set_counts({key: len(entries)})
            status.set_text(text_key, entries[-1][1])
    if meta.get('axes_convention'):
        status.set_text('device axes convention', f"{meta['axes_convention']} "
                        f"({meta.get('axes_convention_source', '')})")
