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
from imu_position.estimation import quaternion as Q
from imu_position.estimation.conditioning import deadband_array, lowpass_array
from imu_position.estimation.config import ESTIMATOR_PARAMETERS, cross_check
from imu_position.estimation.integration import double_integrate, sample_steps
from imu_position.estimation.orientation import (ComplementaryFilter, WorldFrame,
                                                 initial_attitude, orientation_to_frame)
from imu_position.estimation.stationary import detect_stationary_array
from imu_position.parameters import validate


def detrend(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Remove the least-squares line (mean and linear trend) from each column."""
    t = np.asarray(t, float)
    if len(t) < 2:
        return x - x.mean(axis=0) if len(t) else x
    a = np.vstack([np.ones_like(t), t - t.mean()]).T
    coef, *_ = np.linalg.lstsq(a, x, rcond=None)
    return x - a @ coef


def run_paper(log: ImuLog, params=None, progress=None):
    from imu_position.estimation.pipeline import BatchResult
    p = validate(ESTIMATOR_PARAMETERS, params or {}, cross_check=cross_check)
    frame = WorldFrame(p['world_frame'])
    n = len(log)
    t = np.asarray(log.t, float)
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
    dt = sample_steps(t)
    dt[dt < 0] = 0.0

    # 1. complementary filter on every sample
    filt = ComplementaryFilter(p['alpha'], p['time_constant'])
    mag = log.mag
    use_mag = p['use_magnetometer']
    first_mag = None
    if use_mag:
        ok = np.isfinite(mag).all(axis=1)
        if ok.any():
            first_mag = mag[np.argmax(ok)]
    filt.reset(initial_attitude(accel[0], first_mag))
    quat = np.empty((n, 4))
    quat[0] = filt.q
    g_list, a_list = gyro.tolist(), accel.tolist()
    step = max(1, n // 100)
    for i in range(1, n):
        gx, gy, gz = g_list[i]
        ax, ay, az = a_list[i]
        m = None
        if use_mag and np.isfinite(mag[i]).all():
            m = tuple(mag[i])
        d = dt[i] if dt[i] > 0 else 0.0
        quat[i] = filt.update(gx, gy, gz, ax, ay, az, m, d)
        if progress is not None and i % step == 0:
            progress(i, n)
    # 2. world acceleration minus gravity (ENU)
    lin = Q.rotate_array(quat, accel)
    lin[:, 2] -= p['g']
    # 3. mean and trend removal over the whole record
    lin = detrend(lin, t)
    # stationary periods (from the detrended acceleration and the raw gyro)
    stationary = detect_stationary_array(t, lin, gyro, p['stationary_window'],
                                         p['stationary_acc_threshold'],
                                         p['stationary_gyro_threshold'],
                                         p['stationary_min_duration'])
    # 4. deadband and 1 Hz low-pass
    rate = 1.0 / np.median(np.diff(t)) if n > 1 else log.sample_rate
    acc = lowpass_array(deadband_array(lin, p['deadband']), p['lowpass_hz'], rate,
                        p['lowpass_order'])
    # 5. zero the acceleration while stationary
    acc[stationary] = 0.0
    # 6. rectangle double integration
    vel, pos = double_integrate(acc, dt)
    if progress is not None:
        progress(n, n)
    if frame is WorldFrame.NED:
        perm = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1.0]])
        pos, vel, acc = pos @ perm.T, vel @ perm.T, acc @ perm.T
        quat = np.array([orientation_to_frame(tuple(q), frame) for q in quat])
    return BatchResult(t=t.copy(), position=pos, orientation=quat, velocity=vel,
                       stationary=stationary, linear_acceleration=acc, mode='paper',
                       stats=stats, corrections=0)
