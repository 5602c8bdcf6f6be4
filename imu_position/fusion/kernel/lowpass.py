"""Conditioning of the linear acceleration: the paper's per-axis deadband and a causal,
streaming Butterworth low-pass (second-order sections in transposed direct form II, state
kept between samples, so streaming equals scipy.signal.sosfilt over the same samples).

The design (scipy) is Python's (fusion/conditioning.py): the sections are loaded into this
record, and the step asks for a redesign when the nominal rate drifts by 10 % or more.
"""
from __future__ import annotations

import numpy as np

from imu_position.fusion.kernel.jit import njit

MAX_SECTIONS = 4                     # lowpass_order ≤ 8
CHANNELS = 3

LOWPASS_FIELDS = [
    ('sections', np.float64, (MAX_SECTIONS, 5)),   # (b0, b1, b2, a1, a2), a0 = 1
    ('n_sections', np.int64),                      # 0: off (cutoff 0 or near Nyquist)
    ('z', np.float64, (CHANNELS, MAX_SECTIONS, 2)),
    ('sample_rate', np.float64),                   # of the design
    ('retune_rate', np.float64),                   # asked for (the step returned RETUNE)
    ('retune_force', np.bool_),
    ('retune_done', np.bool_),
]


@njit
def deadband(x, width):
    """Zero inside ±width, unchanged outside (a hard deadband keeps pulses unbiased)."""
    return 0.0 if -width < x < width else x


@njit
def reset(lp):
    lp.z[:, :, :] = 0.0


@njit
def needs_design(lp, rate):
    """A design for `rate` differs from the loaded one by 10 % or more of the rate."""
    sr = lp.sample_rate
    return not (sr > 0 and abs(rate / sr - 1.0) < 0.1)


@njit
def channel(lp, c, x):
    for s in range(lp.n_sections):
        sec = lp.sections[s]
        z = lp.z[c, s]
        y = sec[0] * x + z[0]
        z[0] = sec[1] * x - sec[3] * y + z[1]
        z[1] = sec[2] * x - sec[4] * y
        x = y
    return x


@njit
def step(lp, x0, x1, x2):
    if lp.n_sections == 0:
        return x0, x1, x2
    return channel(lp, 0, x0), channel(lp, 1, x1), channel(lp, 2, x2)
