"""Position of a motion about a fixed centre (motion_model highpass): a causal high-pass chain.

The world-frame linear acceleration is integrated to velocity, which is high-passed (second-
order Butterworth at highpass_hz), integrated to position, high-passed again: a bias or a tilt
error cannot make either drift away, and motion well above the cutoff passes (x-io's
oscillatory-motion method, which filters forwards and backwards offline; causal here, so each
stage leads the motion by a few degrees at 5x the cutoff). The design is Python's
(fusion/conditioning.py), loaded here with the low-pass's at every redesign.
"""
from __future__ import annotations

import numpy as np

from imu_position.fusion.kernel.jit import njit

HIGHPASS_FIELDS = [
    ('section', np.float64, 5),      # (b0, b1, b2, a1, a2), a0 = 1 (one second-order section)
    ('designed', np.bool_),
    ('z', np.float64, (2, 3, 2)),    # stage (velocity, position), channel, state
    ('raw_v', np.float64, 3),        # ∫a
    ('raw_p', np.float64, 3),        # ∫(high-passed velocity)
]


@njit
def reset(h):
    h.z[:, :, :] = 0.0
    h.raw_v[:] = 0.0
    h.raw_p[:] = 0.0


@njit
def _stage(h, stage, c, x):
    sec = h.section
    z = h.z[stage, c]
    y = sec[0] * x + z[0]
    z[0] = sec[1] * x - sec[3] * y + z[1]
    z[1] = sec[2] * x - sec[4] * y
    return y


@njit
def track(h, m, a0, a1, a2, dt):
    """One sample of the chain into the motion record's velocity and position."""
    if not h.designed:               # (the first sample, before the rate is known)
        return
    for c in range(3):
        a = a0 if c == 0 else (a1 if c == 1 else a2)
        h.raw_v[c] = h.raw_v[c] + a * dt
        v = _stage(h, 0, c, h.raw_v[c])
        h.raw_p[c] = h.raw_p[c] + v * dt
        m.vel[c] = v
        m.pos[c] = _stage(h, 1, c, h.raw_p[c])
