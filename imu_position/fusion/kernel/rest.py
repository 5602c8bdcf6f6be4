"""What rests teach, and the corrections that follow from a quiet angular rate.

* Alignment (alignment_time): verified at rest when the rate and the accelerometer were quiet
  (stationary_gyro_threshold, stationary_acc_spread), it sets the attitude from the mean
  accelerometer (and magnetometer) and the offset from the rest (the gyro bias is learnt at
  true rests only: rest_bias.py). Otherwise the sensor was moving: the attitude stays the accelerometer's, corrected as
  it goes (step.py: a moving correction even where the profile has none); the gyro bias waits
  for the first rest, and the velocity is unknown until the first stop after a motion
  (motion.velocity_known; drift.py corrects a cruise before it) (alignments_unverified).
* At rest, samples one window old (a move's onset cannot enter) feed the at-rest
  accelerometer mean (tilt reference, offset R·mean − g·ẑ) and the levelling filter.
* Zero angular-rate update: after GYRO_QUIET_S of a quiet rate the gyro is not integrated;
  the rate held back over the last window is applied when a turn starts.
* Re-levelling after a turn: a turn moves the bias absorbed into the tilt onto other world
  axes; one window after it the window-mean acceleration is that leak: the new offset.
"""
from __future__ import annotations

import math

import numpy as np

from imu_position.fusion.kernel import highpass, levelling, lowpass, rejection, stationary
from imu_position.fusion.kernel.buffers import (HELD_RATE, LOOKBACK, PENDING, clear, pop,
                                                push, row)
from imu_position.fusion.kernel.choices import VQF
from imu_position.fusion.kernel.integration import clear_segment
from imu_position.fusion.kernel.jit import njit, py_max, py_min
from imu_position.fusion.kernel.orientation import filter_reset, set_q
from imu_position.fusion.kernel.quaternion import (initial_attitude, q_from_rotvec, q_mul,
                                                   q_normalize, q_rotate)

GYRO_QUIET_S = 0.5          # angular rate quiet this long before the zero-rate update
GYRO_QUIET_RATE = 0.02      # rad/s (1.1 °/s) rms: "not turning"
MEAN_SHIFT_CHI2 = 16.27     # χ², 3 degrees of freedom, 99.9 %: the halves' means agree
SPREAD_Z = 3.09             # normal quantile, 99.9 %: a window's spread of noise alone
EV_LOG_ALIGNMENT = 32       # event: the start-up alignment saw motion, or a noisy sensor

ALIGN_FIELDS = [
    ('aligned', np.bool_),           # an attitude was set (False: the next sample aligns)
    ('active', np.bool_),            # averaging until `until`
    ('t_aligned', np.float64),
    ('until', np.float64),
    ('n', np.float64),
    ('sum_acc', np.float64, 3),
    ('sum_gyro', np.float64, 3),     # (the first sample's gyro is not summed)
    ('sum_mag', np.float64, 3),
    ('n_mag', np.float64),
    ('q', np.float64, 4),            # the attitude the last alignment set: heading reference
    ('has_q', np.bool_),
    ('sum_acc2', np.float64),        # Σ|a|², Σ|ω|²: was it a rest?
    ('sum_gyro2', np.float64),
    ('rate_rms', np.float64),        # of the last alignment (for its log line)
    ('acc_spread', np.float64),
    ('half_n', np.float64),          # the first half's samples and accelerometer sum:
    ('half_sum_acc', np.float64, 3),  # did the mean move between the halves?
    ('mean_shift', np.float64),      # of the last alignment: |shift| over its noise bound
    ('noise', np.float64),           # m/s² rms: the spread at the last still alignment (0: none)
    ('noise_period', np.float64),    # s: the sample period it was measured at
    ('window_bound', np.float64),    # m/s²: what noise alone takes a window's mean beyond in
    ('noisy', np.bool_),             # 1 window of 1,000; beyond stationary_acc_threshold
    ('noisy_now', np.bool_),         # ... found by this alignment (its EV_LOG_ALIGNMENT)
]
REST_FIELDS = [
    ('acc', np.float64, 3),          # at-rest accelerometer mean (sensor frame)
    ('has_acc', np.bool_),
    ('weight', np.float64),
    ('norm', np.float64),            # |at-rest mean|, kept across rests (the bias scale)
    ('q', np.float64, 4),            # attitude when the last rest ended
    ('has_q', np.bool_),
]
BIAS_FIELDS = [
    ('gyro', np.float64, 3),         # gyro bias (rad/s), kept across resets
    ('var', np.float64),             # its variance ((rad/s)², each axis; rest_bias.fuse)
    ('t_fused', np.float64),         # when a rest was last fused into it
    ('acc_offset', np.float64, 3),   # world-frame acceleration offset (m/s²)
    ('rate_quiet_time', np.float64),  # zero-rate update: quiet this long
    ('relevel_at', np.float64),
    ('has_relevel_at', np.bool_),
]
THRESHOLD_FIELDS = [                 # derived from the parameters (step.configure)
    ('turning', np.float64),         # gyro_stat above: turning
    ('quiet', np.float64),           # gyro_stat below: a quiet rate
    ('quiet_rate2', np.float64),     # |ω|² now below: quiet
    ('accel_gate', np.float64),      # acc_stat above: accelerating
]


@njit
def align(s, ax, ay, az, has_mag, mx, my, mz, t):
    """Start an alignment: attitude from this sample now, refined by the mean later."""
    use_mag = has_mag and s.params.use_magnetometer and rejection.plausible(mx, my, mz)
    filter_reset(s.filter, initial_attitude(ax, ay, az, use_mag, mx, my, mz))
    a = s.align
    a.aligned = True
    a.t_aligned = t
    s.input.t_prev = t
    s.motion.vel[:] = 0.0
    s.motion.stationary = True
    stationary.reset(s.detector, s.buffers, True)
    clear(s.buffers, PENDING)
    clear(s.buffers, LOOKBACK)
    clear_segment(s.motion, s.buffers)
    s.motion.integrating = False
    s.pulse.active = False
    a.until = t + s.params.alignment_time
    a.active = True
    a.n = 1.0
    a.sum_acc[0] = ax
    a.sum_acc[1] = ay
    a.sum_acc[2] = az
    a.sum_gyro[:] = 0.0
    a.sum_acc2 = ax * ax + ay * ay + az * az
    a.sum_gyro2 = 0.0
    a.half_n = 1.0
    a.half_sum_acc[0] = ax
    a.half_sum_acc[1] = ay
    a.half_sum_acc[2] = az
    if has_mag:
        a.sum_mag[0] = mx
        a.sum_mag[1] = my
        a.sum_mag[2] = mz
        a.n_mag = 1.0
    else:
        a.sum_mag[:] = 0.0
        a.n_mag = 0.0
    s.rest.has_acc = False
    s.rest.weight = 0.0
    s.levelling.has_step = False


@njit
def realign(s, ax, ay, az, has_mag, mx, my, mz, t):
    s.stats.realigns += 1
    lowpass.reset(s.lowpass)
    highpass.reset(s.highpass)
    align(s, ax, ay, az, has_mag, mx, my, mz, t)


@njit
def accumulate_alignment(a, t, gx, gy, gz, ax, ay, az, has_mag, mx, my, mz):
    a.n += 1
    if t < 0.5 * (a.t_aligned + a.until):
        a.half_n += 1
        a.half_sum_acc[0] = a.half_sum_acc[0] + ax
        a.half_sum_acc[1] = a.half_sum_acc[1] + ay
        a.half_sum_acc[2] = a.half_sum_acc[2] + az
    a.sum_acc[0] = a.sum_acc[0] + ax
    a.sum_acc[1] = a.sum_acc[1] + ay
    a.sum_acc[2] = a.sum_acc[2] + az
    a.sum_gyro[0] = a.sum_gyro[0] + gx
    a.sum_gyro[1] = a.sum_gyro[1] + gy
    a.sum_gyro[2] = a.sum_gyro[2] + gz
    a.sum_acc2 += ax * ax + ay * ay + az * az
    a.sum_gyro2 += gx * gx + gy * gy + gz * gz
    if has_mag:
        a.sum_mag[0] = a.sum_mag[0] + mx
        a.sum_mag[1] = a.sum_mag[1] + my
        a.sum_mag[2] = a.sum_mag[2] + mz
        a.n_mag += 1


@njit
def update_offset(s):
    """Offset = what the at-rest mean accelerometer leaves after rotation and gravity."""
    r = s.rest
    if not s.params.acc_offset_estimation or not r.has_acc:
        return
    q = s.filter.q
    fx, fy, fz = q_rotate(q[0], q[1], q[2], q[3], r.acc[0], r.acc[1], r.acc[2])
    o = s.bias.acc_offset
    o[0] = fx
    o[1] = fy
    o[2] = fz - s.params.g


@njit
def window_samples(p, a):
    """Samples in a detector window at the rate the noise was measured at (0: none)."""
    return p.stationary_window / a.noise_period if a.noise_period > 0.0 else 0.0


@njit
def steady_spread(p, a):
    """The spread the detector's steady test allows: stationary_acc_spread, or, for a sensor
    noisier than that at its still start, what its own noise passes in 99.9 % of windows (a
    window's spread over 3(n − 1) degrees of freedom scatters by 1/√(6n) of it)."""
    n = window_samples(p, a)
    if a.noise <= 0.0 or n < 2.0:
        return p.stationary_acc_spread
    return py_max(p.stationary_acc_spread, a.noise * (1.0 + SPREAD_Z / math.sqrt(6.0 * n)))


@njit
def judge_noise(p, a):
    """a.window_bound, the value noise alone takes a detector window's mean beyond in 1
    window of 1,000 (|mean|² of n samples: σ²/(3n) times χ² with 3 degrees of freedom), and
    a.noisy: that is beyond stationary_acc_threshold. Returns a.noisy."""
    n = window_samples(p, a)
    a.window_bound = a.noise * math.sqrt(MEAN_SHIFT_CHI2 / (3.0 * n)) if n > 0.0 else 0.0
    a.noisy = a.window_bound > p.stationary_acc_threshold
    return a.noisy


@njit
def finish_alignment(s, t):
    """At rest (verified): mean accel gives tilt, |a| − g the offset.
    Moving: see the module docstring."""
    a, p, lev = s.align, s.params, s.levelling
    n = a.n
    nm = a.n_mag
    acc = (a.sum_acc[0] / n, a.sum_acc[1] / n, a.sum_acc[2] / n)
    a.acc_spread = math.sqrt(py_max(a.sum_acc2 / n - (acc[0] * acc[0] + acc[1] * acc[1]
                                                      + acc[2] * acc[2]), 0.0))
    a.rate_rms = math.sqrt(a.sum_gyro2 / (n - 1)) if n > 1 else 0.0
    # A sensor noisier than stationary_acc_spread (set for the x-IMU) is still if the mean did
    # not move between the halves beyond what its own spread allows (white noise: each
    # axis's difference of means has variance σ²(1/n₁ + 1/n₂), σ² ≈ spread²/3); motion
    # moves it.
    n1 = a.half_n
    n2 = n - n1
    a.mean_shift = math.inf
    if n1 >= 2.0 and n2 >= 2.0:
        d2 = 0.0
        for i in range(3):
            d = a.half_sum_acc[i] / n1 - (a.sum_acc[i] - a.half_sum_acc[i]) / n2
            d2 += d * d
        bound = MEAN_SHIFT_CHI2 * a.acc_spread * a.acc_spread / 3.0 * (1.0 / n1 + 1.0 / n2)
        a.mean_shift = math.sqrt(d2 / bound) if bound > 0.0 else (0.0 if d2 == 0.0 else math.inf)
    at_rest = n < 2 or (a.rate_rms <= p.stationary_gyro_threshold
                        and (a.acc_spread <= p.stationary_acc_spread or a.mean_shift <= 1.0))
    a.active = False
    a.until = -math.inf
    a.noisy_now = False
    if at_rest and n >= 2:
        a.noise = a.acc_spread
        a.noise_period = py_max(t - a.t_aligned, 1e-9) / (n - 1)
        s.detector.spread_limit = steady_spread(p, a)
        if judge_noise(p, a):
            a.noisy_now = True
            s.stats.noisy_alignments += 1
            s.out.events |= EV_LOG_ALIGNMENT
    m = s.motion
    m.velocity_known = at_rest
    m.last_rest_t = t
    if not at_rest:
        # moving: keep the attitude the accelerometer and gyro gave; wait for a rest
        s.stats.alignments_unverified += 1
        s.out.events |= EV_LOG_ALIGNMENT
        a.q[:] = s.filter.q
        a.has_q = True
        if lev.active:
            levelling.realign(lev)
        m.stationary = False
        stationary.reset(s.detector, s.buffers, False)
        return
    mean_mag = nm != 0.0 and p.use_magnetometer
    mx = my = mz = 0.0
    if mean_mag:
        mx, my, mz = a.sum_mag[0] / nm, a.sum_mag[1] / nm, a.sum_mag[2] / nm
        mean_mag = rejection.plausible(mx, my, mz)
    if lev.active:
        cx = acc[0] - lev.bias[0]
        cy = acc[1] - lev.bias[1]
        cz = acc[2] - lev.bias[2]
    else:
        cx, cy, cz = acc
    filter_reset(s.filter, initial_attitude(cx, cy, cz, mean_mag, mx, my, mz))
    if mean_mag:
        rejection.set_reference(s.gate, p, s.filter.q, mx, my, mz)
    a.q[:] = s.filter.q
    a.has_q = True
    if lev.active:
        levelling.realign(lev)
    duration = py_max(t - a.t_aligned, 1e-9)
    r = s.rest
    r.acc[0] = acc[0]
    r.acc[1] = acc[1]
    r.acc[2] = acc[2]
    r.has_acc = True
    r.weight = duration
    r.norm = math.sqrt(acc[0] * acc[0] + acc[1] * acc[1] + acc[2] * acc[2])
    update_offset(s)


@njit
def trust_stationary_sample(s, dt, gx, gy, gz, ax, ay, az, rate2):
    """A stationary sample one window old: the at-rest mean, levelling (the gyro bias is
    rest_bias.py's, from true rests only)."""
    p, r = s.params, s.rest
    if rate2 > s.thresholds.turning:     # zero velocity while turning in place: not a rest
        return
    w = py_min(r.weight + dt, p.acc_offset_time_constant)
    r.weight = w
    k = dt / w
    if not r.has_acc:
        r0, r1, r2 = ax, ay, az
        r.has_acc = True
    else:
        r0 = r.acc[0] + k * (ax - r.acc[0])
        r1 = r.acc[1] + k * (ay - r.acc[1])
        r2 = r.acc[2] + k * (az - r.acc[2])
    r.acc[0] = r0
    r.acc[1] = r1
    r.acc[2] = r2
    r.norm = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    g = p.g
    # (as for the at-rest correction without it: not when |at-rest mean| is far from g)
    if s.levelling.active and abs(r.norm - g) <= p.accel_rejection * g:
        q = s.filter.q
        levelling.add_rest_sample(s.levelling, p, dt, ax, ay, az, q[0], q[1], q[2], q[3])


@njit
def trust_pending(s, pending, t, window):
    """Stationary samples now one window old leave PENDING and are trusted."""
    b = s.buffers
    while b.count[PENDING] > 0 and pending[b.head[PENDING], 0] <= t - window:
        o = pop(pending, b, PENDING)
        trust_stationary_sample(s, pending[o, 1], pending[o, 2], pending[o, 3], pending[o, 4],
                                pending[o, 5], pending[o, 6], pending[o, 7], pending[o, 8])


@njit
def zero_rate_update(s, held, t, dt, wx, wy, wz):
    """Returns the rate to integrate (see the module docstring)."""
    b, buf, th = s.bias, s.buffers, s.thresholds
    # the window statistic lags by a sample: the current rate must be small too
    quiet = (s.detector.gyro_stat <= th.quiet and t >= s.align.until
             and wx * wx + wy * wy + wz * wz <= th.quiet_rate2)
    if quiet:
        b.rate_quiet_time += dt
    else:
        b.rate_quiet_time = 0.0
    if quiet and b.rate_quiet_time >= GYRO_QUIET_S:
        r = push(held, buf, HELD_RATE)
        held[r, 0] = t
        held[r, 1] = wx * dt
        held[r, 2] = wy * dt
        held[r, 3] = wz * dt
        window = s.params.stationary_window
        while buf.count[HELD_RATE] > 0 and held[buf.head[HELD_RATE], 0] <= t - window:
            pop(held, buf, HELD_RATE)
        s.stats.zero_rate_samples += 1
        return 0.0, 0.0, 0.0
    n = buf.count[HELD_RATE]
    if n > 0:
        rx = 0.0
        ry = 0.0
        rz = 0.0
        for k in range(n):
            rx += held[row(held, buf, HELD_RATE, k), 1]
        for k in range(n):
            ry += held[row(held, buf, HELD_RATE, k), 2]
        for k in range(n):
            rz += held[row(held, buf, HELD_RATE, k), 3]
        clear(buf, HELD_RATE)
        c = q_from_rotvec(rx, ry, rz)
        q = s.filter.q
        m = q_mul(q[0], q[1], q[2], q[3], c[0], c[1], c[2], c[3])
        set_q(s.filter, q_normalize(m[0], m[1], m[2], m[3]))
    return wx, wy, wz


@njit
def relevel_after_turn(s, win, lookback, t):
    """Returns (applied, mx, my, mz): the shift of the offset, one window after a turn."""
    b, buf = s.bias, s.buffers
    if s.detector.gyro_stat > s.thresholds.turning:
        b.relevel_at = t + s.params.stationary_window
        b.has_relevel_at = True
        return False, 0.0, 0.0, 0.0
    if not b.has_relevel_at or t < b.relevel_at:
        return False, 0.0, 0.0, 0.0
    b.has_relevel_at = False
    # (vqf re-levels itself through a turn: the window's mean is then mostly the motion's)
    if not s.params.acc_offset_estimation or s.params.filter_type == VQF:
        return False, 0.0, 0.0, 0.0
    mx, my, mz = stationary.window_mean(s.detector, buf)
    o = b.acc_offset
    o[0] = o[0] + mx
    o[1] = o[1] + my
    o[2] = o[2] + mz
    stationary.shift(s.detector, buf, win, mx, my, mz)
    # the samples held back for a late motion onset carry the same leak
    for k in range(buf.count[LOOKBACK]):
        j = row(lookback, buf, LOOKBACK, k)
        lookback[j, 2] = lookback[j, 2] - mx
        lookback[j, 3] = lookback[j, 3] - my
        lookback[j, 4] = lookback[j, 4] - mz
    s.stats.relevels += 1
    return True, mx, my, mz
