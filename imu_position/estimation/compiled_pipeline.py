"""The compiled engine: PositionPipeline's API over kernel.py's numba step.

CompiledPositionPipeline is what PositionPipeline(params) returns when the `engine`
parameter resolves to 'compiled' (see resolve_engine). It keeps the Python engine's
public API (update, set_parameters, reset, stats, gyro_bias, acc_offset, params,
corrected_history, filter.name / filter.q, lowpass (its design: the filter state lives in the
kernel), detector.window, position, velocity, stationary) and gives the same
numbers sample for sample (test/test_estimation_compiled.py). The state lives in the
kernel's arrays; Python only handles the rare events the kernel stops for: a full buffer
(grown here), a low-pass redesign (scipy, here), log lines (the same texts as
pipeline.py), and building the SegmentCorrection of an update().
"""
from __future__ import annotations

import math
import time
from typing import Callable, Optional

import numpy as np

from imu_position.data import ImuLog, ImuSample
from imu_position.estimation import kernel as K
from imu_position.estimation.conditioning import StreamingLowPass
from imu_position.estimation.config import ESTIMATOR_PARAMETERS, cross_check
from imu_position.estimation.pipeline import (DEFAULT_HISTORY_LIMIT, GYRO_QUIET_RATE, LOG,
                                              Estimate, PositionPipeline, SegmentCorrection,
                                              _finite3, _rows_to_frame, checked_inputs)
from imu_position.estimation.orientation import WorldFrame
from imu_position.parameters import ParameterError, validate

_FLOAT64 = np.dtype(np.float64)
_NDARRAY = np.ndarray
_SHAPE3 = (3,)
_ST_GROW, _ST_RETUNE = K.ST_GROW, K.ST_RETUNE
_CODE_SLOW = K.CODE_STATIONARY - 1
_CODE_STAT = K.CODE_STATIONARY
# update()'s output block and the Estimate fields in it
_OUT = slice(K.O_Q_FRAME, K.O_END)
_OQ, _OCOV, _OW, _OA, _OP, _OV = (slice(a - K.O_Q_FRAME, a - K.O_Q_FRAME + n) for a, n in (
    (K.O_Q_FRAME, 4), (K.O_COV, 9), (K.O_W, 3), (K.O_A_FRAME, 3), (K.O_POS_FRAME, 3),
    (K.O_VEL_FRAME, 3)))


FILTER_CODES = {'complementary': 0, 'mahony': 1, 'madgwick': 2}
_RINGS = {K.B_DB: K.I_DB_HEAD, K.B_PB: K.I_PB_HEAD, K.B_LB: K.I_LB_HEAD, K.B_GB: K.I_GB_HEAD,
          K.B_ZB: K.I_ZB_HEAD, K.B_HB: K.I_HB_HEAD}
_LINEAR = {K.B_SEG: K.I_SEG_N, K.B_DPH: K.I_DPH_N}
_OPTIONAL_STATS = (('zero_rate_samples', K.I_ZERO_RATE_SAMPLES), ('relevels', K.I_RELEVELS),
                   ('pulses_undone', K.I_PULSES_UNDONE), ('pulses_on_rail', K.I_PULSES_ON_RAIL))
_STATS = (('samples', K.I_SAMPLES), ('accepted', K.I_ACCEPTED),
          ('rejected_nonfinite', K.I_REJ_NONFINITE), ('rejected_mag_nonfinite', K.I_REJ_MAG),
          ('dt_resets', K.I_DT_RESETS), ('gaps', K.I_GAPS), ('realigns', K.I_REALIGNS),
          ('corrections', K.I_CORRECTIONS), ('stationary_periods', K.I_STATIONARY_PERIODS))


class _FilterView:
    """pipe.filter of the compiled engine: the selected filter's name and attitude."""

    def __init__(self, pipe: 'CompiledPositionPipeline'):
        self._pipe = pipe

    @property
    def name(self) -> str:
        return self._pipe.params['filter_type']

    @property
    def q(self) -> tuple:
        return tuple(self._pipe._F[K.S_Q:K.S_Q + 4].tolist())


class _DetectorView:
    """pipe.detector of the compiled engine: its parameters and window statistics."""

    def __init__(self, pipe: 'CompiledPositionPipeline'):
        self._pipe = pipe

    window = property(lambda self: self._pipe.params['stationary_window'])
    acc_threshold = property(lambda self: self._pipe.params['stationary_acc_threshold'])
    gyro_threshold = property(lambda self: self._pipe.params['stationary_gyro_threshold'])
    min_duration = property(lambda self: self._pipe.params['stationary_min_duration'])
    timeout = property(lambda self: self._pipe.params['stationary_timeout'])
    acc_stat = property(lambda self: float(self._pipe._F[K.S_DET_ACC_STAT]))
    gyro_stat = property(lambda self: float(self._pipe._F[K.S_DET_GYRO_STAT]))


_warm = [False]


def _warm_up(pipe: 'CompiledPositionPipeline') -> None:
    """Compile the kernel's entry points (the first process: tens of seconds) or load them
    from numba's cache (well under a second) now, on copies of pipe's state, rather than at
    the first sample: a node would otherwise block in its first message callback."""
    _warm[0] = True
    LOG.info('loading the compiled engine (the first run after an install or a kernel change '
             'compiles it: about a minute)')
    t0 = time.perf_counter()
    F, I, B = pipe._F.copy(), pipe._I.copy(), pipe._B.copy()
    K.update_one(F, I, B, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 9.8, 0, 0.0, 0.0, 0.0)
    one = np.zeros((1, 3))
    K.run_rows(F, I, B, np.zeros(1), one, one, one, 0, 0, np.zeros((1, 14)))
    LOG.info('compiled engine ready in %.2f s (numba cache: compiled once per installation)',
             time.perf_counter() - t0)


class CompiledPositionPipeline(PositionPipeline):
    """PositionPipeline on the compiled kernel (same API, same numbers)."""

    engine = 'compiled'

    @property
    def filter(self) -> _FilterView:
        """The filter's name and attitude (read-only: the compiled engine cannot take another
        filter object; benchmarks/peers.py, which swaps it, runs the python engine)."""
        return self._filter_view

    def __init__(self, params: Optional[dict] = None,
                 history_limit: Optional[int] = DEFAULT_HISTORY_LIMIT):
        self.params = validate(ESTIMATOR_PARAMETERS, params or {}, cross_check=cross_check)
        self.history_limit = history_limit
        F = self._F = np.zeros(K.F_SIZE)
        I = self._I = np.zeros(K.I_SIZE, dtype=np.int64)
        if history_limit is None:
            I[K.I_HIST_MAX] = -1
            hist_rows = 1024
        else:
            I[K.I_HIST_MAX] = max(int(history_limit), 0)
            hist_rows = max(min(int(history_limit), 1024), 1)
        self._B = self._allocate([256, 256, 256, 256, 256, hist_rows, 4096, 4096])
        self._filter_view = _FilterView(self)
        self._update_one = K.update_one
        self.detector = _DetectorView(self)
        F[K.O_LAST_ROW:K.O_LAST_ROW + 13] = math.nan
        F[K.O_LAST_ROW + 13] = 0.0
        self._configure(self.params, initial=True)
        K.start_state(F, I)
        if not _warm[0]:
            _warm_up(self)

    # ---- configuration ---------------------------------------------------------------------
    def _configure(self, p: dict, initial: bool = False) -> None:
        F, I = self._F, self._I
        old = None if initial else self.params
        self.frame = WorldFrame(p['world_frame'])
        if not initial and p['filter_type'] != old['filter_type']:
            F[K.S_INTEGRAL:K.S_INTEGRAL + 3] = 0.0      # a new filter object: q kept
        I[K.I_FILTER] = FILTER_CODES[p['filter_type']]
        dt_nominal = float(F[K.S_DT_NOMINAL])
        rate = 1.0 / dt_nominal if dt_nominal else 0.0
        if initial or (p['lowpass_hz'], p['lowpass_order']) != (self.lowpass.cutoff_hz,
                                                                 self.lowpass.order):
            self.lowpass = StreamingLowPass(p['lowpass_hz'], p['lowpass_order'], rate)
            self._load_lowpass(same_state=False)
        for slot, name in ((K.P_ALPHA, 'alpha'), (K.P_TIME_CONSTANT, 'time_constant'),
                           (K.P_KP, 'mahony_kp'), (K.P_KI, 'mahony_ki'),
                           (K.P_BETA, 'madgwick_beta'), (K.P_ACCEL_REJECTION, 'accel_rejection'),
                           (K.P_MOVING_WEIGHT, 'moving_accel_weight'),
                           (K.P_MODEL_ERROR, 'accel_model_error'),
                           (K.P_GYRO_BIAS_TC, 'gyro_bias_time_constant'), (K.P_G, 'g'),
                           (K.P_ACC_OFFSET_TC, 'acc_offset_time_constant'),
                           (K.P_ALIGNMENT_TIME, 'alignment_time'), (K.P_DEADBAND, 'deadband'),
                           (K.P_WINDOW, 'stationary_window'),
                           (K.P_ACC_THR, 'stationary_acc_threshold'),
                           (K.P_GYRO_THR, 'stationary_gyro_threshold'),
                           (K.P_MIN_DURATION, 'stationary_min_duration'),
                           (K.P_ZUPT_V_THR, 'zupt_velocity_threshold'),
                           (K.P_ZUPT_RATIO, 'zupt_speed_ratio'),
                           (K.P_REST_MEMORY_ANGLE, 'rest_memory_angle'),
                           (K.P_TIMEOUT, 'stationary_timeout'),
                           (K.P_CRUISE_MIN_PULSE, 'cruise_min_pulse'),
                           (K.P_GAP_FACTOR, 'gap_factor'), (K.P_REALIGN_GAP, 'realign_gap')):
            F[slot] = p[name]
        for slot, name in ((K.I_USE_MAG, 'use_magnetometer'),
                           (K.I_GYRO_BIAS_EST, 'gyro_bias_estimation'),
                           (K.I_GYRO_BIAS_MOVING, 'gyro_bias_while_moving'),
                           (K.I_ZRU, 'zero_rate_update'),
                           (K.I_ACC_OFFSET_EST, 'acc_offset_estimation'),
                           (K.I_INTEGRATE_FILTERED, 'integrate_filtered'), (K.I_ZUPT, 'zupt'),
                           (K.I_DRIFT, 'drift_correction'), (K.I_RAIL, 'rail_constraint')):
            I[slot] = 1 if p[name] else 0
        I[K.I_NED] = 1 if self.frame is WorldFrame.NED else 0
        I[K.I_CRUISE] = 1 if p['motion_model'] == 'cruise' else 0
        # derived thresholds (the same expressions as pipeline.py)
        F[K.D_TURNING_STAT] = p['stationary_gyro_threshold'] ** 2
        quiet_rate = min(p['stationary_gyro_threshold'], GYRO_QUIET_RATE)
        F[K.D_QUIET_STAT] = quiet_rate * quiet_rate
        F[K.D_QUIET_RATE2] = 25.0 * quiet_rate * quiet_rate
        F[K.D_ACCEL_GATE] = p['deadband'] if p['deadband'] > 0.0 else p['stationary_acc_threshold']
        # the levelling filter (kept across resets; a fresh one when switched on again)
        if not p['accel_bias_estimation']:
            I[K.I_LEVELLING] = 0
            F[K.P_BIAS_PRIOR] = p['accel_bias_prior']
        elif initial or not I[K.I_LEVELLING]:
            F[K.P_BIAS_PRIOR] = p['accel_bias_prior']
            K.lev_init(F, I)
            I[K.I_LEVELLING] = 1
        else:
            new_prior = p['accel_bias_prior'] != F[K.P_BIAS_PRIOR]
            F[K.P_BIAS_PRIOR] = p['accel_bias_prior']
            if new_prior:
                K.lev_new_prior(F, I)
        self.params = p

    def _load_lowpass(self, same_state: bool) -> None:
        """Copy the low-pass design into the kernel; keep its state only if the number of
        sections is unchanged and same_state (StreamingLowPass.retune's rule)."""
        F, I = self._F, self._I
        sections = self.lowpass.sections
        n_old = int(I[K.I_LP_SECTIONS])
        F[K.LP_SECTIONS:K.LP_SECTIONS + 20] = 0.0
        for i, s in enumerate(sections):
            F[K.LP_SECTIONS + 5 * i:K.LP_SECTIONS + 5 * i + 5] = s
        if not (same_state and len(sections) == n_old):
            F[K.LP_STATE:K.LP_STATE + 24] = 0.0
        I[K.I_LP_SECTIONS] = len(sections)
        F[K.LP_RATE] = self.lowpass.sample_rate

    def set_parameters(self, changes: dict) -> None:
        new = validate(ESTIMATOR_PARAMETERS, changes, base=self.params, cross_check=cross_check)
        if new['engine'] != self.params['engine']:
            raise ParameterError('engine is read-only: it is chosen when the pipeline starts')
        self._configure(new)

    # ---- state -------------------------------------------------------------------------------
    def reset(self) -> None:
        K.start_state(self._F, self._I)
        self._I[K.I_HB_HEAD] = 0
        self._I[K.I_HB_N] = 0

    @property
    def stats(self) -> dict:
        I = self._I
        out = {name: int(I[slot]) for name, slot in _STATS}
        for name, slot in _OPTIONAL_STATS:
            if I[slot]:
                out[name] = int(I[slot])
        return out

    @property
    def gyro_bias(self) -> list:
        return self._F[K.S_GYRO_BIAS:K.S_GYRO_BIAS + 3].tolist()

    @property
    def acc_offset(self) -> list:
        return self._F[K.S_ACC_OFFSET:K.S_ACC_OFFSET + 3].tolist()

    @property
    def position(self) -> list:
        return self._F[K.S_POS:K.S_POS + 3].tolist()

    @property
    def velocity(self) -> list:
        return self._F[K.S_VEL:K.S_VEL + 3].tolist()

    @property
    def stationary(self) -> bool:
        return bool(self._I[K.I_STATIONARY])

    @property
    def aligned(self) -> bool:
        return bool(self._I[K.I_ALIGNED])

    @property
    def _dt_nominal(self) -> float:
        return float(self._F[K.S_DT_NOMINAL])

    # ---- buffers ---------------------------------------------------------------------------
    def _allocate(self, capacities) -> np.ndarray:
        """A buffer array B with these row capacities (kernel B_* order); offsets into I."""
        I = self._I
        off = 0
        for k, cap in enumerate(capacities):
            I[K.I_BUF_OFF + k] = off
            I[K.I_BUF_CAP + k] = cap
            off += cap
        return np.zeros((off, K.B_WIDTH))

    def _buffer(self, k: int) -> np.ndarray:
        """View of buffer k (its rows and columns) in B."""
        o, c = int(self._I[K.I_BUF_OFF + k]), int(self._I[K.I_BUF_CAP + k])
        return self._B[o:o + c, :K.BUF_COLS[k]]

    _SEG = property(lambda self: self._buffer(K.B_SEG))
    _HB = property(lambda self: self._buffer(K.B_HB))

    # ---- rare events -------------------------------------------------------------------------
    def _grow(self) -> None:
        """Double the full buffer (the kernel stopped before touching any state)."""
        I = self._I
        which = int(I[K.I_GROW])
        caps = [int(c) for c in I[K.I_BUF_CAP:K.I_BUF_CAP + 8]]
        new_cap = 2 * caps[which]
        if which == K.B_HB and I[K.I_HIST_MAX] > 0:
            new_cap = min(new_cap, int(I[K.I_HIST_MAX]))
        if which == K.B_SEG:
            new_cap = min(new_cap, K.MAX_SEGMENT_SAMPLES)
        old = [self._buffer(k) for k in range(8)]
        caps[which] = new_cap
        self._B = self._allocate(caps)
        for k, buf in enumerate(old):
            if k in _RINGS:          # unrolled: the oldest row first
                head_slot = _RINGS[k]
                n = int(I[head_slot + 1])
                self._buffer(k)[:n] = np.roll(buf, -int(I[head_slot]), axis=0)[:n]
                I[head_slot] = 0
            else:
                n = int(I[_LINEAR[k]])
                self._buffer(k)[:n] = buf[:n]

    def _retune(self) -> None:
        F, I = self._F, self._I
        force = bool(I[K.I_RETUNE_FORCE])
        self.lowpass.retune(float(F[K.O_RETUNE_RATE]), force=force)
        self._load_lowpass(same_state=True)
        I[K.I_RETUNE_DONE] = 1

    def _log_events(self, events: int, t: float) -> None:
        F, I = self._F, self._I
        if events & K.EV_LOG_NONFINITE:
            LOG.warning('rejected a non-finite sample at t=%s (%d so far)', t,
                        int(I[K.I_REJ_NONFINITE]))
        if events & K.EV_LOG_DT:
            LOG.warning('time did not advance (dt = %.6f s at t = %.6f s): re-aligning',
                        float(F[K.O_DT]), t)
        if events & K.EV_LOG_GAP:
            LOG.warning('gap of %.3f s before t = %.3f s (nominal step %.4f s)',
                        float(F[K.O_DT]), t, float(F[K.S_DT_NOMINAL]))

    # ---- the per-sample step -----------------------------------------------------------------
    def update(self, sample: ImuSample) -> Optional[Estimate]:
        """Process one sample; None when it was rejected (counted in stats)."""
        t = float(sample.t)
        gyro, accel, mag = sample.gyro, sample.accel, sample.mag
        if (type(gyro) is _NDARRAY and type(accel) is _NDARRAY and gyro.shape == _SHAPE3
                and accel.shape == _SHAPE3 and gyro.dtype is _FLOAT64
                and accel.dtype is _FLOAT64):
            # the common case: the kernel makes pipeline._step's finiteness check itself
            gx, gy, gz = gyro.tolist()
            ax, ay, az = accel.tolist()
            finite = True
        else:
            gx, gy, gz, ax, ay, az, finite = checked_inputs(t, gyro, accel)
        m = self._mag_arguments(mag, finite)
        code = self._update_one(self._F, self._I, self._B, t, gx, gy, gz, ax, ay, az, *m)
        correction = None
        if code & _CODE_SLOW:          # a status other than OK, or an event
            st = code & 7
            while st == _ST_GROW or st == _ST_RETUNE:
                if st == _ST_GROW:
                    self._grow()
                else:
                    self._retune()
                code = self._update_one(self._F, self._I, self._B, t, gx, gy, gz, ax, ay, az,
                                        *m)
                st = code & 7
            events = (code >> 3) & 31
            if events:
                self._log_events(events, t)
                if events & K.EV_CORRECTION and st == K.ST_OK:
                    n = int(self._I[K.I_CORR_N])
                    seg = self._SEG[:n]
                    correction = SegmentCorrection(t=seg[:, 0].copy(),
                                                   position=_rows_to_frame(seg[:, 3:6],
                                                                           self.frame))
            if st == K.ST_REJECTED:
                return None
        # one copy of the output block; the Estimate's arrays are views of it
        out = self._F[_OUT].copy()
        return Estimate(t, out[_OQ], out[_OCOV].reshape(3, 3), out[_OW], out[_OA], out[_OP],
                        out[_OV], code >= _CODE_STAT, correction)

    @staticmethod
    def _mag_arguments(mag, finite):
        """The kernel's magnetometer arguments: (0 none / 1 a reading / 2 not finite, x, y, z)."""
        if mag is None or not finite:
            return 0, 0.0, 0.0, 0.0
        if _finite3(mag):
            return 1, float(mag[0]), float(mag[1]), float(mag[2])
        return 2, 0.0, 0.0, 0.0

    def _step(self, t, gyro, accel, mag):
        raise NotImplementedError('the compiled engine has no Python _step; use update()')

    def _log_rows(self, log: ImuLog, progress) -> np.ndarray:
        """run_batch's rows of a whole log: its arrays as float64, straight into the kernel."""
        n = len(log)
        t, gyro, accel, mag = (np.ascontiguousarray(a, dtype=float)
                               for a in (log.t, log.gyro, log.accel, log.mag))
        if gyro.shape != (n, 3) or accel.shape != (n, 3) or mag.shape != (n, 3):
            raise ValueError('log arrays must be (N, 3)')
        return self.run_rows(t, gyro, accel, mag, progress)

    def run_rows(self, t: np.ndarray, gyro: np.ndarray, accel: np.ndarray, mag: np.ndarray,
                 progress: Optional[Callable[[int, int], None]] = None) -> np.ndarray:
        """Every sample of a float64 log into (N, 14) rows (run_batch's), events handled."""
        n = len(t)
        rows = np.empty((n, 14))
        F, I = self._F, self._I
        step = max(1, n // 100)
        i = 0
        while i < n:
            if progress is None:
                stop = n
            else:   # stop after each sample run_batch reports progress at
                j = i if i % step == 0 else (i // step + 1) * step
                stop = min(j, n - 1) + 1
            st, i_next = K.run_rows(F, I, self._B, t, gyro, accel, mag, i, stop, rows)
            if st == K.ST_GROW:
                self._grow()
            elif st == K.ST_RETUNE:
                self._retune()
            elif st == K.ST_EVENT:
                self._log_events(int(I[K.I_EVENTS]), float(t[i_next - 1]))
            if progress is not None and i_next > i:
                last = i_next - 1
                if last % step == 0 or last == n - 1:
                    progress(last + 1, n)
            i = i_next
        return rows

    def corrected_history(self) -> tuple[np.ndarray, np.ndarray]:
        n = int(self._I[K.I_HB_N])
        if n == 0:
            return np.zeros(0), np.zeros((0, 3))
        head = int(self._I[K.I_HB_HEAD])
        arr = np.roll(self._HB, -head, axis=0)[:n]
        return arr[:, 0].copy(), _rows_to_frame(arr[:, 1:4], self.frame)
