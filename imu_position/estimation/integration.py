"""Rectangle-rule integration, the paper's: v_k = v_{k-1} + a_k Δt_k, p_k = p_{k-1} + v_k Δt_k."""
from __future__ import annotations

import numpy as np


def integrate_rectangle(values: np.ndarray, dt: np.ndarray, initial=0.0) -> np.ndarray:
    """Cumulative rectangle-rule integral of rows of `values` with per-sample steps dt."""
    values = np.asarray(values, float)
    dt = np.asarray(dt, float).reshape(-1, *([1] * (values.ndim - 1)))
    return initial + np.cumsum(values * dt, axis=0)


def sample_steps(t: np.ndarray) -> np.ndarray:
    """Δt per sample, with the first sample's step taken as 0 (nothing integrated yet)."""
    t = np.asarray(t, float)
    dt = np.zeros_like(t)
    dt[1:] = np.diff(t)
    return dt


def double_integrate(acc: np.ndarray, dt: np.ndarray):
    vel = integrate_rectangle(acc, dt)
    pos = integrate_rectangle(vel, dt)
    return vel, pos
