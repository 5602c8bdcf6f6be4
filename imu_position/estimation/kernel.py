"""The compiled engine's per-sample step: pipeline.py's PositionPipeline._step in numba.

Every function here is `@njit(cache=True)` and works on explicit state arrays, so the
first process compiles (tens of seconds) and later ones load the machine code from
numba's cache. The code follows pipeline.py, orientation.py, accel_bias.py,
stationary.py, conditioning.py and drift.py operation for operation, in the same order,
so that both engines give the same numbers (numba without fastmath is IEEE arithmetic; the
few places where LLVM would rewrite a libm call that CPython makes, `x ** 0.5`, `x ** 2`
and `math.hypot`, call the same functions CPython calls: `py_pow`, `py_hypot`). Where the
Python code uses numpy's BLAS/LAPACK (the levelling filter's small matrices, the rail's
eigen-decomposition, initial_attitude's norms) this code calls numba's np.dot /
np.linalg, i.e. scipy's OpenBLAS: the same algorithms, equal to the last bit or within a
few ulps (they are equal on every case tested).

Any change to the Python engine's numbers must be made here too: test_estimation_compiled.py
compares the engines sample for sample and fails otherwise; kernel.py's copy of the Python
modules' constants is checked when it is imported.

State layout (CompiledPositionPipeline in compiled_pipeline.py allocates it):
  F   float64 vector: parameters (P_* slots), filter, pipeline, detector, levelling and
      low-pass state and the outputs of the last step (named slot constants below);
      None-able Python attributes have a has-flag in I, levelling.tilt_var None is NaN.
  I   int64 vector: integer parameters (flags), counters (the stats), ring-buffer heads
      and counts, event bits of the last step.
  B   float64 (rows, 8): every buffer below, each a block of rows (offset and capacity in
      I[I_BUF_OFF + id], I[I_BUF_CAP + id]; the kernel works on views of it).
  ring buffers (FIFO: head and count in I, capacity = rows):
      DB  detector window (t, ax, ay, az, |w|^2)       PB pending stationary samples (8)
      LB  look-back (t, dt, ax, ay, az)                GB gyro samples for bias-in-motion
      ZB  zero-rate-update held rotation (t, rx, ry, rz)
      HB  history (t, x, y, z), bounded to I[I_HIST_MAX] rows (-1 = unbounded)
  linear buffers: SEG segment (t, dt, tau, x, y, z), DPH pulse dp history (x, y, z).
  A step never overflows a buffer: when one is full it returns ST_GROW before touching
  any state, Python doubles it and calls again. The low-pass design (scipy) also stays in
  Python: when the nominal rate calls for a redesign the step returns ST_RETUNE first.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, types


# ---- libm calls that LLVM must not rewrite (CPython calls them as they are) ---------------
# LLVM turns pow(x, 0.5) into sqrt and pow(x, 2) into x*x; glibc's pow is not always equal
# to those. powf64 is glibc's alias of pow that LLVM does not recognise.
_powf64 = types.ExternalFunction('powf64', types.float64(types.float64, types.float64))


@njit(cache=True)
def py_pow(x, y):
    """x ** y for floats, as CPython computes it (libm pow)."""
    return _powf64(x, y)


@njit(cache=True)
def _split(x):
    t = x * 134217729.0          # Veltkamp: 2**27 + 1
    hi = t - (t - x)
    return hi, x - hi


@njit(cache=True)
def _dl_mul(x, y):
    xh, xl = _split(x)
    yh, yl = _split(y)
    p = xh * yh
    q = xh * yl + xl * yh
    z = p + q
    return z, p - z + q + xl * yl


@njit(cache=True)
def py_hypot(a, b):
    """math.hypot(a, b) as CPython 3.11 computes it (its own vector_norm, not libm's)."""
    a = abs(a)
    b = abs(b)
    if math.isinf(a) or math.isinf(b):
        return math.inf
    if math.isnan(a) or math.isnan(b):
        return math.nan
    mx = a if a > b else b
    if mx == 0.0:
        return mx
    factor = 1.0
    _, e = math.frexp(mx)
    if e < -1023:                 # deep subnormal: CPython rescales by DBL_MIN first
        factor = 2.2250738585072014e-308
        a /= factor
        b /= factor
        mx /= factor
        _, e = math.frexp(mx)
    scale = math.ldexp(1.0, -e)
    csum = 1.0
    frac1 = 0.0
    frac2 = 0.0
    for x in (a, b):
        x *= scale
        ph, pl = _dl_mul(x, x)
        s = csum + ph
        frac2 += (csum - s) + ph
        csum = s
        frac1 += pl
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    ph, pl = _dl_mul(-h, h)
    s = csum + ph
    frac2 += (csum - s) + ph
    csum = s
    frac1 += pl
    x = csum - 1.0 + (frac1 + frac2)
    h += x / (2.0 * h)
    if factor != 1.0:
        return factor * (h / scale)
    return h / scale


@njit(cache=True)
def py_min(a, b):
    """Python's min(a, b) (the first unless the second is smaller; NaN as Python)."""
    return b if b < a else a


@njit(cache=True)
def py_max(a, b):
    return b if b > a else a


# ---- quaternions (quaternion.py) ------------------------------------------------------------
@njit(cache=True)
def q_mul(pw, px, py, pz, qw, qx, qy, qz):
    return (pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw)


@njit(cache=True)
def q_normalize(w, x, y, z):
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n == 0.0:
        return (1.0, 0.0, 0.0, 0.0)
    if w < 0.0:
        n = -n
    return (w / n, x / n, y / n, z / n)


@njit(cache=True)
def q_rotate(w, x, y, z, vx, vy, vz):
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (vx + w * tx + (y * tz - z * ty),
            vy + w * ty + (z * tx - x * tz),
            vz + w * tz + (x * ty - y * tx))


@njit(cache=True)
def q_rotate_inverse(w, x, y, z, vx, vy, vz):
    return q_rotate(w, -x, -y, -z, vx, vy, vz)


@njit(cache=True)
def q_from_rotvec(rx, ry, rz):
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle < 1e-12:
        return q_normalize(1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz)
    s = math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), rx * s, ry * s, rz * s)


@njit(cache=True)
def q_integrate(qw, qx, qy, qz, wx, wy, wz, dt):
    h = 0.5 * dt
    return q_normalize(qw - h * (qx * wx + qy * wy + qz * wz),
                       qx + h * (qw * wx + qy * wz - qz * wy),
                       qy + h * (qw * wy - qx * wz + qz * wx),
                       qz + h * (qw * wz + qx * wy - qy * wx))


@njit(cache=True)
def q_from_matrix(m):
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = ((m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s)
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = ((m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s)
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = ((m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s)
    return q_normalize(q[0], q[1], q[2], q[3])


@njit(cache=True)
def q_to_matrix(qw, qx, qy, qz):
    w, x, y, z = q_normalize(qw, qx, qy, qz)
    m = np.empty((3, 3))
    m[0, 0] = 1 - 2 * (y * y + z * z)
    m[0, 1] = 2 * (x * y - w * z)
    m[0, 2] = 2 * (x * z + w * y)
    m[1, 0] = 2 * (x * y + w * z)
    m[1, 1] = 1 - 2 * (x * x + z * z)
    m[1, 2] = 2 * (y * z - w * x)
    m[2, 0] = 2 * (x * z - w * y)
    m[2, 1] = 2 * (y * z + w * x)
    m[2, 2] = 1 - 2 * (x * x + y * y)
    return m


@njit(cache=True)
def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


@njit(cache=True)
def initial_attitude(ax, ay, az, has_mag, mx, my, mz):
    """orientation.initial_attitude (numpy's norm is sqrt(dot): the same here)."""
    a = np.array([ax, ay, az])
    na = math.sqrt(np.dot(a, a))
    if not math.isfinite(na) or na < 1e-6:
        return (1.0, 0.0, 0.0, 0.0)
    up = a / na
    rows = np.empty((3, 3))
    done = False
    if has_mag:
        m = np.array([mx, my, mz])
        north = m - np.dot(m, up) * up
        nn = math.sqrt(np.dot(north, north))
        if math.isfinite(nn) and nn > 1e-3 * py_max(math.sqrt(np.dot(m, m)), 1e-30):
            north /= nn
            rows[0] = _cross(north, up)
            rows[1] = north
            rows[2] = up
            done = True
    if not done:
        if abs(up[0]) > 0.99:
            ey = np.array([0.0, 1.0, 0.0])
            y_h = ey - np.dot(ey, up) * up
            y_h /= math.sqrt(np.dot(y_h, y_h))
            rows[0] = _cross(y_h, up)
            rows[1] = y_h
            rows[2] = up
        else:
            ex = np.array([1.0, 0.0, 0.0])
            x_h = ex - np.dot(ex, up) * up
            x_h /= math.sqrt(np.dot(x_h, x_h))
            rows[0] = x_h
            rows[1] = _cross(up, x_h)
            rows[2] = up
    return q_from_matrix(rows)


# ---- state layout -----------------------------------------------------------------------------
class _Slots:
    def __init__(self):
        self.n = 0

    def __call__(self, size=1):
        start = self.n
        self.n += size
        return start


_f = _Slots()
# parameters
P_ALPHA = _f(); P_TIME_CONSTANT = _f(); P_KP = _f(); P_KI = _f(); P_BETA = _f()
P_ACCEL_REJECTION = _f(); P_MOVING_WEIGHT = _f(); P_BIAS_PRIOR = _f(); P_MODEL_ERROR = _f()
P_GYRO_BIAS_TC = _f(); P_G = _f(); P_ACC_OFFSET_TC = _f(); P_ALIGNMENT_TIME = _f()
P_DEADBAND = _f(); P_WINDOW = _f(); P_ACC_THR = _f(); P_GYRO_THR = _f(); P_MIN_DURATION = _f()
P_ZUPT_V_THR = _f(); P_ZUPT_RATIO = _f(); P_REST_MEMORY_ANGLE = _f(); P_TIMEOUT = _f()
P_CRUISE_MIN_PULSE = _f(); P_GAP_FACTOR = _f(); P_REALIGN_GAP = _f()
D_TURNING_STAT = _f(); D_QUIET_STAT = _f(); D_QUIET_RATE2 = _f(); D_ACCEL_GATE = _f()
# orientation filter
S_Q = _f(4); S_INTEGRAL = _f(3)
# pipeline
S_T_PREV = _f(); S_POS = _f(3); S_VEL = _f(3); S_REST_ACC = _f(3); S_REST_WEIGHT = _f()
S_Q_REST = _f(4); S_REST_NORM = _f(); S_T_ALIGNED = _f(); S_ALIGNING_UNTIL = _f()
S_ALIGN_N = _f(); S_ALIGN_SA = _f(3); S_ALIGN_SG = _f(3); S_ALIGN_SM = _f(3); S_ALIGN_NM = _f()
S_LAST_ACCEL_T = _f(); S_SPEED_BEFORE = _f(); S_PULSE_VEL = _f(3)
S_PULSE_V0 = _f(3); S_PULSE_TAU0 = _f(); S_PULSE_T0 = _f(); S_PULSE_PEAK = _f(); S_PULSE_DP = _f(3)
S_GYRO_QUIET_TIME = _f(); S_TURNED_AT = _f(); S_RELEVEL_AT = _f(); S_RAIL_M = _f(9)
S_RATE_QUIET_TIME = _f(); S_LEVEL_STEP = _f(3); S_Q_ALIGN = _f(4); S_DT_NOMINAL = _f()
S_GYRO_BIAS = _f(3); S_BIAS_WEIGHT = _f(); S_ACC_OFFSET = _f(3); S_TAU = _f(); S_SEG_T0 = _f()
# detector
S_DET_QUIET_TIME = _f(); S_DET_ACC_STAT = _f(); S_DET_GYRO_STAT = _f(); S_DET_SUM = _f(4)
# levelling (accel_bias.RestLevelling)
L_BIAS = _f(3); L_TILT_VAR = _f(); L_P = _f(36); L_Q_LAST = _f(4); L_W = _f(); L_MEAN = _f(3)
L_SQ = _f(); L_SINCE_UPDATE = _f(); L_P_START = _f(36); L_P_POST = _f(36); L_UP_START = _f(3)
L_BIAS_START = _f(3); L_MOTION_TIME = _f(); L_TURNED_LEVEL = _f(); L_TURNED_TILTING = _f()
# low-pass: up to 4 sections (b0, b1, b2, a1, a2), state channel-major (3 x 4 x 2)
LP_SECTIONS = _f(20); LP_STATE = _f(24); LP_RATE = _f()
# outputs of the last step (ENU unless noted) and the last batch row
O_Q = _f(4); O_A = _f(3); O_DT = _f(); O_T = _f()
# update()'s Estimate, one block: orientation, covariance (3 x 3), angular velocity, linear
# acceleration, position, velocity (output frame)
O_Q_FRAME = _f(4); O_COV = _f(9); O_W = _f(3); O_A_FRAME = _f(3); O_POS_FRAME = _f(3)
O_VEL_FRAME = _f(3)
O_END = _f.n
O_RETUNE_RATE = _f()
O_LAST_ROW = _f(14)
F_SIZE = _f.n

_i = _Slots()
# parameters
I_FILTER = _i(); I_NED = _i(); I_USE_MAG = _i(); I_LEVELLING = _i(); I_GYRO_BIAS_EST = _i()
I_GYRO_BIAS_MOVING = _i(); I_ZRU = _i(); I_ACC_OFFSET_EST = _i(); I_INTEGRATE_FILTERED = _i()
I_ZUPT = _i(); I_DRIFT = _i(); I_CRUISE = _i(); I_RAIL = _i(); I_LP_SECTIONS = _i()
I_HIST_MAX = _i()
# stats
I_SAMPLES = _i(); I_ACCEPTED = _i(); I_REJ_NONFINITE = _i(); I_REJ_MAG = _i(); I_DT_RESETS = _i()
I_GAPS = _i(); I_REALIGNS = _i(); I_CORRECTIONS = _i(); I_STATIONARY_PERIODS = _i()
I_ZERO_RATE_SAMPLES = _i(); I_RELEVELS = _i(); I_PULSES_UNDONE = _i(); I_PULSES_ON_RAIL = _i()
# flags
I_ALIGNED = _i(); I_STATIONARY = _i(); I_HAS_REST_ACC = _i(); I_HAS_Q_REST = _i()
I_INTEGRATING = _i(); I_ALIGNING = _i(); I_HAS_PULSE = _i(); I_PULSE_SEG0 = _i()
I_HAS_RELEVEL_AT = _i(); I_RAIL_COUNT = _i(); I_HAS_LEVEL_STEP = _i(); I_HAS_Q_ALIGN = _i()
I_SEG_TURNED = _i(); I_WAS_ACCELERATING = _i()
I_DET_STATIONARY = _i(); I_DET_QUIET = _i(); I_DET_COUNT = _i()
I_L_UPDATES = _i(); I_L_HAS_Q_LAST = _i(); I_L_UNKNOWN_TILT = _i(); I_L_IN_REST = _i()
I_L_HAS_P_POST = _i()
I_RETUNE_DONE = _i(); I_RETUNE_FORCE = _i()
# buffers: head and count of each ring, count of each linear buffer, which one is full
I_DB_HEAD = _i(); I_DB_N = _i(); I_PB_HEAD = _i(); I_PB_N = _i(); I_LB_HEAD = _i(); I_LB_N = _i()
I_GB_HEAD = _i(); I_GB_N = _i(); I_ZB_HEAD = _i(); I_ZB_N = _i(); I_HB_HEAD = _i(); I_HB_N = _i()
I_SEG_N = _i(); I_DPH_N = _i(); I_GROW = _i()
# where each buffer lives in the one buffer array B (rows off..off+cap, its first cols columns)
I_BUF_OFF = _i(8); I_BUF_CAP = _i(8)
# events of the last step (bits of I_EVENTS) and the segment length of a correction
I_EVENTS = _i(); I_CORR_N = _i()
I_SIZE = _i.n

EV_LOG_NONFINITE = 1
EV_LOG_DT = 2
EV_LOG_GAP = 4
EV_CORRECTION = 8

ST_OK = 0          # an estimate (O_* slots)
ST_REJECTED = 1    # None (a non-finite sample)
ST_GROW = 2        # buffer I[I_GROW] full: grow it, call again with the same sample
ST_RETUNE = 3      # redesign the low-pass for F[O_RETUNE_RATE], call again
ST_EVENT = 4       # batch: stopped after a sample with an event bit (a log line)
# update_one returns status + 8 * events + 256 * stationary
CODE_EVENTS = 8
CODE_STATIONARY = 256

# buffer ids (I_GROW, I_BUF_OFF + id) and their columns in B
B_DB, B_PB, B_LB, B_GB, B_ZB, B_HB, B_SEG, B_DPH = range(8)
BUF_COLS = (5, 8, 5, 5, 4, 4, 6, 3)
B_WIDTH = 8

# Constants of pipeline.py, accel_bias.py and orientation.py, written out here: numba freezes
# globals into the cached machine code and re-compiles only when THIS file changes, so a
# constant read from another module could go stale in the cache. _check_constants() below
# refuses to load the kernel when one of these no longer equals its original.
MAX_SEGMENT_SAMPLES = 2_000_000
TILT_STD_FLOOR = math.radians(1.3)
YAW_STD_MAG = math.radians(5.0)
TILT_STD_MIN = math.radians(0.2)
YAW_STD_START = math.radians(0.5)
YAW_DRIFT_RATE = math.radians(0.01)
GYRO_QUIET_S = 0.5
RAIL_COS = math.cos(math.radians(20.0))
TURN_ACCEL_WEIGHT = 0.5
TURN_ACCEL_TOLERANCE = 0.01
RAIL_COLLINEAR = 0.97
RAIL_MIN_PULSE = 0.03
GYRO_QUIET_RATE = 0.02
TILT_PRIOR_STD = math.radians(10.0)
GYRO_SCALE_UNCERTAINTY = 0.01
GYRO_MISALIGNMENT = 0.005
GYRO_BIAS_RESIDUAL = math.radians(0.01)
UPDATE_INTERVAL = 0.05
ACCEL_BIAS_RANDOM_WALK = 0.001
MEAN_NOISE_FLOOR = 0.002
Q_ENU_TO_NED = (0.0, 0.7071067811865475, 0.7071067811865476, 0.0)
# derived (by CPython, as the Python code derives them)
TILT_VAR_FLOOR = TILT_STD_FLOOR ** 2
TILT_VAR_MIN = TILT_STD_MIN ** 2
TILT_PRIOR_VAR = TILT_PRIOR_STD ** 2
QN_W, QN_X, QN_Y, QN_Z = Q_ENU_TO_NED
RAD_TO_DEG = 180.0 / math.pi        # math.degrees(x) is x * (180 / pi)


class StaleKernelError(ImportError):
    """kernel.py's copy of a constant differs from the Python engine's."""


def _check_constants():
    from imu_position.estimation import accel_bias, orientation, pipeline
    stale = [name for module, names in (
        (pipeline, ('MAX_SEGMENT_SAMPLES', 'TILT_STD_FLOOR', 'YAW_STD_MAG', 'TILT_STD_MIN',
                    'YAW_STD_START', 'YAW_DRIFT_RATE', 'GYRO_QUIET_S', 'RAIL_COS',
                    'TURN_ACCEL_WEIGHT', 'TURN_ACCEL_TOLERANCE', 'RAIL_COLLINEAR',
                    'RAIL_MIN_PULSE', 'GYRO_QUIET_RATE')),
        (accel_bias, ('TILT_PRIOR_STD', 'GYRO_SCALE_UNCERTAINTY', 'GYRO_MISALIGNMENT',
                      'GYRO_BIAS_RESIDUAL', 'UPDATE_INTERVAL', 'ACCEL_BIAS_RANDOM_WALK',
                      'MEAN_NOISE_FLOOR')),
        (orientation, ('Q_ENU_TO_NED',)))
        for name in names
        if tuple(np.atleast_1d(getattr(module, name)).tolist())
        != tuple(np.atleast_1d(globals()[name]).tolist())]
    if stale:
        raise StaleKernelError('imu_position/estimation/kernel.py is out of date with the '
                               f'python engine (constants {", ".join(stale)}): update it')


_check_constants()


# ---- ring buffers -----------------------------------------------------------------------------
@njit(cache=True)
def _row(buf, I, head_slot, k):
    return (I[head_slot] + k) % buf.shape[0]


@njit(cache=True)
def _push(buf, I, head_slot):
    """Index of a new last row (the caller fills it); the ring was checked not full."""
    r = (I[head_slot] + I[head_slot + 1]) % buf.shape[0]
    I[head_slot + 1] += 1
    return r


@njit(cache=True)
def _pop(buf, I, head_slot):
    """Index of the first row, removed (valid until the next push)."""
    r = I[head_slot]
    I[head_slot] = (r + 1) % buf.shape[0]
    I[head_slot + 1] -= 1
    return r


# ---- levelling (accel_bias.RestLevelling) ----------------------------------------------------
@njit(cache=True)
def lev_begin_rest_state(F, I):
    I[I_L_IN_REST] = 0
    F[L_W] = 0.0
    F[L_MEAN:L_MEAN + 3] = 0.0
    F[L_SQ] = 0.0
    F[L_SINCE_UPDATE] = 0.0
    I[I_L_HAS_P_POST] = 0
    F[L_MOTION_TIME] = 0.0
    F[L_TURNED_LEVEL] = 0.0
    F[L_TURNED_TILTING] = 0.0


@njit(cache=True)
def lev_init(F, I):
    """RestLevelling.__init__ (g, prior, model error, horizon are the P_* parameters)."""
    F[L_BIAS:L_BIAS + 3] = 0.0
    I[I_L_UPDATES] = 0
    F[L_TILT_VAR] = math.nan
    P = F[L_P:L_P + 36].reshape(6, 6)
    P[:, :] = 0.0
    P[3:, 3:] = np.eye(3) * py_pow(F[P_BIAS_PRIOR], 2.0)
    I[I_L_HAS_Q_LAST] = 0
    I[I_L_UNKNOWN_TILT] = 1
    lev_begin_rest_state(F, I)


@njit(cache=True)
def lev_new_prior(F, I):
    """RestLevelling.configure with a new bias prior: forget what was learnt about the bias."""
    P = F[L_P:L_P + 36].reshape(6, 6)
    P[3:, :] = 0.0
    P[:, 3:] = 0.0
    P[3:, 3:] = np.eye(3) * py_pow(F[P_BIAS_PRIOR], 2.0)
    F[L_BIAS:L_BIAS + 3] = 0.0


@njit(cache=True)
def lev_realign(F, I):
    lev_begin_rest_state(F, I)
    I[I_L_UNKNOWN_TILT] = 1


@njit(cache=True)
def lev_moving(F, dt, w, x, y, z, wx, wy, wz):
    F[L_MOTION_TIME] += dt
    vertical = (2.0 * (x * z - w * y) * wx + 2.0 * (y * z + w * x) * wy
                + (1.0 - 2.0 * (x * x + y * y)) * wz)
    total2 = wx * wx + wy * wy + wz * wz
    F[L_TURNED_LEVEL] += abs(vertical) * dt
    F[L_TURNED_TILTING] += math.sqrt(py_max(total2 - vertical * vertical, 0.0)) * dt


@njit(cache=True)
def lev_end_rest(F, I, qw, qx, qy, qz):
    if I[I_L_IN_REST] and I[I_L_HAS_P_POST]:
        F[L_P:L_P + 36] = F[L_P_POST:L_P_POST + 36]
        F[L_Q_LAST:L_Q_LAST + 4] = (qw, qx, qy, qz)
        I[I_L_HAS_Q_LAST] = 1
        lev_begin_rest_state(F, I)


@njit(cache=True)
def lev_start_rest(F, I, qw, qx, qy, qz):
    I[I_L_IN_REST] = 1
    u = q_rotate_inverse(qw, qx, qy, qz, 0.0, 0.0, 1.0)
    up = np.array([u[0], u[1], u[2]])
    across = np.eye(3) - np.outer(up, up)
    P = F[L_P:L_P + 36].reshape(6, 6).copy()
    if I[I_L_UNKNOWN_TILT] or not I[I_L_HAS_Q_LAST]:
        P[:3, :] = 0.0
        P[:, :3] = 0.0
        P[:3, :3] = across * TILT_PRIOR_VAR
        moved = 0.0
        I[I_L_UNKNOWN_TILT] = 0
    else:
        ql = F[L_Q_LAST:L_Q_LAST + 4]
        C = q_to_matrix(qw, qx, qy, qz).T @ q_to_matrix(ql[0], ql[1], ql[2], ql[3])
        Fm = np.eye(6)
        Fm[:3, :3] = C
        P = Fm @ P @ Fm.T
        grow = (py_pow(GYRO_BIAS_RESIDUAL * F[L_MOTION_TIME], 2.0)
                + py_pow(GYRO_SCALE_UNCERTAINTY * F[L_TURNED_TILTING], 2.0)
                + py_pow(GYRO_MISALIGNMENT * (F[L_TURNED_TILTING] + F[L_TURNED_LEVEL]), 2.0))
        P[:3, :3] += across * grow
        v = q_rotate_inverse(ql[0], ql[1], ql[2], ql[3], 0.0, 0.0, 1.0)
        up_last = np.array([v[0], v[1], v[2]])
        moved = math.acos(py_max(-1.0, py_min(1.0, np.dot(up, up_last))))
    walk = (py_pow(F[P_MODEL_ERROR] * moved, 2.0)
            + py_pow(ACCEL_BIAS_RANDOM_WALK, 2.0) * F[L_MOTION_TIME])
    P[3:, 3:] += np.eye(3) * walk
    F[L_P_START:L_P_START + 36] = P.ravel()
    F[L_UP_START:L_UP_START + 3] = up
    F[L_BIAS_START:L_BIAS_START + 3] = F[L_BIAS:L_BIAS + 3]
    F[L_MOTION_TIME] = 0.0
    F[L_TURNED_LEVEL] = 0.0
    F[L_TURNED_TILTING] = 0.0


@njit(cache=True)
def lev_update(F, I, dt, qw, qx, qy, qz):
    """RestLevelling._update; returns (has_step, rx, ry, rz)."""
    g = F[P_G]
    u0 = F[L_UP_START:L_UP_START + 3].copy()
    b0 = F[L_BIAS_START:L_BIAS_START + 3].copy()
    y = F[L_MEAN:L_MEAN + 3] - g * u0 - b0
    noise = (F[L_SQ] / 3.0) * dt / py_max(F[L_W], dt) + py_pow(MEAN_NOISE_FLOOR, 2.0)
    P = F[L_P_START:L_P_START + 36].reshape(6, 6).copy()
    PHt = g * P[:, :3] + P[:, 3:]
    S = g * PHt[:3] + PHt[3:] + np.eye(3) * noise
    # numpy's K is the F-ordered transpose of solve's result; K @ y is then BLAS's gemv on
    # that layout (another layout is another gemv kernel, with other roundings)
    K = np.asfortranarray(np.linalg.solve(S, np.ascontiguousarray(PHt.T)).T)
    x = K @ y
    P_post = P - K @ np.ascontiguousarray(PHt.T)
    F[L_P_POST:L_P_POST + 36] = P_post.ravel()
    I[I_L_HAS_P_POST] = 1
    I[I_L_UPDATES] += 1
    F[L_TILT_VAR] = np.trace(P_post[:3, :3]) / 2.0
    F[L_BIAS:L_BIAS + 3] = b0 + x[3:]
    u = u0 + x[:3]
    u /= math.sqrt(np.dot(u, u))
    vx, vy, vz = q_rotate(qw, qx, qy, qz, u[0], u[1], u[2])
    s = py_hypot(vx, vy)
    if s < 1e-15:
        return False, 0.0, 0.0, 0.0
    angle = math.atan2(s, vz)
    return True, vy / s * angle, -vx / s * angle, 0.0


@njit(cache=True)
def lev_add_rest_sample(F, I, dt, ax, ay, az, qw, qx, qy, qz):
    if not I[I_L_IN_REST]:
        lev_start_rest(F, I, qw, qx, qy, qz)
    w = py_min(F[L_W] + dt, F[P_ACC_OFFSET_TC])
    k = dt / w
    m0, m1, m2 = F[L_MEAN], F[L_MEAN + 1], F[L_MEAN + 2]
    dx, dy, dz = ax - m0, ay - m1, az - m2
    F[L_MEAN] = m0 + k * dx
    F[L_MEAN + 1] = m1 + k * dy
    F[L_MEAN + 2] = m2 + k * dz
    F[L_SQ] = (1.0 - k) * (F[L_SQ] + k * (dx * dx + dy * dy + dz * dz))
    F[L_W] = w
    F[L_SINCE_UPDATE] += dt
    if F[L_SINCE_UPDATE] < UPDATE_INTERVAL:
        return False, 0.0, 0.0, 0.0
    F[L_SINCE_UPDATE] = 0.0
    return lev_update(F, I, dt, qw, qx, qy, qz)


# ---- orientation filters (orientation.py) -------------------------------------------------------
@njit(cache=True)
def _heading_error(w, x, y, z, mx, my, mz):
    wx, wy, _ = q_rotate(w, x, y, z, mx, my, mz)
    if wx == 0.0 and wy == 0.0:
        return 0.0
    return math.atan2(wx, wy)


@njit(cache=True)
def filter_update(F, I, gx, gy, gz, ax, ay, az, has_mag, mx, my, mz, dt, accel_weight,
                  mag_weight):
    """The selected filter's update; the new q in F[S_Q] and returned."""
    kind = I[I_FILTER]
    qw, qx, qy, qz = F[S_Q], F[S_Q + 1], F[S_Q + 2], F[S_Q + 3]
    if kind == 0:          # complementary
        q = q_integrate(qw, qx, qy, qz, gx, gy, gz, dt)
        if F[P_TIME_CONSTANT] > 0.0:
            k = dt / (F[P_TIME_CONSTANT] + dt)
        else:
            k = 1.0 - F[P_ALPHA]
        if accel_weight > 0.0 and k > 0.0:
            vx, vy, vz = q_rotate(q[0], q[1], q[2], q[3], ax, ay, az)
            s = math.sqrt(vx * vx + vy * vy)
            if s > 1e-12:
                angle = math.atan2(s, vz) * k * accel_weight
                c = q_from_rotvec(vy / s * angle, -vx / s * angle, 0.0)
                q = q_mul(c[0], c[1], c[2], c[3], q[0], q[1], q[2], q[3])
        if has_mag and mag_weight > 0.0 and k > 0.0:
            psi = _heading_error(q[0], q[1], q[2], q[3], mx, my, mz) * k * mag_weight
            q = q_mul(math.cos(0.5 * psi), 0.0, 0.0, math.sin(0.5 * psi),
                      q[0], q[1], q[2], q[3])
        q = q_normalize(q[0], q[1], q[2], q[3])
    elif kind == 1:        # mahony
        ex = ey = ez = 0.0
        na = math.sqrt(ax * ax + ay * ay + az * az)
        if accel_weight > 0.0 and na > 0.0:
            vx, vy, vz = q_rotate_inverse(qw, qx, qy, qz, 0.0, 0.0, 1.0)
            ux, uy, uz = ax / na, ay / na, az / na
            ex += accel_weight * (uy * vz - uz * vy)
            ey += accel_weight * (uz * vx - ux * vz)
            ez += accel_weight * (ux * vy - uy * vx)
        if has_mag and mag_weight > 0.0:
            nm = math.sqrt(mx * mx + my * my + mz * mz)
            if nm > 0.0:
                mx, my, mz = mx / nm, my / nm, mz / nm
                hx, hy, hz = q_rotate(qw, qx, qy, qz, mx, my, mz)
                bx, by, bz = q_rotate_inverse(qw, qx, qy, qz, 0.0, py_hypot(hx, hy), hz)
                ex += mag_weight * (my * bz - mz * by)
                ey += mag_weight * (mz * bx - mx * bz)
                ez += mag_weight * (mx * by - my * bx)
        ki = F[P_KI]
        if ki > 0.0 and (ex != 0.0 or ey != 0.0 or ez != 0.0):
            F[S_INTEGRAL] = F[S_INTEGRAL] + ki * ex * dt
            F[S_INTEGRAL + 1] = F[S_INTEGRAL + 1] + ki * ey * dt
            F[S_INTEGRAL + 2] = F[S_INTEGRAL + 2] + ki * ez * dt
        ix, iy, iz = F[S_INTEGRAL], F[S_INTEGRAL + 1], F[S_INTEGRAL + 2]
        kp = F[P_KP]
        q = q_integrate(qw, qx, qy, qz, gx + kp * ex + ix, gy + kp * ey + iy,
                        gz + kp * ez + iz, dt)
    else:                  # madgwick
        w, x, y, z = qw, qx, qy, qz
        dw = 0.5 * (-x * gx - y * gy - z * gz)
        dx = 0.5 * (w * gx + y * gz - z * gy)
        dy = 0.5 * (w * gy - x * gz + z * gx)
        dz = 0.5 * (w * gz + x * gy - y * gx)
        na = math.sqrt(ax * ax + ay * ay + az * az)
        if accel_weight > 0.0 and na > 0.0:
            ax, ay, az = ax / na, ay / na, az / na
            f1 = 2.0 * (x * z - w * y) - ax
            f2 = 2.0 * (w * x + y * z) - ay
            f3 = 2.0 * (0.5 - x * x - y * y) - az
            sw = -2.0 * y * f1 + 2.0 * x * f2
            sx = 2.0 * z * f1 + 2.0 * w * f2 - 4.0 * x * f3
            sy = -2.0 * w * f1 + 2.0 * z * f2 - 4.0 * y * f3
            sz = 2.0 * x * f1 + 2.0 * y * f2
            ns = math.sqrt(sw * sw + sx * sx + sy * sy + sz * sz)
            if ns > 0.0:
                b = F[P_BETA] * accel_weight / ns
                dw -= b * sw
                dx -= b * sx
                dy -= b * sy
                dz -= b * sz
        q = q_normalize(w + dw * dt, x + dx * dt, y + dy * dt, z + dz * dt)
        if has_mag and mag_weight > 0.0:
            psi = _heading_error(q[0], q[1], q[2], q[3], mx, my, mz)
            lim = F[P_BETA] * mag_weight * dt
            step = py_max(-F[P_BETA] * mag_weight * dt, py_min(lim, psi))
            c = q_mul(math.cos(0.5 * step), 0.0, 0.0, math.sin(0.5 * step),
                      q[0], q[1], q[2], q[3])
            q = q_normalize(c[0], c[1], c[2], c[3])
    F[S_Q] = q[0]
    F[S_Q + 1] = q[1]
    F[S_Q + 2] = q[2]
    F[S_Q + 3] = q[3]
    return q


@njit(cache=True)
def filter_reset(F, I, q):
    F[S_Q] = q[0]
    F[S_Q + 1] = q[1]
    F[S_Q + 2] = q[2]
    F[S_Q + 3] = q[3]
    F[S_INTEGRAL:S_INTEGRAL + 3] = 0.0


# ---- stationary detector (stationary.py) ----------------------------------------------------------
@njit(cache=True)
def det_reset(F, I):
    I[I_DB_HEAD] = 0
    I[I_DB_N] = 0
    F[S_DET_SUM:S_DET_SUM + 4] = 0.0
    F[S_DET_QUIET_TIME] = 0.0
    I[I_DET_STATIONARY] = 1
    F[S_DET_ACC_STAT] = 0.0
    F[S_DET_GYRO_STAT] = 0.0
    I[I_DET_QUIET] = 1
    I[I_DET_COUNT] = 0


@njit(cache=True)
def det_update(F, I, DB, t, dt, ax, ay, az, gx, gy, gz, may_stop):
    w2 = gx * gx + gy * gy + gz * gz
    r = _push(DB, I, I_DB_HEAD)
    DB[r, 0] = t
    DB[r, 1] = ax
    DB[r, 2] = ay
    DB[r, 3] = az
    DB[r, 4] = w2
    sx = F[S_DET_SUM] + ax
    sy = F[S_DET_SUM + 1] + ay
    sz = F[S_DET_SUM + 2] + az
    sw = F[S_DET_SUM + 3] + w2
    too_old = t - F[P_WINDOW]
    while I[I_DB_N] > 1 and DB[I[I_DB_HEAD], 0] <= too_old:
        o = _pop(DB, I, I_DB_HEAD)
        sx -= DB[o, 1]
        sy -= DB[o, 2]
        sz -= DB[o, 3]
        sw -= DB[o, 4]
    I[I_DET_COUNT] += 1
    n = I[I_DB_N]
    if I[I_DET_COUNT] % 4096 == 0:
        sx = 0.0
        sy = 0.0
        sz = 0.0
        sw = 0.0
        for k in range(n):
            j = _row(DB, I, I_DB_HEAD, k)
            sx += DB[j, 1]
            sy += DB[j, 2]
            sz += DB[j, 3]
            sw += DB[j, 4]
    F[S_DET_SUM] = sx
    F[S_DET_SUM + 1] = sy
    F[S_DET_SUM + 2] = sz
    F[S_DET_SUM + 3] = sw
    window = F[P_WINDOW]
    if t - DB[I[I_DB_HEAD], 0] < 0.5 * window:
        return I[I_DET_STATIONARY] != 0
    mx, my, mz = sx / n, sy / n, sz / n
    acc_stat = py_pow(mx * mx + my * my + mz * mz, 0.5)
    gyro_stat = py_max(sw / n, 0.0)
    F[S_DET_ACC_STAT] = acc_stat
    F[S_DET_GYRO_STAT] = gyro_stat
    gthr = F[P_GYRO_THR]
    quiet = acc_stat <= F[P_ACC_THR] and gyro_stat <= gthr * gthr
    I[I_DET_QUIET] = 1 if quiet else 0
    if not quiet:
        F[S_DET_QUIET_TIME] = 0.0
        I[I_DET_STATIONARY] = 0
        return False
    F[S_DET_QUIET_TIME] += dt
    if not I[I_DET_STATIONARY] and F[S_DET_QUIET_TIME] >= F[P_MIN_DURATION]:
        timed_out = F[P_TIMEOUT] > 0.0 and F[S_DET_QUIET_TIME] >= F[P_TIMEOUT]
        if may_stop or timed_out:
            I[I_DET_STATIONARY] = 1
    return I[I_DET_STATIONARY] != 0


@njit(cache=True)
def det_window_mean(F, I):
    n = I[I_DB_N]
    if n == 0:
        return 0.0, 0.0, 0.0
    return F[S_DET_SUM] / n, F[S_DET_SUM + 1] / n, F[S_DET_SUM + 2] / n


@njit(cache=True)
def det_shift(F, I, DB, dx, dy, dz):
    n = I[I_DB_N]
    for k in range(n):
        j = _row(DB, I, I_DB_HEAD, k)
        DB[j, 1] = DB[j, 1] - dx
        DB[j, 2] = DB[j, 2] - dy
        DB[j, 3] = DB[j, 3] - dz
    F[S_DET_SUM] -= n * dx
    F[S_DET_SUM + 1] -= n * dy
    F[S_DET_SUM + 2] -= n * dz
    mx, my, mz = det_window_mean(F, I)
    F[S_DET_ACC_STAT] = py_pow(mx * mx + my * my + mz * mz, 0.5)


# ---- low-pass (conditioning.StreamingLowPass.step) --------------------------------------------------
@njit(cache=True)
def _lowpass_channel(F, ns, c, x):
    for s in range(ns):
        cb = LP_SECTIONS + 5 * s
        z = LP_STATE + 2 * (c * ns + s)
        y = F[cb] * x + F[z]
        F[z] = F[cb + 1] * x - F[cb + 3] * y + F[z + 1]
        F[z + 1] = F[cb + 2] * x - F[cb + 4] * y
        x = y
    return x


@njit(cache=True)
def lowpass_step(F, I, x0, x1, x2):
    ns = I[I_LP_SECTIONS]
    if ns == 0:
        return x0, x1, x2
    return _lowpass_channel(F, ns, 0, x0), _lowpass_channel(F, ns, 1, x1), \
        _lowpass_channel(F, ns, 2, x2)


# ---- pipeline state ---------------------------------------------------------------------------------
@njit(cache=True)
def clear_segment(F, I):
    I[I_SEG_N] = 0
    F[S_TAU] = 0.0
    F[S_SEG_T0] = 0.0
    I[I_SEG_TURNED] = 0


@njit(cache=True)
def start_state(F, I):
    """PositionPipeline._start: fresh motion state; biases, dt_nominal and stats are kept."""
    I[I_ALIGNED] = 0
    F[S_POS:S_POS + 3] = 0.0
    F[S_VEL:S_VEL + 3] = 0.0
    I[I_STATIONARY] = 1
    det_reset(F, I)
    F[LP_STATE:LP_STATE + 24] = 0.0
    I[I_PB_HEAD] = 0
    I[I_PB_N] = 0
    I[I_LB_HEAD] = 0
    I[I_LB_N] = 0
    I[I_HAS_REST_ACC] = 0
    F[S_REST_WEIGHT] = 0.0
    I[I_HAS_Q_REST] = 0
    F[S_REST_NORM] = 0.0
    clear_segment(F, I)
    I[I_INTEGRATING] = 0
    F[S_T_ALIGNED] = 0.0
    F[S_ALIGNING_UNTIL] = -math.inf
    I[I_ALIGNING] = 0
    F[S_LAST_ACCEL_T] = -math.inf
    I[I_WAS_ACCELERATING] = 0
    F[S_SPEED_BEFORE] = 0.0
    F[S_PULSE_VEL:S_PULSE_VEL + 3] = 0.0
    I[I_HAS_PULSE] = 0
    I[I_GB_HEAD] = 0
    I[I_GB_N] = 0
    F[S_GYRO_QUIET_TIME] = 0.0
    F[S_TURNED_AT] = -math.inf
    I[I_HAS_RELEVEL_AT] = 0
    F[S_RAIL_M:S_RAIL_M + 9] = 0.0
    I[I_RAIL_COUNT] = 0
    F[S_RATE_QUIET_TIME] = 0.0
    I[I_ZB_HEAD] = 0
    I[I_ZB_N] = 0
    I[I_HAS_LEVEL_STEP] = 0
    I[I_HAS_Q_ALIGN] = 0


@njit(cache=True)
def align(F, I, ax, ay, az, has_mag, mx, my, mz, t):
    use_mag = has_mag and I[I_USE_MAG] != 0
    filter_reset(F, I, initial_attitude(ax, ay, az, use_mag, mx, my, mz))
    I[I_ALIGNED] = 1
    F[S_T_ALIGNED] = t
    F[S_T_PREV] = t
    F[S_VEL:S_VEL + 3] = 0.0
    I[I_STATIONARY] = 1
    det_reset(F, I)
    I[I_PB_HEAD] = 0
    I[I_PB_N] = 0
    I[I_LB_HEAD] = 0
    I[I_LB_N] = 0
    clear_segment(F, I)
    I[I_INTEGRATING] = 0
    I[I_HAS_PULSE] = 0
    F[S_ALIGNING_UNTIL] = t + F[P_ALIGNMENT_TIME]
    I[I_ALIGNING] = 1
    F[S_ALIGN_N] = 1.0
    F[S_ALIGN_SA] = ax
    F[S_ALIGN_SA + 1] = ay
    F[S_ALIGN_SA + 2] = az
    F[S_ALIGN_SG:S_ALIGN_SG + 3] = 0.0
    if has_mag:
        F[S_ALIGN_SM] = mx
        F[S_ALIGN_SM + 1] = my
        F[S_ALIGN_SM + 2] = mz
        F[S_ALIGN_NM] = 1.0
    else:
        F[S_ALIGN_SM:S_ALIGN_SM + 3] = 0.0
        F[S_ALIGN_NM] = 0.0
    I[I_HAS_REST_ACC] = 0
    F[S_REST_WEIGHT] = 0.0
    I[I_HAS_LEVEL_STEP] = 0


@njit(cache=True)
def realign(F, I, ax, ay, az, has_mag, mx, my, mz, t):
    I[I_REALIGNS] += 1
    F[LP_STATE:LP_STATE + 24] = 0.0
    align(F, I, ax, ay, az, has_mag, mx, my, mz, t)


@njit(cache=True)
def update_offset(F, I):
    if not I[I_ACC_OFFSET_EST] or not I[I_HAS_REST_ACC]:
        return
    fx, fy, fz = q_rotate(F[S_Q], F[S_Q + 1], F[S_Q + 2], F[S_Q + 3],
                          F[S_REST_ACC], F[S_REST_ACC + 1], F[S_REST_ACC + 2])
    F[S_ACC_OFFSET] = fx
    F[S_ACC_OFFSET + 1] = fy
    F[S_ACC_OFFSET + 2] = fz - F[P_G]


@njit(cache=True)
def finish_alignment(F, I, t):
    n = F[S_ALIGN_N]
    nm = F[S_ALIGN_NM]
    acc = (F[S_ALIGN_SA] / n, F[S_ALIGN_SA + 1] / n, F[S_ALIGN_SA + 2] / n)
    use_mag = nm != 0.0 and I[I_USE_MAG] != 0
    mx = my = mz = 0.0
    if use_mag:
        mx, my, mz = F[S_ALIGN_SM] / nm, F[S_ALIGN_SM + 1] / nm, F[S_ALIGN_SM + 2] / nm
    if I[I_LEVELLING]:
        cx = acc[0] - F[L_BIAS]
        cy = acc[1] - F[L_BIAS + 1]
        cz = acc[2] - F[L_BIAS + 2]
    else:
        cx, cy, cz = acc
    filter_reset(F, I, initial_attitude(cx, cy, cz, use_mag, mx, my, mz))
    F[S_Q_ALIGN:S_Q_ALIGN + 4] = F[S_Q:S_Q + 4]
    I[I_HAS_Q_ALIGN] = 1
    if I[I_LEVELLING]:
        lev_realign(F, I)
    duration = py_max(t - F[S_T_ALIGNED], 1e-9)
    if I[I_GYRO_BIAS_EST] and n > 1:
        w = py_min(F[S_BIAS_WEIGHT] + duration, F[P_GYRO_BIAS_TC])
        k = duration / w
        for i in range(3):
            mean_g = F[S_ALIGN_SG + i] / (n - 1)
            b = F[S_GYRO_BIAS + i]
            F[S_GYRO_BIAS + i] = b + k * (mean_g - b)
        F[S_BIAS_WEIGHT] = w
    F[S_REST_ACC] = acc[0]
    F[S_REST_ACC + 1] = acc[1]
    F[S_REST_ACC + 2] = acc[2]
    I[I_HAS_REST_ACC] = 1
    F[S_REST_WEIGHT] = duration
    F[S_REST_NORM] = math.sqrt(acc[0] * acc[0] + acc[1] * acc[1] + acc[2] * acc[2])
    update_offset(F, I)
    I[I_ALIGNING] = 0
    F[S_ALIGNING_UNTIL] = -math.inf


@njit(cache=True)
def feed_gyro_bias(F, dt, gx, gy, gz):
    w = py_min(F[S_BIAS_WEIGHT] + dt, F[P_GYRO_BIAS_TC])
    F[S_BIAS_WEIGHT] = w
    k = dt / w
    bx, by, bz = F[S_GYRO_BIAS], F[S_GYRO_BIAS + 1], F[S_GYRO_BIAS + 2]
    F[S_GYRO_BIAS] = bx + k * (gx - bx)
    F[S_GYRO_BIAS + 1] = by + k * (gy - by)
    F[S_GYRO_BIAS + 2] = bz + k * (gz - bz)


@njit(cache=True)
def trust_stationary_sample(F, I, dt, gx, gy, gz, ax, ay, az):
    if I[I_GYRO_BIAS_EST]:
        feed_gyro_bias(F, dt, gx, gy, gz)
    w = py_min(F[S_REST_WEIGHT] + dt, F[P_ACC_OFFSET_TC])
    F[S_REST_WEIGHT] = w
    k = dt / w
    if not I[I_HAS_REST_ACC]:
        r0, r1, r2 = ax, ay, az
        I[I_HAS_REST_ACC] = 1
    else:
        r0 = F[S_REST_ACC] + k * (ax - F[S_REST_ACC])
        r1 = F[S_REST_ACC + 1] + k * (ay - F[S_REST_ACC + 1])
        r2 = F[S_REST_ACC + 2] + k * (az - F[S_REST_ACC + 2])
    F[S_REST_ACC] = r0
    F[S_REST_ACC + 1] = r1
    F[S_REST_ACC + 2] = r2
    F[S_REST_NORM] = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    g = F[P_G]
    if I[I_LEVELLING] and abs(F[S_REST_NORM] - g) <= F[P_ACCEL_REJECTION] * g:
        has, rx, ry, rz = lev_add_rest_sample(F, I, dt, ax, ay, az, F[S_Q], F[S_Q + 1],
                                              F[S_Q + 2], F[S_Q + 3])
        I[I_HAS_LEVEL_STEP] = 1 if has else 0
        F[S_LEVEL_STEP] = rx
        F[S_LEVEL_STEP + 1] = ry
        F[S_LEVEL_STEP + 2] = rz


@njit(cache=True)
def apply_levelling(F, I, qw, qx, qy, qz):
    r = F[S_LEVEL_STEP:S_LEVEL_STEP + 3]
    c = q_from_rotvec(r[0], r[1], r[2])
    m = q_mul(c[0], c[1], c[2], c[3], qw, qx, qy, qz)
    qt = q_normalize(m[0], m[1], m[2], m[3])
    if I[I_USE_MAG] or not I[I_HAS_Q_ALIGN]:
        return qt
    a = F[S_Q_ALIGN:S_Q_ALIGN + 4]
    turned = q_mul(a[0], -a[1], -a[2], -a[3], qw, qx, qy, qz)
    u = q_rotate_inverse(qt[0], qt[1], qt[2], qt[3], 0.0, 0.0, 1.0)
    up = q_rotate(turned[0], turned[1], turned[2], turned[3], u[0], u[1], u[2])
    qa = initial_attitude(up[0], up[1], up[2], False, 0.0, 0.0, 0.0)
    F[S_Q_ALIGN] = qa[0]
    F[S_Q_ALIGN + 1] = qa[1]
    F[S_Q_ALIGN + 2] = qa[2]
    F[S_Q_ALIGN + 3] = qa[3]
    m = q_mul(qa[0], qa[1], qa[2], qa[3], turned[0], turned[1], turned[2], turned[3])
    return q_normalize(m[0], m[1], m[2], m[3])


@njit(cache=True)
def zero_rate_update(F, I, ZB, t, dt, wx, wy, wz):
    quiet = (F[S_DET_GYRO_STAT] <= F[D_QUIET_STAT] and t >= F[S_ALIGNING_UNTIL]
             and wx * wx + wy * wy + wz * wz <= F[D_QUIET_RATE2])
    if quiet:
        F[S_RATE_QUIET_TIME] += dt
    else:
        F[S_RATE_QUIET_TIME] = 0.0
    if quiet and F[S_RATE_QUIET_TIME] >= GYRO_QUIET_S:
        r = _push(ZB, I, I_ZB_HEAD)
        ZB[r, 0] = t
        ZB[r, 1] = wx * dt
        ZB[r, 2] = wy * dt
        ZB[r, 3] = wz * dt
        window = F[P_WINDOW]
        while I[I_ZB_N] > 0 and ZB[I[I_ZB_HEAD], 0] <= t - window:
            _pop(ZB, I, I_ZB_HEAD)
        I[I_ZERO_RATE_SAMPLES] += 1
        return 0.0, 0.0, 0.0
    n = I[I_ZB_N]
    if n > 0:
        rx = 0.0
        ry = 0.0
        rz = 0.0
        for k in range(n):
            rx += ZB[_row(ZB, I, I_ZB_HEAD, k), 1]
        for k in range(n):
            ry += ZB[_row(ZB, I, I_ZB_HEAD, k), 2]
        for k in range(n):
            rz += ZB[_row(ZB, I, I_ZB_HEAD, k), 3]
        I[I_ZB_HEAD] = 0
        I[I_ZB_N] = 0
        c = q_from_rotvec(rx, ry, rz)
        m = q_mul(F[S_Q], F[S_Q + 1], F[S_Q + 2], F[S_Q + 3], c[0], c[1], c[2], c[3])
        q = q_normalize(m[0], m[1], m[2], m[3])
        F[S_Q] = q[0]
        F[S_Q + 1] = q[1]
        F[S_Q + 2] = q[2]
        F[S_Q + 3] = q[3]
    return wx, wy, wz


@njit(cache=True)
def relevel_after_turn(F, I, DB, LB, t):
    """Returns (applied, mx, my, mz)."""
    if F[S_DET_GYRO_STAT] > F[D_TURNING_STAT]:
        F[S_RELEVEL_AT] = t + F[P_WINDOW]
        I[I_HAS_RELEVEL_AT] = 1
        return False, 0.0, 0.0, 0.0
    if not I[I_HAS_RELEVEL_AT] or t < F[S_RELEVEL_AT]:
        return False, 0.0, 0.0, 0.0
    I[I_HAS_RELEVEL_AT] = 0
    if not I[I_ACC_OFFSET_EST]:
        return False, 0.0, 0.0, 0.0
    mx, my, mz = det_window_mean(F, I)
    F[S_ACC_OFFSET] = F[S_ACC_OFFSET] + mx
    F[S_ACC_OFFSET + 1] = F[S_ACC_OFFSET + 1] + my
    F[S_ACC_OFFSET + 2] = F[S_ACC_OFFSET + 2] + mz
    det_shift(F, I, DB, mx, my, mz)
    for k in range(I[I_LB_N]):
        j = _row(LB, I, I_LB_HEAD, k)
        LB[j, 2] = LB[j, 2] - mx
        LB[j, 3] = LB[j, 3] - my
        LB[j, 4] = LB[j, 4] - mz
    I[I_RELEVELS] += 1
    return True, mx, my, mz


@njit(cache=True)
def gyro_bias_in_motion(F, I, GB, t, dt, gx, gy, gz, window):
    if F[S_DET_GYRO_STAT] > F[D_QUIET_STAT]:
        F[S_GYRO_QUIET_TIME] = 0.0
        I[I_GB_HEAD] = 0
        I[I_GB_N] = 0
        return
    F[S_GYRO_QUIET_TIME] += dt
    r = _push(GB, I, I_GB_HEAD)
    GB[r, 0] = t
    GB[r, 1] = dt
    GB[r, 2] = gx
    GB[r, 3] = gy
    GB[r, 4] = gz
    if F[S_GYRO_QUIET_TIME] < GYRO_QUIET_S:
        return
    too_old = t - window
    while I[I_GB_N] > 0 and GB[I[I_GB_HEAD], 0] <= too_old:
        o = _pop(GB, I, I_GB_HEAD)
        feed_gyro_bias(F, GB[o, 1], GB[o, 2], GB[o, 3], GB[o, 4])


@njit(cache=True)
def hold_back(F, I, LB, t, dt, a0, a1, a2, window):
    I[I_INTEGRATING] = 0
    r = _push(LB, I, I_LB_HEAD)
    LB[r, 0] = t
    LB[r, 1] = dt
    LB[r, 2] = a0
    LB[r, 3] = a1
    LB[r, 4] = a2
    while I[I_LB_N] > 0 and LB[I[I_LB_HEAD], 0] <= t - window:
        _pop(LB, I, I_LB_HEAD)


@njit(cache=True)
def start_pulse(F, I):
    F[S_PULSE_V0:S_PULSE_V0 + 3] = F[S_VEL:S_VEL + 3]
    F[S_PULSE_TAU0] = F[S_TAU]
    F[S_PULSE_T0] = F[S_T_PREV]
    F[S_PULSE_PEAK] = 0.0
    I[I_PULSE_SEG0] = I[I_SEG_N]
    F[S_PULSE_DP:S_PULSE_DP + 3] = 0.0
    I[I_DPH_N] = 0
    I[I_HAS_PULSE] = 1


@njit(cache=True)
def project_on_rail(F, I, SEG, DPH, dv0, dv1, dv2):
    dv = np.array([dv0, dv1, dv2])
    norm = math.sqrt(np.dot(dv, dv))
    rail = F[S_RAIL_M:S_RAIL_M + 9].reshape(3, 3)
    if I[I_RAIL_COUNT] >= 2:
        w, vecs = np.linalg.eigh(rail.copy())
        u = np.ascontiguousarray(vecs[:, 2])
        wsum = w[0] + w[1] + w[2]
        collinear = w[2] >= RAIL_COLLINEAR * py_max(wsum, 1e-12)
        du = np.dot(dv, u)
        if collinear and abs(du) >= RAIL_COS * norm:
            I[I_PULSES_ON_RAIL] += 1
            along = du * u - dv
            dp = F[S_PULSE_DP:S_PULSE_DP + 3].copy()
            dp_fix = np.dot(dp, u) * u - dp
            for i in range(3):
                F[S_VEL + i] = F[S_VEL + i] + along[i]
            for i in range(3):
                F[S_PULSE_VEL + i] = F[S_PULSE_VEL + i] + along[i]
            for i in range(3):
                F[S_POS + i] = F[S_POS + i] + dp_fix[i]
            k0 = I[I_PULSE_SEG0]
            n_hist = I[I_DPH_N]
            m = I[I_SEG_N] - k0
            if m < 0:
                m = 0
            if n_hist < m:
                m = n_hist
            for k in range(m):
                h = np.ascontiguousarray(DPH[k])
                hu = np.dot(h, u)
                fx = hu * u[0] - h[0]
                fy = hu * u[1] - h[1]
                fz = hu * u[2] - h[2]
                SEG[k0 + k, 3] = SEG[k0 + k, 3] + fx
                SEG[k0 + k, 4] = SEG[k0 + k, 4] + fy
                SEG[k0 + k, 5] = SEG[k0 + k, 5] + fz
    if norm >= RAIL_MIN_PULSE:
        rail += np.outer(dv, dv)
        I[I_RAIL_COUNT] += 1


@njit(cache=True)
def end_pulse(F, I, SEG, DPH):
    I[I_HAS_PULSE] = 0
    v0 = F[S_PULSE_V0:S_PULSE_V0 + 3]
    dv0 = F[S_VEL] - v0[0]
    dv1 = F[S_VEL + 1] - v0[1]
    dv2 = F[S_VEL + 2] - v0[2]
    if F[S_PULSE_PEAK] >= F[P_CRUISE_MIN_PULSE]:
        if I[I_RAIL]:
            if F[S_PULSE_T0] <= F[S_TURNED_AT]:
                F[S_RAIL_M:S_RAIL_M + 9] = 0.0
                I[I_RAIL_COUNT] = 0
            else:
                project_on_rail(F, I, SEG, DPH, dv0, dv1, dv2)
        return
    I[I_PULSES_UNDONE] += 1
    dp = F[S_PULSE_DP:S_PULSE_DP + 3]
    F[S_VEL:S_VEL + 3] = v0
    for i in range(3):
        F[S_POS + i] = F[S_POS + i] - dp[i]
    F[S_PULSE_VEL] = F[S_PULSE_VEL] - dv0
    F[S_PULSE_VEL + 1] = F[S_PULSE_VEL + 1] - dv1
    F[S_PULSE_VEL + 2] = F[S_PULSE_VEL + 2] - dv2
    tau0 = F[S_PULSE_TAU0]
    F[S_TAU] = tau0
    k0 = I[I_PULSE_SEG0]
    m = I[I_SEG_N] - k0
    if I[I_DPH_N] < m:
        m = I[I_DPH_N]
    for k in range(m):
        SEG[k0 + k, 3] = SEG[k0 + k, 3] - DPH[k, 0]
        SEG[k0 + k, 4] = SEG[k0 + k, 4] - DPH[k, 1]
        SEG[k0 + k, 5] = SEG[k0 + k, 5] - DPH[k, 2]
        SEG[k0 + k, 2] = tau0


@njit(cache=True)
def replay_lookback(F, I, LB):
    dvx = dvy = dvz = dpx = dpy = dpz = 0.0
    for k in range(I[I_LB_N]):
        j = _row(LB, I, I_LB_HEAD, k)
        dt = LB[j, 1]
        dvx += LB[j, 2] * dt
        dvy += LB[j, 3] * dt
        dvz += LB[j, 4] * dt
        dpx += dvx * dt
        dpy += dvy * dt
        dpz += dvz * dt
        F[S_TAU] += dt
    I[I_LB_HEAD] = 0
    I[I_LB_N] = 0
    if I[I_HAS_PULSE]:
        F[S_PULSE_DP] = F[S_PULSE_DP] + dpx
        F[S_PULSE_DP + 1] = F[S_PULSE_DP + 1] + dpy
        F[S_PULSE_DP + 2] = F[S_PULSE_DP + 2] + dpz
    F[S_VEL] = F[S_VEL] + dvx
    F[S_VEL + 1] = F[S_VEL + 1] + dvy
    F[S_VEL + 2] = F[S_VEL + 2] + dvz
    F[S_PULSE_VEL] = F[S_PULSE_VEL] + dvx
    F[S_PULSE_VEL + 1] = F[S_PULSE_VEL + 1] + dvy
    F[S_PULSE_VEL + 2] = F[S_PULSE_VEL + 2] + dvz
    F[S_POS] = F[S_POS] + dpx
    F[S_POS + 1] = F[S_POS + 1] + dpy
    F[S_POS + 2] = F[S_POS + 2] + dpz
    I[I_INTEGRATING] = 1


@njit(cache=True)
def record_segment(F, I, SEG, t, dt):
    if not I[I_DRIFT] or I[I_SEG_N] >= MAX_SEGMENT_SAMPLES:
        return
    k = I[I_SEG_N]
    SEG[k, 0] = t
    SEG[k, 1] = dt
    SEG[k, 2] = F[S_TAU]
    SEG[k, 3] = F[S_POS]
    SEG[k, 4] = F[S_POS + 1]
    SEG[k, 5] = F[S_POS + 2]
    I[I_SEG_N] = k + 1


@njit(cache=True)
def integrate(F, I, SEG, DPH, a0, a1, a2, dt, t):
    vx = F[S_VEL] + a0 * dt
    vy = F[S_VEL + 1] + a1 * dt
    vz = F[S_VEL + 2] + a2 * dt
    F[S_VEL] = vx
    F[S_VEL + 1] = vy
    F[S_VEL + 2] = vz
    F[S_POS] = F[S_POS] + vx * dt
    F[S_POS + 1] = F[S_POS + 1] + vy * dt
    F[S_POS + 2] = F[S_POS + 2] + vz * dt
    F[S_TAU] += dt
    I[I_INTEGRATING] = 1
    if I[I_HAS_PULSE]:
        v0x, v0y, v0z = F[S_PULSE_V0], F[S_PULSE_V0 + 1], F[S_PULSE_V0 + 2]
        d0 = F[S_PULSE_DP] + (vx - v0x) * dt
        d1 = F[S_PULSE_DP + 1] + (vy - v0y) * dt
        d2 = F[S_PULSE_DP + 2] + (vz - v0z) * dt
        F[S_PULSE_DP] = d0
        F[S_PULSE_DP + 1] = d1
        F[S_PULSE_DP + 2] = d2
        change = math.sqrt(py_pow(vx - v0x, 2.0) + py_pow(vy - v0y, 2.0)
                           + py_pow(vz - v0z, 2.0))
        if change > F[S_PULSE_PEAK]:
            F[S_PULSE_PEAK] = change
        if I[I_DRIFT]:
            k = I[I_DPH_N]
            DPH[k, 0] = d0
            DPH[k, 1] = d1
            DPH[k, 2] = d2
            I[I_DPH_N] = k + 1
    record_segment(F, I, SEG, t, dt)


@njit(cache=True)
def hold(F, I, SEG, dt, t):
    F[S_POS] = F[S_POS] + F[S_VEL] * dt
    F[S_POS + 1] = F[S_POS + 1] + F[S_VEL + 1] * dt
    F[S_POS + 2] = F[S_POS + 2] + F[S_VEL + 2] * dt
    record_segment(F, I, SEG, t, dt)


@njit(cache=True)
def tilt_error(F):
    qr = F[S_Q_REST:S_Q_REST + 4]
    r = q_rotate_inverse(qr[0], qr[1], qr[2], qr[3], 0.0, 0.0, 1.0)
    vx, vy, vz = q_rotate(F[S_Q], F[S_Q + 1], F[S_Q + 2], F[S_Q + 3], r[0], r[1], r[2])
    s = py_hypot(vx, vy)
    if s < 1e-12:
        return 0.0, 0.0, 0.0
    angle = math.atan2(s, vz)
    return vy / s * angle, -vx / s * angle, 0.0


@njit(cache=True)
def refine_gyro_bias(F, I, p0, p1, p2, duration):
    if not I[I_GYRO_BIAS_EST] or duration <= 0.0:
        return
    bx, by, bz = q_rotate_inverse(F[S_Q], F[S_Q + 1], F[S_Q + 2], F[S_Q + 3],
                                  p0 / duration, p1 / duration, p2 / duration)
    k = 0.5
    F[S_GYRO_BIAS] = F[S_GYRO_BIAS] - k * bx
    F[S_GYRO_BIAS + 1] = F[S_GYRO_BIAS + 1] - k * by
    F[S_GYRO_BIAS + 2] = F[S_GYRO_BIAS + 2] - k * bz


@njit(cache=True)
def apply_to_history(I, HB, SEG, n):
    """Replace the segment's history entries by the corrected positions (SEG[:, 3:6])."""
    nh = I[I_HB_N]
    if nh == 0 or n == 0:
        return
    t0 = SEG[0, 0]
    idx = nh - 1
    while idx > 0 and HB[_row(HB, I, I_HB_HEAD, idx), 0] > t0:
        idx -= 1
    for j in range(idx, nh):
        r = _row(HB, I, I_HB_HEAD, j)
        tj = HB[r, 0]
        # segment stamps increase strictly: a binary search is the dict lookup
        lo = 0
        hi = n
        while lo < hi:
            mid = (lo + hi) // 2
            if SEG[mid, 0] < tj:
                lo = mid + 1
            else:
                hi = mid
        if lo < n and SEG[lo, 0] == tj:
            HB[r, 1] = SEG[lo, 3]
            HB[r, 2] = SEG[lo, 4]
            HB[r, 3] = SEG[lo, 5]


@njit(cache=True)
def finish_motion(F, I, SEG, HB):
    """PositionPipeline._finish_motion; the corrected positions replace SEG[:, 3:6] and
    I[I_CORR_N] is the segment length (0: no correction)."""
    I[I_STATIONARY_PERIODS] += 1
    I[I_CORR_N] = 0
    keep_rest = False
    if I[I_HAS_REST_ACC] and I[I_HAS_Q_REST]:
        qr = F[S_Q_REST:S_Q_REST + 4]
        ut = q_rotate_inverse(qr[0], qr[1], qr[2], qr[3], 0.0, 0.0, 1.0)
        un = q_rotate_inverse(F[S_Q], F[S_Q + 1], F[S_Q + 2], F[S_Q + 3], 0.0, 0.0, 1.0)
        d = 0.0
        d += ut[0] * un[0]
        d += ut[1] * un[1]
        d += ut[2] * un[2]
        cos_a = py_max(-1.0, py_min(1.0, d))
        keep_rest = math.acos(cos_a) * RAD_TO_DEG <= F[P_REST_MEMORY_ANGLE]
    if not keep_rest:
        I[I_HAS_REST_ACC] = 0
        F[S_REST_WEIGHT] = 0.0
    n = I[I_SEG_N]
    if n > 0 and I[I_DRIFT]:
        last0, last1, last2 = SEG[n - 1, 3], SEG[n - 1, 4], SEG[n - 1, 5]
        r0, r1, r2 = F[S_VEL], F[S_VEL + 1], F[S_VEL + 2]
        if keep_rest and not I[I_SEG_TURNED]:
            phi0, phi1, phi2 = tilt_error(F)
            g = F[P_G]
            t0 = F[S_SEG_T0]
            span = py_max(SEG[n - 1, 0] - t0, 1e-9)
            ax_c = -g * phi1
            ay_c = g * phi0
            v0 = v1 = 0.0
            p0 = p1 = p2 = 0.0
            prev_tau = SEG[0, 2] - SEG[0, 1]
            for k in range(n):
                frac = (SEG[k, 0] - t0) / span
                frac = 0.0 if frac < 0.0 else (1.0 if frac > 1.0 else frac)
                d_tau = SEG[k, 2] - prev_tau
                prev_tau = SEG[k, 2]
                v0 += (ax_c * frac) * d_tau
                v1 += (ay_c * frac) * d_tau
                # (v_err[:, 2] is 0 * d_tau = 0 and so p_err[:, 2])
                p0 += v0 * SEG[k, 1]
                p1 += v1 * SEG[k, 1]
                p2 += 0.0 * SEG[k, 1]
                SEG[k, 3] = SEG[k, 3] - p0
                SEG[k, 4] = SEG[k, 4] - p1
                SEG[k, 5] = SEG[k, 5] - p2
            r0 = r0 - v0
            r1 = r1 - v1
            r2 = r2 - 0.0
            refine_gyro_bias(F, I, phi0, phi1, phi2, SEG[n - 1, 0] - t0)
        tau_end = SEG[n - 1, 2]
        if tau_end > 0.0:
            c0 = c1 = c2 = 0.0
            for k in range(n):
                frac = SEG[k, 2] / tau_end
                c0 += (frac * r0) * SEG[k, 1]
                c1 += (frac * r1) * SEG[k, 1]
                c2 += (frac * r2) * SEG[k, 1]
                SEG[k, 3] = SEG[k, 3] - c0
                SEG[k, 4] = SEG[k, 4] - c1
                SEG[k, 5] = SEG[k, 5] - c2
        F[S_POS] = F[S_POS] + (SEG[n - 1, 3] - last0)
        F[S_POS + 1] = F[S_POS + 1] + (SEG[n - 1, 4] - last1)
        F[S_POS + 2] = F[S_POS + 2] + (SEG[n - 1, 5] - last2)
        apply_to_history(I, HB, SEG, n)
        I[I_CORR_N] = n
        I[I_CORRECTIONS] += 1
        I[I_EVENTS] |= EV_CORRECTION
    clear_segment(F, I)
    I[I_INTEGRATING] = 0
    I[I_HAS_PULSE] = 0
    I[I_LB_HEAD] = 0
    I[I_LB_N] = 0
    F[S_SPEED_BEFORE] = 0.0


# ---- the step -------------------------------------------------------------------------------------
@njit(cache=True)
def _full(buf, I, n_slot):
    return I[n_slot] >= buf.shape[0]


@njit(cache=True)
def step(F, I, DB, PB, LB, GB, ZB, HB, SEG, DPH, t, gx, gy, gz, ax, ay, az, mag_state,
         mx, my, mz):
    """One sample (PositionPipeline._step). mag_state: 0 none, 1 a reading, 2 a rejected
    (non-finite) reading. Returns ST_*; outputs in the O_* slots, events in I[I_EVENTS]."""
    I[I_EVENTS] = 0
    finite = math.isfinite(t + gx + gy + gz + ax + ay + az)
    # -- checks that need Python before anything changes --
    if finite:
        if (_full(DB, I, I_DB_N) or _full(PB, I, I_PB_N) or _full(LB, I, I_LB_N)
                or _full(GB, I, I_GB_N) or _full(ZB, I, I_ZB_N) or _full(DPH, I, I_DPH_N)
                or (_full(SEG, I, I_SEG_N) and I[I_SEG_N] < MAX_SEGMENT_SAMPLES)
                or (_full(HB, I, I_HB_N) and (I[I_HIST_MAX] < 0 or HB.shape[0] < I[I_HIST_MAX]))):
            if _full(DB, I, I_DB_N):
                I[I_GROW] = B_DB
            elif _full(PB, I, I_PB_N):
                I[I_GROW] = B_PB
            elif _full(LB, I, I_LB_N):
                I[I_GROW] = B_LB
            elif _full(GB, I, I_GB_N):
                I[I_GROW] = B_GB
            elif _full(ZB, I, I_ZB_N):
                I[I_GROW] = B_ZB
            elif _full(DPH, I, I_DPH_N):
                I[I_GROW] = B_DPH
            elif _full(SEG, I, I_SEG_N) and I[I_SEG_N] < MAX_SEGMENT_SAMPLES:
                I[I_GROW] = B_SEG
            else:
                I[I_GROW] = B_HB
            return ST_GROW
        if I[I_ALIGNED] and not I[I_RETUNE_DONE]:
            dt = t - F[S_T_PREV]
            if dt > 0.0:
                if F[S_DT_NOMINAL] == 0.0:
                    F[O_RETUNE_RATE] = 1.0 / dt
                    I[I_RETUNE_FORCE] = 1
                    return ST_RETUNE
                elif not dt > F[P_GAP_FACTOR] * F[S_DT_NOMINAL] and I[I_LP_SECTIONS] > 0:
                    dtn = F[S_DT_NOMINAL] + 0.01 * (dt - F[S_DT_NOMINAL])
                    rate = 1.0 / dtn
                    sr = F[LP_RATE]
                    if not (sr > 0 and abs(rate / sr - 1.0) < 0.1):
                        F[O_RETUNE_RATE] = rate
                        I[I_RETUNE_FORCE] = 0
                        return ST_RETUNE
    I[I_RETUNE_DONE] = 0

    I[I_SAMPLES] += 1
    if not finite:
        I[I_REJ_NONFINITE] += 1
        if I[I_REJ_NONFINITE] == 1 or I[I_REJ_NONFINITE] % 1000 == 0:
            I[I_EVENTS] |= EV_LOG_NONFINITE
        F[O_T] = t
        return ST_REJECTED
    has_mag = mag_state == 1
    if mag_state == 2:
        I[I_REJ_MAG] += 1
    I[I_ACCEPTED] += 1
    g = F[P_G]
    use_mag = has_mag and I[I_USE_MAG] != 0

    F[O_T] = t
    F[O_A:O_A + 3] = 0.0
    if not I[I_ALIGNED]:
        align(F, I, ax, ay, az, has_mag, mx, my, mz, t)
        _output(F, I, HB, t, gx, gy, gz)
        return ST_OK
    dt = t - F[S_T_PREV]
    F[O_DT] = dt
    if dt <= 0.0:
        I[I_DT_RESETS] += 1
        I[I_EVENTS] |= EV_LOG_DT
        realign(F, I, ax, ay, az, has_mag, mx, my, mz, t)
        _output(F, I, HB, t, gx, gy, gz)
        return ST_OK
    if F[S_DT_NOMINAL] == 0.0:
        F[S_DT_NOMINAL] = dt        # (the low-pass was retuned by Python: ST_RETUNE)
    elif dt > F[P_GAP_FACTOR] * F[S_DT_NOMINAL]:
        I[I_GAPS] += 1
        I[I_EVENTS] |= EV_LOG_GAP
        if dt > F[P_REALIGN_GAP]:
            realign(F, I, ax, ay, az, has_mag, mx, my, mz, t)
            _output(F, I, HB, t, gx, gy, gz)
            return ST_OK
        dt = F[S_DT_NOMINAL]
    else:
        F[S_DT_NOMINAL] += 0.01 * (dt - F[S_DT_NOMINAL])
    F[S_T_PREV] = t

    # -- alignment --
    if I[I_ALIGNING]:
        F[S_ALIGN_N] += 1
        F[S_ALIGN_SA] = F[S_ALIGN_SA] + ax
        F[S_ALIGN_SA + 1] = F[S_ALIGN_SA + 1] + ay
        F[S_ALIGN_SA + 2] = F[S_ALIGN_SA + 2] + az
        F[S_ALIGN_SG] = F[S_ALIGN_SG] + gx
        F[S_ALIGN_SG + 1] = F[S_ALIGN_SG + 1] + gy
        F[S_ALIGN_SG + 2] = F[S_ALIGN_SG + 2] + gz
        if has_mag:
            F[S_ALIGN_SM] = F[S_ALIGN_SM] + mx
            F[S_ALIGN_SM + 1] = F[S_ALIGN_SM + 1] + my
            F[S_ALIGN_SM + 2] = F[S_ALIGN_SM + 2] + mz
            F[S_ALIGN_NM] += 1
        if t >= F[S_ALIGNING_UNTIL]:
            finish_alignment(F, I, t)
        else:
            filter_update(F, I, gx - F[S_GYRO_BIAS], gy - F[S_GYRO_BIAS + 1],
                          gz - F[S_GYRO_BIAS + 2], ax, ay, az, use_mag, mx, my, mz, dt,
                          1.0, 1.0)
        _output(F, I, HB, t, gx - F[S_GYRO_BIAS], gy - F[S_GYRO_BIAS + 1],
                gz - F[S_GYRO_BIAS + 2])
        return ST_OK

    # -- orientation --
    wx = gx - F[S_GYRO_BIAS]
    wy = gy - F[S_GYRO_BIAS + 1]
    wz = gz - F[S_GYRO_BIAS + 2]
    lev = I[I_LEVELLING] != 0
    stationary_now = I[I_STATIONARY] != 0
    have_tilt = False
    tx = ty = tz = 0.0
    if stationary_now:
        if I[I_HAS_REST_ACC]:
            have_tilt = True
            tx, ty, tz = F[S_REST_ACC], F[S_REST_ACC + 1], F[S_REST_ACC + 2]
        weight = 1.0 if have_tilt and not lev else 0.0
    else:
        weight = F[P_MOVING_WEIGHT]
        if (not lev and TURN_ACCEL_WEIGHT > weight and F[S_DET_GYRO_STAT] > F[D_TURNING_STAT]
                and F[S_REST_NORM] > 0.0):
            na = math.sqrt(ax * ax + ay * ay + az * az)
            if abs(na - F[S_REST_NORM]) < TURN_ACCEL_TOLERANCE * F[S_REST_NORM]:
                weight = TURN_ACCEL_WEIGHT
    if not have_tilt:
        if lev:
            tx, ty, tz = ax - F[L_BIAS], ay - F[L_BIAS + 1], az - F[L_BIAS + 2]
        else:
            tx, ty, tz = ax, ay, az
    if weight > 0.0:
        na = math.sqrt(tx * tx + ty * ty + tz * tz)
        if abs(na - g) > F[P_ACCEL_REJECTION] * g:
            weight = 0.0
    if I[I_ZRU]:
        iwx, iwy, iwz = zero_rate_update(F, I, ZB, t, dt, wx, wy, wz)
    else:
        iwx, iwy, iwz = wx, wy, wz
    q = filter_update(F, I, iwx, iwy, iwz, tx, ty, tz, use_mag, mx, my, mz, dt, weight, 1.0)
    if lev:
        if I[I_HAS_LEVEL_STEP]:
            q = apply_levelling(F, I, q[0], q[1], q[2], q[3])
            F[S_Q] = q[0]
            F[S_Q + 1] = q[1]
            F[S_Q + 2] = q[2]
            F[S_Q + 3] = q[3]
            I[I_HAS_LEVEL_STEP] = 0
        elif not stationary_now:
            lev_moving(F, dt, q[0], q[1], q[2], q[3], iwx, iwy, iwz)
    if stationary_now:
        update_offset(F, I)

    # -- linear acceleration (ENU) --
    fx, fy, fz = q_rotate(q[0], q[1], q[2], q[3], ax, ay, az)
    if I[I_ACC_OFFSET_EST]:
        o0, o1, o2 = F[S_ACC_OFFSET], F[S_ACC_OFFSET + 1], F[S_ACC_OFFSET + 2]
    else:
        o0 = o1 = o2 = 0.0
    cx, cy, cz = fx - o0, fy - o1, fz - g - o2

    # -- stationary detector, with the speed test --
    was_stationary = stationary_now
    pv0, pv1, pv2 = F[S_PULSE_VEL], F[S_PULSE_VEL + 1], F[S_PULSE_VEL + 2]
    speed = math.sqrt(pv0 * pv0 + pv1 * pv1 + pv2 * pv2)
    may_stop = True
    v_thr = F[P_ZUPT_V_THR]
    if I[I_ZUPT] and v_thr > 0.0:
        may_stop = speed <= v_thr or (F[S_SPEED_BEFORE] > v_thr and
                                      speed <= F[P_ZUPT_RATIO] * F[S_SPEED_BEFORE])
    stationary = det_update(F, I, DB, t, dt, cx, cy, cz, wx, wy, wz, may_stop)
    if not stationary:
        applied, rl0, rl1, rl2 = relevel_after_turn(F, I, DB, LB, t)
        if applied:
            cx, cy, cz = cx - rl0, cy - rl1, cz - rl2
    accelerating = F[S_DET_ACC_STAT] > F[D_ACCEL_GATE]
    if speed > F[S_SPEED_BEFORE]:
        F[S_SPEED_BEFORE] = speed
    I[I_WAS_ACCELERATING] = 1 if accelerating else 0

    # -- conditioning --
    cruise = I[I_CRUISE] != 0
    if cruise:
        dx, dy, dz = cx, cy, cz
    else:
        db = F[P_DEADBAND]
        dx = 0.0 if -db < cx < db else cx
        dy = 0.0 if -db < cy < db else cy
        dz = 0.0 if -db < cz < db else cz
    ap0, ap1, ap2 = lowpass_step(F, I, dx, dy, dz)
    if I[I_INTEGRATE_FILTERED]:
        ai0, ai1, ai2 = ap0, ap1, ap2
    else:
        ai0, ai1, ai2 = dx, dy, dz

    # -- position --
    window = F[P_WINDOW]
    if not stationary and I[I_GYRO_BIAS_EST] and I[I_GYRO_BIAS_MOVING]:
        gyro_bias_in_motion(F, I, GB, t, dt, gx, gy, gz, window)
    if stationary:
        if not was_stationary:
            finish_motion(F, I, SEG, HB)
        r = _push(PB, I, I_PB_HEAD)
        PB[r, 0] = t
        PB[r, 1] = dt
        PB[r, 2] = gx
        PB[r, 3] = gy
        PB[r, 4] = gz
        PB[r, 5] = ax
        PB[r, 6] = ay
        PB[r, 7] = az
        while I[I_PB_N] > 0 and PB[I[I_PB_HEAD], 0] <= t - window:
            o = _pop(PB, I, I_PB_HEAD)
            trust_stationary_sample(F, I, PB[o, 1], PB[o, 2], PB[o, 3], PB[o, 4],
                                    PB[o, 5], PB[o, 6], PB[o, 7])
        if I[I_ZUPT]:
            F[S_VEL:S_VEL + 3] = 0.0
            F[S_PULSE_VEL:S_PULSE_VEL + 3] = 0.0
            hold_back(F, I, LB, t, dt, ai0, ai1, ai2, window)
        else:
            integrate(F, I, SEG, DPH, ai0, ai1, ai2, dt, t)
    else:
        if was_stationary:
            I[I_PB_HEAD] = 0
            I[I_PB_N] = 0
            if lev:
                lev_end_rest(F, I, F[S_Q], F[S_Q + 1], F[S_Q + 2], F[S_Q + 3])
            F[S_Q_REST:S_Q_REST + 4] = F[S_Q:S_Q + 4]
            I[I_HAS_Q_REST] = 1
            lsum = 0.0
            for k in range(I[I_LB_N]):
                lsum += LB[_row(LB, I, I_LB_HEAD, k), 1]
            F[S_SEG_T0] = t - lsum
            F[S_LAST_ACCEL_T] = t
            if F[S_SPEED_BEFORE] > speed:
                F[S_SPEED_BEFORE] = speed
        elif accelerating:
            F[S_LAST_ACCEL_T] = t
        in_pulse = t - F[S_LAST_ACCEL_T] < window
        turning = F[S_DET_GYRO_STAT] > F[D_TURNING_STAT]
        if turning:
            F[S_TURNED_AT] = t
            I[I_SEG_TURNED] = 1
        if in_pulse and t - F[S_TURNED_AT] >= window:
            F[S_PULSE_VEL] = F[S_PULSE_VEL] + ai0 * dt
            F[S_PULSE_VEL + 1] = F[S_PULSE_VEL + 1] + ai1 * dt
            F[S_PULSE_VEL + 2] = F[S_PULSE_VEL + 2] + ai2 * dt
        settling = I[I_HAS_RELEVEL_AT] != 0
        if cruise and (not in_pulse or turning or settling):
            if I[I_HAS_PULSE]:
                end_pulse(F, I, SEG, DPH)
            hold(F, I, SEG, dt, t)
            hold_back(F, I, LB, t, dt, ai0, ai1, ai2, window)
        else:
            if not I[I_INTEGRATING]:
                if cruise:
                    start_pulse(F, I)
                replay_lookback(F, I, LB)
            integrate(F, I, SEG, DPH, ai0, ai1, ai2, dt, t)
    I[I_STATIONARY] = 1 if stationary else 0
    F[O_A] = ap0
    F[O_A + 1] = ap1
    F[O_A + 2] = ap2
    _output(F, I, HB, t, wx, wy, wz)
    return ST_OK


@njit(cache=True)
def _output(F, I, HB, t, wx, wy, wz):
    """PositionPipeline._output and the frame conversion of update() / run_batch."""
    F[O_W] = wx
    F[O_W + 1] = wy
    F[O_W + 2] = wz
    F[O_Q:O_Q + 4] = F[S_Q:S_Q + 4]
    if I[I_HIST_MAX] != 0:
        if I[I_HB_N] >= HB.shape[0]:       # bounded and full: drop the oldest
            _pop(HB, I, I_HB_HEAD)
        r = _push(HB, I, I_HB_HEAD)
        HB[r, 0] = t
        HB[r, 1] = F[S_POS]
        HB[r, 2] = F[S_POS + 1]
        HB[r, 3] = F[S_POS + 2]
    if I[I_NED]:
        m = q_mul(QN_W, QN_X, QN_Y, QN_Z, F[S_Q], F[S_Q + 1], F[S_Q + 2], F[S_Q + 3])
        qn = q_normalize(m[0], m[1], m[2], m[3])
        F[O_Q_FRAME] = qn[0]
        F[O_Q_FRAME + 1] = qn[1]
        F[O_Q_FRAME + 2] = qn[2]
        F[O_Q_FRAME + 3] = qn[3]
        for base, src in ((O_A_FRAME, O_A), (O_POS_FRAME, S_POS), (O_VEL_FRAME, S_VEL)):
            F[base] = F[src + 1]
            F[base + 1] = F[src]
            F[base + 2] = -F[src + 2]
    else:
        F[O_Q_FRAME:O_Q_FRAME + 4] = F[S_Q:S_Q + 4]
        F[O_A_FRAME:O_A_FRAME + 3] = F[O_A:O_A + 3]
        F[O_POS_FRAME:O_POS_FRAME + 3] = F[S_POS:S_POS + 3]
        F[O_VEL_FRAME:O_VEL_FRAME + 3] = F[S_VEL:S_VEL + 3]


@njit(cache=True)
def covariance(F, I, t):
    """PositionPipeline._orientation_covariance, row-major into F[O_COV:O_COV + 9]."""
    if I[I_USE_MAG]:
        yaw_std = YAW_STD_MAG
    else:
        yaw_std = YAW_STD_START + YAW_DRIFT_RATE * py_max(t - F[S_T_ALIGNED], 0.0)
    F[O_COV:O_COV + 9] = 0.0
    F[O_COV] = TILT_VAR_FLOOR
    F[O_COV + 4] = TILT_VAR_FLOOR
    F[O_COV + 8] = yaw_std * yaw_std
    if I[I_LEVELLING] and not math.isnan(F[L_TILT_VAR]):
        v = py_max(F[L_TILT_VAR], TILT_VAR_MIN)
        F[O_COV] = v
        F[O_COV + 4] = v


@njit(cache=True)
def _buf(B, I, k, cols):
    o = I[I_BUF_OFF + k]
    return B[o:o + I[I_BUF_CAP + k], :cols]


@njit(cache=True)
def update_one(F, I, B, t, gx, gy, gz, ax, ay, az, mag_state, mx, my, mz):
    """update(): the step, then the covariance of an estimate. (Few arguments: the call's
    own cost is most of update()'s.)"""
    st = step(F, I, _buf(B, I, 0, 5), _buf(B, I, 1, 8), _buf(B, I, 2, 5), _buf(B, I, 3, 5),
              _buf(B, I, 4, 4), _buf(B, I, 5, 4), _buf(B, I, 6, 6), _buf(B, I, 7, 3),
              t, gx, gy, gz, ax, ay, az, mag_state, mx, my, mz)
    if st == ST_OK:
        covariance(F, I, t)
    # one int for Python: status, the event bits, the stationary flag
    return st + 8 * I[I_EVENTS] + 256 * I[I_STATIONARY]


@njit(cache=True)
def run_rows(F, I, B, t, gyro, accel, mag, start, stop, rows):
    """run_batch: samples start..stop-1 into rows (N, 14): position, q, velocity, linear
    acceleration (output frame), stationary 0/1; a rejected sample repeats the last row.
    Returns (status, next index): ST_OK at stop; ST_GROW / ST_RETUNE before sample i;
    ST_EVENT after sample i-1 had an event for Python (a log line)."""
    last = F[O_LAST_ROW:O_LAST_ROW + 14]
    DB, PB, LB, GB = _buf(B, I, 0, 5), _buf(B, I, 1, 8), _buf(B, I, 2, 5), _buf(B, I, 3, 5)
    ZB, HB, SEG, DPH = _buf(B, I, 4, 4), _buf(B, I, 5, 4), _buf(B, I, 6, 6), _buf(B, I, 7, 3)
    for i in range(start, stop):
        m0, m1, m2 = mag[i, 0], mag[i, 1], mag[i, 2]
        if math.isnan(m0) or math.isnan(m1) or math.isnan(m2):
            ms = 0
        elif math.isfinite(m0) and math.isfinite(m1) and math.isfinite(m2):
            ms = 1
        else:
            ms = 2
        st = step(F, I, DB, PB, LB, GB, ZB, HB, SEG, DPH, t[i], gyro[i, 0], gyro[i, 1],
                  gyro[i, 2], accel[i, 0], accel[i, 1], accel[i, 2], ms, m0, m1, m2)
        if st == ST_GROW or st == ST_RETUNE:
            return st, i
        if st == ST_OK:
            last[0:3] = F[O_POS_FRAME:O_POS_FRAME + 3]
            last[3:7] = F[O_Q_FRAME:O_Q_FRAME + 4]
            last[7:10] = F[O_VEL_FRAME:O_VEL_FRAME + 3]
            last[10:13] = F[O_A_FRAME:O_A_FRAME + 3]
            last[13] = float(I[I_STATIONARY])
        rows[i] = last
        if I[I_EVENTS] & (EV_LOG_NONFINITE | EV_LOG_DT | EV_LOG_GAP):
            return ST_EVENT, i + 1
    return ST_OK, stop
