"""Paper mode: the chain of Nagy, Szalai and Fülöp, offline, exactly as they describe it.

  1. complementary filter θ = α(θ + ω·Δt) + (1 − α)·θ_acc on every sample
     (α = 0.98, rectangle rule; on quaternions), no gyro bias, no gating;
  2. world-frame acceleration minus gravity;
  3. mean and linear-trend removal over the whole record (per axis);
  4. deadband (0.1 m/s²), then the 1 Hz Butterworth low-pass (causal);
  5. acceleration zeroed in stationary periods (the velocity is NOT reset);
  6. rectangle-rule double integration.

It needs the whole record (step 3), so it is offline only. It is here for the
side-by-side comparison with the live chain; see docs/estimator.md for why it
drifts (the tilt follows every acceleration pulse, and zeroing the acceleration
never removes a velocity error).
"""
from __future__ import annotations

import numpy as np

from imu_position.data import ImuLog
from imu_position.fusion import engine as engines
from imu_position.fusion.conditioning import deadband_array, lowpass_array
from imu_position.fusion.config import ESTIMATOR_PARAMETERS, cross_check
from imu_position.fusion.kernel import buffers
from imu_position.fusion.kernel.choices import NED, WORLD_FRAMES
from imu_position.fusion.kernel.frames import C_ENU_TO_NED
from imu_position.fusion.results import BatchResult
from imu_position.fusion.kernel.choices import COMPLEMENTARY
from imu_position.fusion.state import KernelState, single_record
from imu_position.parameters import validate


def detrend(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Remove the least-squares line (mean and linear trend) from each column."""
    t = np.asarray(t, float)
    if len(t) < 2:
        return x - x.mean(axis=0) if len(t) else x
    a = np.vstack([np.ones_like(t), t - t.mean()]).T
    coef, *_ = np.linalg.lstsq(a, x, rcond=None)
    return x - a @ coef


def run_paper(log: ImuLog, params=None, progress=None) -> BatchResult:
    p = validate(ESTIMATOR_PARAMETERS, params or {}, cross_check=cross_check)
    engine = engines.resolve_engine(p['engine'])
    kernel = engines.kernel(engine)
    compiled = engine == 'compiled'
    frame = WORLD_FRAMES.index(p['world_frame'])
    n = len(log)
    t = np.ascontiguousarray(log.t, dtype=float)
    gyro = np.array(log.gyro, float)
    accel = np.array(log.accel, float)
    stats = {'samples': n, 'rejected_nonfinite': 0}
    # Offline, a bad row is replaced by the previous good one (counted), so time stays regular.
    bad = ~(np.isfinite(gyro).all(axis=1) & np.isfinite(accel).all(axis=1) & np.isfinite(t))
    stats['rejected_nonfinite'] = int(bad.sum())
    if bad.all():
        raise ValueError('no finite samples in the log')
    if bad.any():
        good_idx = np.where(~bad, np.arange(n), 0)
        np.maximum.accumulate(good_idx, out=good_idx)
        first_good = int(np.argmax(~bad))
        good_idx[:first_good] = first_good
        gyro, accel = gyro[good_idx], accel[good_idx]
    dt = np.zeros_like(t)       # Δt per sample, the first one's 0 (nothing integrated yet)
    dt[1:] = np.diff(t)
    dt[dt < 0] = 0.0

    # 1. the complementary filter on every sample (the kernel's, without gating or bias)
    mag = np.ascontiguousarray(log.mag, dtype=float)
    use_mag = p['use_magnetometer']
    has_mag, first_mag = False, (0.0, 0.0, 0.0)
    if use_mag:
        ok = np.isfinite(mag).all(axis=1)
        if ok.any():
            has_mag, first_mag = True, tuple(float(v) for v in mag[np.argmax(ok)])
    packed = KernelState(compiled).packed_parameters(p)
    filt = single_record('filter', compiled)
    if compiled:                                  # the paper's filter, whatever filter_type says
        filt['kind'] = COMPLEMENTARY
    else:
        filt[0].kind = COMPLEMENTARY
    q0 = kernel.initial_attitude(float(accel[0, 0]), float(accel[0, 1]), float(accel[0, 2]),
                                 has_mag, *first_mag)
    quat = np.empty((n, 4))
    quat[0] = q0
    _set_q(filt, compiled, q0)
    step = max(1, n // 100)
    i = 1
    while i < n:       # in blocks that end where progress is reported
        last = min(-(-i // step) * step, n - 1)
        kernel.run_filter(filt, packed, t, gyro, accel, mag, use_mag, i, last + 1, quat)
        if progress is not None and last % step == 0:
            progress(last, n)
        i = last + 1
    # 2. world acceleration minus gravity (ENU)
    lin = np.empty_like(accel)
    kernel.rotate_rows(quat, np.ascontiguousarray(accel), lin)
    lin[:, 2] -= p['g']
    # 3. mean and trend removal over the whole record
    lin = np.ascontiguousarray(detrend(lin, t))
    # stationary periods (from the detrended acceleration and the raw gyro): the live
    # detector without the speed test and without a timeout
    detector_params = KernelState(compiled).packed_parameters(dict(p, stationary_timeout=0.0))
    stationary = np.zeros(n, dtype=bool)
    window = np.zeros((n, buffers.COLUMNS[buffers.WINDOW]))
    kernel.detect(single_record('detector', compiled), detector_params,
                  single_record('buffers', compiled), window, t, lin,
                  np.ascontiguousarray(gyro), stationary)
    # 4. deadband and 1 Hz low-pass
    rate = 1.0 / np.median(np.diff(t)) if n > 1 else log.sample_rate
    acc = lowpass_array(deadband_array(lin, p['deadband']), p['lowpass_hz'], rate,
                        p['lowpass_order'])
    # 5. zero the acceleration while stationary
    acc[stationary] = 0.0
    # 6. rectangle double integration
    vel = 0.0 + np.cumsum(acc * dt.reshape(-1, 1), axis=0)
    pos = 0.0 + np.cumsum(vel * dt.reshape(-1, 1), axis=0)
    if progress is not None:
        progress(n, n)
    if frame == NED:
        # (as a matrix product on the arrays: frames.vector_to_frame's numbers, but for the
        # signs of exact zeros, which the paper mode's outputs have always had)
        c = np.array(C_ENU_TO_NED)
        pos, vel, acc = pos @ c.T, vel @ c.T, acc @ c.T
        ned = np.empty_like(quat)
        kernel.orientations_to_frame(frame, quat, ned)
        quat = ned
    return BatchResult(t=t.copy(), position=pos, orientation=quat, velocity=vel,
                       stationary=stationary, linear_acceleration=acc, mode='paper',
                       stats=stats, corrections=0)


def _set_q(filter_arg, compiled: bool, q) -> None:
    if compiled:
        filter_arg[0]['q'] = q
    else:
        filter_arg[0].q[:] = q
