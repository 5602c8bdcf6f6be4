"""Per-segment drift correction, when a motion ends at rest (the true velocity is zero).

1. Tilt drift: if the previous rest's mean still applies (gravity turned by less than
   rest_memory_angle) and the segment had no turn, the estimate's up now against its up then
   is the tilt drift; grown linearly (a gyro-bias error), the gravity it leaked,
   g·(−φ_y, φ_x, 0)·t/T, is integrated and removed, and its rate refines the gyro bias.
2. The residual velocity r is removed in proportion to the integration time τ:
   v_err = r·τ/τ_end, p_err = Σ v_err Δt (exact for a constant offset, the Brownian bridge
   for white noise; with the cruise model the drift lands on the pulses).
   After a start in motion (velocity unknown), at the first stop after a quiet spell: the
   spell was a cruise (a quiet sensor moves at constant velocity as well as it rests), at the
   velocity −r, so r is removed as a constant over the segment and over the spell.
3. Level strides (level_stride_height > 0, a foot): a height change of the segment smaller
   than that is drift (a stride on the level), removed in proportion to time; a stair's stays.
The live position jumps to the corrected one (the jump in s.out.jump: odom stays continuous by
it); the history's rows of the segment are replaced. A motion longer than max_correction_time
is not corrected (corrections_skipped): it was not kept, and a linear correction does not fit
dead reckoning that long.
"""
from __future__ import annotations

import math

from imu_position.fusion.kernel.buffers import HISTORY, LOOKBACK, SEGMENT, clear, row
from imu_position.fusion.kernel.choices import CRUISE
from imu_position.fusion.kernel.integration import clear_segment
from imu_position.fusion.kernel.jit import njit, py_hypot, py_max, py_min
from imu_position.fusion.kernel.quaternion import q_rotate, q_rotate_inverse

RAD_TO_DEG = 180.0 / math.pi        # math.degrees(x) is x * (180 / pi)
BIAS_REFINE_GAIN = 0.5              # blend: the rest periods keep estimating the bias too
BIAS_REFINE_T0 = 0.5                # s: a motion this short reads the bias with half the gain
EV_CORRECTION = 8                   # event bit: a correction was made (step.py has the others)
EV_LOG_UNCORRECTED = 128            # event bit: a motion too long to correct ended


@njit
def tilt_error(s):
    """World rotation vector (horizontal) that takes the estimate's up to the last rest's: the
    estimate's own up when that rest ended, so what it turned since is the drift (the at-rest
    mean itself would add what the filter had not converged to, or the levelling's bias)."""
    qr = s.rest.q
    r = q_rotate_inverse(qr[0], qr[1], qr[2], qr[3], 0.0, 0.0, 1.0)
    q = s.filter.q
    vx, vy, vz = q_rotate(q[0], q[1], q[2], q[3], r[0], r[1], r[2])
    sh = py_hypot(vx, vy)
    if sh < 1e-12:
        return 0.0, 0.0, 0.0
    angle = math.atan2(sh, vz)
    return vy / sh * angle, -vx / sh * angle, 0.0


@njit
def refine_gyro_bias(s, p0, p1, p2, duration):
    """A tilt drift φ over `duration` means a bias error of φ/duration about those axes:
    estimate = E⁻¹·truth with E = exp(φ), the gyro read too little by φ/T (world frame).

    The tilt at either end is known only to its noise (a short rest's levelling, about
    0.05°), so φ/T's error grows as 1/T: the gain falls as T²/(T² + T0²), T0 = 0.05° over
    the 0.1 °/s a rest leaves the bias uncertain. Without it a motion of one sample between
    two rests (a stance that flickers) moved the bias by several °/s."""
    if not s.params.gyro_bias_estimation or duration <= 0.0:
        return
    q = s.filter.q
    bx, by, bz = q_rotate_inverse(q[0], q[1], q[2], q[3], p0 / duration, p1 / duration,
                                  p2 / duration)
    k = BIAS_REFINE_GAIN * duration * duration / (duration * duration
                                                  + BIAS_REFINE_T0 * BIAS_REFINE_T0)
    g = s.bias.gyro
    g[0] = g[0] - k * bx
    g[1] = g[1] - k * by
    g[2] = g[2] - k * bz


@njit
def apply_to_history(b, hist, seg, n):
    """Replace the segment's entries of the bounded history by their corrected positions."""
    nh = b.count[HISTORY]
    if nh == 0 or n == 0:
        return
    t0 = seg[0, 0]
    idx = nh - 1
    while idx > 0 and hist[row(hist, b, HISTORY, idx), 0] > t0:
        idx -= 1
    for j in range(idx, nh):
        r = row(hist, b, HISTORY, j)
        tj = hist[r, 0]
        # segment stamps increase strictly: a binary search finds the row
        lo = 0
        hi = n
        while lo < hi:
            mid = (lo + hi) // 2
            if seg[mid, 0] < tj:
                lo = mid + 1
            else:
                hi = mid
        if lo < n and seg[lo, 0] == tj:
            hist[r, 1] = seg[lo, 3]
            hist[r, 2] = seg[lo, 4]
            hist[r, 3] = seg[lo, 5]


@njit
def remove_tilt_drift(seg, n, t0, g, phi0, phi1):
    """Step 1 on the segment rows (positions corrected in place); returns the velocity error
    at the end (ve0, ve1)."""
    span = py_max(seg[n - 1, 0] - t0, 1e-9)
    ax_c = -g * phi1
    ay_c = g * phi0
    v0 = v1 = 0.0
    p0 = p1 = p2 = 0.0
    prev_tau = seg[0, 2] - seg[0, 1]
    for k in range(n):
        frac = (seg[k, 0] - t0) / span
        frac = 0.0 if frac < 0.0 else (1.0 if frac > 1.0 else frac)
        d_tau = seg[k, 2] - prev_tau
        prev_tau = seg[k, 2]
        v0 += (ax_c * frac) * d_tau
        v1 += (ay_c * frac) * d_tau
        # (the vertical velocity error is 0 * d_tau = 0, and so its position error)
        p0 += v0 * seg[k, 1]
        p1 += v1 * seg[k, 1]
        p2 += 0.0 * seg[k, 1]
        seg[k, 3] = seg[k, 3] - p0
        seg[k, 4] = seg[k, 4] - p1
        seg[k, 5] = seg[k, 5] - p2
    return v0, v1


@njit
def remove_residual_velocity(seg, n, r0, r1, r2):
    """Step 2 on the segment rows (in place)."""
    tau_end = seg[n - 1, 2]
    if tau_end > 0.0:
        c0 = c1 = c2 = 0.0
        for k in range(n):
            frac = seg[k, 2] / tau_end
            c0 += (frac * r0) * seg[k, 1]
            c1 += (frac * r1) * seg[k, 1]
            c2 += (frac * r2) * seg[k, 1]
            seg[k, 3] = seg[k, 3] - c0
            seg[k, 4] = seg[k, 4] - c1
            seg[k, 5] = seg[k, 5] - c2


@njit
def remove_cruise_velocity(seg, n, r0, r1, r2, t0, before):
    """Step 2 after a start in motion (in place): a constant velocity error r since t0 − before."""
    for k in range(n):
        span = seg[k, 0] - t0 + before
        seg[k, 3] = seg[k, 3] - r0 * span
        seg[k, 4] = seg[k, 4] - r1 * span
        seg[k, 5] = seg[k, 5] - r2 * span


@njit
def remove_height_drift(seg, n, t0, dz):
    """Step 3 on the segment rows (in place): dz removed in proportion to the time since t0."""
    span = py_max(seg[n - 1, 0] - t0, 1e-9)
    for k in range(n):
        frac = (seg[k, 0] - t0) / span
        frac = 0.0 if frac < 0.0 else (1.0 if frac > 1.0 else frac)
        seg[k, 5] = seg[k, 5] - dz * frac


@njit
def finish_motion(s, seg, hist):
    """A motion segment ended at rest: correct it (the module docstring). The corrected rows
    replace seg[:, 3:6]; s.out.correction_n is the segment length (0: no correction)."""
    s.stats.stationary_periods += 1
    s.out.correction_n = 0
    b, m, r = s.buffers, s.motion, s.rest
    keep_rest = False
    if r.has_acc and r.has_q:
        qr = r.q
        ut = q_rotate_inverse(qr[0], qr[1], qr[2], qr[3], 0.0, 0.0, 1.0)
        q = s.filter.q
        un = q_rotate_inverse(q[0], q[1], q[2], q[3], 0.0, 0.0, 1.0)
        d = 0.0
        d += ut[0] * un[0]
        d += ut[1] * un[1]
        d += ut[2] * un[2]
        cos_a = py_max(-1.0, py_min(1.0, d))
        keep_rest = math.acos(cos_a) * RAD_TO_DEG <= s.params.rest_memory_angle
    if not keep_rest:
        r.has_acc = False
        r.weight = 0.0
    n = b.count[SEGMENT]
    if m.seg_overflow and s.params.drift_correction:
        s.stats.corrections_skipped += 1
        s.out.events |= EV_LOG_UNCORRECTED
        n = 0
    if n > 0 and s.params.drift_correction:
        last0, last1, last2 = seg[n - 1, 3], seg[n - 1, 4], seg[n - 1, 5]
        r0, r1, r2 = m.vel[0], m.vel[1], m.vel[2]
        if keep_rest and not m.seg_turned:
            phi0, phi1, phi2 = tilt_error(s)
            v0, v1 = remove_tilt_drift(seg, n, m.seg_t0, s.params.g, phi0, phi1)
            r0 = r0 - v0
            r1 = r1 - v1
            r2 = r2 - 0.0
            refine_gyro_bias(s, phi0, phi1, phi2, seg[n - 1, 0] - m.seg_t0)
        if (not m.velocity_known and m.unknown_quiet_time > 0.0
                and s.params.motion_model == CRUISE):
            remove_cruise_velocity(seg, n, r0, r1, r2, m.seg_t0, m.unknown_quiet_time)
        else:
            remove_residual_velocity(seg, n, r0, r1, r2)
        level = s.params.level_stride_height
        dz = seg[n - 1, 5] - m.seg_z0
        if level > 0.0 and abs(dz) < level:
            remove_height_drift(seg, n, m.seg_t0, dz)
            s.stats.levelled_strides += 1
        jump = s.out.jump
        jump[0] = seg[n - 1, 3] - last0
        jump[1] = seg[n - 1, 4] - last1
        jump[2] = seg[n - 1, 5] - last2
        m.pos[0] = m.pos[0] + jump[0]
        m.pos[1] = m.pos[1] + jump[1]
        m.pos[2] = m.pos[2] + jump[2]
        jumps = s.out.jumps
        jumps[0] = jumps[0] + jump[0]
        jumps[1] = jumps[1] + jump[1]
        jumps[2] = jumps[2] + jump[2]
        apply_to_history(b, hist, seg, n)
        s.out.correction_n = n
        s.stats.corrections += 1
        s.out.events |= EV_CORRECTION
    clear_segment(m, b)
    m.integrating = False
    s.pulse.active = False
    clear(b, LOOKBACK)
    m.speed_before = 0.0
