"""Gyro bias from true rests, for the VQF attitude engine (fusion/attitude.py).

Orientation-free, in the sensor frame, so it runs before the attitude filter on a whole block
at batch speed and a sample at a time alike. A rest is what a still sensor shows:

* the gyro and the accelerometer stay at their low-passed values (time constant
  bias_rest_time / 3): the mean squared deviation, itself averaged over that time constant so
  that one noisy sample of a noisy accelerometer (the x-IMU's 12-17 mg) does not end a rest,
  below bias_rest_gyro_threshold² and bias_rest_accel_threshold²;
* gravity does not turn in the sensor frame: the low-passed accelerometer's direction stays
  within five times its own noise of its direction when the rest began. A slow rotation about a
  horizontal axis (a hand turning at 0.5 °/s) reads like a bias on the gyro but turns gravity;
  it ends the rest instead of being learnt as bias;
* for bias_rest_time;
* the gyro does not change while it holds: a bias is constant, a hand's slow motion is not.
  What is handed over is cut in SUBWINDOWS quarters of bias_rest_time; their means must agree
  within the samples' own scatter (a χ² test, CHANGE_CHI2 on each axis) or spread by less than
  REST_SIGMA_FLOOR, and so must their scatter (Bartlett's test, SCATTER_CHI2): a still
  sensor's noise is stationary, and a touch or the onset of a move raises it in a part of the
  window while the mean moves too little for the means to show it (BROAD trial 10: five to
  fifteen times the noise, the mean 0.04 °/s off). The longest leading part that passes, at
  least half, is kept (a move starts at the end); a window without one is motion (counted:
  rests_changing). A piece of less than two quarters (what is left when a rest ends, mostly
  the detector's lag behind the onset of a move) cannot show a constant rate and is not
  handed over. Only a perfectly steady turn about the vertical passes every test (6D cannot
  tell it from bias): the innovation test below is what is left for that one;
* before the first measurement is handed over the bias has only its prior (0.5 °/s), and one
  window of a slow hand-held turn looks like a rest: the first is handed over only when a
  second one, later, agrees with it (INNOVATION_SIGMAS of both, with the floor), and then both
  as one: the bias is constant, a hand's rate is not (kept back: rests_unconfirmed);
* the magnetometer, where the log has one (used by the attitude or not, calibrated or not),
  shows whether the rest is still about gravity too, the one axis the accelerometer cannot
  see (field_still): a first measurement shown still is learnt beyond gyro_bias_limit (an
  uncalibrated gyro), where otherwise only the limit tells a bias from a steady slow turn
  (the VQF engine; the kernel's own filters, whose profiles rest 0.3-0.5 s, far less than the
  field needs, pass no field).

While a rest holds, its gyro samples are summed per quarter (a sample further than four
standard deviations from the low-pass, the onset of a move, is left out); every bias_rest_time,
and when the rest ends, the sums are handed over as a measurement (mean and variance of the mean)
for the attitude engine to fuse with its own bias estimate, with an innovation test that a slow
turn about the vertical (which gravity cannot show) fails once the bias is known.
"""
from __future__ import annotations

import math

import numpy as np

from imu_position.fusion.kernel.jit import njit, py_max, py_min

REST_BIAS_FIELDS = [
    ('enabled', np.bool_),         # learn the bias at rests (set by the pipeline)
    ('n_fed', np.int64),           # samples the attitude engine took
    ('t_prev', np.float64),
    ('dt_nominal', np.float64),    # EMA of the sample period
    ('ts', np.float64),            # the engine's sample period (0: not yet known)
    ('started', np.bool_),
    ('g_lp', np.float64, 3),       # low-passed gyro (rad/s) and accelerometer (m/s²)
    ('a_lp', np.float64, 3),
    ('dev_g', np.float64),         # averaged squared deviation from the low-pass
    ('dev_a', np.float64),
    ('quietest_g', np.float64),    # the least dev_g seen with the accelerometer quiet, and
    ('quietest_a', np.float64),    # dev_a with the gyro quiet, once settled (0: none yet)
    ('n_lp', np.int64),            # samples in the low-passes (their warm-up: a running mean)
    ('resting', np.bool_),         # a rest candidate holds
    ('rest_time', np.float64),     # s since it began
    ('u0', np.float64, 3),         # gravity's direction (sensor frame) when it began
    ('sub_g', np.float64, 12),     # gyro samples not yet handed over: sums per quarter of
    ('sub_g2', np.float64, 12),    # the window (quarter·3 + axis), of squares, and counts
    ('sub_n', np.int64, 4),
    ('n', np.int64),
    ('since_handover', np.float64),
    ('rest_mean', np.float64, 3),  # the measurement handed over: mean (rad/s) ...
    ('rest_var', np.float64, 3),   # ... and its variance ((rad/s)²: of that mean, plus the floor)
    ('rest_span', np.float64),     # ... and the time its samples span (s)
    ('rests', np.int64),           # rests that lasted bias_rest_time
    ('turns', np.int64),           # rest candidates ended by gravity turning
    ('changing', np.int64),        # windows dropped: the gyro's rate changed (motion)
    ('confirmed', np.bool_),       # two measurements have agreed: hand them over as they come
    ('pending_mean', np.float64, 3),   # before that, the last one (rad/s) ...
    ('pending_var', np.float64, 3),    # ... and its variance (as rest_var) and span
    ('pending_span', np.float64),
    ('has_pending', np.bool_),
    ('unconfirmed', np.int64),     # measurements kept back because none agreed with them yet
    ('beyond_limit', np.float64),  # the least largest axis of those beyond gyro_bias_limit
    ('field_n', np.int64),         # field readings since the rest began: count, sums of
    ('field_t', np.float64, 2),    # the time (s since it began) and its square, of the reading,
    ('field_m', np.float64, 3),    # of its square and of its product with the time (a line
    ('field_m2', np.float64, 3),   # fitted over the rest: field_still)
    ('field_tm', np.float64, 3),
    ('rest_still', np.bool_),      # the field showed the measurement's rest still
    ('pending_still', np.bool_),   # ... and the one kept back's
    ('learnt_still', np.int64),    # first measurements learnt beyond the limit: shown still
    ('n_mag', np.int64),           # magnetometer readings fed
    ('mag_t_prev', np.float64),
    ('mag_dt', np.float64),        # EMA of the interval between readings (s)
    ('mag_ts', np.float64),        # the engine's magnetometer period (0: not yet known)
]

# prepare()'s code bits: what the attitude engine does with the sample
FED, ACC, HELD, START, NEW_TS, READY, MAG, MAG_TS = 1, 2, 4, 8, 16, 32, 64, 128
TS_TOLERANCE = 0.02                # the engine's period follows the measured one within 2 %
STEP_CLAMP = 1.5                   # a longer step counts as this many periods for the EMA: a
                                   # missed sample moves it by 0.5 %, a real rate change gets there
REST_SIGMA_FLOOR = math.radians(0.03)   # rad/s: what a rest cannot resolve (VQF's biasSigmaRest)
INNOVATION_SIGMAS = 3.0            # a rest mean further than this from the bias is motion
REFUSED, BEYOND_LIMIT = -1.0, -2.0     # fuse()'s answers when it does not fuse
BIAS_SIGMA_INIT = math.radians(0.5)     # rad/s before any rest (VQF's biasSigmaInit)
BIAS_DRIFT = math.radians(0.1) ** 2 / 100.0   # (rad/s)² a second: 0.1 °/s in 100 s (VQF's)
# (rad/s)²·s: VQF's design of a long rest (its biasRestW), where the bias uncertainty settles at
# REST_SIGMA_FLOOR against BIAS_DRIFT, so the bias is the gyro low-passed with a time constant
# of REST_SIGMA_FLOOR² / BIAS_DRIFT (9 s): a measurement spanning T s is weighted as if its
# variance were this / T larger (fuse)
SETTLED_VAR_SECONDS = REST_SIGMA_FLOOR ** 4 / BIAS_DRIFT
DIRECTION_SIGMAS = 5.0             # gravity may move by this many of its noise's sigmas
SAMPLE_SIGMAS = 4.0                # a gyro sample this far off the low-pass is not summed
MIN_SAMPLES = 16
SUBWINDOWS = 4                     # the constant-rate test's parts of a handed-over window
CHANGE_CHI2 = 25.0                 # χ² (3 degrees of freedom) above which the rate changed
SCATTER_CHI2 = (0.0, 10.83, 13.82, 16.27)   # Bartlett's statistic beyond which the quarters'
                                   # scatter differs: χ² 99.9 % at (parts - 1) degrees of freedom
FIELD_RESOLUTION = math.radians(0.1)   # rad/s: the turn about gravity the field must resolve
                                   # to show a rest still
FIELD_MIN_READINGS = 16            # readings in the rest to fit its line
FIELD_MIN_SCATTER = 1e-4           # of the field: less scatter is a stuck reading
FIELD_MIN_HORIZONTAL = 0.2         # the field's part across gravity, of its magnitude, to see
                                   # a turn about gravity


@njit
def beyond(x, y, z, limit):
    """Any axis beyond limit (a reading no sensor of that range gives; 0: no check)."""
    return limit > 0.0 and (abs(x) > limit or abs(y) > limit or abs(z) > limit)


@njit
def reset(r):
    """Forget the rest in progress (the bias itself is the engine's)."""
    r.started = False
    r.resting = False
    r.rest_time = 0.0
    r.n = 0
    r.since_handover = 0.0


@njit
def _end(r, verified):
    """The candidate ends: its samples not yet handed over become the measurement if it was a
    rest (a move that began in them is cut off by the constant-rate test)."""
    ready = verified and _measure(r)
    _clear_sums(r)
    r.resting = False
    r.rest_time = 0.0
    return ready


@njit
def _clear_sums(r):
    for j in range(SUBWINDOWS * 3):
        r.sub_g[j] = 0.0
        r.sub_g2[j] = 0.0
    for k in range(SUBWINDOWS):
        r.sub_n[k] = 0
    r.n = 0


@njit
def rate_changes(r, axis, parts, n):
    """Do the means of quarters 0..parts-1 (n samples) of one gyro axis differ by more than
    the samples' scatter allows (χ² of the between-quarter sum of squares over the
    within-quarter variance), and by more than REST_SIGMA_FLOOR (RMS)?"""
    total = 0.0
    for k in range(parts):
        total += r.sub_g[k * 3 + axis]
    mean = total / n
    between = 0.0
    within = 0.0
    filled = 0
    for k in range(parts):
        nk = float(r.sub_n[k])
        if nk > 0.0:
            mk = r.sub_g[k * 3 + axis] / nk
            between += nk * (mk - mean) * (mk - mean)
            within += r.sub_g2[k * 3 + axis] - nk * mk * mk
            filled += 1
    if filled < 2 or n - filled < 1.0:
        return False
    if between <= REST_SIGMA_FLOOR * REST_SIGMA_FLOOR * n:
        return False
    within /= n - filled
    return within <= 0.0 or between > CHANGE_CHI2 * within


@njit
def scatter_changes(r, axis, parts):
    """Does the scatter of quarters 0..parts-1 of one gyro axis (those with samples: the piece
    a rest's end leaves has its last ones empty) differ by more than their sampling allows
    (Bartlett's test), by more than REST_SIGMA_FLOOR (the excess's RMS)? A still sensor's
    noise is stationary; a touch, or the onset of a move, raises it in a part of the window
    while its mean may barely move."""
    pooled = 0.0
    dof = 0.0
    logs = 0.0
    inv = 0.0
    lo = 1e300
    hi = 0.0
    groups = 0
    for k in range(parts):
        nk = float(r.sub_n[k])
        if nk < 3.0:                   # an empty or nearly empty quarter (a rest's end piece)
            continue
        mk = r.sub_g[k * 3 + axis] / nk
        vk = (r.sub_g2[k * 3 + axis] - nk * mk * mk) / (nk - 1.0)
        if not vk > 0.0:
            return False
        groups += 1
        pooled += (nk - 1.0) * vk
        dof += nk - 1.0
        logs += (nk - 1.0) * math.log(vk)
        inv += 1.0 / (nk - 1.0)
        lo = py_min(lo, vk)
        hi = py_max(hi, vk)
    if groups < 2 or hi - lo <= REST_SIGMA_FLOOR * REST_SIGMA_FLOOR:
        return False
    pooled /= dof
    c = 1.0 + (inv - 1.0 / dof) / (3.0 * (groups - 1.0))
    return (dof * math.log(pooled) - logs) / c > SCATTER_CHI2[groups - 1]


@njit
def _clear_field(r):
    r.field_n = 0
    for i in range(2):
        r.field_t[i] = 0.0
    for i in range(3):
        r.field_m[i] = 0.0
        r.field_m2[i] = 0.0
        r.field_tm[i] = 0.0


@njit
def field_still(r):
    """Does the magnetometer show the rest so far still, about gravity too?

    Gravity not turning already shows the rate across gravity (the accelerometer test in
    step()); a rate w about gravity turns the field's part across gravity,
    dm/dt = -w (u × m), calibrated or not: a hard or soft iron moves the reading but does not
    make it turn. dm/dt is the slope of a line fitted to the readings since the rest began
    (a window alone is too short: BROAD's 0.7 µT noise on 13 µT across gravity resolves
    0.4 °/s in 1.5 s, 0.1 °/s in 3.4 s), its sigma from the residuals. Still: every axis's
    slope within three sigma of zero (with a hard iron the direction a turn moves the reading
    is not known), and that sigma at most FIELD_RESOLUTION as a rate about gravity, so the
    gyro's whole reading is bias. Not with too few readings, a field nearly along gravity, or
    readings without any scatter (a stuck magnetometer, or one reading repeated). A turn the
    field sees is not refused here: tried on the simulated slow hand-held turns with a magnetometer, refusing
    the first windows that turn (beyond three sigma and 0.2 °/s) mended one run of 24 and broke
    another (2.2 -> 6.5° heading RMS): a hand's 0.3 °/s is below what a short rest resolves, and
    which windows are left to confirm each other is then chance."""
    n = float(r.field_n)
    if r.field_n < FIELD_MIN_READINGS:
        return False
    tbar = r.field_t[0] / n
    stt = r.field_t[1] - n * tbar * tbar
    if not stt > 0.0:
        return False
    mean = np.zeros(3)
    slope = np.zeros(3)
    resid = np.zeros(3)
    for i in range(3):
        mean[i] = r.field_m[i] / n
        slope[i] = (r.field_tm[i] - n * tbar * mean[i]) / stt
        ss = r.field_m2[i] - n * mean[i] * mean[i] - slope[i] * slope[i] * stt
        resid[i] = py_max(ss, 0.0) / (n - 2.0)
    # the field's part across gravity: a turn w about gravity moves the reading by w times it
    u = r.u0
    h0 = u[1] * mean[2] - u[2] * mean[1]
    h1 = u[2] * mean[0] - u[0] * mean[2]
    h2 = u[0] * mean[1] - u[1] * mean[0]
    hh = h0 * h0 + h1 * h1 + h2 * h2
    mm = mean[0] * mean[0] + mean[1] * mean[1] + mean[2] * mean[2]
    if not hh > FIELD_MIN_HORIZONTAL * FIELD_MIN_HORIZONTAL * mm:
        return False
    # no scatter (below 1e-4 of the field, where any magnetometer's noise is 1e-3 or more and
    # rounding 1e-8) is a stuck or repeated reading, not a still sensor: it shows nothing
    floor = FIELD_MIN_SCATTER * FIELD_MIN_SCATTER * mm
    still = True
    worst = 0.0
    for i in range(3):
        if not resid[i] > floor:
            return False
        sigma_slope = math.sqrt(resid[i] / stt)
        worst = py_max(worst, sigma_slope)
        # every axis: a hard iron shifts the mean, so the slope's direction is not known
        if abs(slope[i]) > INNOVATION_SIGMAS * sigma_slope:
            still = False
    # resolution: the slope's sigma as a rate about gravity (the mean's part across gravity
    # stands for the Earth's: exact when calibrated)
    return still and worst / math.sqrt(hh) <= FIELD_RESOLUTION


@njit
def _measure(r):
    """The samples summed since the last handover become the measurement (True): the leading
    quarters over which the rate stays constant, at least two (otherwise motion: dropped,
    counted), unless fewer than two quarters or MIN_SAMPLES were summed."""
    r.since_handover = 0.0
    parts = SUBWINDOWS
    # the longest leading part over which the rate is constant (a move starts at the end)
    ok = False
    n = 0.0
    while parts >= 2 and not ok:
        count = 0
        filled = 0
        for k in range(parts):
            count += r.sub_n[k]
            if r.sub_n[k] > 0:
                filled += 1
        n = float(count)
        # a rate must be seen constant to count: less than two quarters cannot show it (the
        # end of a rest, mostly the detector's lag behind the onset of a move)
        if count < MIN_SAMPLES or filled < 2:
            break
        ok = True
        for i in range(3):
            if rate_changes(r, i, parts, n) or scatter_changes(r, i, parts):
                ok = False
        if not ok:
            if parts <= 2:
                r.changing += 1
                break
            parts -= 1
    if ok:
        r.rest_still = field_still(r)
        for i in range(3):
            s1 = 0.0
            s2 = 0.0
            for k in range(parts):
                s1 += r.sub_g[k * 3 + i]
                s2 += r.sub_g2[k * 3 + i]
            m = s1 / n
            v = py_min(s2 / n - m * m, 1.0)
            r.rest_mean[i] = m
            # the variance of the mean, and what a rest cannot resolve (each window's own)
            r.rest_var[i] = (v if v > 0.0 else 0.0) / n + REST_SIGMA_FLOOR * REST_SIGMA_FLOOR
        r.rest_span = n * r.ts
    _clear_sums(r)
    return ok and _confirmed(r)


@njit
def _confirmed(r):
    """The measurement in rest_mean may be handed over: two have agreed once (module
    docstring); otherwise it agrees with the one kept back, or it is kept back instead."""
    if r.confirmed:
        return True
    agree = r.has_pending
    for i in range(3):
        d = r.rest_mean[i] - r.pending_mean[i]
        if d * d > INNOVATION_SIGMAS * INNOVATION_SIGMAS * (r.rest_var[i] + r.pending_var[i]):
            agree = False
    if agree:                          # both, as one measurement with the weight of two
        r.confirmed = True
        r.rest_still = r.rest_still or r.pending_still   # the same bias, once shown still
        for i in range(3):
            w1 = 1.0 / r.pending_var[i]
            w2 = 1.0 / r.rest_var[i]
            r.rest_mean[i] = (w1 * r.pending_mean[i] + w2 * r.rest_mean[i]) / (w1 + w2)
            r.rest_var[i] = 1.0 / (w1 + w2)
        r.rest_span += r.pending_span
        return True
    for i in range(3):
        r.pending_mean[i] = r.rest_mean[i]
        r.pending_var[i] = r.rest_var[i]
    r.pending_span = r.rest_span
    r.pending_still = r.rest_still
    r.has_pending = True
    r.unconfirmed += 1
    return False


@njit
def _begin(r, na):
    r.resting = True
    r.rest_time = 0.0
    r.n = 0
    r.since_handover = 0.0
    for i in range(3):
        r.u0[i] = r.a_lp[i] / na
    _clear_sums(r)
    _clear_field(r)


@njit
def step(r, rest_time, gyro_threshold, accel_threshold, dt, gx, gy, gz, ax, ay, az,
         field, mx, my, mz):
    """One sample (Δt dt > 0); field: it brings a plausible magnetometer reading (mx, my, mz,
    any unit). Returns True when a measurement is ready in r.rest_mean, r.rest_var (and the
    field's word in r.rest_still)."""
    if not r.started:
        r.started = True
        r.g_lp[0], r.g_lp[1], r.g_lp[2] = gx, gy, gz
        r.a_lp[0], r.a_lp[1], r.a_lp[2] = ax, ay, az
        r.dev_g = 0.0
        r.dev_a = 0.0
        r.n_lp = 1
        return False
    # a running mean until the time constant is reached: the first sample's noise must not
    # look like gravity turning for a time constant
    r.n_lp += 1
    k = py_max(dt / (rest_time / 3.0 + dt), 1.0 / r.n_lp)
    dgx, dgy, dgz = gx - r.g_lp[0], gy - r.g_lp[1], gz - r.g_lp[2]
    dax, day, daz = ax - r.a_lp[0], ay - r.a_lp[1], az - r.a_lp[2]
    r.g_lp[0] += k * dgx
    r.g_lp[1] += k * dgy
    r.g_lp[2] += k * dgz
    r.a_lp[0] += k * dax
    r.a_lp[1] += k * day
    r.a_lp[2] += k * daz
    r.dev_g += k * (dgx * dgx + dgy * dgy + dgz * dgz - r.dev_g)
    r.dev_a += k * (dax * dax + day * day + daz * daz - r.dev_a)
    gyro_quiet = r.dev_g <= gyro_threshold * gyro_threshold
    accel_quiet = r.dev_a <= accel_threshold * accel_threshold
    if r.n_lp * dt >= rest_time:            # settled (three time constants): how still can it
        if gyro_quiet and (r.quietest_a == 0.0 or r.dev_a < r.quietest_a):     # read?
            r.quietest_a = r.dev_a
        if accel_quiet and (r.quietest_g == 0.0 or r.dev_g < r.quietest_g):
            r.quietest_g = r.dev_g
    quiet = gyro_quiet and accel_quiet
    na = math.sqrt(r.a_lp[0] * r.a_lp[0] + r.a_lp[1] * r.a_lp[1] + r.a_lp[2] * r.a_lp[2])
    ready = False
    if not quiet or na == 0.0:
        if r.resting:
            ready = _end(r, r.rest_time >= rest_time)
        return ready
    if not r.resting:
        _begin(r, na)
        return False
    # gravity's direction against the rest's first: the low-pass's own noise is about
    # sqrt(k·σ²) per axis with σ² = dev_a / 3 (both ends noisy: × √2 of each)
    c = (r.a_lp[0] * r.u0[0] + r.a_lp[1] * r.u0[1] + r.a_lp[2] * r.u0[2]) / na
    s2 = 2.0 * (1.0 - py_min(c, 1.0))                       # ≈ angle²
    noise = DIRECTION_SIGMAS * math.sqrt(k * r.dev_a / 3.0) / na
    if s2 > noise * noise:
        ready = _end(r, r.rest_time >= rest_time)
        r.turns += 1
        _begin(r, na)                  # it may come to rest at the new attitude
        return ready
    r.rest_time += dt
    r.since_handover += dt
    limit = SAMPLE_SIGMAS * SAMPLE_SIGMAS * r.dev_g / 3.0
    if dgx * dgx <= limit and dgy * dgy <= limit and dgz * dgz <= limit:
        part = py_min(int(SUBWINDOWS * r.since_handover / rest_time), SUBWINDOWS - 1)
        j = part * 3
        r.sub_g[j] += gx
        r.sub_g[j + 1] += gy
        r.sub_g[j + 2] += gz
        r.sub_g2[j] += gx * gx
        r.sub_g2[j + 1] += gy * gy
        r.sub_g2[j + 2] += gz * gz
        r.sub_n[part] += 1
        r.n += 1
    if field:                          # the sums of field_still's line
        tr = r.rest_time
        r.field_n += 1
        r.field_t[0] += tr
        r.field_t[1] += tr * tr
        reading = (mx, my, mz)
        for i in range(3):
            r.field_m[i] += reading[i]
            r.field_m2[i] += reading[i] * reading[i]
            r.field_tm[i] += tr * reading[i]
    if r.rest_time >= rest_time:
        if r.rest_time - dt < rest_time:
            r.rests += 1
        if r.since_handover >= rest_time and r.n >= MIN_SAMPLES:
            return _measure(r)
    return False


@njit
def fuse(bias, var, mean, mean_var, span, test_var, learnt, limit, still):
    """A rest's gyro mean (with its variance per axis, REST_SIGMA_FLOOR² included) into a bias
    estimate (bias (3,), variance var on each axis): the Kalman update, or not (returns the
    reason). Once a rest has been learnt (learnt) it is refused (REFUSED) when it is more than
    INNOVATION_SIGMAS off the bias on an axis (against test_var + mean_var): a slow turn, or a
    real change. The first (already confirmed by two rests) is learnt when every axis is within
    limit (gyro_bias_limit), when the field showed the sensor still (still: gravity and the
    field did not turn, so the whole reading is bias), or when it passes that test against the
    estimate VQF made in motion; otherwise BEYOND_LIMIT. The prior's sigma (0.5 °/s) alone
    would refuse any gyro more than 1.5 °/s off for good.

    span > 0 (s, the time the measurement's samples span): VQF's gain for a rest. The
    measurement counts as if its variance were SETTLED_VAR_SECONDS / span larger, so that a
    long rest averages its gyro over about 18 s, not over its last few windows; the first
    measurement, which has only the prior (a bound) before it, replaces it. That variance is
    VQF's design, not how far the bias can be off, so the test takes test_var (the caller's:
    the bias's variance as the measurements' own variances give it). span 0 (the kernel's own
    filters): the plain update, test_var = var. Returns the new variance."""
    within = True
    agrees = True
    for i in range(3):
        if abs(mean[i]) > limit:
            within = False
        d = mean[i] - bias[i]
        if d * d > INNOVATION_SIGMAS * INNOVATION_SIGMAS * (test_var + mean_var[i]):
            agrees = False
    if learnt and not agrees:
        return REFUSED
    if not (learnt or within or still or agrees):
        return BEYOND_LIMIT
    settle = SETTLED_VAR_SECONDS / span if span > 0.0 else 0.0
    new_var = 0.0
    for i in range(3):
        r = mean_var[i] + settle
        if span > 0.0 and not learnt:
            bias[i] = mean[i]
            new_var = py_max(new_var, r)
        else:
            k = var / (var + r)
            bias[i] = bias[i] + k * (mean[i] - bias[i])
            new_var = py_max(new_var, var * r / (var + r))
    return new_var


@njit
def fuse_into_kernel(s, t):
    """The kernel's own filters (not vqf): the measurement after a READY into s.bias, whose
    variance grows by BIAS_DRIFT a second between rests."""
    b, r = s.bias, s.rest_bias
    var = b.var + BIAS_DRIFT * py_max(t - b.t_fused, 0.0)
    new_var = fuse(b.gyro, var, r.rest_mean, r.rest_var, 0.0, var, s.stats.rests_fused > 0,
                   s.params.gyro_bias_limit, r.rest_still)
    if new_var < 0.0:
        count_refusal(s.stats, r, new_var)
        return
    b.var = new_var
    b.t_fused = t
    s.stats.rests_fused += 1


@njit
def remember_beyond(r, mean):
    """r.beyond_limit: the least of the measurements' largest axes (a bias reads in every still
    spell; a steady turn about the vertical, which passes the tests too, adds to it)."""
    m = py_max(abs(mean[0]), py_max(abs(mean[1]), abs(mean[2])))
    if r.beyond_limit == 0.0 or m < r.beyond_limit:
        r.beyond_limit = m


@njit
def count_refusal(stats, r, code):
    """A measurement fuse() refused (code): counted, and one beyond the limit remembered."""
    if code == BEYOND_LIMIT:
        stats.rests_beyond_limit += 1
        remember_beyond(r, r.rest_mean)
    else:
        stats.rests_refused += 1


@njit
def fuse_entry(bias, var, mean, mean_var, span, test_var, learnt, limit, still):
    """fuse() for the VQF engine's bias (fusion/attitude.py): an entry point."""
    return fuse(bias, var, mean, mean_var, span, test_var, learnt, limit, still)


@njit
def prepare_one(state, t, gx, gy, gz, ax, ay, az, mag_fresh, field, mx, my, mz):
    """prepare() of one sample (update()'s entry point)."""
    s = state[0]
    return prepare(s.rest_bias, s.params, t, gx, gy, gz, ax, ay, az, mag_fresh, field, mx, my,
                   mz)


@njit
def prepare(r, p, t, gx, gy, gz, ax, ay, az, mag_fresh, field, mx, my, mz):
    """What the attitude engine does with one sample (a code of the bits above): a non-finite
    sample or a gyro beyond gyro_range is not fed (FED unset); an accelerometer beyond
    accel_range is left out (ACC unset). The first fed sample is HELD until the second gives
    the sample period (START); the period then follows the measured one (NEW_TS); READY when a
    rest's gyro measurement is in r.rest_mean, r.rest_var after this sample. mag_fresh: the
    sample brings a magnetometer reading to use (MAG); the magnetometer's own period follows
    the measured interval between readings (MAG_TS when it moved, or is first known). field:
    the sample brings a plausible reading (mx, my, mz), used or not, for the rest detector's
    field_still. p: the parameters record."""
    if not math.isfinite(t + gx + gy + gz + ax + ay + az) or beyond(gx, gy, gz, p.gyro_range):
        return 0
    code = FED
    acc_ok = not beyond(ax, ay, az, p.accel_range)
    if acc_ok:
        code |= ACC
    r.n_fed += 1
    if mag_fresh:                      # the held first sample's reading is fed with it
        code |= MAG
    if r.n_fed == 1:
        r.t_prev = t
        if mag_fresh:
            code |= magnetometer_period(r, p, t)
        return code | HELD
    dt = t - r.t_prev
    if r.ts == 0.0:
        if not dt > 0.0:               # no period yet: this one is held instead
            r.n_fed = 1
            r.t_prev = t
            if mag_fresh:
                code |= magnetometer_period(r, p, t)
            return code | HELD
        r.ts = dt
        r.dt_nominal = dt
        code |= START
    elif dt > 0.0 and dt <= p.gap_factor * r.dt_nominal:
        r.dt_nominal += 0.01 * (py_min(dt, STEP_CLAMP * r.dt_nominal) - r.dt_nominal)
        if abs(r.dt_nominal - r.ts) > TS_TOLERANCE * r.ts:
            r.ts = r.dt_nominal
            code |= NEW_TS
    r.t_prev = t
    if mag_fresh:
        code |= magnetometer_period(r, p, t)
    if r.enabled:
        if acc_ok:
            ready = step(r, p.bias_rest_time, p.bias_rest_gyro_threshold,
                         p.bias_rest_accel_threshold, r.ts, gx, gy, gz, ax, ay, az, field, mx,
                         my, mz)
        else:                          # a saturated accelerometer: not a rest
            ready = r.resting and _end(r, r.rest_time >= p.bias_rest_time)
        if ready:
            code |= READY
    return code


@njit
def magnetometer_period(r, p, t):
    """A reading at t: the interval's EMA as prepare() keeps the sample period's (a missed
    reading counts as STEP_CLAMP intervals, a gap not at all). Returns MAG_TS when the engine's
    magnetometer period moves by more than TS_TOLERANCE, or is first known (second reading)."""
    r.n_mag += 1
    dt = t - r.mag_t_prev
    r.mag_t_prev = t
    if r.n_mag == 1 or not dt > 0.0:
        return 0
    if r.mag_ts == 0.0:
        r.mag_dt = dt
        r.mag_ts = dt
        return MAG_TS
    if dt <= p.gap_factor * r.mag_dt:
        r.mag_dt += 0.01 * (py_min(dt, STEP_CLAMP * r.mag_dt) - r.mag_dt)
        if abs(r.mag_dt - r.mag_ts) > TS_TOLERANCE * r.mag_ts:
            r.mag_ts = r.mag_dt
            return MAG_TS
    return 0


@njit
def prepare_rows(state, t, gyro, accel, mag_fresh, field, mag, start, stop, out_code,
                 out_mean, out_var, out_span, out_still, out_ts, out_mag_ts):
    """prepare() over samples start..stop-1 into out_code, and each READY row's measurement
    (out_mean, out_var, out_span, out_still: the field showed it still) and each row's engine
    periods (out_ts, out_mag_ts). An entry point (the kernel's state record in [0])."""
    r, p = state[0].rest_bias, state[0].params
    for i in range(start, stop):
        c = prepare(r, p, t[i], gyro[i, 0], gyro[i, 1], gyro[i, 2], accel[i, 0], accel[i, 1],
                    accel[i, 2], mag_fresh[i], field[i], mag[i, 0], mag[i, 1], mag[i, 2])
        out_code[i] = c
        out_ts[i] = r.ts
        out_mag_ts[i] = r.mag_ts
        if c & READY:
            out_still[i] = r.rest_still
            out_span[i] = r.rest_span
            for j in range(3):
                out_mean[i, j] = r.rest_mean[j]
                out_var[i, j] = r.rest_var[j]
