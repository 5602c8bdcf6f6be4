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


def tilt_drift_errors(t: np.ndarray, dt: np.ndarray, integrated_dt: np.ndarray, t0: float,
                      tilt_error_end: np.ndarray, g: float):
    """Velocity and position errors (K, 3) that a tilt error growing linearly in time causes.

    A gyro-bias error makes the tilt drift while moving (the accelerometer cannot
    correct it then). Back at rest the accelerometer shows the tilt error φ
    accumulated at the end (a world-frame rotation vector, horizontal). Assuming
    φ(t) grew linearly from the segment start t0, gravity leaks into the
    horizontal acceleration as a_err = −g·φ(t) × ẑ = g·(−φ_y, φ_x, 0); integrated
    only where acceleration was integrated (integrated_dt > 0).
    """
    t = np.asarray(t, float)
    span = max(float(t[-1]) - t0, 1e-9) if len(t) else 1.0
    frac = np.clip((t - t0) / span, 0.0, 1.0)
    phi = np.asarray(tilt_error_end, float)
    a_err = np.zeros((len(t), 3))
    a_err[:, 0] = -g * phi[1] * frac
    a_err[:, 1] = g * phi[0] * frac
    v_err = np.cumsum(a_err * np.asarray(integrated_dt, float)[:, None], axis=0)
    p_err = np.cumsum(v_err * np.asarray(dt, float)[:, None], axis=0)
    return v_err, p_err
