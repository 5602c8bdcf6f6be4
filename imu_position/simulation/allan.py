"""Overlapping Allan deviation (numpy only), to separate white noise from bias drift.

For white noise of density N (unit/√Hz) the Allan deviation falls as N/√τ, so
N = σ_A(τ)·√τ on the -1/2 slope; a bias-instability floor shows as the flat minimum,
and a rate random walk K as a +1/2 slope, σ_A = K·√(τ/3).
"""
from __future__ import annotations

from typing import Optional, Sequence, Tuple

import numpy as np


def allan_deviation(x: np.ndarray, rate_hz: float, taus: Optional[Sequence[float]] = None
                    ) -> Tuple[np.ndarray, np.ndarray]:
    """(taus, adev) of rate samples x (N,) or (N, k) per column. Overlapping estimator.

    taus default: log-spaced cluster sizes from 1 sample up to N/4.
    """
    x = np.asarray(x, dtype=float)
    one_d = x.ndim == 1
    if one_d:
        x = x[:, None]
    n = len(x)
    if n < 8:
        raise ValueError('need at least 8 samples for an Allan deviation')
    if taus is None:
        m_values = np.unique(np.round(np.logspace(0, np.log10(n // 4), 40)).astype(int))
    else:
        m_values = np.unique(np.maximum(1, np.round(np.asarray(taus) * rate_hz).astype(int)))
        m_values = m_values[m_values <= n // 2]
    dt = 1.0 / rate_hz
    theta = np.vstack([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0) * dt])  # integrated
    adev = np.empty((len(m_values), x.shape[1]))
    for i, m in enumerate(m_values):
        tau = m * dt
        d = theta[2 * m:] - 2.0 * theta[m:-m] + theta[:-2 * m]
        adev[i] = np.sqrt(np.mean(d * d, axis=0) / (2.0 * tau * tau))
    taus_out = m_values * dt
    return taus_out, (adev[:, 0] if one_d else adev)


def white_noise_density(x: np.ndarray, rate_hz: float, tau_max: float = 0.25) -> np.ndarray:
    """Density N per column from the Allan -1/2 slope: median of σ_A(τ)·√τ for τ ≤ tau_max."""
    taus, adev = allan_deviation(x, rate_hz)
    sel = taus <= tau_max
    if not sel.any():
        sel = taus == taus.min()
    adev = adev if adev.ndim == 2 else adev[:, None]
    return np.median(adev[sel] * np.sqrt(taus[sel])[:, None], axis=0)


def psd_density(x: np.ndarray, rate_hz: float, band=(1.0, None)) -> np.ndarray:
    """White-noise density per column from a Welch PSD, in unit/√Hz (one-sided PSD = 2N²)."""
    from scipy.signal import welch
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    nper = int(min(len(x), max(256, 2 ** int(np.log2(rate_hz * 4)))))
    f, p = welch(x - x.mean(axis=0), fs=rate_hz, nperseg=nper, axis=0)
    hi = band[1] if band[1] is not None else 0.4 * rate_hz
    sel = (f >= band[0]) & (f <= hi)
    return np.sqrt(np.mean(p[sel], axis=0) / 2.0)
