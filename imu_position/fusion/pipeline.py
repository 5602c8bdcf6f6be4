"""The streaming estimator: one ImuSample in, one Estimate out, causally.

PositionPipeline holds one kernel state (state.py) and calls the kernel's entry points
(kernel/step.py) on the engine the parameter `engine` selects (engine.py). Python does what
the kernel stops for: a full buffer, a low-pass design (scipy), log lines, building an
update()'s SegmentCorrection. run_rows streams blocks at batch speed (run_batch: batch.py).
"""
from __future__ import annotations

import math
import queue
import threading
from collections import namedtuple
from typing import Callable, Optional

import numpy as np

from imu_position.calibration.field_check import FieldCheck, FieldOffset, offset_reason
from imu_position.data import ImuSample
from imu_position.fusion import engine as engines
from imu_position.fusion.attitude import FIELD_OK, VqfAttitude, field_rules
from imu_position.fusion.conditioning import LowPassDesign, design_highpass
from imu_position.fusion.config import ESTIMATOR_PARAMETERS, cross_check
from imu_position.fusion.kernel import buffers as bf
from imu_position.fusion.kernel import step as K
from imu_position.fusion.kernel.choices import REPLAY, WORLD_FRAMES
from imu_position.fusion.kernel import drift as drift_events
from imu_position.fusion.kernel import rejection as rejection_events
from imu_position.fusion.kernel import rest as rest_events
from imu_position.fusion.kernel.drift import EV_CORRECTION
from imu_position.fusion.profiles import with_profile
from imu_position.fusion.results import Estimate, SegmentCorrection
from imu_position.fusion.state import KernelState
from imu_position.parameters import ParameterError, validate

LOG = engines.LOG
DEFAULT_HISTORY_LIMIT = 100_000          # samples kept for corrected_history()
PIPELINE_BLOCK = 2048                    # samples: VQF on the next block while the kernel runs this one

_FLOAT64 = np.dtype(np.float64)
_NDARRAY = np.ndarray
_SHAPE3 = (3,)
_CODE_SLOW = K.CODE_STATIONARY - 1       # a status other than OK, or an event
_NO_REPLAY = np.zeros((0, 4))
_NO_MAG = (0, 0.0, 0.0, 0.0)
_OQ, _OCOV, _OW, _OA, _OP, _OV, _OJ = (slice(a, b) for a, b in (
    (K.EST_Q, K.EST_COV), (K.EST_COV, K.EST_W), (K.EST_W, K.EST_A), (K.EST_A, K.EST_POS),
    (K.EST_POS, K.EST_VEL), (K.EST_VEL, K.EST_JUMPS), (K.EST_JUMPS, K.EST_SIZE)))
DEFAULT_RATE = 1024.0    # Hz assumed for buffer bounds until the rate is measured


def _finite3(v) -> bool:
    return (v is not None and len(v) == 3 and math.isfinite(v[0]) and math.isfinite(v[1])
            and math.isfinite(v[2]))


def checked_inputs(t: float, gyro, accel) -> tuple:
    """(gx, gy, gz, ax, ay, az, finite): the sample's readings as floats; finite False (and
    the readings NaN) when gyro or accel is not 3 finite numbers or t is not finite."""
    try:
        # one sum: NaN and ±inf propagate (inf - inf is NaN)
        finite = (len(gyro) == 3 and len(accel) == 3 and
                  math.isfinite(t + gyro[0] + gyro[1] + gyro[2] + accel[0] + accel[1] + accel[2]))
    except TypeError:
        finite = False
    if not finite:
        return (math.nan,) * 6 + (False,)
    return (float(gyro[0]), float(gyro[1]), float(gyro[2]), float(accel[0]), float(accel[1]),
            float(accel[2]), True)


def mag_arguments(mag, finite: bool) -> tuple:
    """The kernel's magnetometer arguments: (0 none / 1 a reading / 2 not finite, x, y, z)."""
    if mag is None or not finite:
        return 0, 0.0, 0.0, 0.0
    if _finite3(mag):
        return 1, float(mag[0]), float(mag[1]), float(mag[2])
    return 2, 0.0, 0.0, 0.0


FilterState = namedtuple('FilterState', 'name q')   # pipe.filter: filter_type, attitude (ENU)


class PositionPipeline:
    """Streaming orientation and position (kernel/step.py has the chain).

    update(sample) -> Estimate or None (rejected); run_rows(t, gyro, accel, mag) for a block;
    set_parameters (validated as a whole, applied without a restart), reset(), stats,
    gyro_bias, acc_offset, position, velocity (world, ENU), corrected_history()."""

    def __init__(self, params: Optional[dict] = None,
                 history_limit: Optional[int] = DEFAULT_HISTORY_LIMIT):
        self.params = validate(ESTIMATOR_PARAMETERS, with_profile(params), cross_check=cross_check)
        self.history_limit = history_limit
        self.engine = engines.resolve_engine(self.params['engine'])
        self._kernel = engines.kernel(self.engine)
        self._state = KernelState(compiled=self.engine == 'compiled')
        self._rec = self._state.record
        if history_limit is None:
            history_max, history_rows = -1, 1024
        else:       # allocated whole: no copy of the buffers later, however long the run
            history_max = max(int(history_limit), 0)
            history_rows = max(history_max, 1)
        capacities = list(bf.INITIAL_ROWS)
        capacities[bf.HISTORY] = history_rows
        # a motion's rows at their bound now: a growth later would copy every buffer (ms)
        capacities[bf.SEGMENT] = capacities[bf.PULSE_HISTORY] = self._segment_rows(
            self.params, 0.0)
        self._B = engines.allocate_buffers(self._rec.buffers, capacities, history_max)
        last = self._rec.out.last_row
        last[:13] = math.nan               # a row before any accepted sample
        last[13] = 0.0
        self._estimate = self._rec.out.estimate      # views: update() reads them every sample
        self._filter_q = self._rec.filter.q
        self._replayed_q = self._rec.filter.replayed_q
        self._update_one, self._arg = self._kernel.update_one, self._state.arg
        self._attitude = (VqfAttitude(self.params, self._kernel, self._state)
                          if self.params['filter_type'] == 'vqf' else None)
        self._field_check: Optional[FieldCheck] = None     # with use_magnetometer
        self.field_fit: Optional[FieldOffset] = None    # the check's latest sound fit
        self.hard_iron_removed_t: Optional[float] = None   # s: first taken off VQF's readings
        self._hinted: set = set()       # profiles the log has named (EV_LOG_PROFILE: once each)
        self._configure(self.params, initial=True)
        self._kernel.start_state(self._state.arg)

    # ---- configuration -------------------------------------------------------------------
    def _configure(self, p: dict, initial: bool = False) -> None:
        old = self._state.parameters()
        packed = self._state.packed_parameters(self._kernel_values(p))
        self._state.set_parameters(packed)
        self._kernel.configure(self._state.arg, packed if initial else old, initial)
        self._frame = WORLD_FRAMES.index(p['world_frame'])
        self._rec.buffers.segment_max = self._segment_rows(p, self._rate())
        if initial or (p['lowpass_hz'], p['lowpass_order']) != (self.lowpass.cutoff_hz,
                                                                 self.lowpass.order):
            dt_nominal = float(self._rec.input.dt_nominal)
            self.lowpass = LowPassDesign(p['lowpass_hz'], p['lowpass_order'],
                                         1.0 / dt_nominal if dt_nominal else 0.0)
            self._load_lowpass(same_state=False)
        self.params = p
        self._load_highpass(self._rate())
        self._rec.rest_bias.enabled = bool(p['gyro_bias_estimation'])
        if p['use_magnetometer'] and self._field_check is None:
            self._field_check = FieldCheck()
        if self._attitude is not None:
            self._attitude.configure(p)
            self._attitude.remove_hard_iron(self._hard_iron_in_use(p))

    @staticmethod
    def _kernel_values(p: dict) -> dict:
        """The values the kernel runs on: with vqf the attitude engine has the gyro bias and
        the tilt, so the kernel's own bias learning, levelling and zero-rate update are off."""
        if p['filter_type'] != 'vqf':
            return p
        return {**p, 'gyro_bias_estimation': False, 'accel_bias_estimation': False,
                'zero_rate_update': False}

    def _hard_iron_in_use(self, p: dict) -> tuple:
        """T: what the attitude takes off the readings (mag_hard_iron_correction)."""
        if self.field_fit is None or not self.field_fit.hard_iron or \
                not (p['use_magnetometer'] and p['mag_hard_iron_correction']):
            return (0.0, 0.0, 0.0)
        return tuple(float(c) for c in self.field_fit.centre)

    def _hard_iron_found(self, offset: FieldOffset, t: float) -> tuple:
        """A sound fit of the field check at stamp t: what the attitude is to take off the
        readings after it (T)."""
        self.field_fit = offset
        was, removed = self._taken_off, self._hard_iron_in_use(self.params)
        if any(was) and not any(removed):
            LOG.info('the magnetometer\'s readings lie on a sphere about zero again (%.1f uT): '
                     'the hard iron of %.1f uT is no longer taken off, from t=%.1f s on',
                     offset.radius * 1e6, math.hypot(*was) * 1e6, float(t))
        if self.hard_iron_removed_t is None and self._attitude is not None and any(removed):
            self.hard_iron_removed_t = float(t)
            c = offset.centre * 1e6
            LOG.warning('the magnetometer\'s readings lie on a sphere centred %.1f uT off zero '
                        '(%+.1f, %+.1f, %+.1f uT): a hard iron, taken off the readings the '
                        'heading uses from t=%.1f s on (mag_hard_iron_correction); calibrate it',
                        float(np.linalg.norm(c)), c[0], c[1], c[2], float(t))
        return removed

    def _hard_iron_rows(self, t: np.ndarray, found: list) -> tuple:
        """(rows (N, 3): the offset each row's reading loses, from the row after a fit's
        reading on, as update() does, or None: no fit in this block; the offset after the
        block)."""
        if not found or self._attitude is None:
            for row, offset in found:
                self._hard_iron_found(offset, t[row])
            return None, None
        rows = np.empty((len(t), 3))
        rows[:] = self._attitude.hard_iron
        for row, offset in found:
            rows[row + 1:] = after = self._hard_iron_found(offset, t[row])
        return rows, after

    @property
    def _taken_off(self) -> tuple:
        """T: what the attitude takes off the readings now."""
        return self._attitude.hard_iron if self._attitude is not None else (0.0, 0.0, 0.0)

    def _rate(self) -> float:
        dt = float(self._rec.input.dt_nominal)
        return 1.0 / dt if dt > 0 else 0.0

    @staticmethod
    def _segment_rows(p: dict, rate: float) -> int:
        """Rows a motion may fill before it is too long to correct (max_correction_time)."""
        rate = rate or DEFAULT_RATE
        return int(math.ceil(p['max_correction_time'] * rate * 1.25)) + 64

    def _load_highpass(self, rate: float) -> None:
        """motion_model highpass: the chain's section for the sample rate."""
        h = self._rec.highpass
        sos = design_highpass(self.params['highpass_hz'], rate) if rate else None
        h.designed = sos is not None
        if sos is not None:
            s = sos[0]
            h.section[:] = (s[0], s[1], s[2], s[4], s[5])

    def _load_lowpass(self, same_state: bool) -> None:
        """The design into the kernel; its state kept only if same_state and the number of
        sections is unchanged."""
        lp = self._rec.lowpass
        sections = self.lowpass.sections
        n_old = int(lp.n_sections)
        lp.sections[:, :] = 0.0
        for i, s in enumerate(sections):
            lp.sections[i] = s
        if not (same_state and len(sections) == n_old):
            lp.z[:, :, :] = 0.0
        lp.n_sections = len(sections)
        lp.sample_rate = self.lowpass.sample_rate

    def set_parameters(self, changes: dict) -> None:
        """Validate the whole new set, then apply it without a restart (or raise ParameterError)."""
        new = validate(ESTIMATOR_PARAMETERS, changes, base=self.params, cross_check=cross_check)
        for name in ('engine', 'motion_profile'):
            if new[name] != self.params[name]:
                raise ParameterError(f'{name} is read-only: it is chosen when the pipeline '
                                     'starts')
        if (new['filter_type'] == 'vqf') != (self.params['filter_type'] == 'vqf'):
            raise ParameterError('filter_type vqf (the attitude engine) is chosen when the '
                                 'pipeline starts; the other filters can be switched at run time')
        self._configure(new)

    # ---- state ---------------------------------------------------------------------------
    def reset(self) -> None:
        """Zero position and velocity and re-align from the next samples (biases are kept)."""
        self._kernel.start_state(self._state.arg)
        bf_rec = self._rec.buffers
        bf_rec.head[bf.HISTORY] = 0
        bf_rec.count[bf.HISTORY] = 0

    @property
    def stats(self) -> dict:
        st = self._rec.stats
        out = {name: int(getattr(st, name)) for name, _ in K.STATS_FIELDS
               if name not in K.OPTIONAL_STATS}
        for name in K.OPTIONAL_STATS:
            if getattr(st, name):
                out[name] = int(getattr(st, name))
        lev = self._rec.levelling
        for name, value in (('levelling_rejected', lev.rejected),
                            ('levelling_limited', lev.limited),
                            ('rests_changing', self._rec.rest_bias.changing),
                            ('rests_unconfirmed', self._rec.rest_bias.unconfirmed),
                            ('rests_field_still', self._rec.rest_bias.learnt_still)):
            if value:
                out[name] = int(value)
        rb, p = self._rec.rest_bias, self.params
        if rb.beyond_limit:      # rad/s: what the warning about it says
            out['rest_gyro_beyond_limit_rad_s'] = float(rb.beyond_limit)
        # a sensor whose stillest spell is noisier than a rest may be: no rest can be seen
        if rb.quietest_a > p['bias_rest_accel_threshold'] ** 2:
            out['rest_accel_quietest_m_s2'] = math.sqrt(float(rb.quietest_a))
        if rb.quietest_g > p['bias_rest_gyro_threshold'] ** 2:
            out['rest_gyro_quietest_rad_s'] = math.sqrt(float(rb.quietest_g))
        fc = self._field_check
        if fc is not None and self.params['use_magnetometer']:     # the live hard-iron check
            out['mag_directions_seen_pct'] = int(100 * fc.coverage)
            out['mag_sphere_fits'] = fc.sound_fits
            if any(self._taken_off):
                out['hard_iron_taken_off_ut'] = round(math.hypot(*self._taken_off) * 1e6, 1)
        att = self._attitude
        if att is not None and att.rests_across_gravity:
            out['rests_across_gravity'] = att.rests_across_gravity
        if att is not None and att.mag_fed:       # the VQF engine's magnetometer (9D)
            out['mag_readings_fed'] = att.mag_fed
            if att.field_accepted_t is not None:
                out['field_accepted_s'] = att.field_accepted_t
                out['mag_readings_since_accepted'] = att.mag_since_accepted
                out['mag_readings_disturbed'] = att.mag_disturbed
        return out

    @property
    def time_without_rest(self) -> float:
        """s since the last stationary sample (the alignment's, before any)."""
        return max(float(self._rec.out.t) - float(self._rec.motion.last_rest_t), 0.0)

    @property
    def time_aligned(self) -> float:
        """s since the estimate was aligned (0 before)."""
        if not self.aligned:
            return 0.0
        return max(float(self._rec.out.t) - float(self._rec.align.t_aligned), 0.0)

    @property
    def gyro_bias_learnt(self) -> bool:
        """A rest's gyro mean has been fused into the bias (kernel/rest_bias.py)."""
        return int(self._rec.stats.rests_fused) > 0

    @property
    def field_offset(self) -> Optional[FieldOffset]:
        """With use_magnetometer: the hard-iron offset the readings show (calibration/
        field_check.py), or None."""
        if not self.params['use_magnetometer'] or self._field_check is None:
            return None
        return self._field_check.offset

    @property
    def field_offset_reason(self) -> Optional[str]:
        """What /diagnostics and `imu-position process` say of the hard iron: the check's latest
        fit, or the offset the attitude still takes off the readings (a later fit unsound)."""
        removed = self.hard_iron_removed_t if any(self._taken_off) else None
        if self.field_offset is not None:
            return offset_reason(self.field_offset, removed)
        if removed is None or self.field_fit is None:
            return None
        # still taken off, but the readings have left its sphere since (the check starts over)
        return offset_reason(self.field_fit, removed, left=True)

    @property
    def velocity_known(self) -> bool:
        """False after an alignment in motion, until the first rest (the velocity there is
        unknown: the position is dead reckoning from an assumed zero)."""
        return bool(self._rec.motion.velocity_known)

    @property
    def cruises_timed_out(self) -> int:
        """Rests the speed test refused and stationary_timeout declared (rail)."""
        return int(self._rec.stats.cruises_timed_out)

    @property
    def accel_noise(self) -> tuple:
        """(the accelerometer's spread at the last still alignment, m/s² rms; the value
        noise alone takes a detector window's mean beyond in 1 window of 1,000) when that is
        above stationary_acc_threshold, else (0, 0)."""
        a = self._rec.align
        return (float(a.noise), float(a.window_bound)) if a.noisy else (0.0, 0.0)

    @property
    def walks_seen(self) -> int:
        """Runs of strides seen without the foot profile (a foot-mounted walk)."""
        return int(self._rec.stats.walks_seen)

    @property
    def rests_at_speed(self) -> int:
        """Rests that began with the motion's speed still there (a cruise read as a rest)."""
        return int(self._rec.stats.rests_at_speed)

    @property
    def magnetometer_state(self) -> Optional[str]:
        """With the VQF engine: fusion.attitude's FIELD_* (no plausible reading yet, no field
        accepted yet, disturbed, ok); None with the kernel's filters (magnetometer_usable)."""
        return self._attitude.field_state if self._attitude is not None else None

    def _log_field_accepted(self) -> None:
        att = self._attitude
        att.field_just_accepted = False
        r = field_rules(self.params['vqf_tau_mag'])
        LOG.info('the magnetometer\'s field was accepted at t=%.1f s: its norm and dip held for '
                 '%g s while the sensor turned faster than %g deg/s; the heading follows it',
                 att.field_accepted_t, r['magNewFirstTime'], r['magNewMinGyr'])

    @property
    def magnetometer_usable(self) -> bool:
        """With use_magnetometer: whether the last readings agreed with the Earth's field."""
        if self._attitude is not None:
            return self._attitude.field_state == FIELD_OK
        g = self._rec.gate
        return bool(g.mag_has_reference) and math.isnan(float(g.mag_rejected_since))

    @property
    def gyro_bias(self) -> list:
        """gyro bias (rad/s, sensor frame)"""
        if self._attitude is not None:
            return list(self._attitude.bias)
        return self._rec.bias.gyro.tolist()

    acc_offset = property(lambda self: self._rec.bias.acc_offset.tolist(),
                          doc='world-frame acceleration offset (m/s², ENU)')
    position = property(lambda self: self._rec.motion.pos.tolist(), doc='m, world (ENU)')
    velocity = property(lambda self: self._rec.motion.vel.tolist(), doc='m/s, world (ENU)')
    stationary = property(lambda self: bool(self._rec.motion.stationary))
    filter = property(lambda self: FilterState(self.params['filter_type'],
                                               tuple(self._filter_q.tolist())))
    aligned = property(lambda self: bool(self._rec.align.aligned))

    # ---- buffers and redesigns -------------------------------------------------------------
    def _buffer(self, k: int) -> np.ndarray:
        b = self._rec.buffers
        o, c = int(b.offset[k]), int(b.capacity[k])
        return self._B[o:o + c, :bf.COLUMNS[k]]

    def _grow(self) -> None:
        """Double the full buffer (the kernel stopped before touching any state)."""
        b = self._rec.buffers
        which = int(b.grow)
        caps = [int(c) for c in b.capacity]
        new_cap = 2 * caps[which]
        if which == bf.HISTORY and b.history_max > 0:
            new_cap = min(new_cap, int(b.history_max))
        if which in (bf.SEGMENT, bf.PULSE_HISTORY):    # at once to the bound: one copy
            new_cap = max(int(b.segment_max), caps[which])
        old = [self._buffer(k) for k in range(bf.COUNT)]
        caps[which] = new_cap
        self._B = engines.allocate_buffers(b, caps, int(b.history_max))
        for k, buf in enumerate(old):
            n = int(b.count[k])
            if k in bf.RINGS:          # unrolled: the oldest row first
                self._buffer(k)[:n] = np.roll(buf, -int(b.head[k]), axis=0)[:n]
                b.head[k] = 0
            else:
                self._buffer(k)[:n] = buf[:n]

    def _retune(self) -> None:
        lp = self._rec.lowpass
        self.lowpass.retune(float(lp.retune_rate), force=bool(lp.retune_force))
        self._load_lowpass(same_state=True)
        rate = float(lp.retune_rate)
        self._rec.buffers.segment_max = self._segment_rows(self.params, rate)
        self._load_highpass(rate)
        lp.retune_done = True

    def _log_events(self, events: int, t: float) -> None:
        rec = self._rec
        if events & K.EV_LOG_NONFINITE:
            LOG.warning('rejected a non-finite sample at t=%s (%d so far)', t,
                        int(rec.stats.rejected_nonfinite))
        if events & K.EV_LOG_DT:
            LOG.warning('time did not advance (dt = %.6f s at t = %.6f s): re-aligning',
                        float(rec.input.dt), t)
        if events & K.EV_LOG_GAP:
            LOG.warning('gap of %.3f s before t = %.3f s (nominal step %.4f s)',
                        float(rec.input.dt), t, float(rec.input.dt_nominal))
        self._log_health_events(events, t)

    def _log_noisy(self, t: float) -> None:
        noise, threshold = self.accel_noise
        p = self.params
        LOG.warning('the accelerometer at rest (start-up alignment at t=%.3f s) is noisier, '
                    '%.3f m/s^2 rms, than stationary_acc_threshold (%g m/s^2, set for the '
                    'x-IMU) allows: noise alone takes a detector window\'s mean to %.2f in 1 '
                    'window of 1,000, so rests may be missed and position drift. For this '
                    'sensor raise stationary_acc_threshold a little above that; a slow stop is '
                    'then taken for a rest sooner (docs/estimator.md, "A noisier '
                    'accelerometer")', t, noise, p['stationary_acc_threshold'], threshold)

    def _log_health_events(self, events: int, t: float) -> None:
        rec, p = self._rec, self.params
        if events & K.EV_LOG_RANGE:
            LOG.warning('rejected a sample beyond the sensor\'s range (gyro_range %g rad/s, '
                        'accel_range %g m/s^2) at t=%s (%d so far)', p['gyro_range'],
                        p['accel_range'], t, int(rec.stats.rejected_out_of_range))
        if events & rest_events.EV_LOG_ALIGNMENT and rec.align.noisy_now:
            if 'noisy' not in self._hinted:         # once: a property of the sensor
                self._hinted.add('noisy')
                self._log_noisy(t)
        elif events & rest_events.EV_LOG_ALIGNMENT:
            a = rec.align
            LOG.warning('start-up alignment at t=%.3f s saw motion (rate %.3f rad/s rms, '
                        'accelerometer spread %.3f m/s^2): the attitude is the accelerometer\'s, '
                        'corrected as it goes; the gyro bias waits for a rest and the velocity '
                        'is taken as zero until the first stop',
                        t, float(a.rate_rms), float(a.acc_spread))
        if events & rejection_events.EV_LOG_MAG:
            g = rec.gate
            if g.mag_implausible and not g.mag_has_reference:
                LOG.warning('the magnetometer reads %.1f uT, not an Earth field (15-100 uT): '
                            'saturated or not calibrated; it is ignored and the heading follows '
                            'the gyro', float(g.mag_implausible) * 1e6)
            elif g.mag_has_reference and self._attitude is None:   # VQF keeps its own
                LOG.warning('the magnetic field changed for %.0f s (now %.1f uT, dip %.1f deg): '
                            'taken as the new reference', p['mag_recovery_time'],
                            float(g.mag_reference) * 1e6, float(g.mag_dip))
        if events & drift_events.EV_LOG_UNCORRECTED:
            LOG.warning('a motion of more than max_correction_time (%g s) ended at t=%.1f s: not '
                        'drift-corrected (position is dead reckoning)', p['max_correction_time'], t)
        if events & rejection_events.EV_LOG_ACCEL:
            LOG.warning('the accelerometer disagreed with the attitude for accel_recovery_time '
                        '(%g s) at t=%.1f s: using it again to recover the tilt',
                        p['accel_recovery_time'], t)
        if events & K.EV_LOG_NO_REST:
            hint = {'': 'motion_profile oscillating (motion about a point) or free fits',
                    'rail': 'a linear unit should rest between moves',
                    'foot': 'no stance seen: is the sensor on a foot?'}.get(
                        p['motion_profile'], 'position is dead reckoning')
            LOG.warning('no rest for %g s (max_time_without_rest) at t=%.1f s: position is dead '
                        'reckoning; %s', p['max_time_without_rest'], t, hint)
        if events & K.EV_LOG_PROFILE:
            if rec.stats.rests_at_speed >= K.RESTS_AT_SPEED_TO_SAY and 'rail' not in self._hinted:
                self._hinted.add('rail')
                LOG.warning('%d rests began at speed with no deceleration before them (at t=%.1f '
                            's the last): a constant-speed cruise reads exactly like a rest, and '
                            'its velocity was zeroed. For a linear unit or gantry use '
                            'motion_profile rail (imu-position process --profile rail)',
                            int(rec.stats.rests_at_speed), t)
            if rec.stats.walks_seen and 'foot' not in self._hinted:
                self._hinted.add('foot')
                LOG.warning('the motion looks like a foot-mounted walk at t=%.1f s (%d strides '
                            'in a row: fast turns of %g-%g s between stances shorter than %g s, '
                            'at a steady cadence): the defaults\' rest detector misses a rolling '
                            'stance or one the swing\'s tilt error hides, and position drifts. '
                            'On a foot use motion_profile foot (imu-position process --profile '
                            'foot)', t, K.STRIDES_TO_SAY, K.STRIDE_S[0], K.STRIDE_S[1],
                            K.STANCE_MAX_S)
        if events & K.EV_LOG_TIMED_OUT:
            LOG.warning('a rest began at t=%.1f s while the speed test still read the motion\'s '
                        'speed (no deceleration seen): stationary_timeout (%g s) declared it, so '
                        'a cruise longer than that, or a stop too gentle to see, lost its '
                        'velocity. If a move lasts longer, raise stationary_timeout above its '
                        'duration', t, p['stationary_timeout'])
        if events & K.EV_LOG_FAR:
            LOG.warning('the position is further than max_plausible_distance (%g m) from the '
                        'start at t=%.1f s', p['max_plausible_distance'], t)

    # ---- the per-sample step -------------------------------------------------------------
    def update(self, sample: ImuSample) -> Optional[Estimate]:
        """Process one sample; None when it was rejected (counted in stats)."""
        t = float(sample.t)
        gyro, accel, mag = sample.gyro, sample.accel, sample.mag
        if (type(gyro) is _NDARRAY and type(accel) is _NDARRAY and gyro.shape == _SHAPE3
                and accel.shape == _SHAPE3 and gyro.dtype is _FLOAT64
                and accel.dtype is _FLOAT64):
            # the common case: the kernel makes the finiteness check itself
            gx, gy, gz = gyro.tolist()
            ax, ay, az = accel.tolist()
            finite = True
        else:
            gx, gy, gz, ax, ay, az, finite = checked_inputs(t, gyro, accel)
        m = _NO_MAG if mag is None else mag_arguments(mag, finite)
        return self._update(t, gx, gy, gz, ax, ay, az, m)

    def update_floats(self, t: float, gx: float, gy: float, gz: float, ax: float, ay: float,
                      az: float, mag=None) -> Optional[Estimate]:
        """update() of a sample given as floats (a ROS message's fields; the kernel checks
        that they are finite); mag None or (3,): the same result, without the sample's arrays."""
        return self._update(t, gx, gy, gz, ax, ay, az,
                            _NO_MAG if mag is None else mag_arguments(mag, True))

    def _update(self, t, gx, gy, gz, ax, ay, az, m) -> Optional[Estimate]:
        update_one, arg = self._update_one, self._arg
        found = None
        if m[0] == 1 and self._field_check is not None:
            found = self._field_check.add(m[1:])
        if self._attitude is not None:
            att = self._attitude
            q = att.step(t, gx, gy, gz, ax, ay, az, *m)
            if att.field_just_accepted:
                self._log_field_accepted()
            self._replayed_q[:] = q
            self._filter_q[:] = q
            b = att.bias
            gx, gy, gz = gx - b[0], gy - b[1], gz - b[2]
        if found:                       # from the next reading on, as in blocks
            removed = self._hard_iron_found(found[-1][1], t)
            if self._attitude is not None:
                self._attitude.remove_hard_iron(removed, m[1:4])
        code = update_one(arg, self._B, t, gx, gy, gz, ax, ay, az, *m)
        correction = None
        if code & _CODE_SLOW:
            st = code & 7
            while st == K.GROW or st == K.RETUNE:
                if st == K.GROW:
                    self._grow()
                else:
                    self._retune()
                code = update_one(arg, self._B, t, gx, gy, gz, ax, ay, az, *m)
                st = code & 7
            events = (code >> 3) & K.EVENT_MASK
            if events:
                self._log_events(events, t)
                if events & EV_CORRECTION and st == K.OK:
                    seg = self._buffer(bf.SEGMENT)[:int(self._rec.out.correction_n)]
                    correction = SegmentCorrection(
                        t=seg[:, 0].copy(), position=self._kernel.to_frame(self._frame,
                                                                           seg[:, 3:6]))
            if st == K.REJECTED:
                return None
        # one copy of the output block; the Estimate's arrays are views of it
        out = self._estimate.copy()
        return Estimate(t, out[_OQ], out[_OCOV].reshape(3, 3), out[_OW], out[_OA], out[_OP],
                        out[_OV], code >= K.CODE_STATIONARY, correction, out[_OJ])

    def run_rows(self, t: np.ndarray, gyro: np.ndarray, accel: np.ndarray, mag: np.ndarray,
                 progress: Optional[Callable[[int, int], None]] = None) -> np.ndarray:
        """A block of samples (t (N,), gyro, accel, mag (N, 3), mag NaN where no new reading)
        through the streaming pipeline: rows (N, 14) of position, q, velocity, linear
        acceleration (output frame) and stationary 0/1, as run_batch computes them; a rejected
        sample repeats the last row. State carries over, so successive blocks give the rows of
        one whole log (update() gives the same numbers a sample at a time)."""
        return self._rows(t, gyro, accel, mag, _NO_REPLAY, progress)

    def replay_rows(self, t, gyro, accel, mag, orientation: np.ndarray,
                    progress: Optional[Callable[[int, int], None]] = None) -> np.ndarray:
        """run_rows with the orientation of each sample given (N, 4, ENU) in place of the
        pipeline's own filter (its corrections' writes hold for their sample only); from the
        first call on this pipeline replays. For comparing orientation filters through the
        same position chain (benchmarks/peers.py)."""
        self._rec.filter.kind = REPLAY
        replay = np.ascontiguousarray(orientation, dtype=float)
        if replay.shape != (len(t), 4):
            raise ValueError('orientation must be (N, 4)')
        return self._rows(t, gyro, accel, mag, replay, progress)

    def _rows(self, t, gyro, accel, mag, replay, progress) -> np.ndarray:
        t, gyro, accel, mag = (np.ascontiguousarray(a, dtype=float) for a in (t, gyro, accel, mag))
        n = len(t)
        if t.shape != (n,) or gyro.shape != (n, 3) or accel.shape != (n, 3) or \
                mag.shape != (n, 3):
            raise ValueError('t must be (N,) and gyro, accel, mag (N, 3)')
        rows = np.empty((n, K.ROW_SIZE))
        found = self._field_check.add(mag) if self._field_check is not None else []
        hard_iron, after = self._hard_iron_rows(t, found)
        if self._attitude is not None and replay is _NO_REPLAY and n:
            if self.engine == 'compiled' and n >= 2 * PIPELINE_BLOCK:
                self._rows_pipelined(t, gyro, accel, mag, hard_iron, rows, progress)
            else:
                replay, bias = self._attitude.rows(t, gyro, accel, mag, hard_iron)
                self._kernel_rows(t, gyro - bias, accel, mag, replay, rows, 0, n, progress)
            if self._attitude.field_just_accepted:
                self._log_field_accepted()
        else:
            self._kernel_rows(t, gyro, accel, mag, replay, rows, 0, n, progress)
        if after is not None:           # a fit at the block's last reading: from the next on
            self._attitude.remove_hard_iron(after, mag[found[-1][0]])
        return rows

    def _rows_pipelined(self, t, gyro, accel, mag, hard_iron, rows, progress) -> None:
        """The attitude of the next blocks (VQF, which holds the GIL) in a worker thread while
        the kernel, which lets it go, runs this block here: two cores for a long block, the
        same numbers (the attitude carries its state from block to block, the kernel reads
        each row once). The queue holds two blocks, so the worker waits, and lets the GIL go,
        when it is ahead."""
        n = len(t)
        replay = np.empty((n, 4))
        corrected = np.empty((n, 3))
        done: queue.Queue = queue.Queue(maxsize=2)
        stop = threading.Event()

        def attitude_worker():
            try:
                for a in range(0, n, PIPELINE_BLOCK):
                    if stop.is_set():
                        return
                    b = min(a + PIPELINE_BLOCK, n)
                    q, bias = self._attitude.rows(
                        t[a:b], gyro[a:b], accel[a:b], mag[a:b],
                        None if hard_iron is None else hard_iron[a:b])
                    replay[a:b] = q
                    np.subtract(gyro[a:b], bias, out=corrected[a:b])
                    done.put((a, b))
            except BaseException as exc:           # re-raised in the caller's thread
                done.put(exc)

        worker = threading.Thread(target=attitude_worker, name='estimator-attitude',
                                  daemon=True)
        worker.start()
        try:
            end = 0
            while end < n:
                item = done.get()
                if isinstance(item, BaseException):
                    raise item
                a, end = item
                self._kernel_rows(t, corrected, accel, mag, replay, rows, a, end, progress)
        finally:
            stop.set()
            while worker.is_alive():            # let it finish a put it may be blocked in
                try:
                    done.get(timeout=0.05)
                except queue.Empty:
                    pass
            worker.join()

    def _kernel_rows(self, t, gyro, accel, mag, replay, rows, start, end, progress) -> None:
        """The kernel over samples start..end-1 of the arrays (Python handles its stops)."""
        n = len(t)
        run_rows, arg, rec = self._kernel.run_rows, self._state.arg, self._rec
        step = max(1, n // 100)
        i = start
        while i < end:
            if progress is None:
                stop = end
            else:   # stop after each sample that progress is reported at
                j = i if i % step == 0 else (i // step + 1) * step
                stop = min(j, n - 1, end - 1) + 1
            st, i_next = run_rows(arg, self._B, t, gyro, accel, mag, replay, i, stop, rows)
            if st == K.GROW:
                self._grow()
            elif st == K.RETUNE:
                self._retune()
            elif st == K.EVENT:
                self._log_events(int(rec.out.events), float(t[i_next - 1]))
            if progress is not None and i_next > i:
                last = i_next - 1
                if last % step == 0 or last == n - 1:
                    progress(last + 1, n)
            i = i_next

    def corrected_history(self) -> tuple[np.ndarray, np.ndarray]:
        """(t, position) of the last samples (bounded), every correction applied, world frame."""
        b = self._rec.buffers
        n = int(b.count[bf.HISTORY])
        if n == 0:
            return np.zeros(0), np.zeros((0, 3))
        arr = np.roll(self._buffer(bf.HISTORY), -int(b.head[bf.HISTORY]), axis=0)[:n]
        return arr[:, 0].copy(), self._kernel.to_frame(self._frame, arr[:, 1:4])
