"""From a message stream to pipeline samples: times, stale stamps, magnetometer pairing, logs.

Time: each sample's time is its stamp (integer nanoseconds relative to the first stamp, so no
precision is lost to the epoch). A zero stamp means "unset": time then advances by
constant_dt, or by the period inferred from earlier stamps, or from the arrival times.
"""
from __future__ import annotations

import logging
import time
from collections import deque
from typing import Optional

from imu_position.timing import StampJumps

MAG_HOLD_NS = 500_000_000   # a mag reading stamped up to 0.5 s ahead waits for its Imu sample


class SampleClock:
    """Turns header stamps into pipeline times (s), with a fallback for unset stamps.

    Valid stamps map to (stamp_ns - epoch_ns) * 1e-9, exactly, so a stream stamped
    1.7e9 s after the Unix epoch loses no resolution. A zero stamp advances the
    time by constant_dt, else by the period inferred from earlier stamps, else by
    the mean spacing of arrival times.
    """

    def __init__(self, constant_dt: float = 0.0):
        self.constant_dt = constant_dt
        self.epoch_ns: Optional[int] = None
        self.last_t: Optional[float] = None
        self.fallbacks = 0
        self._stamp_period: Optional[float] = None    # EMA of valid stamp spacing
        self._arrival_period: Optional[float] = None  # EMA of arrival spacing
        self._last_arrival: Optional[float] = None
        self._last_valid_t: Optional[float] = None

    def fallback_dt(self) -> float:
        if self.constant_dt > 0.0:
            return self.constant_dt
        if self._stamp_period is not None:
            return self._stamp_period
        if self._arrival_period is not None:
            return self._arrival_period
        return 0.0

    def time_of(self, stamp_ns: int, arrival: float) -> float:
        if self._last_arrival is not None:
            gap = arrival - self._last_arrival
            if gap > 0.0:
                self._arrival_period = (gap if self._arrival_period is None
                                        else self._arrival_period + 0.02 * (gap - self._arrival_period))
        self._last_arrival = arrival
        if stamp_ns > 0:
            if self.epoch_ns is None:
                # Continue seamlessly from any fallback-timed samples before this one.
                ahead = 0.0 if self.last_t is None else self.last_t + self.fallback_dt()
                self.epoch_ns = stamp_ns - int(round(ahead * 1e9))
            t = (stamp_ns - self.epoch_ns) * 1e-9
            if self._last_valid_t is not None:
                step = t - self._last_valid_t
                if 0.0 < step < 1.0:
                    self._stamp_period = (step if self._stamp_period is None
                                          else self._stamp_period + 0.02 * (step - self._stamp_period))
            self._last_valid_t = t
        else:
            self.fallbacks += 1
            t = 0.0 if self.last_t is None else self.last_t + self.fallback_dt()
        self.last_t = t
        return t


class SlidingMinimum:
    """The minimum of the last `window` values, O(1) amortised per value (a monotonic queue:
    min() over the whole window each sample cost 20 µs, a fifth of the node's time)."""

    def __init__(self, window: int):
        self.window = window
        self._queue: deque = deque()     # (index, value), values increasing
        self._count = 0

    def clear(self) -> None:
        self._queue.clear()
        self._count = 0

    def append(self, value) -> None:
        queue = self._queue
        while queue and queue[-1][1] >= value:
            queue.pop()
        queue.append((self._count, value))
        if queue[0][0] <= self._count - self.window:
            queue.popleft()
        self._count += 1

    def minimum(self, empty=0):
        return self._queue[0][1] if self._queue else empty


RATE_CHANGE_STEPS = 8       # equal longer steps in a row: the stream's rate, not losses
RATE_CHANGE_TOLERANCE = 0.25  # of the step: "equal" for a steady stream's (jittery) stamps


class StampGate:
    """Repeated or late stamps, missed samples and time jumps.

    A stamp at or before the previous one by less than realign_gap is a duplicate or
    out-of-order message: dropped (passed on, it would make the pipeline re-align and zero the
    velocity mid-move). A larger step back is a new time base (a bag played again) and goes on
    to re-align. Forward steps of more than 1.5 periods (the smallest recent step: losses only
    make steps longer) count the samples missed (best-effort losses, gaps); a step of more than
    max_stamp_jump either way is a time jump (imu_position.timing), counted once, not a loss.

    A steady stream is never counted as losses: RATE_CHANGE_STEPS equal steps in a row, each
    longer than 1.5 periods, are a slower rate (512 Hz, then a real 256 Hz stream: was 256
    missed samples a second for 4 s, the 1024-step window of the minimum); the period becomes
    that step at once, and the misses those steps would have counted are not. Misses are
    therefore counted up to RATE_CHANGE_STEPS steps late (`missed` holds the settled ones)."""

    def __init__(self, history: int = 1024):
        self.last_ns: Optional[int] = None
        self._steps_ns = SlidingMinimum(history)
        self._jumps = StampJumps()
        self.dropped = 0
        self.missed = 0
        self.rate_changes = 0
        self.jumped = False          # the last stamp was a time jump
        self._run_step = 0           # the first step of the present run of equal long steps
        self._run_length = 0
        self._run_missed = 0         # what the run counted so far: settled when it breaks

    @property
    def jumps(self) -> int:
        return self._jumps.jumps

    @property
    def period_ns(self) -> int:
        """The stream's sample period as seen so far (the smallest recent step; 0: none)."""
        return self._steps_ns.minimum()

    def reset(self) -> None:
        self.last_ns = None
        self._steps_ns.clear()
        self._jumps.reset()
        self._settle_run()

    def _settle_run(self) -> None:
        self.missed += self._run_missed
        self._run_step = self._run_length = self._run_missed = 0

    def _count_missed(self, step: int, missed: int) -> None:
        """Misses of one forward step, held while the steps may be a steady slower rate."""
        if missed <= 0:
            self._settle_run()
            return
        if self._run_length and abs(step - self._run_step) <= RATE_CHANGE_TOLERANCE * self._run_step:
            self._run_length += 1
            self._run_missed += missed
        else:
            self._settle_run()
            self._run_step, self._run_length, self._run_missed = step, 1, missed
        if self._run_length >= RATE_CHANGE_STEPS:     # the stream's own period: not losses
            self.rate_changes += 1
            self._steps_ns.clear()
            self._steps_ns.append(step)
            self._run_step = self._run_length = self._run_missed = 0

    def stale(self, stamp_ns: int, realign_gap_s: float, max_jump_s: float = float('inf')
              ) -> bool:
        """True for a stamp to drop (counted in .dropped); counts missed samples and jumps."""
        last = self.last_ns
        self.jumped = False
        if last is not None:
            back = last - stamp_ns
            if 0 <= back < realign_gap_s * 1e9:
                self.dropped += 1
                return True
            step = -back
            period = self._steps_ns.minimum()
            max_jump_ns = max_jump_s * 1e9
            missed = self._jumps.missed(last, stamp_ns, period, max_jump_ns)
            if missed is None:
                self.jumped = True
                self._settle_run()
            elif 0 < step <= max_jump_ns:
                changes = self.rate_changes
                self._count_missed(step, missed)
                if changes == self.rate_changes:      # (a rate change set the period itself)
                    self._steps_ns.append(step)
            else:
                self._settle_run()
                self.missed += missed
        self.last_ns = stamp_ns
        return False


class MagnetometerPairing:
    """The latest NEW magnetometer reading goes, once, with the next Imu sample whose stamp is
    not older than the reading's (two topics have no mutual order: a reading can arrive before
    the Imu message of its own sample)."""

    def __init__(self, hold_ns: int = MAG_HOLD_NS):
        self.hold_ns = hold_ns
        self.attached = 0
        self.clear()

    def clear(self) -> None:
        self._field = None
        self._stamp_ns = 0

    def offer(self, field, stamp_ns: int) -> None:
        self._field = field
        self._stamp_ns = stamp_ns

    def take(self, stamp_ns: int):
        """The reading for the Imu sample stamped stamp_ns, or None."""
        field = self._field
        if field is None or (stamp_ns > 0 and 0 < self._stamp_ns - stamp_ns <= self.hold_ns):
            return None      # (a reading of a later sample waits for it)
        self._field = None
        self.attached += 1
        return field


class CoreLogBridge(logging.Handler):
    """Forwards the core's `logging` records to another logger (the node's: .error, .warning,
    .info), at most one line per message template every `throttle_s` seconds, so a stream full
    of gaps ("gap of ... s") cannot flood the log. Suppressed lines are counted (.suppressed)
    and reported: in the next line of the same template, or by flush() (call it periodically,
    e.g. with the diagnostics), which repeats the last suppressed line with its count once the
    template's window is over, so a burst's count is never lost."""

    def __init__(self, target_logger, throttle_s: float = 5.0, clock=time.monotonic):
        super().__init__(level=logging.INFO)
        self.target = target_logger
        self.throttle_s = throttle_s
        self.clock = clock
        self._last: dict = {}       # template -> (time of its last line, suppressed since, record)
        self.suppressed = 0

    def emit(self, record: logging.LogRecord) -> None:
        now = self.clock()
        key = (record.levelno, record.msg)
        last, skipped, _ = self._last.get(key, (None, 0, None))
        if last is not None and now - last < self.throttle_s:
            self._last[key] = (last, skipped + 1, record)
            self.suppressed += 1
            return
        self._last[key] = (now, 0, None)
        self._forward(record, skipped)

    def flush(self) -> None:
        """Report the templates whose lines were suppressed and whose window is over."""
        now = self.clock()
        for key, (last, skipped, record) in list(self._last.items()):
            if skipped and now - last >= self.throttle_s:
                self._last[key] = (now, 0, None)
                self.suppressed -= 1            # the last one is shown now
                self._forward(record, skipped - 1)

    def _forward(self, record: logging.LogRecord, skipped: int) -> None:
        """One line; `skipped`: lines of this template not shown since the previous one."""
        try:
            text = record.getMessage()
        except Exception:  # a malformed record must not take the node down
            text = str(record.msg)
        if skipped:
            text += f' ({skipped} similar lines suppressed)'
        if record.levelno >= logging.ERROR:
            self.target.error(text)
        elif record.levelno >= logging.WARNING:
            self.target.warning(text)
        else:
            self.target.info(text)
