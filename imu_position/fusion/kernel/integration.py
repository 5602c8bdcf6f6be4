"""Position: rectangle double integration, v += a·Δt, p += v·Δt, and what shapes it.

* Look-back: motion is detected up to a window late; what was held back (ring LOOKBACK) is
  integrated when integration starts.
* Cruise: between pulses the velocity is held; a pulse whose largest velocity change stays
  below cruise_min_pulse was noise crossing the deadband and is undone.
* Rail: once the pulses agree on a line (RAIL_COLLINEAR of their energy), a pulse within 20°
  of it keeps only its component along it; a turn forgets the line.
* The segment (t, dt, τ, position) of a motion, for drift.py; τ, the integration time,
  advances only while acceleration is integrated.
"""
from __future__ import annotations

import math

import numpy as np

from imu_position.fusion.kernel.buffers import (LOOKBACK, PULSE_HISTORY, SEGMENT, clear,
                                                pop, push, row)
from imu_position.fusion.kernel.jit import njit, py_max, py_pow

RAIL_COS = math.cos(math.radians(20.0))  # a pulse this close to the learned rail is on it
RAIL_COLLINEAR = 0.97                    # share of pulse energy on the first axis for a rail
RAIL_MIN_PULSE = 0.03                    # m/s: pulses that teach the rail direction

MOTION_FIELDS = [
    ('pos', np.float64, 3),          # world (ENU), m
    ('vel', np.float64, 3),
    ('stationary', np.bool_),
    ('integrating', np.bool_),
    ('tau', np.float64),             # integration time of this segment
    ('seg_t0', np.float64),          # the segment's start (the look-back included)
    ('seg_turned', np.bool_),
    ('pulse_vel', np.float64, 3),    # velocity gained in acceleration pulses (the speed test)
    ('speed_before', np.float64),    # the highest such speed of this motion
    ('last_accel_t', np.float64),
    ('was_accelerating', np.bool_),
    ('turned_at', np.float64),
    ('rail', np.float64, (3, 3)),    # Σ dv dvᵀ of the pulses since the last turn
    ('rail_count', np.int64),
    ('velocity_known', np.bool_),    # zero at a verified rest (else the speed test waits)
    ('unknown_quiet_time', np.float64),  # s stationary before the first stop after motion
    ('accelerated', np.bool_),       # since the start (a stop after it makes the velocity known)
    ('seg_overflow', np.bool_),      # the segment outgrew max_correction_time: not recorded
    ('seg_z0', np.float64),          # height where the segment started (level strides)
    ('last_rest_t', np.float64),     # t of the last stationary sample
    ('motion_t0', np.float64),       # the gait signature (step.walk_signature): this motion's
    ('peak_rate2', np.float64),      # start and highest window-mean |w|^2, the last rest's
    ('rest_t0', np.float64),         # start, whether the motion before it was stride-like,
    ('stride_before', np.bool_),     # and the strides (stride, short stance) in a row
    ('stride_run', np.int64),
    ('stride_periods', np.float64, 8),   # s: the last strides' stride + stance (a ring)
    ('in_spell', np.bool_),          # a rest or the detector's steady test, since rest_t0
    ('in_stance', np.bool_),         # ... for STANCE_MIN_S or more
]
PULSE_FIELDS = [                     # the cruise model's current pulse
    ('active', np.bool_),
    ('v0', np.float64, 3),
    ('tau0', np.float64),
    ('t0', np.float64),
    ('peak', np.float64),            # largest velocity change during the pulse
    ('dp', np.float64, 3),           # displacement it added (relative to v0)
    ('seg0', np.int64),              # its first segment row
]


@njit
def clear_segment(m, b):
    clear(b, SEGMENT)
    m.tau = 0.0
    m.seg_t0 = 0.0
    m.seg_turned = False
    m.seg_overflow = False


@njit
def hold_back(m, b, lookback, t, dt, a0, a1, a2, window):
    """Keep the last window of samples that were not integrated, for a late motion onset."""
    m.integrating = False
    r = push(lookback, b, LOOKBACK)
    lookback[r, 0] = t
    lookback[r, 1] = dt
    lookback[r, 2] = a0
    lookback[r, 3] = a1
    lookback[r, 4] = a2
    while b.count[LOOKBACK] > 0 and lookback[b.head[LOOKBACK], 0] <= t - window:
        pop(lookback, b, LOOKBACK)


@njit
def lookback_time(b, lookback):
    total = 0.0
    for k in range(b.count[LOOKBACK]):
        total += lookback[row(lookback, b, LOOKBACK, k), 1]
    return total


@njit
def start_pulse(s):
    m, u = s.motion, s.pulse
    u.v0[:] = m.vel
    u.tau0 = m.tau
    u.t0 = s.input.t_prev
    u.peak = 0.0
    u.seg0 = s.buffers.count[SEGMENT]
    u.dp[:] = 0.0
    s.buffers.count[PULSE_HISTORY] = 0
    u.active = True


@njit
def project_on_rail(s, seg, dph, dv0, dv1, dv2):
    m, b = s.motion, s.buffers
    dv = np.array([dv0, dv1, dv2])
    norm = math.sqrt(np.dot(dv, dv))
    if m.rail_count >= 2:
        w, vecs = np.linalg.eigh(m.rail.copy())
        u = np.ascontiguousarray(vecs[:, 2])
        wsum = w[0] + w[1] + w[2]
        # only a rail if all pulses so far lie on one line (first eigenvalue dominates)
        collinear = w[2] >= RAIL_COLLINEAR * py_max(wsum, 1e-12)
        du = np.dot(dv, u)
        if collinear and abs(du) >= RAIL_COS * norm:
            s.stats.pulses_on_rail += 1
            along = du * u - dv
            dp = s.pulse.dp.copy()
            dp_fix = np.dot(dp, u) * u - dp
            for i in range(3):
                m.vel[i] = m.vel[i] + along[i]
            for i in range(3):
                m.pulse_vel[i] = m.pulse_vel[i] + along[i]
            for i in range(3):
                m.pos[i] = m.pos[i] + dp_fix[i]
            k0 = s.pulse.seg0
            n = b.count[SEGMENT] - k0
            if n < 0:
                n = 0
            if b.count[PULSE_HISTORY] < n:
                n = b.count[PULSE_HISTORY]
            for k in range(n):
                h = np.ascontiguousarray(dph[k])
                hu = np.dot(h, u)
                seg[k0 + k, 3] = seg[k0 + k, 3] + (hu * u[0] - h[0])
                seg[k0 + k, 4] = seg[k0 + k, 4] + (hu * u[1] - h[1])
                seg[k0 + k, 5] = seg[k0 + k, 5] + (hu * u[2] - h[2])
    if norm >= RAIL_MIN_PULSE:
        rail = m.rail
        rail += np.outer(dv, dv)
        m.rail_count += 1


@njit
def end_pulse(s, seg, dph):
    """A pulse ended: one below cruise_min_pulse is undone; a real one may go onto the rail."""
    m, u, b = s.motion, s.pulse, s.buffers
    u.active = False
    dv0 = m.vel[0] - u.v0[0]
    dv1 = m.vel[1] - u.v0[1]
    dv2 = m.vel[2] - u.v0[2]
    # the largest velocity change during the pulse: a whole move without cruise (speed up,
    # slow down) nets ~0 but is no blip
    if u.peak >= s.params.cruise_min_pulse:
        if s.params.rail_constraint:
            if u.t0 <= m.turned_at:
                # it turned since the pulse began: the rail (if any) is not known any more
                m.rail[:, :] = 0.0
                m.rail_count = 0
            else:
                project_on_rail(s, seg, dph, dv0, dv1, dv2)
        return
    s.stats.pulses_undone += 1
    m.vel[:] = u.v0
    for i in range(3):
        m.pos[i] = m.pos[i] - u.dp[i]
    m.pulse_vel[0] = m.pulse_vel[0] - dv0
    m.pulse_vel[1] = m.pulse_vel[1] - dv1
    m.pulse_vel[2] = m.pulse_vel[2] - dv2
    tau0 = u.tau0
    m.tau = tau0
    k0 = u.seg0
    n = b.count[SEGMENT] - k0
    if b.count[PULSE_HISTORY] < n:
        n = b.count[PULSE_HISTORY]
    for k in range(n):
        seg[k0 + k, 3] = seg[k0 + k, 3] - dph[k, 0]
        seg[k0 + k, 4] = seg[k0 + k, 4] - dph[k, 1]
        seg[k0 + k, 5] = seg[k0 + k, 5] - dph[k, 2]
        seg[k0 + k, 2] = tau0


@njit
def replay_lookback(s, lookback):
    """Motion is detected up to a window late: integrate what was held back."""
    m, b = s.motion, s.buffers
    dvx = dvy = dvz = dpx = dpy = dpz = 0.0
    for k in range(b.count[LOOKBACK]):
        j = row(lookback, b, LOOKBACK, k)
        dt = lookback[j, 1]
        dvx += lookback[j, 2] * dt
        dvy += lookback[j, 3] * dt
        dvz += lookback[j, 4] * dt
        dpx += dvx * dt
        dpy += dvy * dt
        dpz += dvz * dt
        m.tau += dt
    clear(b, LOOKBACK)
    if s.pulse.active:
        d = s.pulse.dp
        d[0] = d[0] + dpx
        d[1] = d[1] + dpy
        d[2] = d[2] + dpz
    m.vel[0] = m.vel[0] + dvx
    m.vel[1] = m.vel[1] + dvy
    m.vel[2] = m.vel[2] + dvz
    m.pulse_vel[0] = m.pulse_vel[0] + dvx
    m.pulse_vel[1] = m.pulse_vel[1] + dvy
    m.pulse_vel[2] = m.pulse_vel[2] + dvz
    m.pos[0] = m.pos[0] + dpx
    m.pos[1] = m.pos[1] + dpy
    m.pos[2] = m.pos[2] + dpz
    m.integrating = True


@njit
def record_segment(s, seg, t, dt):
    b, m = s.buffers, s.motion
    if not s.params.drift_correction or m.seg_overflow:
        return
    k = b.count[SEGMENT]
    if k >= seg.shape[0] or t - m.seg_t0 > s.params.max_correction_time:
        m.seg_overflow = True      # too long to correct: not kept (memory stays bounded)
        return
    seg[k, 0] = t
    seg[k, 1] = dt
    seg[k, 2] = m.tau
    seg[k, 3] = m.pos[0]
    seg[k, 4] = m.pos[1]
    seg[k, 5] = m.pos[2]
    b.count[SEGMENT] = k + 1


@njit
def integrate(s, seg, dph, a0, a1, a2, dt, t):
    m = s.motion
    vx = m.vel[0] + a0 * dt
    vy = m.vel[1] + a1 * dt
    vz = m.vel[2] + a2 * dt
    m.vel[0] = vx
    m.vel[1] = vy
    m.vel[2] = vz
    m.pos[0] = m.pos[0] + vx * dt
    m.pos[1] = m.pos[1] + vy * dt
    m.pos[2] = m.pos[2] + vz * dt
    m.tau += dt
    m.integrating = True
    u = s.pulse
    if u.active:
        v0x, v0y, v0z = u.v0[0], u.v0[1], u.v0[2]
        d0 = u.dp[0] + (vx - v0x) * dt
        d1 = u.dp[1] + (vy - v0y) * dt
        d2 = u.dp[2] + (vz - v0z) * dt
        u.dp[0] = d0
        u.dp[1] = d1
        u.dp[2] = d2
        change = math.sqrt(py_pow(vx - v0x, 2.0) + py_pow(vy - v0y, 2.0)
                           + py_pow(vz - v0z, 2.0))
        if change > u.peak:
            u.peak = change
        b = s.buffers
        k = b.count[PULSE_HISTORY]
        if s.params.drift_correction and k < dph.shape[0]:
            dph[k, 0] = d0
            dph[k, 1] = d1
            dph[k, 2] = d2
            b.count[PULSE_HISTORY] = k + 1
    record_segment(s, seg, t, dt)


@njit
def hold(s, seg, dt, t):
    """Cruise: the velocity held."""
    m = s.motion
    m.pos[0] = m.pos[0] + m.vel[0] * dt
    m.pos[1] = m.pos[1] + m.vel[1] * dt
    m.pos[2] = m.pos[2] + m.vel[2] * dt
    record_segment(s, seg, t, dt)
