"""The driver's counters and their diagnostic summary. ROS-free.

The worker thread counts (packets by type, rejected frames by reason, published
messages, magnetometer saturations, sample gaps, reconnects); the diagnostics timer
asks for a report: a level (OK / WARN / ERROR, the numbers of
diagnostic_msgs/DiagnosticStatus), a one-line message and key/value pairs, with
rates computed over the interval since the previous report.
"""
from __future__ import annotations

import threading
from collections import Counter
from dataclasses import dataclass, field
from typing import List, Optional, Tuple

from imu_position.protocol.decoder import REJECTION_REASONS

OK, WARN, ERROR = 0, 1, 2

# states of the source
STARTING = 'starting'
CONNECTING = 'connecting'
STREAMING = 'streaming'
DISCONNECTED = 'disconnected'
WAITING = 'waiting for subscribers'
REPLAYING = 'replaying'
FINISHED = 'replay finished'
FAILED = 'failed'

# counters only the x-IMU3 has (imu_position.driver.ximu3_live), shown when present
XIMU3_COUNT_KEYS = ('device notifications', 'device error messages', 'device command errors',
                    'timestamps_out_of_order', 'device_restarts', 'mag_not_finite',
                    'orientation_invalid')
INERTIAL_KINDS = ('cal_inertial_mag', 'raw_inertial_mag', 'inertial')   # x-IMU, x-IMU3


@dataclass
class Report:
    level: int
    message: str
    values: List[Tuple[str, str]] = field(default_factory=list)


class DriverStatus:
    def __init__(self, hardware_id: str, expected_rate: Optional[float] = None,
                 data_timeout: float = 2.0):
        self.hardware_id = hardware_id
        self.expected_rate = expected_rate
        self.data_timeout = data_timeout
        self.state = STARTING
        self.detail = ''
        self.counts = Counter()          # published_*, reconnects, sample_gaps, mag_*, ...
        self.packets = Counter()         # accepted packets by kind (all connections)
        self.rejected = Counter()        # rejected frames by reason (all connections)
        self.bytes_in = 0
        self.last_data: Optional[float] = None     # monotonic time of the last valid packet
        self.clock_rate: Optional[float] = None    # live: the device clock's estimated rate
        self.clock_offset: Optional[float] = None  # live: arrival minus stamp of the last read
        self.texts = {}                  # key -> text (e.g. the device's last notification)
        self._lock = threading.Lock()
        self._retired_packets = Counter()
        self._retired_rejected = Counter()
        self._retired_bytes = 0
        self._decoder_stats = None
        self._previous: Optional[tuple] = None     # (time, packets, published imu, rejected)

    # ------------------------------------------------------------------ updates
    def set_state(self, state: str, detail: str = '') -> bool:
        """True when the state changed (the caller logs once per change)."""
        with self._lock:
            changed = state != self.state
            self.state, self.detail = state, detail
            return changed

    def count(self, key: str, n: int = 1) -> None:
        with self._lock:
            self.counts[key] += n

    def set_counts(self, values: dict) -> None:
        """Set counters kept elsewhere (e.g. by LiveStream) to their current totals."""
        with self._lock:
            self.counts.update({k: 0 for k in values})
            for k, n in values.items():
                self.counts[k] = int(n)
            self._sync()

    def attach_decoder(self, stats) -> None:
        """Follow a new decoder's DecoderStats; the previous decoder's totals are kept."""
        with self._lock:
            self._retire()
            self._decoder_stats = stats
            self._sync()

    def set_packets(self, packets: dict, rejected: dict, bytes_in: int = 0) -> None:
        """For sources decoded in one go (a replayed log): totals as the loader saw them."""
        with self._lock:
            self._decoder_stats = None
            self._retired_packets = Counter(packets)
            self._retired_rejected = Counter(rejected)
            self._retired_bytes = int(bytes_in)
            self._sync()

    def set_text(self, key: str, text: str) -> None:
        with self._lock:
            self.texts[key] = str(text)

    def data_seen(self, now: float) -> None:
        self.last_data = now

    def sync(self) -> None:
        with self._lock:
            self._sync()

    def _retire(self) -> None:
        s = self._decoder_stats
        if s is not None:
            self._retired_packets.update(s.accepted)
            self._retired_rejected.update(s.rejected)
            self._retired_bytes += s.bytes_in
        self._decoder_stats = None

    def _sync(self) -> None:
        s = self._decoder_stats
        self.packets = self._retired_packets + (Counter(s.accepted) if s else Counter())
        self.rejected = self._retired_rejected + (Counter(s.rejected) if s else Counter())
        self.bytes_in = self._retired_bytes + (s.bytes_in if s else 0)

    # ------------------------------------------------------------------ report
    def report(self, now: float) -> Report:
        with self._lock:
            self._sync()
            packets = Counter(self.packets)
            rejected = Counter(self.rejected)
            counts = Counter(self.counts)
            state, detail = self.state, self.detail
            previous = self._previous
            total_rejected = sum(rejected.values())
            self._previous = (now, Counter(packets), counts['published_imu'], total_rejected,
                              counts['sample_gaps'])
        values: List[Tuple[str, str]] = [('state', state), ('hardware_id', self.hardware_id)]
        if detail:
            values.append(('detail', detail))
        rates = {}
        new_rejections = new_gaps = 0
        if previous is not None and now > previous[0]:
            dt = now - previous[0]
            for kind in sorted(set(packets) | set(previous[1])):
                rates[kind] = (packets[kind] - previous[1][kind]) / dt
            values.append(('imu publish rate (Hz)', f'{(counts["published_imu"] - previous[2]) / dt:.1f}'))
            new_rejections = total_rejected - previous[3]
            new_gaps = counts['sample_gaps'] - previous[4]
        for kind in sorted(packets):
            values.append((f'packets {kind}', str(packets[kind])))
            if kind in rates:
                values.append((f'rate {kind} (Hz)', f'{rates[kind]:.1f}'))
        for reason in REJECTION_REASONS:
            values.append((f'rejected {reason}', str(rejected[reason])))
        for reason in sorted(set(rejected) - set(REJECTION_REASONS)):   # x-IMU3 reasons
            values.append((f'rejected {reason}', str(rejected[reason])))
        values.append(('rejected total', str(total_rejected)))
        for key in ('published_imu', 'published_mag', 'published_orientation', 'mag_repeated',
                    'mag_saturated', 'sample_gaps', 'reconnects', 'open_failures',
                    'disconnect_partial_frames', 'ack_timeouts', 'dropped_backlog',
                    'implausible_samples', 'processing_errors'):
            values.append((key, str(counts[key])))
        for key in sorted(k for k in counts if k.startswith('device error code')):
            values.append((key, str(counts[key])))
        for key in XIMU3_COUNT_KEYS:
            if key in counts:
                values.append((key, str(counts[key])))
        with self._lock:
            values.extend(sorted(self.texts.items()))
        values.append(('bytes in', str(self.bytes_in)))
        if self.expected_rate:
            values.append(('expected inertial rate (Hz)', f'{self.expected_rate:g}'))
        if self.clock_rate is not None:
            values.append(('device clock rate (Hz)', f'{self.clock_rate:.3f}'))
        if self.clock_offset is not None:
            values.append(('arrival minus stamp (ms)', f'{self.clock_offset * 1e3:.1f}'))

        level, message = OK, state
        if state in (DISCONNECTED, FAILED, CONNECTING):
            level = ERROR
            message = f'{state}: {detail}' if detail else state
        elif state == STREAMING and (self.last_data is None or now - self.last_data > self.data_timeout):
            level, message = ERROR, f'no valid packet for more than {self.data_timeout:g} s'
        elif new_rejections or new_gaps:
            level = WARN
            message = f'{state}; {new_rejections} frames rejected, {new_gaps} sample gaps since last report'
        elif state == STREAMING and self.expected_rate:
            inertial = sum(rates.get(k, 0.0) for k in INERTIAL_KINDS)
            if rates and abs(inertial - self.expected_rate) > 0.1 * self.expected_rate:
                level = WARN
                message = (f'inertial packets at {inertial:.1f} Hz, expected '
                           f'{self.expected_rate:g} Hz')
        return Report(level, message, values)
