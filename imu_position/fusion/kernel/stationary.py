"""The stationary detector: over a sliding window (stationary_window, ring WINDOW) of the
world-frame linear acceleration and the bias-corrected rate, |mean acceleration| (a box
low-pass) and mean |ω|².

* Quiet: the first ≤ stationary_acc_threshold and the second ≤ stationary_gyro_threshold².
  Stationary after quiet for stationary_min_duration and `may_stop` (the step's speed test,
  which tells a pause from a cruise).
* Turning in place (zupt_turning_mag_threshold, with vqf): while the rate is above its
  threshold, | |a| low-passed at 5 Hz − g | within zupt_turning_mag_threshold is quiet too:
  zero velocity, not a rest for the at-rest mean (turning_zv; rest.py, step.py).
* Steady, the plain rest, whatever the attitude: the rate quiet, the accelerometer within
  `spread_limit` rms of its window mean (stationary_acc_spread, or what a noisier sensor's
  own noise passes: rest.steady_spread), and |mean| within stationary_acc_threshold of
  its at-rest value (|R·ā| is |ā|; skipped while that is unknown). Steady for
  `steady_after` (stationary_timeout; stationary_min_duration before a first rest, when
  neither tilt nor offset is known) is stationary too: a rest is seen even when a tilt error leaves residual
  acceleration in the world frame (it is then corrected at rest).
It leaves the state at the first sample that is not quiet (entered steady: not steady).
"""
from __future__ import annotations

import math

import numpy as np

from imu_position.fusion.kernel.buffers import WINDOW, clear, pop, push, row
from imu_position.fusion.kernel.jit import njit, py_max, py_pow

DETECTOR_FIELDS = [
    ('sums', np.float64, 5),         # Σax, Σay, Σaz, Σ|ω|², Σ|a|² over the window
    ('steady', np.bool_),
    ('steady_time', np.float64),
    ('by_timeout', np.bool_),        # stationary since a steady spell, not yet quiet
    ('quiet_time', np.float64),
    ('acc_stat', np.float64),        # |window mean linear acceleration|
    ('gyro_stat', np.float64),       # window mean |ω|²
    ('stationary', np.bool_),
    ('quiet', np.bool_),
    ('updates', np.int64),
    ('mag_lp', np.float64),          # |a| (sensor frame) low-passed at MAG_LOWPASS_HZ
    ('turning_zv', np.bool_),        # quiet by the magnitude test while turning
    ('spread_limit', np.float64),    # m/s² rms: the steady test's (rest.steady_spread)
]
MAG_LOWPASS_HZ = 5.0                 # x-io's smoothing of |a| for its stationary test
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
    d.steady = initially_stationary
    d.steady_time = 0.0
    d.by_timeout = False
    d.updates = 0


@njit
def update(d, p, b, win, t, dt, ax, ay, az, gx, gy, gz, may_stop, ux, uy, uz, rest_norm,
           steady_after, na, turning_zv):
    """One sample; returns the stationary flag. p: the parameters record; (ux, uy, uz): what
    the world-frame acceleration adds to a (gravity and the offset), rest_norm: |a| at rest
    (0: unknown), steady_after: the steady time that is a rest (0: never); na: |a| in the
    sensor frame, turning_zv: while turning, zero velocity by the magnitude test
    (zupt_turning_mag_threshold)."""
    if d.updates == 0:
        d.mag_lp = na
    elif dt > 0.0:
        d.mag_lp += dt / (1.0 / (2.0 * math.pi * MAG_LOWPASS_HZ) + dt) * (na - d.mag_lp)
    w2 = gx * gx + gy * gy + gz * gz
    a2 = ax * ax + ay * ay + az * az
    r = push(win, b, WINDOW)
    win[r, 0] = t
    win[r, 1] = ax
    win[r, 2] = ay
    win[r, 3] = az
    win[r, 4] = w2
    win[r, 5] = a2
    sx = d.sums[0] + ax
    sy = d.sums[1] + ay
    sz = d.sums[2] + az
    sw = d.sums[3] + w2
    sa = d.sums[4] + a2
    # keep samples with t_i > t - window (always at least the newest)
    too_old = t - p.stationary_window
    while b.count[WINDOW] > 1 and win[b.head[WINDOW], 0] <= too_old:
        o = pop(win, b, WINDOW)
        sx -= win[o, 1]
        sy -= win[o, 2]
        sz -= win[o, 3]
        sw -= win[o, 4]
        sa -= win[o, 5]
    d.updates += 1
    n = b.count[WINDOW]
    if d.updates % RESUM_EVERY == 0:
        sx = 0.0
        sy = 0.0
        sz = 0.0
        sw = 0.0
        sa = 0.0
        for k in range(n):
            j = row(win, b, WINDOW, k)
            sx += win[j, 1]
            sy += win[j, 2]
            sz += win[j, 3]
            sw += win[j, 4]
            sa += win[j, 5]
    d.sums[0] = sx
    d.sums[1] = sy
    d.sums[2] = sz
    d.sums[3] = sw
    d.sums[4] = sa
    window = p.stationary_window
    if t - win[b.head[WINDOW], 0] < 0.5 * window:
        # too few samples for a mean yet (start, re-alignment): keep the state
        return d.stationary
    mx, my, mz = sx / n, sy / n, sz / n
    mean2 = mx * mx + my * my + mz * mz
    acc_stat = py_pow(mean2, 0.5)
    gyro_stat = py_max(sw / n, 0.0)
    d.acc_stat = acc_stat
    d.gyro_stat = gyro_stat
    gthr = p.stationary_gyro_threshold
    rate_quiet = gyro_stat <= gthr * gthr
    quiet = acc_stat <= p.stationary_acc_threshold and rate_quiet
    d.turning_zv = (turning_zv and not rate_quiet
                    and abs(d.mag_lp - p.g) <= p.zupt_turning_mag_threshold)
    quiet = quiet or d.turning_zv
    steady = rate_quiet and sa / n - mean2 <= d.spread_limit * d.spread_limit
    if steady and rest_norm > 0.0:
        level = math.sqrt((mx + ux) * (mx + ux) + (my + uy) * (my + uy) + (mz + uz) * (mz + uz))
        steady = abs(level - rest_norm) <= p.stationary_acc_threshold
    d.quiet = quiet
    d.steady = steady
    d.steady_time = d.steady_time + dt if steady else 0.0
    if quiet:
        d.quiet_time += dt
        d.by_timeout = False          # the attitude agrees again: the usual exit applies
    else:
        d.quiet_time = 0.0
    timeout = steady_after
    if d.stationary:
        if not quiet and not (d.by_timeout and steady):
            d.stationary = False
            d.by_timeout = False
            # a departure ends the plain spell: the steady test cannot see a horizontal
            # pulse (|a| changes to second order), so the cruise after it must last the
            # whole timeout itself, not be counted on from the rest before it
            d.steady_time = 0.0
    elif quiet and d.quiet_time >= p.stationary_min_duration and may_stop:
        d.stationary = True
    elif steady and timeout > 0.0 and d.steady_time >= timeout:
        d.stationary = True
        d.by_timeout = not quiet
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
    sa = 0.0
    for k in range(n):
        j = row(win, b, WINDOW, k)
        win[j, 1] = win[j, 1] - dx
        win[j, 2] = win[j, 2] - dy
        win[j, 3] = win[j, 3] - dz
        win[j, 5] = win[j, 1] * win[j, 1] + win[j, 2] * win[j, 2] + win[j, 3] * win[j, 3]
        sa += win[j, 5]
    d.sums[0] -= n * dx
    d.sums[1] -= n * dy
    d.sums[2] -= n * dz
    d.sums[4] = sa
    mx, my, mz = window_mean(d, b)
    d.acc_stat = py_pow(mx * mx + my * my + mz * mz, 0.5)


@njit
def detect(detector_arg, params_arg, buffers_arg, win, t, lin_acc, gyro, out):
    """Offline use (paper mode): a fresh detector over every sample, no speed test; out (N,)
    the flags. Δt of sample i is t[i] - t[i-1] (0 for the first). (An entry point: records in
    [0]; win must hold the whole window.)"""
    d, p, b = detector_arg[0], params_arg[0], buffers_arg[0]
    reset(d, b, True)
    d.spread_limit = p.stationary_acc_spread
    t_prev = t[0] if t.shape[0] else 0.0
    for i in range(t.shape[0]):
        dt = t[i] - t_prev if i else 0.0
        t_prev = t[i]
        out[i] = update(d, p, b, win, t[i], dt, lin_acc[i, 0], lin_acc[i, 1], lin_acc[i, 2],
                        gyro[i, 0], gyro[i, 1], gyro[i, 2], True, 0.0, 0.0, 0.0, 0.0,
                        p.stationary_timeout, 0.0, False)
