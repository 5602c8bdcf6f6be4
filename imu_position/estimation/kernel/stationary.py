"""The stationary detector: over a sliding window (stationary_window, ring WINDOW) of the
world-frame linear acceleration and the bias-corrected rate, |mean acceleration| (a box
low-pass) and mean |ω|². Quiet: the first ≤ stationary_acc_threshold and the second ≤
stationary_gyro_threshold². Stationary: quiet for stationary_min_duration and `may_stop` (the
step's speed test, which tells a pause from a cruise), or quiet for stationary_timeout. It
leaves the state at the first sample that is not quiet.
"""
from __future__ import annotations

import numpy as np

from imu_position.estimation.kernel.buffers import WINDOW, clear, pop, push, row
from imu_position.estimation.kernel.jit import njit, py_max, py_pow

DETECTOR_FIELDS = [
    ('sums', np.float64, 4),         # Σax, Σay, Σaz, Σ|ω|² over the window
    ('quiet_time', np.float64),
    ('acc_stat', np.float64),        # |window mean linear acceleration|
    ('gyro_stat', np.float64),       # window mean |ω|²
    ('stationary', np.bool_),
    ('quiet', np.bool_),
    ('updates', np.int64),
]
RESUM_EVERY = 4096                   # samples between re-summing the window (bounds rounding)


@njit
def reset(d, b, initially_stationary):
    clear(b, WINDOW)
    d.sums[:] = 0.0
    d.quiet_time = 0.0
    d.stationary = initially_stationary
    d.acc_stat = 0.0
    d.gyro_stat = 0.0
    d.quiet = initially_stationary
    d.updates = 0


@njit
def update(d, p, b, win, t, dt, ax, ay, az, gx, gy, gz, may_stop):
    """One sample; returns the stationary flag. p: the parameters record."""
    w2 = gx * gx + gy * gy + gz * gz
    r = push(win, b, WINDOW)
    win[r, 0] = t
    win[r, 1] = ax
    win[r, 2] = ay
    win[r, 3] = az
    win[r, 4] = w2
    sx = d.sums[0] + ax
    sy = d.sums[1] + ay
    sz = d.sums[2] + az
    sw = d.sums[3] + w2
    # keep samples with t_i > t - window (always at least the newest)
    too_old = t - p.stationary_window
    while b.count[WINDOW] > 1 and win[b.head[WINDOW], 0] <= too_old:
        o = pop(win, b, WINDOW)
        sx -= win[o, 1]
        sy -= win[o, 2]
        sz -= win[o, 3]
        sw -= win[o, 4]
    d.updates += 1
    n = b.count[WINDOW]
    if d.updates % RESUM_EVERY == 0:
        sx = 0.0
        sy = 0.0
        sz = 0.0
        sw = 0.0
        for k in range(n):
            j = row(win, b, WINDOW, k)
            sx += win[j, 1]
            sy += win[j, 2]
            sz += win[j, 3]
            sw += win[j, 4]
    d.sums[0] = sx
    d.sums[1] = sy
    d.sums[2] = sz
    d.sums[3] = sw
    window = p.stationary_window
    if t - win[b.head[WINDOW], 0] < 0.5 * window:
        # too few samples for a mean yet (start, re-alignment): keep the state
        return d.stationary
    mx, my, mz = sx / n, sy / n, sz / n
    acc_stat = py_pow(mx * mx + my * my + mz * mz, 0.5)
    gyro_stat = py_max(sw / n, 0.0)
    d.acc_stat = acc_stat
    d.gyro_stat = gyro_stat
    gthr = p.stationary_gyro_threshold
    quiet = acc_stat <= p.stationary_acc_threshold and gyro_stat <= gthr * gthr
    d.quiet = quiet
    if not quiet:
        d.quiet_time = 0.0
        d.stationary = False
        return False
    d.quiet_time += dt
    if not d.stationary and d.quiet_time >= p.stationary_min_duration:
        timeout = p.stationary_timeout
        timed_out = timeout > 0.0 and d.quiet_time >= timeout
        if may_stop or timed_out:
            d.stationary = True
    return d.stationary


@njit
def window_mean(d, b):
    n = b.count[WINDOW]
    if n == 0:
        return 0.0, 0.0, 0.0
    return d.sums[0] / n, d.sums[1] / n, d.sums[2] / n


@njit
def shift(d, b, win, dx, dy, dz):
    """Subtract a constant from the window's accelerations (the offset was re-estimated)."""
    n = b.count[WINDOW]
    for k in range(n):
        j = row(win, b, WINDOW, k)
        win[j, 1] = win[j, 1] - dx
        win[j, 2] = win[j, 2] - dy
        win[j, 3] = win[j, 3] - dz
    d.sums[0] -= n * dx
    d.sums[1] -= n * dy
    d.sums[2] -= n * dz
    mx, my, mz = window_mean(d, b)
    d.acc_stat = py_pow(mx * mx + my * my + mz * mz, 0.5)


@njit
def detect(detector_arg, params_arg, buffers_arg, win, t, lin_acc, gyro, out):
    """Offline use (paper mode): a fresh detector over every sample, no speed test; out (N,)
    the flags. Δt of sample i is t[i] - t[i-1] (0 for the first). (An entry point: records in
    [0]; win must hold the whole window.)"""
    d, p, b = detector_arg[0], params_arg[0], buffers_arg[0]
    reset(d, b, True)
    t_prev = t[0] if t.shape[0] else 0.0
    for i in range(t.shape[0]):
        dt = t[i] - t_prev if i else 0.0
        t_prev = t[i]
        out[i] = update(d, p, b, win, t[i], dt, lin_acc[i, 0], lin_acc[i, 1], lin_acc[i, 2],
                        gyro[i, 0], gyro[i, 1], gyro[i, 2], True)
