"""The per-sample step, composing the concerns; and the kernel's entry points.

Per sample, in ENU (frames.py converts the outputs): input checks (non-finite samples
rejected; time not advancing or a long gap re-aligns; a gap integrated with the nominal
period), alignment (rest.py), orientation (orientation.py; the accelerometer trusted only when
stationary or by moving_accel_weight; levelling.py at rest), linear acceleration R·a − g·ẑ −
offset, the stationary detector with the speed test (stationary.py), conditioning
(lowpass.py), position (integration.py; drift.py when a motion ends).

Entry points (Python calls only these): configure, start_state, update_one, run_rows. A step
stops and returns GROW (a buffer is full) or RETUNE (the low-pass needs a design for
lowpass.retune_rate) before it changes anything, and Python calls it again.
"""
from __future__ import annotations

import math

import numpy as np

from imu_position.fusion.kernel import buffers as bf
from imu_position.fusion.kernel import (drift, highpass, levelling, lowpass, rejection, rest,
                                        rest_bias)
from imu_position.fusion.kernel import stationary as detector
from imu_position.fusion.kernel.buffers import (HELD_RATE, HISTORY, LOOKBACK,
                                                PENDING, PULSE_HISTORY, SEGMENT, WINDOW)
from imu_position.fusion.kernel.choices import CRUISE, FOOT, HIGHPASS, REPLAY, VQF
from imu_position.fusion.kernel.drift import finish_motion
from imu_position.fusion.kernel.frames import orientation_to_frame, vector_to_frame
from imu_position.fusion.kernel.integration import (clear_segment,
                                                    end_pulse, hold, hold_back, integrate,
                                                    lookback_time, replay_lookback,
                                                    start_pulse)
from imu_position.fusion.kernel.jit import njit, py_max, py_min, py_pow
from imu_position.fusion.kernel.orientation import filter_update, set_q, weight_for
from imu_position.fusion.kernel.quaternion import q_rotate
from imu_position.fusion.kernel.rest_bias import beyond

# Orientation uncertainty model (documented in docs/estimator.md).
TILT_STD_FLOOR = math.radians(1.3)       # unobservable accelerometer bias: ~1.2-1.4 deg
YAW_STD_MAG = math.radians(5.0)
TILT_STD_MIN = math.radians(0.2)         # accelerometer cross-axis errors stay unobserved
YAW_STD_START = math.radians(0.5)
YAW_DRIFT_RATE = math.radians(0.01)      # rad/s residual gyro bias after estimation
TILT_VAR_FLOOR = TILT_STD_FLOOR ** 2
TILT_VAR_MIN = TILT_STD_MIN ** 2
TURN_ACCEL_WEIGHT = 0.5                  # tilt correction weight while turning with |a| = rest
TURN_ACCEL_TOLERANCE = 0.01              # ... within 1 % of the at-rest magnitude
UNVERIFIED_ACCEL_TIME_CONSTANT = 2.0     # s, tilt correction in motion until a first rest
STARTED_SPEED = 0.03                     # m/s gained in pulses: a motion, not a tilt error
CRUISE_SPEED = 0.05                      # m/s gained in pulses and kept when a rest begins ...
RESTS_AT_SPEED_TO_SAY = 3                # ... this many times: a cruise read as rests (say so)
STRIDE_RATE = 2.0                        # rad/s rms over the window: a foot's swing turns faster
STRIDE_S = (0.3, 3.0)                    # s: a swing, or two when a stance was missed
STANCE_MAX_S = 1.0                       # s: a stance is shorter ...
STANCE_MIN_S = 0.1                       # ... and longer than this (a flicker mid-swing)
STRIDES_TO_SAY = 8                       # strides in a row (at most the ring's 8) ...
STRIDE_CV = 0.15                         # ... at a steady cadence: a foot-mounted walk (say foot)

# status of a step (update_one returns status + 8 * events + 65536 * stationary)
OK, REJECTED, GROW, RETUNE, EVENT = range(5)
CODE_EVENTS = 8
CODE_STATIONARY = 65536
EVENT_MASK = CODE_STATIONARY // CODE_EVENTS - 1
# event bits of a step: log lines for Python (drift.EV_CORRECTION = 8: a correction)
EV_LOG_NONFINITE, EV_LOG_DT, EV_LOG_GAP, EV_LOG_RANGE = 1, 2, 4, 16
# EV_LOG_PROFILE: a profile fits the motion better (rests_at_speed: rail; walks_seen: foot)
EV_LOG_NO_REST, EV_LOG_FAR, EV_LOG_PROFILE, EV_LOG_TIMED_OUT = 512, 1024, 2048, 4096
EV_LOG = (EV_LOG_NONFINITE | EV_LOG_DT | EV_LOG_GAP | EV_LOG_RANGE | rest.EV_LOG_ALIGNMENT
          | rejection.EV_LOG_MAG | drift.EV_LOG_UNCORRECTED | rejection.EV_LOG_ACCEL
          | EV_LOG_NO_REST | EV_LOG_FAR | EV_LOG_PROFILE | EV_LOG_TIMED_OUT)

# update()'s Estimate, one block (output frame): orientation, covariance (3 x 3, row-major),
# angular velocity (sensor), linear acceleration, position, velocity, the sum of the
# correction jumps (odom = position - that: continuous, REP 105)
EST_Q, EST_COV, EST_W, EST_A, EST_POS, EST_VEL, EST_JUMPS, EST_SIZE = (0, 4, 13, 16, 19, 22, 25,
                                                                       28)
ROW_SIZE = 14      # run_rows: position, q, velocity, linear acceleration, stationary 0/1

INPUT_FIELDS = [
    ('t_prev', np.float64),
    ('dt_nominal', np.float64),      # EMA of the sample period (0: none yet)
    ('dt', np.float64),              # of the last sample, for a log line
]
OPTIONAL_STATS = (
    # counted only when they happen (PositionPipeline.stats lists them once non-zero)
    'zero_rate_samples', 'relevels', 'pulses_undone', 'pulses_on_rail', 'rejected_out_of_range',
    'accel_rejected', 'accel_recoveries', 'mag_rejected', 'mag_recoveries', 'alignments_unverified', 'corrections_skipped',
    'levelled_strides', 'rests_at_speed', 'cruises_timed_out', 'walks_seen', 'rests_fused',
    'rests_refused',
    'rests_beyond_limit', 'noisy_alignments')
STATS_FIELDS = [(name, np.int64) for name in (
    'samples', 'accepted', 'rejected_nonfinite', 'rejected_mag_nonfinite', 'dt_resets', 'gaps',
    'realigns', 'corrections', 'stationary_periods') + OPTIONAL_STATS]
OUT_FIELDS = [
    ('events', np.int64),            # EV_* bits of the last step
    ('correction_n', np.int64),      # EV_CORRECTION: rows of the corrected segment
    ('jump', np.float64, 3),         # EV_CORRECTION: how far the live position jumped (ENU)
    ('jumps', np.float64, 3),        # their sum since the start (ENU)
    ('said_no_rest', np.bool_),      # EV_LOG_NO_REST / EV_LOG_FAR asked for in this spell
    ('said_far', np.bool_),
    ('t', np.float64),
    ('a', np.float64, 3),            # published linear acceleration (ENU)
    ('estimate', np.float64, EST_SIZE),
    ('last_row', np.float64, ROW_SIZE),   # run_rows: what a rejected sample repeats
]


@njit
def configure(state, old_params, initial):
    """s.params was just replaced (old_params[0]: the previous set): carry the state over."""
    s = state[0]
    p, old = s.params, old_params[0]
    f = s.filter
    if initial or f.kind != REPLAY:
        if not initial and p.filter_type != old.filter_type:
            f.integral[:] = 0.0          # another filter: the attitude kept
        # vqf: the attitude engine (fusion/attitude.py) gives each sample's orientation
        f.kind = REPLAY if p.filter_type == VQF else p.filter_type
    lev = s.levelling                    # kept across resets; fresh when switched on again
    if not p.accel_bias_estimation:
        lev.active = False
    elif initial or not lev.active:
        levelling.init(lev, p)
        lev.active = True
    elif p.accel_bias_prior != old.accel_bias_prior:
        levelling.new_prior(lev, p)
    if initial:
        s.bias.var = rest_bias.BIAS_SIGMA_INIT * rest_bias.BIAS_SIGMA_INIT
    th = s.thresholds
    th.turning = py_pow(p.stationary_gyro_threshold, 2.0)
    quiet_rate = py_min(p.stationary_gyro_threshold, rest.GYRO_QUIET_RATE)
    th.quiet = quiet_rate * quiet_rate
    th.quiet_rate2 = 25.0 * quiet_rate * quiet_rate
    th.accel_gate = p.deadband if p.deadband > 0.0 else p.stationary_acc_threshold
    s.detector.spread_limit = rest.steady_spread(p, s.align)
    rest.judge_noise(p, s.align)


@njit
def start_state(state):
    """Fresh motion state, re-aligning on the next sample; biases, the nominal period, the
    levelling filter, stats and the history are kept."""
    s = state[0]
    b, m = s.buffers, s.motion
    s.align.aligned = False
    m.pos[:] = 0.0
    m.vel[:] = 0.0
    m.stationary = True
    detector.reset(s.detector, b, True)
    lowpass.reset(s.lowpass)
    for k in (PENDING, LOOKBACK, HELD_RATE):
        bf.clear(b, k)
    r = s.rest
    r.has_acc = False
    r.weight = 0.0
    r.has_q = False
    r.norm = 0.0
    clear_segment(m, b)
    m.integrating = False
    s.align.t_aligned = 0.0
    s.align.until = -math.inf
    s.align.active = False
    m.last_accel_t = -math.inf
    m.was_accelerating = False
    m.speed_before = 0.0
    m.pulse_vel[:] = 0.0
    s.pulse.active = False
    m.turned_at = -math.inf
    s.bias.has_relevel_at = False
    m.rail[:, :] = 0.0
    m.rail_count = 0
    s.bias.rate_quiet_time = 0.0
    s.levelling.has_step = False
    s.align.has_q = False
    rejection.reset(s.gate)
    highpass.reset(s.highpass)
    m.velocity_known = False
    m.unknown_quiet_time = 0.0
    m.accelerated = False
    m.last_rest_t = 0.0
    m.motion_t0 = 0.0
    m.peak_rate2 = 0.0
    m.rest_t0 = 0.0
    m.stride_before = False
    m.stride_run = 0
    m.in_spell = False
    m.in_stance = False
    s.out.jumps[:] = 0.0
    s.out.said_no_rest = False
    s.out.said_far = False


@njit
def growth_needed(b):
    """The buffer a step could overflow, or -1 (b: the BUFFERS record)."""
    for k in (WINDOW, PENDING, LOOKBACK, HELD_RATE):
        if bf.full(b, k):
            return k
    for k in (SEGMENT, PULSE_HISTORY):      # bounded: beyond segment_max they stop recording
        if bf.full(b, k) and b.capacity[k] < b.segment_max:
            return k
    if bf.full(b, HISTORY) and (b.history_max < 0 or b.capacity[HISTORY] < b.history_max):
        return HISTORY
    return -1


@njit
def retune_needed(s, t):
    """Before the step: whether the low-pass needs a design for this sample's rate (into
    lowpass.retune_rate; the first Δt forces one)."""
    lp, inp = s.lowpass, s.input
    dt = t - inp.t_prev
    if not dt > 0.0:
        return False
    if inp.dt_nominal == 0.0:
        lp.retune_rate = 1.0 / dt
        lp.retune_force = True
        return True
    if not dt > s.params.gap_factor * inp.dt_nominal and lp.n_sections > 0:
        rate = 1.0 / (inp.dt_nominal + 0.01 * (dt - inp.dt_nominal))
        if lowpass.needs_design(lp, rate):
            lp.retune_rate = rate
            lp.retune_force = False
            return True
    return False


@njit
def step(s, win, pending, lookback, held, hist, seg, dph, t, gx, gy, gz, ax, ay,
         az, mag_state, mx, my, mz):
    """One sample. mag_state: 0 none, 1 a reading, 2 a rejected (non-finite) reading.
    Returns a status; the outputs in s.out, events in s.out.events."""
    status = admit(s, t, gx, gy, gz, ax, ay, az, mag_state)
    if status != OK:
        return status
    p = s.params
    # the kernel's own filters learn the gyro bias at true rests (vqf: attitude.py does); they
    # take the magnetometer themselves
    if p.filter_type != VQF and \
            rest_bias.prepare(s.rest_bias, p, t, gx, gy, gz, ax, ay, az, False, False, 0.0, 0.0,
                              0.0) & rest_bias.READY:
        rest_bias.fuse_into_kernel(s, t)
    has_mag = mag_state == 1
    p, m = s.params, s.motion
    use_mag = has_mag and p.use_magnetometer
    handled, dt = time_step(s, hist, t, gx, gy, gz, ax, ay, az, has_mag, mx, my, mz)
    if handled:
        return OK
    bias = s.bias.gyro
    if s.align.active:       # assumed at rest: average, then attitude, bias and offset
        rest.accumulate_alignment(s.align, t, gx, gy, gz, ax, ay, az, has_mag, mx, my, mz)
        if t >= s.align.until:
            rest.finish_alignment(s, t)
        else:
            filter_update(s.filter, p, gx - bias[0], gy - bias[1], gz - bias[2], ax, ay, az,
                          use_mag and rejection.plausible(mx, my, mz), mx, my, mz, dt, 1.0, 1.0)
        output(s, hist, t, gx - bias[0], gy - bias[1], gz - bias[2])
        return OK
    wx = gx - bias[0]
    wy = gy - bias[1]
    wz = gz - bias[2]
    was_stationary = m.stationary
    q = orient(s, held, t, dt, wx, wy, wz, ax, ay, az, use_mag, mx, my, mz)
    # linear acceleration (ENU)
    fx, fy, fz = q_rotate(q[0], q[1], q[2], q[3], ax, ay, az)
    if p.acc_offset_estimation:
        o = s.bias.acc_offset
        o0, o1, o2 = o[0], o[1], o[2]
    else:
        o0 = o1 = o2 = 0.0
    cx, cy, cz = fx - o0, fy - o1, fz - p.g - o2
    still, cx, cy, cz, speed, accelerating = detect_motion(s, win, lookback, t, dt, cx, cy, cz,
                                                           wx, wy, wz, o0, o1, o2 + p.g,
                                                           math.sqrt(ax * ax + ay * ay + az * az))
    ap0, ap1, ap2, ai0, ai1, ai2 = condition(s, cx, cy, cz)
    # the position: the high-pass chain, or integrated (ZUPT at the rests)
    position = p.motion_model != HIGHPASS
    if still:
        m.last_rest_t = t
        if position and not was_stationary:
            rest_at_speed(s, speed)
        at_rest(s, pending, lookback, seg, hist, dph, t, dt, gx, gy, gz, ax, ay, az, ai0, ai1,
                ai2, was_stationary, position)
        if not m.velocity_known:
            # after an alignment in motion: a quiet spell may be a cruise; the first stop
            # after a motion is a rest (drift.py corrects the spell before it)
            if not m.accelerated:
                m.unknown_quiet_time += dt
            elif not was_stationary:
                m.velocity_known = True
    else:
        if (m.unknown_quiet_time > 0.0
                and speed > py_max(2.0 * p.zupt_velocity_threshold, STARTED_SPEED)):
            m.accelerated = True         # (after a quiet spell, which measured tilt and offset)
        in_motion(s, lookback, seg, dph, t, dt, gx, gy, gz, ai0, ai1, ai2,
                  was_stationary, speed, accelerating, position)
    if p.motion_model == HIGHPASS:
        highpass.track(s.highpass, m, ai0, ai1, ai2, dt)
    m.stationary = still
    walk_signature(s, t, still)
    health(s, t, still)
    out = s.out.a
    out[0] = ap0
    out[1] = ap1
    out[2] = ap2
    output(s, hist, t, wx, wy, wz)
    return OK


@njit
def admit(s, t, gx, gy, gz, ax, ay, az, mag_state):
    """First what needs Python, before anything changes (GROW, RETUNE); then the sample is
    counted, and REJECTED when not finite."""
    out, st = s.out, s.stats
    out.events = 0
    finite = math.isfinite(t + gx + gy + gz + ax + ay + az)
    if finite:
        k = growth_needed(s.buffers)
        if k >= 0:
            s.buffers.grow = k
            return GROW
        if s.align.aligned and not s.lowpass.retune_done and retune_needed(s, t):
            return RETUNE
    s.lowpass.retune_done = False
    st.samples += 1
    if not finite:
        st.rejected_nonfinite += 1
        if st.rejected_nonfinite == 1 or st.rejected_nonfinite % 1000 == 0:
            out.events |= EV_LOG_NONFINITE
        out.t = t
        return REJECTED
    p = s.params
    if beyond(gx, gy, gz, p.gyro_range) or beyond(ax, ay, az, p.accel_range):
        # a reading no sensor of this range can give (a corrupt packet): never integrated
        st.rejected_out_of_range += 1
        if st.rejected_out_of_range == 1 or st.rejected_out_of_range % 1000 == 0:
            out.events |= EV_LOG_RANGE
        out.t = t
        return REJECTED
    if mag_state == 2:
        st.rejected_mag_nonfinite += 1
    st.accepted += 1
    return OK


@njit
def time_step(s, hist, t, gx, gy, gz, ax, ay, az, has_mag, mx, my, mz):
    """(handled, Δt): the sample's step, the nominal one over a gap; handled when the sample
    (re-)aligned instead (the first one, time not advancing, a gap beyond realign_gap)."""
    p, inp, st, out = s.params, s.input, s.stats, s.out
    out.t = t
    out.a[:] = 0.0
    if not s.align.aligned:
        rest.align(s, ax, ay, az, has_mag, mx, my, mz, t)
        output(s, hist, t, gx, gy, gz)
        return True, 0.0
    dt = t - inp.t_prev
    inp.dt = dt
    if dt <= 0.0:
        st.dt_resets += 1
        out.events |= EV_LOG_DT
        rest.realign(s, ax, ay, az, has_mag, mx, my, mz, t)
        output(s, hist, t, gx, gy, gz)
        return True, 0.0
    if inp.dt_nominal == 0.0:
        inp.dt_nominal = dt        # (the low-pass was designed by Python: RETUNE)
    elif dt > p.gap_factor * inp.dt_nominal:
        st.gaps += 1
        out.events |= EV_LOG_GAP
        if dt > p.realign_gap:
            rest.realign(s, ax, ay, az, has_mag, mx, my, mz, t)
            output(s, hist, t, gx, gy, gz)
            return True, 0.0
        dt = inp.dt_nominal
    else:
        inp.dt_nominal += 0.01 * (dt - inp.dt_nominal)
    inp.t_prev = t
    return False, dt


@njit
def orient(s, held, t, dt, wx, wy, wz, ax, ay, az, use_mag, mx, my, mz):
    """The filter's update with the accelerometer as far as it is trusted (at rest: the at-rest
    mean or the levelling filter's update; moving: moving_accel_weight, and the gated
    correction of rejection.py), the magnetometer where it agrees with its reference, the
    zero-rate update; returns the attitude."""
    p, lev, m = s.params, s.levelling, s.motion
    stationary_now = m.stationary
    if s.filter.kind == REPLAY:          # a given orientation: nothing here corrects it
        if use_mag:                      # (the attitude engine is fed the plausible ones)
            rejection.implausible(s.gate, s.stats, s.out, mx, my, mz)
        q = filter_update(s.filter, p, wx, wy, wz, ax, ay, az, False, mx, my, mz, dt, 0.0, 0.0)
        if stationary_now and not s.detector.turning_zv:
            rest.update_offset(s)
        return q
    g = p.g
    have_tilt = False
    tx = ty = tz = 0.0
    if stationary_now:
        if s.rest.has_acc:                # at-rest mean, samples ≥ one window old
            have_tilt = True
            tx, ty, tz = s.rest.acc[0], s.rest.acc[1], s.rest.acc[2]
        # (with the levelling filter the at-rest correction is its update)
        weight = 1.0 if have_tilt and not lev.active else 0.0
    else:
        weight = p.moving_accel_weight
        rest_norm = s.rest.norm
        if (not lev.active and TURN_ACCEL_WEIGHT > weight
                and s.detector.gyro_stat > s.thresholds.turning and rest_norm > 0.0):
            # Turning on the spot (a gantry): |a| equal to its at-rest value means no linear
            # acceleration, so the accelerometer can hold the tilt against gyro scale errors.
            # (Not with the levelling filter: it needs the attitude carried across a turn by
            # the gyro alone, which makes the bias observable.)
            na = math.sqrt(ax * ax + ay * ay + az * az)
            if abs(na - rest_norm) < TURN_ACCEL_TOLERANCE * rest_norm:
                weight = TURN_ACCEL_WEIGHT
    if not have_tilt:
        if lev.active:
            tx, ty, tz = ax - lev.bias[0], ay - lev.bias[1], az - lev.bias[2]
        else:
            tx, ty, tz = ax, ay, az
    if weight > 0.0:
        na = math.sqrt(tx * tx + ty * ty + tz * tz)
        if abs(na - g) > p.accel_rejection * g:
            weight = 0.0
    tau = p.moving_accel_time_constant
    if tau <= 0.0 and not m.velocity_known:
        tau = UNVERIFIED_ACCEL_TIME_CONSTANT
    if not stationary_now and tau > 0.0 and \
            rejection.accel_usable(s.gate, p, s.stats, s.out, s.filter.q, tx, ty, tz, t):
        weight = py_max(weight, weight_for(s.filter, p, dt, tau))
    if use_mag:
        use_mag = rejection.mag_usable(s.gate, p, s.stats, s.out, s.filter.q, mx, my, mz, t)
    if p.zero_rate_update:
        iwx, iwy, iwz = rest.zero_rate_update(s, held, t, dt, wx, wy, wz)
    else:
        iwx, iwy, iwz = wx, wy, wz
    mag_weight = 1.0
    if use_mag and p.mag_time_constant > 0.0:
        mag_weight = weight_for(s.filter, p, dt, p.mag_time_constant)
    q = filter_update(s.filter, p, iwx, iwy, iwz, tx, ty, tz, use_mag, mx, my, mz, dt, weight,
                      mag_weight)
    if lev.active:
        if lev.has_step:                  # the levelling update of the last sample
            q = levelling.apply_step(lev, s.align, p.use_magnetometer, q[0], q[1], q[2], q[3])
            set_q(s.filter, q)
            lev.has_step = False
        elif not stationary_now:
            levelling.moving(lev, dt, q[0], q[1], q[2], q[3], iwx, iwy, iwz)
    if stationary_now:
        rest.update_offset(s)
    return q


@njit
def detect_motion(s, win, lookback, t, dt, cx, cy, cz, wx, wy, wz, ux, uy, uz, na):
    """The detector with the speed test (the velocity gained in pulses: between them a cruise
    adds only drift, which must not hide a stop), then the re-levelling after a turn. Returns
    (stationary, the linear acceleration (re-levelled), the speed, accelerating)."""
    p, m = s.params, s.motion
    pv = m.pulse_vel
    speed = math.sqrt(pv[0] * pv[0] + pv[1] * pv[1] + pv[2] * pv[2])
    may_stop = True
    v_thr = p.zupt_velocity_threshold
    if p.zupt and v_thr > 0.0 and m.velocity_known:
        # a stop removes most of the highest speed this motion reached
        may_stop = speed <= v_thr or (m.speed_before > v_thr and
                                      speed <= p.zupt_speed_ratio * m.speed_before)
    # before a first rest neither the tilt nor the offset is known: a steady spell is a rest
    steady_after = p.stationary_timeout if m.velocity_known else p.stationary_min_duration
    # (|a| at rest once averaged over a window: a few samples of a vibrating rest are not it)
    rest_norm = s.rest.norm if s.rest.weight >= p.stationary_window else 0.0
    still = detector.update(s.detector, p, s.buffers, win, t, dt, cx, cy, cz, wx, wy, wz,
                            may_stop, ux, uy, uz, rest_norm, steady_after,
                            na, p.filter_type == VQF and p.zupt_turning_mag_threshold > 0.0)
    if not still:
        applied, rl0, rl1, rl2 = rest.relevel_after_turn(s, win, lookback, t)
        if applied:
            cx, cy, cz = cx - rl0, cy - rl1, cz - rl2
    # "Accelerating": the window-mean |linear acceleration| above the deadband (the paper's
    # deadband where the noise is averaged down, not on single noisy samples)
    accelerating = s.detector.acc_stat > s.thresholds.accel_gate
    if speed > m.speed_before:
        m.speed_before = speed           # the peak pulse speed of this motion
    m.was_accelerating = accelerating
    return still, cx, cy, cz, speed, accelerating


@njit
def condition(s, cx, cy, cz):
    """(published, integrated) acceleration: the paper's per-sample, per-axis deadband (free
    model), the low-pass; integrated is the low-passed one only with integrate_filtered."""
    p = s.params
    if p.motion_model == CRUISE:
        dx, dy, dz = cx, cy, cz
    else:
        db = p.deadband
        dx = lowpass.deadband(cx, db)
        dy = lowpass.deadband(cy, db)
        dz = lowpass.deadband(cz, db)
    ap0, ap1, ap2 = lowpass.step(s.lowpass, dx, dy, dz)
    if p.integrate_filtered:
        return ap0, ap1, ap2, ap0, ap1, ap2
    return ap0, ap1, ap2, dx, dy, dz


@njit
def at_rest(s, pending, lookback, seg, hist, dph, t, dt, gx, gy, gz, ax, ay, az, ai0, ai1, ai2,
            was_stationary, position):
    """A stationary sample: samples one window old are trusted (rest.py); with `position`, a
    motion that just ended is corrected and the velocity is zero (zupt) or integrated."""
    p, m, b = s.params, s.motion, s.buffers
    window = p.stationary_window
    if position and not was_stationary:
        finish_motion(s, seg, hist)
    r = bf.push(pending, b, PENDING)
    pending[r, 0] = t
    pending[r, 1] = dt
    pending[r, 2] = gx
    pending[r, 3] = gy
    pending[r, 4] = gz
    pending[r, 5] = ax
    pending[r, 6] = ay
    pending[r, 7] = az
    pending[r, 8] = s.detector.gyro_stat
    rest.trust_pending(s, pending, t, window)
    if not position:
        return
    if p.zupt:
        m.vel[:] = 0.0
        m.pulse_vel[:] = 0.0
        hold_back(m, b, lookback, t, dt, ai0, ai1, ai2, window)
    else:
        integrate(s, seg, dph, ai0, ai1, ai2, dt, t)


@njit
def in_motion(s, lookback, seg, dph, t, dt, gx, gy, gz, ai0, ai1, ai2,
              was_stationary, speed, accelerating, position):
    """A moving sample: with `position`, integrated, or with the cruise model held between
    pulses."""
    p, m, b = s.params, s.motion, s.buffers
    window = p.stationary_window
    if was_stationary:
        bf.clear(b, PENDING)               # may hold the onset of this motion
        fq = s.filter.q
        if s.levelling.active:
            levelling.end_rest(s.levelling, fq[0], fq[1], fq[2], fq[3])
        s.rest.q[:] = fq
        s.rest.has_q = True
        m.seg_t0 = t - lookback_time(b, lookback)
        m.seg_z0 = m.pos[2]
        m.last_accel_t = t
        if m.speed_before > speed:
            m.speed_before = speed
    elif accelerating:
        m.last_accel_t = t
    if not position:
        return
    in_pulse = t - m.last_accel_t < window
    # only pulses without rotation count for the stop test: while the sensor turns the
    # accelerometer bias (absorbed into tilt at rest) leaks and looks like acceleration
    turning = s.detector.gyro_stat > s.thresholds.turning
    if turning:
        m.turned_at = t
        m.seg_turned = True
    pv = m.pulse_vel
    if in_pulse and t - m.turned_at >= window:
        pv[0] = pv[0] + ai0 * dt
        pv[1] = pv[1] + ai1 * dt
        pv[2] = pv[2] + ai2 * dt
    settling = s.bias.has_relevel_at      # a turn just ended: offset not re-levelled
    cruise = p.motion_model == CRUISE
    if cruise and (not in_pulse or turning or settling):
        # between pulses a linear unit cruises: hold the velocity (a gantry turns on the spot
        # or at constant velocity; while it turns, and until the offset is re-levelled after
        # the turn, the accelerometer shows mostly its own bias moving)
        if s.pulse.active:
            end_pulse(s, seg, dph)
        hold(s, seg, dt, t)
        hold_back(m, b, lookback, t, dt, ai0, ai1, ai2, window)
    else:
        if not m.integrating:
            if cruise:
                start_pulse(s)
            replay_lookback(s, lookback)
        integrate(s, seg, dph, ai0, ai1, ai2, dt, t)


@njit
def rest_at_speed(s, speed):
    """A rest begins: if the speed gained in the motion's pulses is still there (above
    CRUISE_SPEED and above zupt_speed_ratio of its peak: no deceleration was seen), it was
    probably a constant-speed cruise, which reads exactly like a rest, and its velocity is lost.
    Counted; after RESTS_AT_SPEED_TO_SAY of them logged once. With the speed test on
    (zupt_velocity_threshold, the rail profile) such a rest is refused, so one that begins at
    speed was declared by stationary_timeout: a cruise longer than it, or a stop whose
    deceleration was not seen; counted (cruises_timed_out) and logged at the first. The foot
    profile takes every stance for a rest by design (its thresholds let a stance begin while
    the foot still slows down)."""
    p, m, st = s.params, s.motion, s.stats
    if not m.velocity_known:
        return
    if p.zupt_velocity_threshold > 0.0:
        if p.zupt and speed > p.zupt_velocity_threshold and \
                speed > p.zupt_speed_ratio * m.speed_before:
            st.cruises_timed_out += 1
            if st.cruises_timed_out == 1:
                s.out.events |= EV_LOG_TIMED_OUT
        return
    if p.motion_profile == FOOT:
        return
    if speed > CRUISE_SPEED and speed > p.zupt_speed_ratio * m.speed_before:
        if s.detector.turning_zv:        # (turning by hand, the pulses' speed is mostly the
            return                       # attitude's error: no telling a vehicle from it)
        if m.seg_turned:                 # a carriage's cruise does not turn: a motion that
            return                       # turned (a foot's stride) is no sign of a rail
        st.rests_at_speed += 1
        if st.rests_at_speed == RESTS_AT_SPEED_TO_SAY:
            s.out.events |= EV_LOG_PROFILE


@njit
def walk_signature(s, t, still):
    """Strides: a motion of STRIDE_S that turned faster than STRIDE_RATE (a foot pitches tens
    of degrees at push-off and heel strike), then a stance shorter than STANCE_MAX_S. After
    STRIDES_TO_SAY without the foot profile, with no pause (a stance of STANCE_MAX_S or more)
    and no slow motion between them, at a steady cadence (their periods within STRIDE_CV of
    their mean: a hand's fast turns are not regular), counted (walks_seen) and said once.

    A stance is a spell of STANCE_MIN_S or more that is a rest or passes the detector's
    steady test (rate quiet, accelerometer steady, |a| at rest). The rest test reads the
    world-frame acceleration, so the tilt a swing leaves (a degree is 0.17 m/s²) can hide a
    stance; the steady test does not depend on the attitude. A shorter spell is a flicker
    mid-swing (zero velocity by the magnitude test while turning). A motion of several
    strides (a stance missed even so) neither counts nor breaks the run. A carriage does not
    turn."""
    p, m, st = s.params, s.motion, s.stats
    if p.motion_profile == FOOT:
        return
    d = s.detector
    was_stance = m.in_stance
    if still or d.steady:
        if not m.in_spell:
            m.in_spell = True
            m.rest_t0 = t
        stance = was_stance or t - m.rest_t0 >= STANCE_MIN_S
    else:
        m.in_spell = False
        stance = False
    m.in_stance = stance
    if not stance:
        if was_stance:                      # a stance ended: was it after a stride?
            if t - m.rest_t0 >= STANCE_MAX_S:
                m.stride_run = 0            # a pause, not a stance
            elif m.stride_before:
                periods = m.stride_periods
                periods[m.stride_run % STRIDES_TO_SAY] = t - m.motion_t0
                m.stride_run += 1
                if m.stride_run >= STRIDES_TO_SAY and st.walks_seen == 0:
                    mean = 0.0
                    for k in range(STRIDES_TO_SAY):
                        mean += periods[k]
                    mean /= STRIDES_TO_SAY
                    var = 0.0
                    for k in range(STRIDES_TO_SAY):
                        var += (periods[k] - mean) * (periods[k] - mean)
                    if math.sqrt(var / STRIDES_TO_SAY) <= STRIDE_CV * mean:
                        st.walks_seen += 1
                        s.out.events |= EV_LOG_PROFILE
            m.motion_t0 = t
            m.peak_rate2 = 0.0
        if d.gyro_stat > m.peak_rate2:
            m.peak_rate2 = d.gyro_stat
    elif not was_stance:                    # a stance began (at rest_t0)
        fast = m.peak_rate2 >= STRIDE_RATE * STRIDE_RATE
        if not fast:
            m.stride_run = 0                # a motion that did not turn like a foot
        # a longer one is strides whose stances were missed: neither counted nor a reset
        m.stride_before = fast and STRIDE_S[0] <= m.rest_t0 - m.motion_t0 <= STRIDE_S[1]


@njit
def health(s, t, still):
    """A log line when a spell without a rest grows beyond max_time_without_rest, or the
    position beyond max_plausible_distance (once each spell)."""
    p, m, out = s.params, s.motion, s.out
    if still:
        out.said_no_rest = False
    elif (p.max_time_without_rest > 0.0 and not out.said_no_rest
          and t - m.last_rest_t > p.max_time_without_rest):
        out.said_no_rest = True
        out.events |= EV_LOG_NO_REST
    far = p.max_plausible_distance > 0.0 and (m.pos[0] * m.pos[0] + m.pos[1] * m.pos[1]
                                              + m.pos[2] * m.pos[2]
                                              > p.max_plausible_distance * p.max_plausible_distance)
    if far and not out.said_far:
        out.events |= EV_LOG_FAR
    out.said_far = far


@njit
def output(s, hist, t, wx, wy, wz):
    """The history row (ENU) and the estimate block in the output frame."""
    b, m, e = s.buffers, s.motion, s.out.estimate
    if b.history_max != 0:
        if b.count[HISTORY] >= hist.shape[0]:      # bounded and full: drop the oldest
            bf.pop(hist, b, HISTORY)
        r = bf.push(hist, b, HISTORY)
        hist[r, 0] = t
        hist[r, 1] = m.pos[0]
        hist[r, 2] = m.pos[1]
        hist[r, 3] = m.pos[2]
    frame = s.params.world_frame
    q = s.filter.q
    e[EST_Q], e[EST_Q + 1], e[EST_Q + 2], e[EST_Q + 3] = orientation_to_frame(
        frame, q[0], q[1], q[2], q[3])
    e[EST_W] = wx
    e[EST_W + 1] = wy
    e[EST_W + 2] = wz
    a = s.out.a
    e[EST_A], e[EST_A + 1], e[EST_A + 2] = vector_to_frame(frame, a[0], a[1], a[2])
    e[EST_POS], e[EST_POS + 1], e[EST_POS + 2] = vector_to_frame(frame, m.pos[0], m.pos[1],
                                                                 m.pos[2])
    e[EST_VEL], e[EST_VEL + 1], e[EST_VEL + 2] = vector_to_frame(frame, m.vel[0], m.vel[1],
                                                                 m.vel[2])
    j = s.out.jumps
    e[EST_JUMPS], e[EST_JUMPS + 1], e[EST_JUMPS + 2] = vector_to_frame(frame, j[0], j[1], j[2])


@njit
def covariance(s, t):
    """Orientation covariance (rad², roll, pitch, yaw about world axes) into the estimate:
    tilt from the levelling filter after the last rest (≈ the bias floor until turns have
    revealed the bias; at least TILT_STD_MIN), else TILT_STD_FLOOR; yaw a model."""
    if s.params.use_magnetometer:
        yaw_std = YAW_STD_MAG
    else:
        yaw_std = YAW_STD_START + YAW_DRIFT_RATE * py_max(t - s.align.t_aligned, 0.0)
    e = s.out.estimate
    e[EST_COV:EST_COV + 9] = 0.0
    e[EST_COV] = TILT_VAR_FLOOR
    e[EST_COV + 4] = TILT_VAR_FLOOR
    e[EST_COV + 8] = yaw_std * yaw_std
    lev = s.levelling
    if lev.active and not math.isnan(lev.tilt_var):
        v = py_max(lev.tilt_var, TILT_VAR_MIN)
        e[EST_COV] = v
        e[EST_COV + 4] = v


@njit
def update_one(state, B, t, gx, gy, gz, ax, ay, az, mag_state, mx, my, mz):
    """update(): the step, then the covariance of an estimate. Returns one int for Python:
    status + 8 * events + 256 * stationary (few arguments: the call's cost is most of it)."""
    s = state[0]
    b = s.buffers
    st = step(s, bf.block(B, b, WINDOW), bf.block(B, b, PENDING), bf.block(B, b, LOOKBACK),
              bf.block(B, b, HELD_RATE), bf.block(B, b, HISTORY),
              bf.block(B, b, SEGMENT), bf.block(B, b, PULSE_HISTORY), t, gx, gy, gz, ax, ay, az,
              mag_state, mx, my, mz)
    if st == OK:
        covariance(s, t)
    return st + CODE_EVENTS * s.out.events + CODE_STATIONARY * (1 if s.motion.stationary else 0)


@njit(nogil=True)        # the attitude of the next block is computed meanwhile (pipeline.py)
def run_rows(state, B, t, gyro, accel, mag, replay, start, stop, rows):
    """Samples start..stop-1 into rows (N, 14): position, q, velocity, linear acceleration
    (output frame), stationary 0/1; a rejected sample repeats the last row. replay (N, 4) or
    (0, 4): with the REPLAY filter, each sample's orientation. Returns (status, next index):
    OK at stop; GROW / RETUNE before sample i; EVENT after sample i-1 had a log line."""
    s = state[0]
    b = s.buffers
    last, e = s.out.last_row, s.out.estimate
    win, pending = bf.block(B, b, WINDOW), bf.block(B, b, PENDING)
    lookback = bf.block(B, b, LOOKBACK)
    held, hist = bf.block(B, b, HELD_RATE), bf.block(B, b, HISTORY)
    seg, dph = bf.block(B, b, SEGMENT), bf.block(B, b, PULSE_HISTORY)
    replaying = replay.shape[0] > 0
    for i in range(start, stop):
        if replaying:
            s.filter.q[:] = replay[i]
            s.filter.replayed_q[:] = replay[i]
        m0, m1, m2 = mag[i, 0], mag[i, 1], mag[i, 2]
        if math.isnan(m0) or math.isnan(m1) or math.isnan(m2):
            ms = 0
        elif math.isfinite(m0) and math.isfinite(m1) and math.isfinite(m2):
            ms = 1
        else:
            ms = 2
        st = step(s, win, pending, lookback, held, hist, seg, dph, t[i], gyro[i, 0],
                  gyro[i, 1], gyro[i, 2], accel[i, 0], accel[i, 1], accel[i, 2], ms, m0, m1, m2)
        if st == GROW or st == RETUNE:
            return st, i
        if st == OK:
            last[0:3] = e[EST_POS:EST_POS + 3]
            last[3:7] = e[EST_Q:EST_Q + 4]
            last[7:10] = e[EST_VEL:EST_VEL + 3]
            last[10:13] = e[EST_A:EST_A + 3]
            last[13] = 1.0 if s.motion.stationary else 0.0
        rows[i] = last
        if s.out.events & EV_LOG:
            return EVENT, i + 1
    return OK, stop
