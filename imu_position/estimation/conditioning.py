"""Acceleration conditioning: the paper's deadband and a causal Butterworth low-pass.

The low-pass is streaming: second-order sections in transposed direct form II
with their state kept between samples, so the live pipeline and an offline
scipy.signal.sosfilt over the same samples give the same numbers.
"""
from __future__ import annotations

import math

import numpy as np
from scipy import signal


def deadband(x: float, width: float) -> float:
    """Zero inside ±width, unchanged outside (a hard deadband keeps pulses unbiased)."""
    return 0.0 if -width < x < width else x


def deadband_array(x: np.ndarray, width: float) -> np.ndarray:
    x = np.asarray(x, float)
    return np.where(np.abs(x) < width, 0.0, x)


def design_lowpass(cutoff_hz: float, sample_rate: float, order: int):
    """Butterworth SOS, or None when the cutoff is off (≤ 0) or too close to Nyquist."""
    if cutoff_hz <= 0.0 or sample_rate <= 0.0 or cutoff_hz >= 0.45 * sample_rate:
        return None
    return signal.butter(order, cutoff_hz, btype='low', fs=sample_rate, output='sos')


def lowpass_array(x: np.ndarray, cutoff_hz: float, sample_rate: float, order: int) -> np.ndarray:
    """Causal low-pass along axis 0, starting from rest (zero state)."""
    sos = design_lowpass(cutoff_hz, sample_rate, order)
    x = np.asarray(x, float)
    if sos is None:
        return x.copy()
    return signal.sosfilt(sos, x, axis=0)


class StreamingLowPass:
    """A causal Butterworth low-pass over `channels` signals, one sample at a time.

    Designed for a nominal sample rate; `retune(rate)` redesigns it when the
    measured rate drifts by more than 10 % (the state is kept, so no jump at rest).
    """

    def __init__(self, cutoff_hz: float, order: int, sample_rate: float, channels: int = 3):
        self.cutoff_hz = cutoff_hz
        self.order = order
        self.channels = channels
        self.sample_rate = 0.0
        self.sections: list = []
        self.state = [[0.0, 0.0] for _ in range(0)]
        self.retune(sample_rate, force=True)

    @property
    def active(self) -> bool:
        return bool(self.sections)

    def retune(self, sample_rate: float, force: bool = False) -> None:
        if not force and self.sample_rate > 0 and abs(sample_rate / self.sample_rate - 1.0) < 0.1:
            return
        self.sample_rate = sample_rate
        sos = design_lowpass(self.cutoff_hz, sample_rate, self.order)
        old = self.state
        if sos is None:
            self.sections = []
            self.state = []
            return
        # Normalised so that a0 = 1: (b0, b1, b2, a1, a2).
        self.sections = [(float(s[0]), float(s[1]), float(s[2]), float(s[4]), float(s[5]))
                         for s in sos]
        n = len(self.sections) * self.channels
        self.state = old if len(old) == n else [[0.0, 0.0] for _ in range(n)]

    def reset(self) -> None:
        self.state = [[0.0, 0.0] for _ in range(len(self.state))]

    def step(self, values):
        """Filter one sample (a sequence of `channels` floats); returns a tuple."""
        sections = self.sections
        if not sections:
            return tuple(values)
        out = []
        states = iter(self.state)         # channel-major: each channel's sections in order
        for x in values:
            for b0, b1, b2, a1, a2 in sections:
                z = next(states)
                y = b0 * x + z[0]
                z[0] = b1 * x - a1 * y + z[1]
                z[1] = b2 * x - a2 * y
                x = y
            out.append(x)
        return tuple(out)


def settling_time(cutoff_hz: float, order: int, sample_rate: float, tolerance: float = 0.01) -> float:
    """Time (s) after which the filter's step response stays within `tolerance` of 1."""
    sos = design_lowpass(cutoff_hz, sample_rate, order)
    if sos is None:
        return 0.0
    n = int(math.ceil(20.0 * sample_rate / cutoff_hz))
    step = signal.sosfilt(sos, np.ones(n))
    outside = np.nonzero(np.abs(step - 1.0) > tolerance)[0]
    return 0.0 if len(outside) == 0 else float(outside[-1] + 1) / sample_rate
