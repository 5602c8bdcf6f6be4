"""Acceleration conditioning, offline and the low-pass's design: the paper's deadband on
arrays, the causal Butterworth low-pass (scipy), whose second-order sections the kernel's
streaming low-pass runs sample by sample (kernel/lowpass.py: the same numbers as sosfilt).
"""
from __future__ import annotations

import math

import numpy as np
from scipy import signal


def deadband_array(x: np.ndarray, width: float) -> np.ndarray:
    x = np.asarray(x, float)
    return np.where(np.abs(x) < width, 0.0, x)


def design_lowpass(cutoff_hz: float, sample_rate: float, order: int):
    """Butterworth SOS, or None when the cutoff is off (≤ 0) or too close to Nyquist."""
    if cutoff_hz <= 0.0 or sample_rate <= 0.0 or cutoff_hz >= 0.45 * sample_rate:
        return None
    return signal.butter(order, cutoff_hz, btype='low', fs=sample_rate, output='sos')


def design_highpass(cutoff_hz: float, sample_rate: float):
    """Second-order Butterworth high-pass SOS (one section), or None when not designable."""
    if cutoff_hz <= 0.0 or sample_rate <= 0.0 or cutoff_hz >= 0.45 * sample_rate:
        return None
    return signal.butter(2, cutoff_hz, btype='high', fs=sample_rate, output='sos')


def lowpass_array(x: np.ndarray, cutoff_hz: float, sample_rate: float, order: int) -> np.ndarray:
    """Causal low-pass along axis 0, starting from rest (zero state)."""
    sos = design_lowpass(cutoff_hz, sample_rate, order)
    x = np.asarray(x, float)
    if sos is None:
        return x.copy()
    return signal.sosfilt(sos, x, axis=0)


class LowPassDesign:
    """The streaming low-pass's design (the kernel runs it: kernel/lowpass.py): sections for
    `sample_rate`, redesigned by retune() when the measured rate drifts by 10 % or more."""

    def __init__(self, cutoff_hz: float, order: int, sample_rate: float):
        self.cutoff_hz = cutoff_hz
        self.order = order
        self.sample_rate = 0.0
        self.sections: list = []
        self.retune(sample_rate, force=True)

    def retune(self, sample_rate: float, force: bool = False) -> bool:
        """Redesign for `sample_rate` (unless within 10 % and not forced); whether it did."""
        if not force and self.sample_rate > 0 and abs(sample_rate / self.sample_rate - 1.0) < 0.1:
            return False
        self.sample_rate = sample_rate
        sos = design_lowpass(self.cutoff_hz, sample_rate, self.order)
        # normalised so that a0 = 1: (b0, b1, b2, a1, a2)
        self.sections = [] if sos is None else [
            (float(s[0]), float(s[1]), float(s[2]), float(s[4]), float(s[5])) for s in sos]
        return True


def settling_time(cutoff_hz: float, order: int, sample_rate: float, tolerance: float = 0.01) -> float:
    """Time (s) after which the filter's step response stays within `tolerance` of 1."""
    sos = design_lowpass(cutoff_hz, sample_rate, order)
    if sos is None:
        return 0.0
    n = int(math.ceil(20.0 * sample_rate / cutoff_hz))
    step = signal.sosfilt(sos, np.ones(n))
    outside = np.nonzero(np.abs(step - 1.0) > tolerance)[0]
    return 0.0 if len(outside) == 0 else float(outside[-1] + 1) / sample_rate
