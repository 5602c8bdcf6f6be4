"""The default attitude engine: VQF (Laidig and Seel, Information Fusion 91, 2023; the `vqf`
package, MIT, C++ core), fed and steered by the kernel's rest detector.

VQF low-passes the accelerometer in an almost inertial frame (linear accelerations that start
and end at rest barely tilt it), estimates the gyro bias in motion from its inclination
corrections, and rejects magnetic disturbances. Its own rest detection is off: it compares
single samples with fixed thresholds (0.5 m/s²), which the x-IMU's noisy accelerometer never
meets, and it takes a turn slower than 2 °/s for bias. kernel/rest_bias.py finds the true
rests instead (noise-averaged, gravity not turning); each rest's gyro mean is fused into VQF's
bias estimate (a Kalman update with VQF's own gain for a rest, so a long rest averages its gyro
over about 18 s as VQF's does, and an innovation test, so a slow turn about the vertical is
refused once the bias is known).

Both ways of running give the same numbers: `step` a sample at a time (the node), `rows` a
block (run_batch): the block is cut at each rest measurement and period change, and VQF's
batch update is its per-sample update in C++.

Conventions: quaternions w, x, y, z, sensor -> world ENU. 6D (no magnetometer): heading zeroed
at the first sample by the project's convention (sensor x's horizontal projection along +x);
9D (use_magnetometer): VQF's magnetic ENU. The magnetometer, often slower than the gyro (the
x-IMU's logs: a reading every 4-14 samples), is fed only with the sample its reading comes
with, and VQF is given its measured period (kernel/rest_bias.magnetometer_period): a reading held
between samples is stale while the sensor turns (BROAD with a reading every 14th sample: 9D
4.12° for VQF fed the held reading, 2.85° this way, 2.84° at the full rate). A reading no Earth field gives (outside
15-100 µT: saturated, not calibrated) is never fed (the kernel counts and logs it).
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

from imu_position import quaternion as Q
from imu_position.fusion.kernel import rest_bias as rb
from imu_position.fusion.kernel.rejection import EARTH_FIELD_MAX, EARTH_FIELD_MIN
from imu_position.parameters import ParameterError

_MISSING = ('the estimator\'s default attitude engine needs the vqf package (pip install '
            'vqf==2.1.0); or set filter_type to complementary, mahony or madgwick')


VQF_BIAS_CLIP = 2.0                     # deg/s: VQF's default bound on its bias estimate
# VQF's defaults (the engine keeps them) for taking a new field (magNew*) and for a disturbed
# one (magMaxRejectionTime, magRejectionFactor)
VQF_FIELD_RULES = {'magNewFirstTime': 5.0, 'magNewMinGyr': 20.0, 'magMaxRejectionTime': 60.0,
                   'magRejectionFactor': 2.0}
FIELD_NONE, FIELD_UNACCEPTED, FIELD_DISTURBED, FIELD_OK = 'none', 'unaccepted', 'disturbed', 'ok'
# VQF's state about the field (vqf.VQF.state): what remove_hard_iron's restart resets
MAG_STATE = ('delta', 'magDistDetected', 'kMagInit', 'lastMagDisAngle', 'lastMagCorrAngularRate',
             'magRefNorm', 'magRefDip', 'magUndisturbedT', 'magRejectT', 'magCandidateNorm',
             'magCandidateDip', 'magCandidateT', 'magNormDip', 'magNormDipLpState')


def field_rules(tau_mag: float) -> dict:
    """The VQF settings the magnetometer messages quote (the engine sets only tauMag of them)."""
    return {**VQF_FIELD_RULES, 'tauMag': float(tau_mag)}


def vqf_class():
    try:
        from vqf import VQF
    except ImportError as exc:
        raise ParameterError(_MISSING) from exc
    return VQF


def _yaw_turn(q) -> tuple:
    """The rotation about world z that gives q the project's heading (ZYX yaw 0: sensor x's
    horizontal projection along world +x, sensor y's along +y when x is near vertical)."""
    w, x, y, z = q
    r00 = 1 - 2 * (y * y + z * z)
    r10 = 2 * (x * y + w * z)
    r20 = 2 * (x * z - w * y)
    if abs(r20) <= 0.99:
        psi = math.atan2(r10, r00)
    else:                                # x near vertical: sensor y along +y
        psi = math.atan2(-(2 * (x * y - w * z)), 1 - 2 * (x * x + z * z))
    return (math.cos(-psi / 2), 0.0, 0.0, math.sin(-psi / 2))


class VqfAttitude:
    """VQF fed sample by sample (`step`) or by blocks (`rows`); the kernel's rest_bias record
    (state.record.rest_bias) decides what it is fed and when a rest's bias is fused."""

    def __init__(self, params: dict, kernel, state):
        self._VQF = vqf_class()
        self._kernel, self._state = kernel, state
        self._rec = state.record.rest_bias
        self._clip_learnt = 0.0         # deg/s: the clip a bias learnt beyond it needed
        self.configure(params)
        self._vqf = None
        self._held = None               # the first sample, until the period is known
        self._turn = (1.0, 0.0, 0.0, 0.0)  # 6D: the heading convention's rotation
        self._mag = None                # the latest magnetometer reading (held)
        self.q = (1.0, 0.0, 0.0, 0.0)
        self.bias = (0.0, 0.0, 0.0)     # rad/s, as of the last rest fused
        # (rad/s)², s: the bias's variance as the rests' own variances give it, for their
        # innovation test (VQF's own is its design for a rest: rest_bias.fuse), and its stamp
        self._test_var, self._test_t = rb.BIAS_SIGMA_INIT ** 2, None
        self.mag_fed = 0                # readings VQF took; since it took a field, and of
        self.mag_since_accepted = 0     # those the ones it saw disturbed
        self.mag_disturbed = 0
        self.field_accepted_t = None    # s: the stamp of the reading with which VQF took a field
        self.field_just_accepted = False   # set then, for the pipeline to log (it clears it)
        self.rests_across_gravity = 0   # rests beyond the limit whose part across gravity was fused
        self.hard_iron = (0.0, 0.0, 0.0)   # T: taken off the readings VQF is fed (the pipeline's)

    def configure(self, p: dict) -> None:
        self.use_mag = bool(p['use_magnetometer'])
        self._bias_limit = float(p['gyro_bias_limit'])
        # biasClip (deg/s) bounds VQF's own estimate: with a limit above its 2 deg/s, a bias
        # learnt beyond that would be clipped back at the next motion update
        self._vqf_params = dict(tauAcc=float(p['vqf_tau_acc']), tauMag=float(p['vqf_tau_mag']),
                                motionBiasEstEnabled=bool(p['vqf_motion_bias']),
                                restBiasEstEnabled=False,
                                biasClip=max(VQF_BIAS_CLIP, math.degrees(self._bias_limit),
                                             self._clip_learnt))
        if getattr(self, '_vqf', None) is not None:
            v = self._vqf
            v.setTauAcc(self._vqf_params['tauAcc'])
            v.setTauMag(self._vqf_params['tauMag'])
            v.setMotionBiasEstEnabled(self._vqf_params['motionBiasEstEnabled'])
            if v.params['biasClip'] != self._vqf_params['biasClip']:   # no setter: rebuilt
                self._new_period(float(v.coeffs['gyrTs']), float(v.coeffs['magTs']))

    # ---- the engine's life --------------------------------------------------------------
    def _start(self, ts: float, mag_ts: float) -> None:
        """The period is known: VQF from the held first sample on (mag_ts 0: the
        magnetometer's period not known yet, taken as the gyro's until it is)."""
        self._vqf = self._VQF(ts, ts, mag_ts or ts, **self._vqf_params)
        t0, gyro, accel, mag = self._held
        self._held = None
        self._feed(gyro, accel, mag)
        if mag is not None:
            self._count_one(self._vqf.getMagDistDetected(), t0)
        if not self.use_mag:
            self._turn = _yaw_turn(self._vqf.getQuat6D())

    def _new_period(self, ts: float, mag_ts: float) -> None:
        """VQF rebuilt, its state kept: the sample rate or the magnetometer's moved by more than
        2 % (coefficients for the new ones), or a parameter changed that VQF has no setter for."""
        state = self._vqf.state
        self._vqf = self._VQF(ts, ts, mag_ts or ts, **self._vqf_params)
        self._vqf.state = state

    def _feed(self, gyro, accel, mag) -> None:
        if mag is not None:
            self._vqf.update(gyro, accel, mag)
        else:
            self._vqf.update(gyro, accel)

    def _output(self, q) -> tuple:
        return tuple(q) if self.use_mag else Q.multiply(self._turn, q)

    def _fuse(self, mean, var, span: float, still: bool, t: float) -> None:
        """A rest's gyro mean (and the variance of that mean, over span s, handed over at t)
        into VQF's bias estimate: the kernel's rest_bias.fuse (a Kalman update with VQF's gain
        for a rest, refused beyond three sigma of the variance the rests themselves give; the
        first, beyond gyro_bias_limit unless the field showed the sensor still or VQF's
        estimate agrees). still: rest_bias.field_still's word on its rest."""
        b, sigma = self._vqf.getBiasEstimate()
        b = np.array(b, float)
        stats = self._state.record.stats
        mean = np.asarray(mean, float)
        var = np.asarray(var, float)
        first = stats.rests_fused == 0
        test_var = (float(sigma) ** 2 if first or self._test_t is None else
                    self._test_var + rb.BIAS_DRIFT * max(t - self._test_t, 0.0))
        new_var = self._kernel.fuse_rest(b, float(sigma) ** 2, mean, var, float(span), test_var,
                                         not first, self._bias_limit, still)
        if new_var == rb.BEYOND_LIMIT:
            stats.rests_beyond_limit += 1
            self._kernel.remember_beyond(self._rec, mean)
            self._fuse_across_gravity(b, float(sigma) ** 2, mean, var)
            return
        if new_var < 0.0:
            stats.rests_refused += 1
            return
        if first and still and float(np.max(np.abs(mean))) > self._bias_limit:
            self._rec.learnt_still += 1
        self._test_var = float(np.max(test_var * var / (test_var + var)))
        self._test_t = t
        self._vqf.setBiasEstimate(b, float(math.sqrt(new_var)))
        self._widen_clip(b)
        self.bias = tuple(b.tolist())
        stats.rests_fused += 1

    def _fuse_across_gravity(self, b, var, mean, mean_var) -> None:
        """A rest beyond gyro_bias_limit: only its rate about the vertical could be a slow turn
        (gravity did not turn, so the rate across it is bias, whatever its size). That part is
        fused (VQF's uncertainty kept: the vertical part is still unknown); about the vertical
        the bias is left as it was, and the warning stays."""
        w, x, y, z = self._vqf.getQuat6D()          # at a rest: level to VQF's tilt error
        up = np.array((2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))
        innovation = mean - b
        across = innovation - up * float(up @ innovation)
        gain = var / (var + float(np.max(mean_var)))
        b = b + gain * across
        self._vqf.setBiasEstimate(b, -1.0)          # -1: VQF's covariance as it was
        self._widen_clip(b)
        self.bias = tuple(b.tolist())
        self.rests_across_gravity += 1

    def _widen_clip(self, bias) -> None:
        """VQF clips its bias estimate at biasClip in every motion update: a learnt bias
        beyond it (one the field showed, beyond gyro_bias_limit) gets a clip half as large
        again, VQF rebuilt with its state."""
        need = 1.5 * math.degrees(float(np.max(np.abs(bias))))
        if need > self._vqf_params['biasClip']:
            self._clip_learnt = need
            self._vqf_params['biasClip'] = need
            self._new_period(float(self._vqf.coeffs['gyrTs']), float(self._vqf.coeffs['magTs']))

    def remove_hard_iron(self, centre, reading=None) -> None:
        """From the next reading on, take centre (T) off the readings VQF gets. A change VQF
        would take for a disturbance (more than its magNormTh of the field's norm: its
        reference's, or the present field's before it has one) starts its field over, as a
        fresh VQF's: else it would reject the corrected field for up to magMaxRejectionTime and
        keep the heading the offset gave. A refinement of a few percent passes through VQF's
        own tracking of its reference, and so does the change from one offset to another (or to
        none) when the raw reading (T, the latest: the one that showed the new one) less the new
        offset has the reference's norm: the reference was learnt with an offset off, on the
        Earth field, which the readings are again (a magnet removed, a calibration applied
        upstream)."""
        centre, before = tuple(float(c) for c in centre), self.hard_iron
        change = math.dist(centre, before)
        self.hard_iron = centre
        if change == 0.0 or self._vqf is None or not self.use_mag:
            return
        state = self._vqf.state
        th, ref = self._vqf.params['magNormTh'], state['magRefNorm']
        if any(before) and reading is not None and ref > 0.0 and \
                abs(math.dist(reading, centre) - ref) <= th * ref:
            return
        norm = ref or state['magNormDip'][0]   # no field taken: the present one
        if change > th * norm:
            c = self._vqf.coeffs
            fresh = self._VQF(float(c['gyrTs']), float(c['accTs']), float(c['magTs']),
                              **self._vqf_params).state
            for key in MAG_STATE:
                state[key] = fresh[key]
            self._vqf.state = state
            self.field_accepted_t = None
            self.mag_since_accepted = self.mag_disturbed = 0

    def _count_field(self, disturbed: np.ndarray, stamps: np.ndarray) -> None:
        """Readings fed (disturbed: VQF's word after each, stamps: theirs) counted; VQF has no
        field before it takes one (disturbed until then): the first undisturbed one is when."""
        self.mag_fed += len(disturbed)
        if self.field_accepted_t is None:
            ok = np.flatnonzero(~disturbed)
            if len(ok) == 0:
                return
            self.field_accepted_t = float(stamps[ok[0]])
            self.field_just_accepted = True
            disturbed = disturbed[ok[0]:]
        self.mag_since_accepted += len(disturbed)
        self.mag_disturbed += int(np.count_nonzero(disturbed))

    def _count_one(self, disturbed: bool, t: float) -> None:
        """_count_field for one reading (the node's path: no arrays)."""
        if self.field_accepted_t is None and not disturbed:
            self.field_accepted_t = float(t)
            self.field_just_accepted = True
        self.mag_fed += 1
        if self.field_accepted_t is not None:
            self.mag_since_accepted += 1
            self.mag_disturbed += bool(disturbed)

    @property
    def field_state(self) -> str:
        """FIELD_NONE (no plausible reading fed yet), FIELD_UNACCEPTED (VQF has not taken a
        field yet: estimator/health.magnetometer_reason says why), FIELD_DISTURBED (it has, and
        the reading now departs from it), FIELD_OK."""
        if self._vqf is None or self.mag_fed == 0:
            return FIELD_NONE
        if self.field_accepted_t is None:
            return FIELD_UNACCEPTED
        return FIELD_DISTURBED if self._vqf.getMagDistDetected() else FIELD_OK

    def _fresh_mag(self, mag_state: int, mx, my, mz) -> tuple[bool, bool]:
        """(this sample brings a reading to use, it brings a plausible one: the rest detector
        reads the field's turn even when the attitude does not use it); self._mag: the latest."""
        if mag_state == 1 and \
                EARTH_FIELD_MIN <= math.sqrt(mx * mx + my * my + mz * mz) <= EARTH_FIELD_MAX:
            if self.use_mag:
                h = self.hard_iron
                self._mag = np.array((mx - h[0], my - h[1], mz - h[2]))
            return self.use_mag, True
        return False, False

    def _fresh_rows(self, mag: np.ndarray, readings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """_fresh_mag over a block's rows (NaN: no reading; readings: what VQF gets of them);
        self._mag: the block's latest."""
        norm2 = np.einsum('ij,ij->i', mag, mag)
        plausible = (norm2 >= EARTH_FIELD_MIN ** 2) & (norm2 <= EARTH_FIELD_MAX ** 2)   # NaN: no
        if not self.use_mag:
            return np.zeros(len(mag), np.bool_), plausible
        if plausible.any():
            self._mag = np.array(readings[np.flatnonzero(plausible)[-1]], float)
        return plausible, plausible

    # ---- one sample -----------------------------------------------------------------------
    def step(self, t, gx, gy, gz, ax, ay, az, mag_state, mx, my, mz) -> tuple:
        """The attitude after this sample (the last one for a sample not fed)."""
        fresh, field = self._fresh_mag(mag_state, mx, my, mz)
        code = self._kernel.prepare_one(self._state.arg, t, gx, gy, gz, ax, ay, az, fresh, field,
                                        float(mx), float(my), float(mz))
        if not code & rb.FED:
            return self.q
        mag = self._mag.copy() if code & rb.MAG else None
        gyro = np.array((gx, gy, gz))
        accel = np.array((ax, ay, az)) if code & rb.ACC else np.zeros(3)
        if code & rb.HELD:
            self._held = (float(t), gyro, accel, mag)
            self.q = self._level(accel)
            return self.q
        if code & rb.START:
            self._start(float(self._rec.ts), float(self._rec.mag_ts))
        elif code & (rb.NEW_TS | rb.MAG_TS):
            self._new_period(float(self._rec.ts), float(self._rec.mag_ts))
        self._feed(gyro, accel, mag)
        v = self._vqf
        if mag is not None:
            self._count_one(v.getMagDistDetected(), t)
        self.q = self._output(v.getQuat9D() if self.use_mag else v.getQuat6D())
        if code & rb.READY:
            self._fuse(self._rec.rest_mean.copy(), self._rec.rest_var.copy(),
                       float(self._rec.rest_span), bool(self._rec.rest_still), float(t))
        return self.q

    def _level(self, accel) -> tuple:
        """The first sample's attitude: level by its accelerometer, the convention's heading."""
        q = self._kernel.initial_attitude(float(accel[0]), float(accel[1]), float(accel[2]),
                                          False, 0.0, 0.0, 0.0)
        return tuple(q)

    # ---- a block ---------------------------------------------------------------------------
    def rows(self, t: np.ndarray, gyro: np.ndarray, accel: np.ndarray, mag: np.ndarray,
             hard_iron: Optional[np.ndarray] = None) -> tuple[np.ndarray, np.ndarray]:
        """(q (N, 4), bias (N, 3)): step() over a block, at batch speed; hard_iron (N, 3): the
        offset taken off each row's reading before VQF gets it (None: self.hard_iron's)."""
        n = len(t)
        code = np.zeros(n, np.int64)
        mean = np.zeros((n, 3))
        var = np.zeros((n, 3))
        span = np.zeros(n)
        ts = np.zeros(n)
        mag_ts = np.zeros(n)
        still = np.zeros(n, np.bool_)
        changes = set()
        if hard_iron is not None:
            readings = mag - hard_iron
            before = np.vstack((self.hard_iron, hard_iron[:-1]))
            changes = set(np.flatnonzero((hard_iron != before).any(axis=1)).tolist())
        elif self.use_mag and any(self.hard_iron):
            readings = mag - np.asarray(self.hard_iron)
        else:
            readings = mag
        fresh, field = self._fresh_rows(mag, readings)
        self._kernel.prepare_rows(self._state.arg, t, gyro, accel, fresh, field,
                                  np.ascontiguousarray(mag, dtype=float), 0, n, code, mean, var,
                                  span, still, ts, mag_ts)
        q_out = np.empty((n, 4))
        b_out = np.empty((n, 3))
        fed = (code & rb.FED) != 0
        acc_ok = (code & rb.ACC) != 0
        acc = accel if acc_ok.all() else np.where(acc_ok[:, None], accel, 0.0)
        # a reading where the row brings one, zeros (VQF skips them) elsewhere
        mag_in = (np.where(((code & rb.MAG) != 0)[:, None], readings, 0.0) if self.use_mag
                  else None)
        # cut at every event: before START / NEW_TS / MAG_TS rows, after READY rows
        cuts = set(np.flatnonzero(code & (rb.START | rb.NEW_TS | rb.MAG_TS | rb.HELD)).tolist())
        cuts.update((np.flatnonzero(code & rb.READY) + 1).tolist())
        cuts.update(changes)
        cuts.discard(n)
        bounds = [0] + sorted(c for c in cuts if 0 < c < n) + [n]
        for a, b in zip(bounds[:-1], bounds[1:]):
            if a in changes:
                self.remove_hard_iron(hard_iron[a], mag[a - 1] if a else None)
            c0 = int(code[a])
            i0 = a
            if c0 & rb.FED and c0 & rb.HELD:
                m = mag_in[a].copy() if c0 & rb.MAG else None
                self._held = (float(t[a]), gyro[a].copy(), acc[a].copy(), m)
                self.q = self._level(acc[a])
                q_out[a] = self.q
                b_out[a] = self.bias
                i0 = a + 1
            elif c0 & rb.START:
                self._start(float(ts[a]), float(mag_ts[a]))
            elif c0 & (rb.NEW_TS | rb.MAG_TS):
                self._new_period(float(ts[a]), float(mag_ts[a]))
            if i0 < b:
                self._block(i0, b, fed, t, gyro, acc, mag_in, q_out)
                b_out[i0:b] = self.bias
            last = int(code[b - 1])
            if last & rb.READY:
                self._fuse(mean[b - 1], var[b - 1], float(span[b - 1]), bool(still[b - 1]),
                           float(t[b - 1]))
        return q_out, b_out

    def _block(self, a: int, b: int, fed, t, gyro, acc, mag_in, q_out) -> None:
        """Rows a..b-1 (no event inside): VQF's batch update over the fed ones, each row's
        attitude that of the last fed sample up to it."""
        if self._vqf is None:
            q_out[a:b] = self.q
            return
        every = bool(fed[a:b].all())
        if every:                         # the common case: rows as they are (no copies)
            sel = None
            g, ac = gyro[a:b], acc[a:b]
        else:
            sel = np.flatnonzero(fed[a:b]) + a
            if len(sel) == 0:
                q_out[a:b] = self.q
                return
            g, ac = gyro[sel], acc[sel]
        g, ac = np.ascontiguousarray(g), np.ascontiguousarray(ac)
        if mag_in is not None:
            rows = mag_in[a:b] if every else mag_in[sel]
            out = self._vqf.updateBatch(g, ac, np.ascontiguousarray(rows))
            q = out['quat9D']
            took = np.flatnonzero(rows.any(axis=1))      # VQF skips the zero rows
            if len(took):
                stamps = t[a:b] if every else t[sel]
                self._count_field(out['magDistDetected'][took], stamps[took])
        else:
            out = self._vqf.updateBatch(g, ac)
            q = Q.multiply_array(self._turn, out['quat6D'])
        if every:
            q_out[a:b] = q
        else:       # each row: the last fed sample's attitude (the previous one's before any)
            pos = np.searchsorted(sel, np.arange(a, b), side='right') - 1
            q_out[a:b] = np.where((pos >= 0)[:, None], q[np.maximum(pos, 0)], self.q)
        self.q = tuple(q[-1].tolist())
