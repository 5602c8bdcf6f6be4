"""Replay timing of a recorded log. ROS-free.

Stamps come from the sample clock: the n-th published sample (counting across
loops) is stamped start + n / sample_rate, whatever the replay speed. The wall
time at which a sample is *sent* follows the log's time divided by rate_factor
(0 = as fast as possible: the node then sends one sample per executor cycle, at most
max_fast_rate per second). A
run-time change of rate_factor re-anchors the schedule at the next sample, so the
replay neither jumps nor races to catch up.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator, Optional

import numpy as np

from imu_position.data import ImuLog


@dataclass(frozen=True)
class ReplayItem:
    count: int            # samples sent before this one (across loops): the stamp index
    row: int              # row of the log
    loop: int             # 0 for the first pass


def select_rows(log: ImuLog, start_offset: float = 0.0, stop_offset: float = 0.0) -> range:
    """Rows with start_offset <= t < stop_offset (0 = to the end). Empty range if none."""
    t = np.asarray(log.t)
    first = int(np.searchsorted(t, start_offset - 1e-9, side='left'))
    last = len(t) if not stop_offset else int(np.searchsorted(t, stop_offset - 1e-9, side='left'))
    return range(first, max(first, last))


def iterate(rows: range, loop: bool, loop_enabled=None) -> Iterator[ReplayItem]:
    """Items in send order. `loop_enabled()` (if given) is asked at every end of the log,
    so a run-time change of the loop parameter takes effect at the next wrap."""
    if len(rows) == 0:
        return
    count = 0
    n_loop = 0
    while True:
        for row in rows:
            yield ReplayItem(count, row, n_loop)
            count += 1
        keep = loop_enabled() if loop_enabled is not None else loop
        if not keep:
            return
        n_loop += 1


def samples_per_tick(given: int, automatic: int, rate_factor: float) -> int:
    """Samples a replay tick may send: the samples_per_tick parameter, or when it is 0
    (automatic): the one-process pipeline's choice (automatic, 0 if none), else 2 in real
    time (a tick per sample period, room for one more to catch up) and 1 as fast as possible
    (one per executor cycle)."""
    if given:
        return given
    if automatic:
        return automatic
    return 2 if rate_factor > 0 else 1


def tick_period(samples: int, sample_rate: float, rate_factor: float,
                max_fast_rate: float) -> float:
    """The replay timer's period, s, for ticks of up to `samples` samples."""
    if rate_factor > 0:        # a tick per samples / 2 samples: room to catch up
        return 0.5 * samples / (sample_rate * rate_factor)
    # As fast as possible: one sample per tick. With no limit the timer is always ready,
    # so a sample and a subscriber's callback on the same executor share one cycle.
    return samples / max_fast_rate if max_fast_rate > 0 else 0.0


def schedule_lead(sample_rate: float, rate_factor: float) -> float:
    """How long before the first tick the schedule and the stamps start, s: half a sample
    period at the replay rate (0 as fast as possible). The timer keeps its own phase and fires
    only late, so a later tick at a sample's time finds it due, however late the first came."""
    return 0.5 / (sample_rate * rate_factor) if rate_factor > 0 else 0.0


class ReplayClock:
    """When to send sample `count` (log time count / rate) at a given rate factor."""

    def __init__(self, sample_rate: float, rate_factor: float, wall_start: float):
        self.period = 1.0 / float(sample_rate)
        self.rate_factor = float(rate_factor)
        self._anchor_wall = float(wall_start)
        self._anchor_count = 0

    def set_rate_factor(self, rate_factor: float, count: int, now: float) -> None:
        """Change speed from sample `count` on; it is due at `now` (no jump, no catch-up)."""
        self.rate_factor = float(rate_factor)
        self._anchor_wall = float(now)
        self._anchor_count = int(count)

    def due(self, count: int) -> Optional[float]:
        """Wall time at which sample `count` is due, or None when not paced (rate 0)."""
        if self.rate_factor <= 0:
            return None
        return self._anchor_wall + (count - self._anchor_count) * self.period / self.rate_factor

    def rebase_if_late(self, count: int, now: float, max_late: float = 0.5) -> bool:
        """If sending fell more than max_late s behind (host stall), restart the schedule at
        `now` instead of bursting to catch up. True when it did."""
        due = self.due(count)
        if due is not None and now - due > max_late:
            self._anchor_wall = now
            self._anchor_count = count
            return True
        return False


def orientation_changes(orientation: Optional[np.ndarray]) -> np.ndarray:
    """Boolean per row: the device quaternion in this row is a new one (differs from the
    previous row and is not NaN). Replays publish device orientation only then."""
    if orientation is None:
        return np.zeros(0, dtype=bool)
    q = np.asarray(orientation, dtype=float)
    valid = ~np.isnan(q).any(axis=1)
    new = valid.copy()
    if len(q) > 1:
        same = np.all(q[1:] == q[:-1], axis=1)
        new[1:] &= ~same
    return new



class ConsumerGate:
    """Closed-loop pacing of a replay on a consumer's progress. ROS-free.

    A publisher cannot see when a subscriber in another process *takes* a message (DDS
    acknowledges receipt into the reader's keep-last cache), so "as fast as possible"
    across processes is paced on the consumer's own output instead: the replay may run
    at most `window` samples ahead of the newest sample the consumer has reported done.
    Progress is given as the consumer's output stamp, so samples the consumer drops or
    skips never stall the gate. With no progress for `timeout` s the gate opens once
    (counted), so a dead consumer cannot hang the replay forever.
    """

    def __init__(self, window: int, timeout: float):
        if window < 1:
            raise ValueError('window must be at least 1')
        self.window = int(window)
        self.timeout = float(timeout)
        self.done_count = -1            # newest sample count the consumer reported done
        self.timeouts = 0
        self._last_progress = None

    def progress(self, start_ns: int, period_ns: float, stamp_ns: int, now: float) -> None:
        """The consumer published the output for the sample stamped stamp_ns."""
        count = int(round((stamp_ns - start_ns) / period_ns))
        if count > self.done_count:
            self.done_count = count
        self._last_progress = now

    def ready(self, count: int, now: float) -> bool:
        """Would sample number `count` be let through now? (No side effects.)"""
        if count - self.done_count <= self.window:
            return True
        return self._last_progress is not None and now - self._last_progress >= self.timeout

    def may_send(self, count: int, now: float) -> bool:
        """True when sample number `count` may be sent now (a timeout is counted here)."""
        if count - self.done_count <= self.window:
            return True
        if self._last_progress is None:
            self._last_progress = now       # the timeout runs from the first wait
        if now - self._last_progress >= self.timeout:
            self.timeouts += 1
            self._last_progress = now       # open once per timeout, then wait again
            return True
        return False


class ReplayStamps:
    """Stamp offsets (ns from the replay's start) of the items of a replay.

    A log from a device that timestamps its samples (an x-IMU3: meta 'timestamps_us') is
    stamped from its own times, so a message the device lost stays a hole, as it is in
    `imu-position process`; a pass of a loop lasts the span of the rows plus one median
    period. Other logs: count / sample_rate, as always."""

    def __init__(self, log: ImuLog, rows: range):
        self.period_ns = 1e9 / log.sample_rate
        self._offsets = None
        if log.meta.get('timestamps_us') is not None and len(rows):
            t = np.asarray(log.t, dtype=float)[rows.start:rows.stop]
            self._offsets = np.round((t - t[0]) * 1e9).astype(np.int64)
            self._first = rows.start
            self._pass_ns = int(self._offsets[-1] + round(self.period_ns))

    def offset_ns(self, item: ReplayItem) -> int:
        if self._offsets is None:
            return int(round(item.count * self.period_ns))
        return item.loop * self._pass_ns + int(self._offsets[item.row - self._first])
