"""The streaming estimator: one ImuSample in, one Estimate out, causally.

Per sample (all in ENU internally; NED is applied on output):
  1. input checks: non-finite samples are rejected and counted; a zero/negative
     Δt or time going back re-aligns (logged); a gap is counted and integrated
     with the nominal period, a long one re-aligns.
  2. orientation: the selected filter with the gyro minus its estimated bias;
     the accelerometer corrects tilt only when it can be trusted (stationary, or
     weighted by moving_accel_weight; never when | |a| - g | is large). While
     stationary the tilt reference is the accelerometer one detector window
     ago, so that the onset of a move (not yet detected) cannot tilt the estimate.
  3. linear acceleration: R·a − g·up − offset, where offset is the mean
     world-frame residual seen while stationary (accelerometer bias and tilt
     leakage): the causal counterpart of the paper's offset removal.
  4. stationary detector (stationary.py), with the speed estimate as a test.
  5. conditioning: deadband per axis, causal low-pass (published; integrated
     only if integrate_filtered).
  6. position: rectangle double integration in motion; zero velocity while
     stationary; at the end of each motion segment the residual velocity is
     removed over the segment (drift.py) and the live pose jumps to the
     corrected one, reported once in Estimate.correction.
  With motion_model 'cruise' the velocity is held between acceleration pulses.

run_batch in live mode is this object's update() over log.samples().

This module is the 'python' engine, the reference. The 'compiled' engine (parameter engine;
kernel.py in numba, compiled_pipeline.py for the same API) runs the same chain with the same
numbers, about 5x faster through update() and 30x through run_batch.
"""
from __future__ import annotations

import itertools
import logging
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from imu_position.data import ImuLog, ImuSample
from imu_position.estimation import quaternion as Q
from imu_position.estimation.accel_bias import RestLevelling
from imu_position.estimation.conditioning import StreamingLowPass
from imu_position.estimation.config import ESTIMATOR_PARAMETERS, cross_check
from imu_position.estimation.drift import correct_segment, tilt_drift_errors
from imu_position.estimation.orientation import (WorldFrame, initial_attitude, make_filter,
                                                 orientation_to_frame, vector_to_frame)
from imu_position.estimation.stationary import StationaryDetector
from imu_position.parameters import ParameterError, validate

LOG = logging.getLogger('imu_position.estimation')

DEFAULT_HISTORY_LIMIT = 100_000          # samples kept for corrected_history()
MAX_SEGMENT_SAMPLES = 2_000_000          # a motion longer than this is corrected only in part
# Orientation uncertainty model (documented in docs/estimator.md).
TILT_STD_FLOOR = math.radians(1.3)       # unobservable accelerometer bias: ~1.2-1.4 deg
YAW_STD_MAG = math.radians(5.0)
TILT_STD_MIN = math.radians(0.2)         # accelerometer cross-axis errors stay unobserved
YAW_STD_START = math.radians(0.5)
YAW_DRIFT_RATE = math.radians(0.01)      # rad/s residual gyro bias after estimation
GYRO_QUIET_S = 0.5                       # angular-rate quiet this long before bias-in-motion
RAIL_COS = math.cos(math.radians(20.0))  # a pulse this close to the learned rail is on it
TURN_ACCEL_WEIGHT = 0.5                  # tilt correction weight while turning with |a| = rest
TURN_ACCEL_TOLERANCE = 0.01              # ... within 1 % of the at-rest magnitude
RAIL_COLLINEAR = 0.97                    # share of pulse energy on the first axis for a rail
RAIL_MIN_PULSE = 0.03                    # m/s: pulses that teach the rail direction
GYRO_QUIET_RATE = 0.02                   # rad/s (1.1 °/s) rms: "not turning" for bias-in-motion


_COV_TEMPLATE = np.diag([TILT_STD_FLOOR ** 2, TILT_STD_FLOOR ** 2, 0.0])


@dataclass
class SegmentCorrection:
    """Made when a motion segment ends in a stationary period."""
    t: np.ndarray                 # (K,) stamps of the corrected samples
    position: np.ndarray          # (K, 3) corrected positions (world)


@dataclass
class Estimate:
    t: float
    orientation: np.ndarray       # (4,) w, x, y, z sensor -> world
    orientation_covariance: np.ndarray  # (3, 3) rad^2 (roll, pitch, yaw about world axes)
    angular_velocity: np.ndarray  # (3,) rad/s sensor frame, bias-corrected
    linear_acceleration: np.ndarray  # (3,) m/s^2 world frame, gravity removed
    position: np.ndarray          # (3,) m world, starts at 0
    velocity: np.ndarray          # (3,) m/s world
    stationary: bool
    correction: Optional[SegmentCorrection] = None


@dataclass
class BatchResult:
    t: np.ndarray                 # (N,) s
    position: np.ndarray          # (N, 3) m world
    orientation: np.ndarray       # (N, 4) w, x, y, z
    velocity: np.ndarray          # (N, 3) m/s world
    stationary: np.ndarray        # (N,) bool
    linear_acceleration: np.ndarray  # (N, 3) m/s^2 world, conditioned (for plots)
    mode: str = 'live'
    stats: dict = field(default_factory=dict)
    corrections: int = 0

    def __len__(self) -> int:
        return len(self.t)


def _rows_to_frame(rows: np.ndarray, frame: WorldFrame) -> np.ndarray:
    """(K, 3) ENU rows expressed in `frame` (vector_to_frame on every row), a new array."""
    if frame is WorldFrame.NED:
        return np.column_stack([rows[:, 1], rows[:, 0], -rows[:, 2]])
    return rows.copy()


_FLOAT64 = np.dtype(np.float64)
_NAN_ROW = (math.nan,) * 13 + (False,)   # a row before any accepted sample


def _plain(v):
    """A 1-D float64 array as a list of Python floats, anything else as it is: the same
    values, but element access and arithmetic without numpy scalars (ImuSample holds arrays)."""
    if type(v) is np.ndarray and v.dtype is _FLOAT64 and v.ndim == 1:
        return v.tolist()
    return v


def _rows_array(rows: list) -> np.ndarray:
    """(K, 3) float array of a list of 3-tuples (np.array(rows), without its per-row cost)."""
    return np.fromiter(itertools.chain.from_iterable(rows), float, 3 * len(rows)).reshape(-1, 3)


def _finite3(v) -> bool:
    return (v is not None and len(v) == 3 and math.isfinite(v[0]) and math.isfinite(v[1])
            and math.isfinite(v[2]))


def checked_inputs(t: float, gyro, accel) -> tuple:
    """(gx, gy, gz, ax, ay, az, finite): the sample's readings as floats, finite False (and the
    readings NaN) when gyro or accel is not 3 finite numbers or t is not finite."""
    gyro, accel = _plain(gyro), _plain(accel)
    # one sum: NaN and ±inf propagate (inf - inf is NaN)
    try:
        finite = (len(gyro) == 3 and len(accel) == 3 and
                  math.isfinite(t + gyro[0] + gyro[1] + gyro[2] + accel[0] + accel[1] + accel[2]))
    except TypeError:
        finite = False
    if not finite:
        return (math.nan,) * 6 + (False,)
    return (float(gyro[0]), float(gyro[1]), float(gyro[2]), float(accel[0]), float(accel[1]),
            float(accel[2]), True)


_ENGINES_LOGGED: set = set()


def resolve_engine(requested: str = 'auto') -> str:
    """The engine a pipeline with parameter engine=`requested` runs on: 'compiled' (numba,
    compiled_pipeline.py) or 'python' (this module). 'auto' is compiled when numba imports;
    'compiled' without numba is a ParameterError. Logs the choice once per process."""
    spec = next(s for s in ESTIMATOR_PARAMETERS if s.name == 'engine')
    requested = spec.coerce(requested)
    if requested == 'python':
        return 'python'
    try:
        import numba
        # (the kernel compiles, or loads numba's cache, when the first pipeline is made)
        from imu_position.estimation import kernel  # noqa: F401
    except ImportError as exc:
        if requested == 'compiled':
            raise ParameterError(f"engine 'compiled' needs numba and the kernel, which do not "
                                 f"import here ({exc}); install numba or use engine 'auto' or "
                                 f"'python'") from None
        if 'python' not in _ENGINES_LOGGED:
            _ENGINES_LOGGED.add('python')
            LOG.info('estimator engine: python (the compiled one does not import: %s)', exc)
        return 'python'
    if 'compiled' not in _ENGINES_LOGGED:
        _ENGINES_LOGGED.add('compiled')
        LOG.info('estimator engine: compiled (numba %s)', numba.__version__)
    return 'compiled'


class PositionPipeline:
    """Streaming orientation and position. See the module docstring for the chain.

    PositionPipeline(params) is the compiled engine (compiled_pipeline.CompiledPositionPipeline,
    a subclass with the same API and numbers) when params['engine'] resolves to 'compiled';
    this class's own code is the 'python' engine, the reference."""

    engine = 'python'

    def __new__(cls, params: Optional[dict] = None, *args, **kwargs):
        if cls is PositionPipeline and resolve_engine((params or {}).get('engine', 'auto')) \
                == 'compiled':
            from imu_position.estimation.compiled_pipeline import CompiledPositionPipeline
            return super().__new__(CompiledPositionPipeline)
        return super().__new__(cls)

    def __init__(self, params: Optional[dict] = None,
                 history_limit: Optional[int] = DEFAULT_HISTORY_LIMIT):
        self.params = validate(ESTIMATOR_PARAMETERS, params or {}, cross_check=cross_check)
        self.history_limit = history_limit
        self.stats = {'samples': 0, 'accepted': 0, 'rejected_nonfinite': 0,
                      'rejected_mag_nonfinite': 0, 'dt_resets': 0, 'gaps': 0, 'realigns': 0,
                      'corrections': 0, 'stationary_periods': 0}
        self.gyro_bias = [0.0, 0.0, 0.0]
        self._bias_weight = 0.0
        self.acc_offset = [0.0, 0.0, 0.0]
        self.history: deque = deque(maxlen=history_limit)
        self._dt_nominal = 0.0
        self._last_row = _NAN_ROW         # run_rows: what a rejected sample repeats
        self._configure(self.params, initial=True)
        self._start()

    # ---- configuration -------------------------------------------------------------------
    def _configure(self, p: dict, initial: bool = False) -> None:
        self.frame = WorldFrame(p['world_frame'])
        if initial or p['filter_type'] != self.filter.name:
            q_keep = None if initial else self.filter.q
            self.filter = make_filter(p['filter_type'], p)
            if q_keep is not None:
                self.filter.reset(q_keep)
        else:
            f = self.filter
            if f.name == 'complementary':
                f.alpha, f.time_constant = p['alpha'], p['time_constant']
            elif f.name == 'mahony':
                f.kp, f.ki = p['mahony_kp'], p['mahony_ki']
            else:
                f.beta = p['madgwick_beta']
        rate = 1.0 / self._dt_nominal if self._dt_nominal else 0.0
        if initial or (p['lowpass_hz'], p['lowpass_order']) != (self.lowpass.cutoff_hz,
                                                                 self.lowpass.order):
            self.lowpass = StreamingLowPass(p['lowpass_hz'], p['lowpass_order'], rate)
        det_args = (p['stationary_window'], p['stationary_acc_threshold'],
                    p['stationary_gyro_threshold'], p['stationary_min_duration'],
                    p['stationary_timeout'])
        if initial:
            self.detector = StationaryDetector(*det_args)
        else:
            d = self.detector
            d.window, d.acc_threshold, d.gyro_threshold, d.min_duration, d.timeout = det_args
        self.params = p
        self._cruise = p['motion_model'] == 'cruise'
        # derived thresholds, computed once per parameter set (same expressions as before)
        self._turning_stat = p['stationary_gyro_threshold'] ** 2     # gyro_stat above: turning
        quiet_rate = min(p['stationary_gyro_threshold'], GYRO_QUIET_RATE)
        self._quiet_stat = quiet_rate * quiet_rate                   # gyro_stat below: quiet
        self._quiet_rate2 = 25.0 * quiet_rate * quiet_rate          # |ω|² now below: quiet
        self._accel_gate = p['deadband'] if p['deadband'] > 0.0 else p['stationary_acc_threshold']
        self._configure_levelling(p)

    def _configure_levelling(self, p: dict) -> None:
        """The bias-aware levelling at rest (accel_bias.py), kept across resets like the gyro bias."""
        args = (p['g'], p['accel_bias_prior'], p['accel_model_error'], p['acc_offset_time_constant'])
        if not p['accel_bias_estimation']:
            self.levelling = None
        elif getattr(self, 'levelling', None) is None:
            self.levelling = RestLevelling(*args)
        else:
            self.levelling.configure(*args)

    def set_parameters(self, changes: dict) -> None:
        """Validate the whole new set, then apply it without a restart (or raise ParameterError)."""
        new = validate(ESTIMATOR_PARAMETERS, changes, base=self.params, cross_check=cross_check)
        if new['engine'] != self.params['engine']:
            raise ParameterError('engine is read-only: it is chosen when the pipeline starts')
        self._configure(new)

    # ---- state ---------------------------------------------------------------------------
    def _start(self) -> None:
        """Fresh motion state; the orientation re-aligns on the next sample."""
        self.aligned = False
        self._t_prev = None
        self.position = [0.0, 0.0, 0.0]
        self.velocity = [0.0, 0.0, 0.0]
        self.stationary = True
        self.detector.reset()
        self.lowpass.reset()
        self._pending: deque = deque()    # stationary samples younger than one window
        self._lookback: deque = deque()   # (t, dt, ax, ay, az) held back, last window
        self._rest_acc = None             # at-rest accelerometer mean (sensor frame)
        self._rest_weight = 0.0
        self._q_rest = None               # attitude when the last rest ended
        self._rest_norm = 0.0             # |at-rest mean| (kept across rests: the bias scale)
        self._clear_segment()
        self._integrating = False
        self._t_aligned = 0.0
        self._aligning_until = -math.inf
        self._align_sum = None
        self._last_accelerating_t = -math.inf
        self._was_accelerating = False
        self._speed_before_pulse = 0.0
        self._pulse_velocity = [0.0, 0.0, 0.0]
        self._pulse = None
        self._gyro_pending: deque = deque()
        self._gyro_quiet_time = 0.0
        self._turned_at = -math.inf
        self._relevel_at = None
        self._rail_m = np.zeros((3, 3))
        self._rail_count = 0
        self._rate_quiet_time = 0.0
        self._zaru_held: deque = deque()
        self._level_step = None           # levelling correction due at the next sample
        self._q_align = None              # attitude set by the last alignment (heading reference)

    def reset(self) -> None:
        """Zero position and velocity and re-align from the next samples (biases are kept)."""
        self._start()
        self.history.clear()

    def _clear_segment(self) -> None:
        self._segment_t: list = []
        self._segment_dt: list = []
        self._segment_tau: list = []
        self._segment_p: list = []
        self._tau = 0.0
        self._segment_t0 = 0.0
        self._segment_turned = False

    def _align(self, accel, mag, t) -> None:
        """Start an alignment: attitude from this sample now, refined by the mean later."""
        use_mag = mag if self.params['use_magnetometer'] else None
        self.filter.reset(initial_attitude(accel, use_mag))
        self.aligned = True
        self._t_aligned = t
        self._t_prev = t
        self.velocity = [0.0, 0.0, 0.0]
        self.stationary = True
        self.detector.reset()
        self._pending.clear()
        self._lookback.clear()
        self._clear_segment()
        self._integrating = False
        self._pulse = None
        self._aligning_until = t + self.params['alignment_time']
        self._align_sum = [1, list(accel), [0.0, 0.0, 0.0], list(mag) if mag else [0.0] * 3,
                           1 if mag else 0]
        self._rest_acc = None
        self._rest_weight = 0.0
        self._level_step = None

    def _accumulate_alignment(self, gx, gy, gz, ax, ay, az, mag) -> None:
        s = self._align_sum
        s[0] += 1
        s[1] = [s[1][0] + ax, s[1][1] + ay, s[1][2] + az]
        s[2] = [s[2][0] + gx, s[2][1] + gy, s[2][2] + gz]
        if mag is not None:
            s[3] = [s[3][0] + mag[0], s[3][1] + mag[1], s[3][2] + mag[2]]
            s[4] += 1

    def _finish_alignment(self, t) -> None:
        """The sensor was at rest: mean accel gives tilt, mean gyro the bias, |a| − g the offset."""
        n, sa, sg, sm, nm = self._align_sum
        p = self.params
        acc = [v / n for v in sa]
        mag = [v / nm for v in sm] if nm and p['use_magnetometer'] else None
        lev = self.levelling
        self.filter.reset(initial_attitude(lev.corrected(*acc) if lev else acc, mag))
        self._q_align = self.filter.q
        if lev is not None:
            lev.realign()
        duration = max(t - self._t_aligned, 1e-9)
        if p['gyro_bias_estimation'] and n > 1:
            # the first sample's gyro was not summed
            mean_g = [v / (n - 1) for v in sg]
            w = min(self._bias_weight + duration, p['gyro_bias_time_constant'])
            k = duration / w
            b = self.gyro_bias
            self.gyro_bias = [b[i] + k * (mean_g[i] - b[i]) for i in range(3)]
            self._bias_weight = w
        self._rest_acc = acc
        self._rest_weight = duration
        self._rest_norm = math.sqrt(sum(v * v for v in acc))
        self._update_offset()
        self._align_sum = None
        self._aligning_until = -math.inf

    def _update_offset(self) -> None:
        """Offset = what the at-rest mean accelerometer leaves after rotation and gravity."""
        if not self.params['acc_offset_estimation'] or self._rest_acc is None:
            return
        fx, fy, fz = Q.rotate(self.filter.q, self._rest_acc)
        self.acc_offset = [fx, fy, fz - self.params['g']]

    # ---- the per-sample step -------------------------------------------------------------
    def update(self, sample: ImuSample) -> Optional[Estimate]:
        """Process one sample; None when it was rejected (counted in stats)."""
        out = self._step(sample.t, sample.gyro, sample.accel, sample.mag)
        if out is None:
            return None
        t, q, w, a_pub, stationary, correction = out
        pos, vel = self.position, self.velocity
        if self.frame is WorldFrame.NED:
            a_pub, pos, vel = (vector_to_frame(v, WorldFrame.NED) for v in (a_pub, pos, vel))
        # positional: Estimate's field order (t, orientation, covariance, angular velocity,
        # linear acceleration, position, velocity, stationary, correction)
        return Estimate(t, np.array(q), self._orientation_covariance(t), np.array(w),
                        np.array(a_pub), np.array(pos), np.array(vel), stationary, correction)

    def _step(self, t, gyro, accel, mag):
        st = self.stats
        st['samples'] += 1
        t = float(t)
        gx, gy, gz, ax, ay, az, finite = checked_inputs(t, gyro, accel)
        if not finite:
            st['rejected_nonfinite'] += 1
            if st['rejected_nonfinite'] == 1 or st['rejected_nonfinite'] % 1000 == 0:
                LOG.warning('rejected a non-finite sample at t=%s (%d so far)', t,
                            st['rejected_nonfinite'])
            return None
        if mag is not None:
            mag = _plain(mag)
            if _finite3(mag):
                mag = (float(mag[0]), float(mag[1]), float(mag[2]))
            else:
                st['rejected_mag_nonfinite'] += 1
                mag = None
        st['accepted'] += 1
        p = self.params
        zero = (0.0, 0.0, 0.0)

        if not self.aligned:
            self._align((ax, ay, az), mag, t)
            return self._output(t, gx, gy, gz, zero, None)
        dt = t - self._t_prev
        if dt <= 0.0:
            st['dt_resets'] += 1
            LOG.warning('time did not advance (dt = %.6f s at t = %.6f s): re-aligning', dt, t)
            self._realign((ax, ay, az), mag, t)
            return self._output(t, gx, gy, gz, zero, None)
        if self._dt_nominal == 0.0:
            self._dt_nominal = dt
            self.lowpass.retune(1.0 / dt, force=True)
        elif dt > p['gap_factor'] * self._dt_nominal:
            st['gaps'] += 1
            LOG.warning('gap of %.3f s before t = %.3f s (nominal step %.4f s)', dt, t,
                        self._dt_nominal)
            if dt > p['realign_gap']:
                self._realign((ax, ay, az), mag, t)
                return self._output(t, gx, gy, gz, zero, None)
            dt = self._dt_nominal
        else:
            self._dt_nominal += 0.01 * (dt - self._dt_nominal)
            if self.lowpass.sections:
                self.lowpass.retune(1.0 / self._dt_nominal)
        self._t_prev = t
        g = p['g']
        use_mag = mag if p['use_magnetometer'] else None

        # -- alignment: assumed at rest; average, then set attitude, bias and offset --
        if self._align_sum is not None:
            self._accumulate_alignment(gx, gy, gz, ax, ay, az, mag)
            if t >= self._aligning_until:
                self._finish_alignment(t)
            else:
                b = self.gyro_bias
                self.filter.update(gx - b[0], gy - b[1], gz - b[2], ax, ay, az, use_mag, dt)
            return self._output(t, gx - self.gyro_bias[0], gy - self.gyro_bias[1],
                                gz - self.gyro_bias[2], zero, None)

        # -- orientation --
        b = self.gyro_bias
        wx, wy, wz = gx - b[0], gy - b[1], gz - b[2]
        lev = self.levelling
        if self.stationary:
            tilt = self._rest_acc                 # at-rest mean, samples ≥ one window old
            # (with the levelling filter the at-rest correction is its update, in
            # _trust_stationary_sample)
            weight = 1.0 if tilt is not None and lev is None else 0.0
        else:
            tilt = None
            weight = p['moving_accel_weight']
            d = self.detector
            if (lev is None and TURN_ACCEL_WEIGHT > weight and d.gyro_stat > self._turning_stat
                    and self._rest_norm > 0.0):
                # Turning on the spot (a gantry): |a| equal to its at-rest value means no linear
                # acceleration, so the accelerometer can hold the tilt against gyro scale errors.
                # (Not with the levelling filter: it needs the attitude carried across a turn by
                # the gyro alone, which is what makes the bias observable; it allows for the
                # gyro's scale error itself.)
                na = math.sqrt(ax * ax + ay * ay + az * az)
                if abs(na - self._rest_norm) < TURN_ACCEL_TOLERANCE * self._rest_norm:
                    weight = TURN_ACCEL_WEIGHT
        if tilt is None:
            tilt = (ax, ay, az) if lev is None else lev.corrected(ax, ay, az)
        if weight > 0.0:
            na = math.sqrt(tilt[0] * tilt[0] + tilt[1] * tilt[1] + tilt[2] * tilt[2])
            if abs(na - g) > p['accel_rejection'] * g:
                weight = 0.0
        if p['zero_rate_update']:
            iwx, iwy, iwz = self._zero_rate_update(t, dt, wx, wy, wz, p)
        else:
            iwx, iwy, iwz = wx, wy, wz
        # (positional: ..., dt, accel_weight, mag_weight)
        q = self.filter.update(iwx, iwy, iwz, tilt[0], tilt[1], tilt[2], use_mag, dt, weight, 1.0)
        if lev is not None:
            if self._level_step is not None:      # the levelling update of the last sample
                q = self.filter.q = self._apply_levelling(q, self._level_step)
                self._level_step = None
            elif not self.stationary:
                lev.moving(dt, q, iwx, iwy, iwz)
        if self.stationary:
            self._update_offset()

        # -- linear acceleration in the world (ENU) --
        fx, fy, fz = Q.rotate(q, (ax, ay, az))
        o = self.acc_offset if p['acc_offset_estimation'] else zero
        if not p['acc_offset_estimation']:
            o = (0.0, 0.0, 0.0)
        cx, cy, cz = fx - o[0], fy - o[1], fz - g - o[2]

        # -- stationary detector, with the speed test --
        was_stationary = self.stationary
        # The speed test uses the velocity gained in acceleration pulses only: between
        # pulses a cruise adds nothing but drift, which must not hide a stop.
        v = self._pulse_velocity
        speed = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        may_stop = True
        v_thr = p['zupt_velocity_threshold']
        if p['zupt'] and v_thr > 0.0:
            # a stop removes most of the highest speed this motion reached
            may_stop = speed <= v_thr or (self._speed_before_pulse > v_thr and
                                          speed <= p['zupt_speed_ratio'] * self._speed_before_pulse)
        stationary = self.detector.update(t, dt, cx, cy, cz, wx, wy, wz, may_stop)
        if not stationary:
            relevel = self._relevel_after_turn(t, p)
            if relevel is not None:
                cx, cy, cz = cx - relevel[0], cy - relevel[1], cz - relevel[2]
        # "Accelerating": the window-mean |linear acceleration| is above the deadband. Below
        # it the acceleration counts as zero (the paper's deadband, applied where the noise
        # is averaged down instead of on single noisy samples, where it would bias pulses).
        accelerating = self.detector.acc_stat > self._accel_gate
        if speed > self._speed_before_pulse:
            self._speed_before_pulse = speed          # the peak pulse speed of this motion
        self._was_accelerating = accelerating

        # -- conditioning --
        if self._cruise:
            dx, dy, dz = cx, cy, cz
        else:   # the paper's per-sample, per-axis deadband
            db = p['deadband']
            dx = 0.0 if -db < cx < db else cx
            dy = 0.0 if -db < cy < db else cy
            dz = 0.0 if -db < cz < db else cz
        a_pub = self.lowpass.step((dx, dy, dz))
        a_int = a_pub if p['integrate_filtered'] else (dx, dy, dz)

        # -- position --
        window = p['stationary_window']
        correction = None
        if not stationary and p['gyro_bias_estimation'] and p['gyro_bias_while_moving']:
            self._gyro_bias_in_motion(t, dt, gx, gy, gz, window)
        if stationary:
            if not was_stationary:
                correction = self._finish_motion()
            self._pending.append((t, dt, gx, gy, gz, ax, ay, az))
            while self._pending and self._pending[0][0] <= t - window:
                self._trust_stationary_sample(self._pending.popleft())
            if p['zupt']:
                self.velocity = [0.0, 0.0, 0.0]
                self._pulse_velocity = [0.0, 0.0, 0.0]
                self._hold_back(t, dt, a_int, window)
            else:
                self._integrate(a_int, dt, t)
        else:
            if was_stationary:
                self._pending.clear()          # may hold the onset of this motion
                if self.levelling is not None:
                    self.levelling.end_rest(self.filter.q)
                self._q_rest = self.filter.q
                self._segment_t0 = t - sum(e[1] for e in self._lookback)
                self._last_accelerating_t = t
                if self._speed_before_pulse > speed:
                    self._speed_before_pulse = speed
            elif accelerating:
                self._last_accelerating_t = t
            in_pulse = t - self._last_accelerating_t < window
            # Only pulses without rotation count for the stop test: while the sensor turns the
            # accelerometer bias (absorbed into tilt at rest) leaks and looks like acceleration.
            turning = self.detector.gyro_stat > self._turning_stat
            if turning:
                self._turned_at = t
                self._segment_turned = True
            if in_pulse and t - self._turned_at >= window:
                pv = self._pulse_velocity
                self._pulse_velocity = [pv[0] + a_int[0] * dt, pv[1] + a_int[1] * dt,
                                        pv[2] + a_int[2] * dt]
            settling = self._relevel_at is not None   # a turn just ended: offset not re-levelled
            if self._cruise and (not in_pulse or turning or settling):
                # (a gantry turns on the spot or at constant velocity; while it turns, and until
                # the offset is re-levelled after the turn, the accelerometer shows mostly its
                # own bias moving to other axes)
                # between pulses a linear unit cruises: hold the velocity
                if self._pulse is not None:
                    self._end_pulse()
                self._hold(dt, t)
                self._hold_back(t, dt, a_int, window)
            else:
                if not self._integrating:
                    if self._cruise:
                        self._start_pulse()
                    self._replay_lookback()
                self._integrate(a_int, dt, t)
        self.stationary = stationary
        return self._output(t, wx, wy, wz, a_pub, correction)

    # ---- helpers of _step ----------------------------------------------------------------
    def _hold_back(self, t, dt, a, window) -> None:
        """Keep the last window of samples that were not integrated, for a late motion onset."""
        self._integrating = False
        lb = self._lookback
        lb.append((t, dt, a[0], a[1], a[2]))
        while lb and lb[0][0] <= t - window:
            lb.popleft()

    def _start_pulse(self) -> None:
        self._pulse = {'v0': list(self.velocity), 'tau0': self._tau, 't0': self._t_prev,
                       'peak': 0.0,
                       'seg0': len(self._segment_t), 'dp': [0.0, 0.0, 0.0], 'dp_hist': []}

    def _end_pulse(self) -> None:
        """A pulse ended. One that changed the velocity by less than cruise_min_pulse was
        noise or drift crossing the deadband, not a real acceleration: undo it."""
        pulse, self._pulse = self._pulse, None
        v, v0 = self.velocity, pulse['v0']
        dv = [v[0] - v0[0], v[1] - v0[1], v[2] - v0[2]]
        # the largest velocity change during the pulse: a whole move without cruise (speed up,
        # slow down) nets ~0 but is no blip
        if pulse['peak'] >= self.params['cruise_min_pulse']:
            if self.params['rail_constraint']:
                if pulse['t0'] <= self._turned_at:
                    # it turned since the pulse began: the rail (if any) is not known any more
                    self._rail_m = np.zeros((3, 3))
                    self._rail_count = 0
                else:
                    self._project_on_rail(pulse, dv)
            return
        self.stats['pulses_undone'] = self.stats.get('pulses_undone', 0) + 1
        dp = pulse['dp']
        self.velocity = list(v0)
        self.position = [self.position[i] - dp[i] for i in range(3)]
        pv = self._pulse_velocity
        self._pulse_velocity = [pv[i] - dv[i] for i in range(3)]
        self._tau = pulse['tau0']
        seg_p, seg_tau, tau0 = self._segment_p, self._segment_tau, pulse['tau0']
        for k, (hx, hy, hz) in zip(range(pulse['seg0'], len(seg_p)), pulse['dp_hist']):
            row = seg_p[k]
            seg_p[k] = (row[0] - hx, row[1] - hy, row[2] - hz)
            seg_tau[k] = tau0

    def _project_on_rail(self, pulse, dv) -> None:
        """A linear unit moves along one line: once the pulses so far agree on a direction u,
        a pulse within RAIL_ANGLE of ±u keeps only its component along u (the rest is noise)."""
        dv_arr = np.array(dv)
        norm = float(np.linalg.norm(dv_arr))
        if self._rail_count >= 2:
            w, vecs = np.linalg.eigh(self._rail_m)
            u = vecs[:, -1]
            # only a rail if all pulses so far lie on one line (first eigenvalue dominates)
            collinear = w[-1] >= RAIL_COLLINEAR * max(float(w.sum()), 1e-12)
            if collinear and abs(dv_arr @ u) >= RAIL_COS * norm:
                self.stats['pulses_on_rail'] = self.stats.get('pulses_on_rail', 0) + 1
                along = (dv_arr @ u) * u - dv_arr
                dp = np.array(pulse['dp'])
                dp_fix = (dp @ u) * u - dp
                self.velocity = [self.velocity[i] + float(along[i]) for i in range(3)]
                self._pulse_velocity = [self._pulse_velocity[i] + float(along[i]) for i in range(3)]
                self.position = [self.position[i] + float(dp_fix[i]) for i in range(3)]
                seg_p, k0 = self._segment_p, pulse['seg0']
                hist = pulse['dp_hist'][:max(len(seg_p) - k0, 0)]
                if hist:
                    # every row at once; vecdot is the same per-row dot as h @ u
                    h = np.array(hist)
                    fixes = (np.vecdot(h, u)[:, None] * u - h).tolist()
                    for k, (fx, fy, fz) in enumerate(fixes, start=k0):
                        row = seg_p[k]
                        seg_p[k] = (row[0] + fx, row[1] + fy, row[2] + fz)
        if norm >= RAIL_MIN_PULSE:
            self._rail_m += np.outer(dv_arr, dv_arr)
            self._rail_count += 1

    def _replay_lookback(self) -> None:
        """Motion is detected up to a window late: integrate what was held back."""
        dvx = dvy = dvz = dpx = dpy = dpz = 0.0
        for (_, dt, ax, ay, az) in self._lookback:
            dvx += ax * dt
            dvy += ay * dt
            dvz += az * dt
            dpx += dvx * dt
            dpy += dvy * dt
            dpz += dvz * dt
            self._tau += dt
        self._lookback.clear()
        v, pos = self.velocity, self.position
        if self._pulse is not None:
            d = self._pulse['dp']
            self._pulse['dp'] = [d[0] + dpx, d[1] + dpy, d[2] + dpz]
        self.velocity = [v[0] + dvx, v[1] + dvy, v[2] + dvz]
        pv = self._pulse_velocity
        self._pulse_velocity = [pv[0] + dvx, pv[1] + dvy, pv[2] + dvz]
        self.position = [pos[0] + dpx, pos[1] + dpy, pos[2] + dpz]
        self._integrating = True

    def _integrate(self, a, dt, t) -> None:
        v, pos = self.velocity, self.position
        vx, vy, vz = v[0] + a[0] * dt, v[1] + a[1] * dt, v[2] + a[2] * dt
        self.velocity = [vx, vy, vz]
        self.position = [pos[0] + vx * dt, pos[1] + vy * dt, pos[2] + vz * dt]
        self._tau += dt
        self._integrating = True
        pulse = self._pulse
        if pulse is not None:
            v0, d = pulse['v0'], pulse['dp']
            pulse['dp'] = d = [d[0] + (vx - v0[0]) * dt, d[1] + (vy - v0[1]) * dt,
                               d[2] + (vz - v0[2]) * dt]
            change = math.sqrt((vx - v0[0]) ** 2 + (vy - v0[1]) ** 2 + (vz - v0[2]) ** 2)
            if change > pulse['peak']:
                pulse['peak'] = change
            if self.params['drift_correction']:
                pulse['dp_hist'].append(d)
        self._record_segment(t, dt)

    def _hold(self, dt, t) -> None:
        v, pos = self.velocity, self.position
        self.position = [pos[0] + v[0] * dt, pos[1] + v[1] * dt, pos[2] + v[2] * dt]
        self._record_segment(t, dt)

    def _record_segment(self, t, dt) -> None:
        if not self.params['drift_correction'] or len(self._segment_t) >= MAX_SEGMENT_SAMPLES:
            return
        self._segment_t.append(t)
        self._segment_dt.append(dt)
        self._segment_tau.append(self._tau)
        self._segment_p.append(tuple(self.position))

    def _finish_motion(self) -> Optional[SegmentCorrection]:
        """A motion segment ended at rest: remove its drift (drift.py).

        When the at-rest accelerometer mean of the previous rest still applies (the
        sensor's gravity direction turned by less than rest_memory_angle), it shows at
        once how far the tilt drifted while moving; that part of the drift (gravity
        leaking through a linearly growing tilt error) is removed first, and its rate
        refines the gyro bias. The residual velocity left is removed in proportion to
        the integration time.
        """
        self.stats['stationary_periods'] += 1
        p = self.params
        out = None
        keep_rest = False
        if self._rest_acc is not None and self._q_rest is not None:
            up_then = Q.rotate_inverse(self._q_rest, (0.0, 0.0, 1.0))
            up_now = Q.rotate_inverse(self.filter.q, (0.0, 0.0, 1.0))
            cos_a = max(-1.0, min(1.0, sum(a * b for a, b in zip(up_then, up_now))))
            keep_rest = math.degrees(math.acos(cos_a)) <= p['rest_memory_angle']
        if not keep_rest:
            self._rest_acc = None
            self._rest_weight = 0.0
        if self._segment_t and p['drift_correction']:
            pos = _rows_array(self._segment_p)
            t_arr = np.array(self._segment_t)
            dt_arr = np.array(self._segment_dt)
            tau_arr = np.array(self._segment_tau)
            residual = np.array(self.velocity)
            if keep_rest and not self._segment_turned:
                # (a turn's tilt error comes from gyro scale/misalignment, not from a bias
                # drifting linearly in time: only the linear correction below applies then)
                phi = self._tilt_error()
                d_tau = np.diff(np.concatenate([[tau_arr[0] - dt_arr[0]], tau_arr]))
                v_err, p_err = tilt_drift_errors(t_arr, dt_arr, d_tau, self._segment_t0, phi,
                                                 p['g'])
                pos = pos - p_err
                residual = residual - v_err[-1]
                self._refine_gyro_bias(phi, t_arr[-1] - self._segment_t0)
            fixed = correct_segment(pos, dt_arr, tau_arr, residual)
            shift = fixed[-1] - np.array(self._segment_p[-1])
            self.position = [float(x) for x in (np.array(self.position) + shift)]
            self._apply_to_history(t_arr, fixed)
            out = SegmentCorrection(t=t_arr, position=_rows_to_frame(fixed, self.frame))
            self.stats['corrections'] += 1
        self._clear_segment()
        self._integrating = False
        self._pulse = None
        self._lookback.clear()
        self._speed_before_pulse = 0.0
        return out

    def _apply_levelling(self, q, step):
        """Apply a levelling update: tilt the estimate about a world horizontal axis by `step`.

        Without a magnetometer the heading is defined by the alignment (yaw 0: sensor x's
        horizontal projection along world +x), computed from the up the estimate had then.
        When the levelling filter finds a better up, that reference moves too: the estimate is
        rebuilt as the alignment attitude from the better up (carried back through what the
        gyro turned since) followed by that same turn, which corrects the tilt the same way and
        the heading the alignment got wrong with it."""
        q_tilted = self.levelling.apply(q, step)
        if self.params['use_magnetometer'] or self._q_align is None:
            return q_tilted
        turned = Q.multiply(Q.conjugate(self._q_align), q)        # q = q_align ⊗ turned
        up_then = Q.rotate(turned, Q.rotate_inverse(q_tilted, (0.0, 0.0, 1.0)))
        self._q_align = initial_attitude(up_then)
        return Q.normalize(Q.multiply(self._q_align, turned))

    def _tilt_error(self) -> np.ndarray:
        """World rotation vector (horizontal) that takes the estimate's up to the last rest's."""
        # The estimate's own up when that rest ended: what it turned since is the drift. (The
        # at-rest mean itself would add whatever the filter had not converged to, or, with the
        # levelling filter, the accelerometer bias it found.)
        ref = Q.rotate_inverse(self._q_rest, (0.0, 0.0, 1.0))
        vx, vy, vz = Q.rotate(self.filter.q, ref)
        s = math.hypot(vx, vy)
        if s < 1e-12:
            return np.zeros(3)
        angle = math.atan2(s, vz)
        return np.array([vy / s * angle, -vx / s * angle, 0.0])

    def _refine_gyro_bias(self, phi, duration) -> None:
        """A tilt drift φ over `duration` means a bias error of φ/duration about those axes."""
        if not self.params['gyro_bias_estimation'] or duration <= 0.0:
            return
        # estimate = E⁻¹·truth with E = exp(φ): the gyro read too little by φ/T (world frame)
        bx, by, bz = Q.rotate_inverse(self.filter.q, tuple(phi / duration))
        k = 0.5   # blend: the rest periods keep estimating it too
        b = self.gyro_bias
        self.gyro_bias = [b[0] - k * bx, b[1] - k * by, b[2] - k * bz]

    def _zero_rate_update(self, t, dt, wx, wy, wz, p):
        """Zero angular-rate update: after GYRO_QUIET_S of a quiet angular rate (rms below
        GYRO_QUIET_RATE over the detector window) the sensor is taken as not turning and the
        gyro is not integrated, so the residual bias cannot turn the estimate. The held-back
        rate of the last window is applied at once when a turn starts, so nothing of the turn
        is lost. Returns the rate to integrate."""
        # the window statistic lags by a sample: the current rate must be small too
        quiet = (self.detector.gyro_stat <= self._quiet_stat and t >= self._aligning_until
                 and wx * wx + wy * wy + wz * wz <= self._quiet_rate2)
        if quiet:
            self._rate_quiet_time += dt
        else:
            self._rate_quiet_time = 0.0
        held = self._zaru_held
        if quiet and self._rate_quiet_time >= GYRO_QUIET_S:
            held.append((t, wx * dt, wy * dt, wz * dt))
            window = p['stationary_window']
            while held and held[0][0] <= t - window:
                held.popleft()
            self.stats['zero_rate_samples'] = self.stats.get('zero_rate_samples', 0) + 1
            return (0.0, 0.0, 0.0)
        if held:
            rx = sum(h[1] for h in held)
            ry = sum(h[2] for h in held)
            rz = sum(h[3] for h in held)
            held.clear()
            self.filter.q = Q.normalize(Q.multiply(self.filter.q, Q.from_rotation_vector(rx, ry, rz)))
        return (wx, wy, wz)

    def _relevel_after_turn(self, t, p):
        """One window after a turn ends, take the window-mean acceleration as the new offset.

        Turning moves the accelerometer bias that was absorbed into the tilt at rest to other
        world axes, where it looks like a constant acceleration until the next rest. A turn
        ends with the sensor at rest or cruising, so the acceleration right after it is zero:
        what the window shows then is that leak. Returns the shift applied, or None.
        """
        d = self.detector
        if d.gyro_stat > self._turning_stat:
            self._relevel_at = t + p['stationary_window']
            return None
        if self._relevel_at is None or t < self._relevel_at:
            return None
        self._relevel_at = None
        if not p['acc_offset_estimation']:
            return None
        mx, my, mz = d.window_mean()
        o = self.acc_offset
        self.acc_offset = [o[0] + mx, o[1] + my, o[2] + mz]
        d.shift(mx, my, mz)
        # the samples held back for a late motion onset carry the same leak
        self._lookback = deque((lt, ldt, ax - mx, ay - my, az - mz)
                               for (lt, ldt, ax, ay, az) in self._lookback)
        self.stats['relevels'] = self.stats.get('relevels', 0) + 1
        return (mx, my, mz)

    def _gyro_bias_in_motion(self, t, dt, gx, gy, gz, window) -> None:
        """A linear unit does not turn: while the angular rate stays quiet the gyro bias can
        be averaged in motion too (like Fusion's offset algorithm), samples ≥ one window old
        after ≥ GYRO_QUIET_S of quiet, so that the start of a turn never enters the mean."""
        if self.detector.gyro_stat > self._quiet_stat:
            self._gyro_quiet_time = 0.0
            self._gyro_pending.clear()
            return
        self._gyro_quiet_time += dt
        pending = self._gyro_pending
        pending.append((t, dt, gx, gy, gz))
        if self._gyro_quiet_time < GYRO_QUIET_S:
            return
        too_old = t - window
        while pending and pending[0][0] <= too_old:
            _, sdt, sx, sy, sz = pending.popleft()
            self._feed_gyro_bias(sdt, sx, sy, sz)

    def _feed_gyro_bias(self, dt, gx, gy, gz) -> None:
        w = min(self._bias_weight + dt, self.params['gyro_bias_time_constant'])
        self._bias_weight = w
        k = dt / w
        bx, by, bz = self.gyro_bias
        self.gyro_bias = [bx + k * (gx - bx), by + k * (gy - by), bz + k * (gz - bz)]

    def _trust_stationary_sample(self, s) -> None:
        """A stationary sample one window old: feed the gyro bias and the at-rest mean."""
        _, dt, gx, gy, gz, ax, ay, az = s
        p = self.params
        if p['gyro_bias_estimation']:
            self._feed_gyro_bias(dt, gx, gy, gz)
        w = min(self._rest_weight + dt, p['acc_offset_time_constant'])
        self._rest_weight = w
        k = dt / w
        r = self._rest_acc
        if r is None:
            self._rest_acc = r = [ax, ay, az]
        else:
            self._rest_acc = r = [r[0] + k * (ax - r[0]), r[1] + k * (ay - r[1]),
                                  r[2] + k * (az - r[2])]
        self._rest_norm = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
        lev = self.levelling
        # (as for the at-rest correction without it: not when |at-rest mean| is far from g)
        if lev is not None and abs(self._rest_norm - p['g']) <= p['accel_rejection'] * p['g']:
            self._level_step = lev.add_rest_sample(dt, ax, ay, az, self.filter.q)

    def _realign(self, accel, mag, t) -> None:
        self.stats['realigns'] += 1
        self.lowpass.reset()
        self._align(accel, mag, t)

    def _output(self, t, wx, wy, wz, a_pub, correction):
        q = self.filter.q
        if self.frame is WorldFrame.NED:
            q = orientation_to_frame(q, WorldFrame.NED)
        pos = self.position
        self.history.append((t, pos[0], pos[1], pos[2]))
        return (t, q, (wx, wy, wz), a_pub, self.stationary, correction)

    def _apply_to_history(self, t_arr, fixed) -> None:
        """Replace the segment's entries of the bounded history by their corrected positions."""
        h = self.history
        if not h or len(t_arr) == 0:
            return
        t0 = t_arr[0]
        idx = len(h) - 1
        while idx > 0 and h[idx][0] > t0:
            idx -= 1
        lookup = {tt: i for i, tt in enumerate(t_arr.tolist())}
        rows = fixed.tolist()
        for j in range(idx, len(h)):
            i = lookup.get(h[j][0])
            if i is not None:
                x, y, z = rows[i]
                h[j] = (h[j][0], x, y, z)

    def _orientation_covariance(self, t) -> np.ndarray:
        if self.params['use_magnetometer']:
            yaw_std = YAW_STD_MAG
        else:
            yaw_std = YAW_STD_START + YAW_DRIFT_RATE * max(t - self._t_aligned, 0.0)
        cov = _COV_TEMPLATE.copy()
        cov[2, 2] = yaw_std * yaw_std
        lev = self.levelling
        if lev is not None and lev.tilt_var is not None:
            # the levelling filter's tilt variance after the last rest (≈ the bias floor until
            # turns have revealed the bias)
            cov[0, 0] = cov[1, 1] = max(lev.tilt_var, TILT_STD_MIN ** 2)
        return cov

    def run_rows(self, t: np.ndarray, gyro: np.ndarray, accel: np.ndarray, mag: np.ndarray,
                 progress: Optional[Callable[[int, int], None]] = None) -> np.ndarray:
        """A block of samples (arrays: t (N,), gyro, accel, mag (N, 3), mag NaN where no new
        reading) through the streaming pipeline: rows (N, 14) of position, q, velocity, linear
        acceleration (output frame) and stationary 0/1, as run_batch computes them. State carries
        over, so successive blocks give the same rows as one whole log (the streaming mode at
        batch speed; update() gives the same numbers a sample at a time)."""
        log = ImuLog(np.asarray(t, float), np.asarray(gyro, float), np.asarray(accel, float),
                     np.asarray(mag, float), 0.0)
        return _rows_loop(self, _sample_fields(log), len(log), progress)

    def _log_rows(self, log: ImuLog, progress) -> np.ndarray:
        """run_batch's rows of a whole log (the fields of log.samples(), whatever its dtype)."""
        return _rows_loop(self, _sample_fields(log), len(log), progress)

    def corrected_history(self) -> tuple[np.ndarray, np.ndarray]:
        """(t, position) of the last samples (bounded), every correction applied, world frame."""
        if not self.history:
            return np.zeros(0), np.zeros((0, 3))
        arr = np.array(self.history, dtype=float)
        return arr[:, 0], _rows_to_frame(arr[:, 1:4], self.frame)


def _sample_fields(log: ImuLog):
    """(t, gyro, accel, mag) of each sample, the fields of log.samples() (mag None where the
    row has a NaN); float64 logs as plain floats converted once for the whole log."""
    if not all(a.dtype == np.float64 for a in (log.gyro, log.accel, log.mag)):
        for s in log.samples():
            yield s.t, s.gyro, s.accel, s.mag
        return
    mag_new = (~np.isnan(log.mag).any(axis=1)).tolist()
    mags = (m if new else None for m, new in zip(log.mag.tolist(), mag_new))
    yield from zip(np.asarray(log.t, float).tolist(), log.gyro.tolist(), log.accel.tolist(), mags)


def _rows_loop(pipe: 'PositionPipeline', fields, n: int,
               progress: Optional[Callable[[int, int], None]]) -> np.ndarray:
    """run_batch's rows (N, 14): position, q, velocity, linear acceleration (output frame),
    stationary 0/1, one per sample; a rejected sample repeats the last row (kept on the pipeline,
    so successive blocks chain)."""
    rows = []
    step = max(1, n // 100)
    last = pipe._last_row
    ned = pipe.frame is WorldFrame.NED
    # The same per-sample step as update(); the numbers go straight into rows instead of
    # through Estimate's arrays (identical values: test_run_batch_equals_streaming...).
    for i, (t, gyro, accel, mag) in enumerate(fields):
        out = pipe._step(t, gyro, accel, mag)
        if out is not None:
            _, q, _, a_pub, still, _ = out
            p, v = pipe.position, pipe.velocity
            if ned:
                p, v, a_pub = (vector_to_frame(x, WorldFrame.NED) for x in (p, v, a_pub))
            last = (*p, *q, *v, *a_pub, still)
        rows.append(last)
        if progress is not None and (i % step == 0 or i == n - 1):
            progress(i + 1, n)
    pipe._last_row = last
    return np.array(rows, dtype=float).reshape(-1, 14)   # the flag as 0.0 / 1.0


def run_batch(log: ImuLog, params: Optional[dict] = None, mode: str = 'live',
              corrected: bool = False, progress: Optional[Callable[[int, int], None]] = None
              ) -> BatchResult:
    """Process a whole log. 'live': PositionPipeline's per-sample step over log.samples(), row
    for row, the same numbers update() returns (rows of rejected samples repeat the previous
    estimate); corrected=True returns the corrected history instead of what was live at each
    sample. 'paper': the paper's offline chain."""
    if mode == 'paper':
        from imu_position.estimation.paper import run_paper
        return run_paper(log, params, progress=progress)
    if mode != 'live':
        raise ParameterError(f"mode must be 'live' or 'paper', got {mode!r}")
    n = len(log)
    pipe = PositionPipeline(params, history_limit=n + 1 if corrected else 0)  # either engine
    t_out = np.asarray(log.t, float).copy()
    arr = pipe._log_rows(log, progress)
    pos = arr[:, 0:3]
    quat = arr[:, 3:7]
    vel = arr[:, 7:10]
    acc = arr[:, 10:13]
    stat = arr[:, 13] != 0.0
    if corrected:
        th, ph = pipe.corrected_history()
        # one history row per accepted sample, in time order: map them back by stamp
        idx = np.searchsorted(t_out, th)
        ok = idx < len(t_out)
        pos = pos.copy()
        pos[idx[ok]] = ph[ok]
    stats = dict(pipe.stats)
    return BatchResult(t=t_out, position=pos, orientation=quat, velocity=vel, stationary=stat,
                       linear_acceleration=acc, mode='live', stats=stats,
                       corrections=stats['corrections'])
