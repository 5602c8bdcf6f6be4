"""Acceleration conditioning, offline, and the Butterworth designs: the paper's deadband on
arrays, and the causal Butterworth low-pass and high-pass as second-order sections, which the
kernel's streaming filters run sample by sample (kernel/lowpass.py, kernel/highpass.py).

The design is closed-form numpy (bilinear transform of the analog prototype, pre-warped at the
cutoff): scipy.signal costs a second to import, most of a warm node start. It equals
scipy.signal.butter(..., output='sos') to rounding, with the same layout: the gain in the first
section, the pole pair nearest the unit circle last (test_fusion_conditioning.py).
"""
from __future__ import annotations

import math

import numpy as np


def deadband_array(x: np.ndarray, width: float) -> np.ndarray:
    x = np.asarray(x, float)
    return np.where(np.abs(x) < width, 0.0, x)


def _designable(cutoff_hz: float, sample_rate: float) -> bool:
    return 0.0 < cutoff_hz < 0.45 * sample_rate and sample_rate > 0.0


def _butterworth_sos(order: int, cutoff_hz: float, sample_rate: float, highpass: bool) -> np.ndarray:
    """Rows (b0, b1, b2, 1, a1, a2). Each analog pole pair s² + 2ζs + 1 maps through
    s = (1 - z⁻¹) / (K (1 + z⁻¹)), K = tan(π fc / fs); odd orders add the real pole s + 1."""
    warp = math.tan(math.pi * cutoff_hz / sample_rate)
    # damping of each pair, largest first (farthest from the unit circle: scipy's order)
    dampings = [math.sin(math.pi * (2 * k + 1) / (2 * order)) for k in range(order // 2)]
    dampings.sort(reverse=True)
    sign = -1.0 if highpass else 1.0
    rows, gain = [], 1.0
    if order % 2:
        a0 = 1.0 + warp
        rows.append([1.0, 0.0, 0.0, 1.0, (warp - 1.0) / a0, 0.0])
        gain *= (1.0 if highpass else warp) / a0
    for zeta in dampings:
        a0 = 1.0 + 2.0 * zeta * warp + warp * warp
        rows.append([1.0, 0.0, 0.0, 1.0, (2.0 * warp * warp - 2.0) / a0,
                     (1.0 - 2.0 * zeta * warp + warp * warp) / a0])
        gain *= (1.0 if highpass else warp * warp) / a0
    sos = np.array(rows)
    # zeros at z = -1 (low-pass) or +1 (high-pass), two a section. An odd order's spare zero
    # (with one at the origin) goes, as scipy pairs it, to the first pole pair from the unit
    # circle inwards that is nearer the origin than the zero, else to the real pole's section.
    sos[:, 1:3] = (2.0 * sign, 1.0)
    if order % 2:
        spare = next((i for i in range(len(rows) - 1, 0, -1) if sign * sos[i, 4] < 1.0), 0)
        sos[spare, 1:3] = (sign, 0.0)
    sos[0, :3] *= gain
    return sos


def design_lowpass(cutoff_hz: float, sample_rate: float, order: int):
    """Butterworth SOS, or None when the cutoff is off (≤ 0) or too close to Nyquist."""
    if not _designable(cutoff_hz, sample_rate):
        return None
    return _butterworth_sos(int(order), cutoff_hz, sample_rate, highpass=False)


def design_highpass(cutoff_hz: float, sample_rate: float):
    """Second-order Butterworth high-pass SOS (one section), or None when not designable."""
    if not _designable(cutoff_hz, sample_rate):
        return None
    return _butterworth_sos(2, cutoff_hz, sample_rate, highpass=True)


def lowpass_array(x: np.ndarray, cutoff_hz: float, sample_rate: float, order: int) -> np.ndarray:
    """Causal low-pass along axis 0, starting from rest (zero state)."""
    sos = design_lowpass(cutoff_hz, sample_rate, order)
    x = np.asarray(x, float)
    if sos is None:
        return x.copy()
    from scipy import signal      # offline only: kept off the live start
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
    from scipy import signal
    n = int(math.ceil(20.0 * sample_rate / cutoff_hz))
    step = signal.sosfilt(sos, np.ones(n))
    outside = np.nonzero(np.abs(step - 1.0) > tolerance)[0]
    return 0.0 if len(outside) == 0 else float(outside[-1] + 1) / sample_rate
