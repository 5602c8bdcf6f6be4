"""Stamps from the sample clock, mapped onto the host (ROS) clock. ROS-free.

The x-IMU sends no timestamps: sample k of a stream was taken at t0 + k / f_device,
where f_device is the nominal rate (256 Hz) give or take the tolerance of the device
clock. A serial port delivers the samples in bursts (USB frames, FTDI latency timer)
with a delay that is never negative but varies. So the arrival time of each sample is
an upper bound of its true time, and the earliest arrivals (the lower envelope) lie
closest to the truth.

DeviceClockMapper turns (sample index, arrival time) into a stamp with these rules:

* The period is estimated by a least-squares line through the lower envelope (the
  earliest arrival of each second) of the last `rate_window` seconds, clamped to
  nominal * (1 +- max_rate_error). It starts at the nominal period and is trusted after
  `min_rate_span` (2) seconds of data; a pause (below) starts the estimate afresh.
* The target for sample k is the lower envelope of the last `envelope_window`
  seconds: min_j(a_j - j * P) + k * P. That is "the earliest the sample could have
  been seen", so the stamp lies no later than the arrival, up to the jitter.
* Stamps advance by one period per sample, plus a correction toward the target of
  at most `max_slew` periods per sample (spread over `horizon` seconds). Hence the
  spacing of consecutive stamps stays within P * (1 +- max_slew): never backwards,
  never a jump, and the offset to the host clock is bounded instead of drifting.
  Exception: a stamp later than its sample's arrival is impossible, so when the stamps
  run more than AHEAD_TOLERANCE periods ahead of the arrival they come back toward it at
  up to half a period per sample (FAST_SLEW).
* When the stamps lag the target by more than `max_lag` seconds (the device paused,
  samples were lost, the host stalled), they step forward to it at once and the gap
  is counted. A forward step is the only discontinuity.
* After a reconnect (`restart()`), indices start again at 0 but stamps continue to be
  at least one period after the last stamp given out.
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np


class DeviceClockMapper:
    FAST_SLEW = 0.5          # fraction of a period: correction when stamps run ahead of arrival
    AHEAD_TOLERANCE = 2.0    # periods ahead of arrival tolerated before that correction

    def __init__(self, nominal_rate: float, max_rate_error: float = 0.05,
                 max_slew: float = 0.01, max_lag: float = 0.5, horizon: float = 1.0,
                 envelope_window: float = 2.0, rate_window: float = 30.0,
                 min_rate_span: float = 2.0):
        if not nominal_rate > 0:
            raise ValueError('nominal_rate must be positive')
        self.nominal_period = 1.0 / float(nominal_rate)
        self.max_rate_error = float(max_rate_error)
        self.max_slew = float(max_slew)
        self.max_lag = float(max_lag)
        self.horizon = float(horizon)
        self.envelope_window = float(envelope_window)
        self.rate_window = float(rate_window)
        self.min_rate_span = float(min_rate_span)
        self.period = self.nominal_period
        self.gaps = 0                       # forward steps (pauses / lost data)
        self.last_stamp: Optional[float] = None
        self._cap = max(16, int(math.ceil(rate_window * nominal_rate * (1 + max_rate_error))) + 1)
        self._k = np.zeros(self._cap)
        self._a = np.zeros(self._cap)
        self._n = 0                         # pairs stored (ring buffer)
        self._head = 0
        self._epoch_samples = 0
        self._envelope: Optional[float] = None
        self._since_envelope = 0
        self._since_rate = 0
        self._last_position = None          # stamps_at(): the previous sample's position

    # ------------------------------------------------------------------ public
    def restart(self) -> None:
        """A new stream (reconnect): indices start at 0 again; stamps stay monotonic."""
        self._last_position = None
        self._n = 0
        self._head = 0
        self._epoch_samples = 0
        self._envelope = None

    def set_nominal_rate(self, rate: float) -> None:
        """The device told its rate (register 69): restart the estimate from it."""
        if rate > 0 and abs(1.0 / rate - self.nominal_period) > 1e-12:
            self.nominal_period = 1.0 / rate
            self.period = self.nominal_period
            self._last_position = None      # stamps_at() positions change their unit
            self._n = 0
            self._head = 0
            self._envelope = None

    @property
    def rate(self) -> float:
        return 1.0 / self.period

    def stamp(self, index: int, arrival: float) -> float:
        """Stamp of sample `index` (0-based in this stream) that arrived at host time `arrival`."""
        return self.stamps(index, 1, arrival)[0]

    def stamps(self, first_index: int, count: int, arrival: float) -> list:
        """Stamps of `count` consecutive samples from `first_index` that arrived together
        (one read from the port) at host time `arrival`. Seeing the whole burst at once
        puts its earlier samples before the arrival instead of at it."""
        if count <= 0:
            return []
        for i in range(count):
            self._push(first_index + i, arrival)
        last_index = first_index + count - 1
        if self._envelope is None or self._since_envelope >= 32:
            self._update_envelope()
        else:
            self._envelope = min(self._envelope, arrival - last_index * self.period)
        self._since_envelope += count
        out = []
        for i in range(count):
            out.append(self._next(self._envelope + (first_index + i) * self.period, arrival))
        return out

    def stamps_at(self, positions, arrival: float) -> list:
        """Like stamps(), for samples at known, not necessarily consecutive positions in
        sample periods (a device that timestamps its samples: position = device time x
        nominal rate). Positions must increase; a missing sample leaves a hole instead of
        being taken for the next one, so the spacing of the stamps follows the device."""
        if not len(positions):
            return []
        for k in positions:
            self._push(k, arrival)
        last_position = positions[-1]
        if self._envelope is None or self._since_envelope >= 32:
            self._update_envelope()
        else:
            self._envelope = min(self._envelope, arrival - last_position * self.period)
        self._since_envelope += len(positions)
        out = []
        previous = self._last_position
        for k in positions:
            steps = 1.0 if previous is None else max(1e-6, k - previous)
            out.append(self._next(self._envelope + k * self.period, arrival, steps))
            previous = k
        self._last_position = previous
        return out

    def _next(self, target: float, arrival: float, steps: float = 1.0) -> float:
        # steps: sample periods since the previous sample (1 for consecutive samples)
        self._epoch_samples += 1
        last = self.last_stamp
        if last is None:
            stamp = target
        elif self._epoch_samples == 1:
            # first sample after a reconnect: the host clock decides, but never backwards
            stamp = max(target, last + self.period)
        else:
            predicted = last + steps * self.period
            error = target - predicted
            if error > self.max_lag:
                self.gaps += 1
                stamp = target
                self._forget_before_gap()
            elif predicted > arrival + self.AHEAD_TOLERANCE * self.period:
                # ahead of the host clock (impossible for a real sample: it arrived already):
                # come back quickly, but keep at least half a period between stamps
                stamp = max(last + (1.0 - self.FAST_SLEW) * steps * self.period, arrival)
            else:
                limit = self.max_slew * self.period * steps
                step = error * self.period * min(steps, self.horizon / self.period) / self.horizon
                stamp = predicted + min(limit, max(-limit, step))
        self.last_stamp = stamp
        return stamp

    # ------------------------------------------------------------------ internals
    def _forget_before_gap(self) -> None:
        """After a pause the arrivals before it lie on another line: keep only the newest
        pair, so neither the envelope nor the rate mixes the two."""
        last = (self._head - 1) % self._cap
        self._k[0], self._a[0] = self._k[last], self._a[last]
        self._head, self._n = 1 % self._cap, 1
        self._envelope = float(self._a[0] - self._k[0] * self.period)
        self._since_envelope = 0

    def _push(self, index: int, arrival: float) -> None:
        self._k[self._head] = index
        self._a[self._head] = arrival
        self._head = (self._head + 1) % self._cap
        self._n = min(self._n + 1, self._cap)
        self._since_rate += 1
        if self._since_rate >= 256:
            self._since_rate = 0
            self._update_rate()

    def _window(self, seconds: float):
        n = min(self._n, int(math.ceil(seconds / self.period)) + 1)
        idx = (self._head - 1 - np.arange(n)) % self._cap
        return self._k[idx], self._a[idx]

    def _update_envelope(self) -> None:
        k, a = self._window(self.envelope_window)
        self._envelope = float(np.min(a - k * self.period))
        self._since_envelope = 0

    def _update_rate(self) -> None:
        """Period from a line through the lower envelope: the earliest arrival of every
        second of data. Late deliveries (a stalled host, USB bursts) only raise the other
        arrivals, so unlike a plain fit through all of them they do not tilt the line."""
        k, a = self._window(self.rate_window)
        if len(k) < 2 or (k.max() - k.min()) * self.period < self.min_rate_span:
            return
        p0 = self.nominal_period
        residual = a - k * p0
        bins = np.floor((k - k.min()) * p0).astype(np.int64)        # 1 s bins of samples
        n_bins = int(bins.max()) + 1
        if n_bins < 2:
            return
        order = np.lexsort((residual, bins))
        first = np.ones(len(order), dtype=bool)
        first[1:] = bins[order][1:] != bins[order][:-1]
        pick = order[first]                                          # the minimum of each bin
        if len(pick) < 2:
            return
        kk, rr = k[pick], residual[pick]
        kc = kk - kk.mean()
        slope = float(np.dot(kc, rr - rr.mean()) / np.dot(kc, kc)) + p0
        lo = p0 / (1.0 + self.max_rate_error)
        hi = p0 / (1.0 - self.max_rate_error) if self.max_rate_error < 1 else math.inf
        self.period = min(hi, max(lo, slope))
        self._envelope = None           # recompute with the new period
