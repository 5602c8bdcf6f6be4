"""Per-segment velocity-drift correction.

A motion segment runs from the end of one stationary period to the start of the
next, where the true velocity is zero again. Whatever velocity the integration
reached there is drift. Integrated white noise or an acceleration offset makes
that drift grow with the time spent integrating, so the correction removes it
in proportion to that time τ:

    v_err(t) = r · τ(t) / τ_end,   p_err(t) = Σ v_err Δt   (rectangle rule)

For a constant acceleration offset this is exact; for white noise it is the
best linear estimate (a Brownian bridge). With the cruise model τ only advances
while acceleration is integrated, so the drift lands on the pulses, not on the
constant-velocity cruise between them.
"""
from __future__ import annotations

import numpy as np


def correct_segment(positions: np.ndarray, dt: np.ndarray, tau: np.ndarray,
                    residual_velocity: np.ndarray) -> np.ndarray:
    """Corrected (K, 3) positions of a segment given its residual end velocity (3,)."""
    positions = np.asarray(positions, float)
    tau = np.asarray(tau, float)
    dt = np.asarray(dt, float)
    if len(tau) == 0:
        return positions.copy()
    tau_end = tau[-1]
    if tau_end <= 0.0:
        return positions.copy()
    frac = (tau / tau_end)[:, None]
    v_err = frac * np.asarray(residual_velocity, float)[None, :]
    p_err = np.cumsum(v_err * dt[:, None], axis=0)
    return positions - p_err
