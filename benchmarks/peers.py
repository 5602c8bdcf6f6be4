"""Peer orientation filters for the accuracy benchmark, and the shared position chain.

Each peer returns orientation (N, 4) as w, x, y, z rotating sensor vectors into ENU, with its
initial heading removed (ZYX yaw 0 at the first sample, the package's convention), so every
method is scored against the same truth without alignment.

Every peer first runs on 3 s of the log's initial rest (with_warmup) so that it starts
converged. All peers run without the magnetometer (the simulated one carries uncalibrated hard and
soft iron, and the package's live mode defaults to no magnetometer as well), on gyro readings
minus the mean of the first `bias_window_s` (at rest in every scenario), in their own units.

The position chain: a peer's orientation is replayed into imu_position's PositionPipeline in
place of its own filter, so gravity removal, offset estimation, stationary detection, ZUPT and
drift correction are identical and position differences show the filter's effect.
"""
from __future__ import annotations

import math
import time
from typing import Callable, Dict, Optional

import numpy as np

from imu_position.data import ImuLog
from imu_position.simulation import rotations as rot

G = 9.80665


def _remove_initial_yaw(q: np.ndarray) -> np.ndarray:
    q = rot.normalize(np.asarray(q, dtype=float))
    yaw0 = rot.to_euler_zyx(q[0])[2]
    out = rot.multiply(rot.from_axis_angle([0.0, 0.0, 1.0], -yaw0), q)
    return np.where(out[:, :1] < 0, -out, out)


def _gyro_debiased(log: ImuLog, bias_window_s: float) -> np.ndarray:
    n0 = max(1, int(bias_window_s * log.sample_rate))
    return log.gyro - log.gyro[:n0].mean(axis=0)


WARMUP_S = 3.0      # Fusion's start-up ramp lasts 3 s; the scenarios rest 1.5-2 s


def with_warmup(fn):
    """Run a peer on `WARMUP_S` of at-rest data (the log's first second, repeated) followed by
    the log, and return the outputs of the log's samples only: the filter starts converged, as
    a user who initialises at rest would have it, instead of tracking the first moves as tilt
    during its start-up phase."""
    def run(log: ImuLog, *args, **kw) -> np.ndarray:
        rate = float(log.sample_rate)
        n1 = max(1, int(rate))
        reps = int(math.ceil(WARMUP_S * rate / n1))
        pre = np.arange(reps * n1) % n1
        idx = np.concatenate([pre, np.arange(len(log))])
        t = np.arange(len(idx)) / rate
        warm = ImuLog(t, log.gyro[idx], log.accel[idx], log.mag[idx], rate)
        q = fn(warm, *args, **kw)
        return _remove_initial_yaw(q[len(pre):])
    run.__doc__ = fn.__doc__
    run.__name__ = fn.__name__
    return run


def _imufusion(log: ImuLog, bias_window_s: float):
    """x-io Fusion (imufusion) with the settings x-io recommends in its examples: gain 0.5,
    gyroscope range 2000 °/s, acceleration and magnetic rejection 10°, rejection timeout 5 s,
    plus its gyro Bias (offset) algorithm; ENU convention. Returns (ahrs, bias, gyro °/s,
    accel g) for a per-sample update loop."""
    import imufusion
    rate = float(log.sample_rate)
    settings = imufusion.AhrsSettings()
    settings.sample_rate = rate
    settings.convention = imufusion.CONVENTION_ENU
    settings.gain = 0.5
    settings.gyroscope_range = 2000.0
    settings.acceleration_rejection = 10.0
    settings.magnetic_rejection = 10.0
    settings.rejection_timeout = 5.0
    ahrs = imufusion.Ahrs()
    ahrs.set_settings(settings)
    bias_settings = imufusion.BiasSettings()
    bias_settings.sample_rate = rate
    bias = imufusion.Bias()
    bias.set_settings(bias_settings)
    return ahrs, bias, np.degrees(_gyro_debiased(log, bias_window_s)), log.accel / G


def imufusion_fusion(log: ImuLog, bias_window_s: float = 1.0) -> np.ndarray:
    """imufusion 6-axis (_imufusion's settings), per-sample update loop in °/s and g."""
    ahrs, bias, gyro, accel = _imufusion(log, bias_window_s)
    out = np.empty((len(log), 4))
    for i in range(len(log)):
        g = bias.update(np.ascontiguousarray(gyro[i]))
        ahrs.update_no_magnetometer(g, np.ascontiguousarray(accel[i]))
        out[i] = ahrs.get_quaternion()
    return _remove_initial_yaw(out)


def imufusion_fusion_mag(log: ImuLog, bias_window_s: float = 1.0) -> np.ndarray:
    """imufusion 9-axis (the last magnetometer reading held between the magnetometer's
    samples), for a calibrated field."""
    ahrs, bias, gyro, accel = _imufusion(log, bias_window_s)
    mag = np.asarray(log.mag, dtype=float) * 1e6          # µT (Fusion normalises it)
    out = np.empty((len(log), 4))
    last = None
    for i in range(len(log)):
        if np.isfinite(mag[i]).all():
            last = np.ascontiguousarray(mag[i])
        g = bias.update(np.ascontiguousarray(gyro[i]))
        if last is None:
            ahrs.update_no_magnetometer(g, np.ascontiguousarray(accel[i]))
        else:
            ahrs.update(g, np.ascontiguousarray(accel[i]), last)
        out[i] = ahrs.get_quaternion()
    return out


def _ahrs_to_ros(q: np.ndarray) -> np.ndarray:
    # ahrs' filters rotate sensor vectors into their global frame too (checked by
    # test_simulation_peers: gravity direction matches the truth on a tilted static run).
    return np.asarray(q, dtype=float)


def ahrs_complementary(log: ImuLog, bias_window_s: float = 1.0, gain: float = 0.98) -> np.ndarray:
    """ahrs.filters.Complementary on Euler angles, gyro weight 0.98 = the paper's α."""
    from ahrs.filters import Complementary
    f = Complementary(gyr=_gyro_debiased(log, bias_window_s), acc=log.accel,
                      frequency=float(log.sample_rate), gain=gain)
    return _remove_initial_yaw(_ahrs_to_ros(f.Q))


def ahrs_mahony(log: ImuLog, bias_window_s: float = 1.0) -> np.ndarray:
    """ahrs.filters.Mahony, default gains (k_P = 1, k_I = 0.3)."""
    from ahrs.filters import Mahony
    f = Mahony(gyr=_gyro_debiased(log, bias_window_s), acc=log.accel,
               frequency=float(log.sample_rate))
    return _remove_initial_yaw(_ahrs_to_ros(f.Q))


def ahrs_madgwick(log: ImuLog, bias_window_s: float = 1.0) -> np.ndarray:
    """ahrs.filters.Madgwick, default IMU gain (β = 0.033)."""
    from ahrs.filters import Madgwick
    f = Madgwick(gyr=_gyro_debiased(log, bias_window_s), acc=log.accel,
                 frequency=float(log.sample_rate))
    return _remove_initial_yaw(_ahrs_to_ros(f.Q))


def ahrs_ekf(log: ImuLog, bias_window_s: float = 1.0) -> np.ndarray:
    """ahrs.filters.EKF, default noise variances. frame='NED' on purpose: ahrs 0.4 compares the
    accelerometer reading with a_ref = +z in 'NED' (-z in 'ENU'), so without a magnetometer its
    'NED' output is the z-up orientation we use and its 'ENU' output is upside down (checked
    against the simulator's truth in test_simulation_peers)."""
    from ahrs.filters import EKF
    f = EKF(gyr=_gyro_debiased(log, bias_window_s), acc=log.accel,
            frequency=float(log.sample_rate), frame='NED')
    return _remove_initial_yaw(_ahrs_to_ros(f.Q))


PEERS: Dict[str, Callable[[ImuLog], np.ndarray]] = {
    'imufusion': with_warmup(imufusion_fusion),
    'ahrs Complementary': with_warmup(ahrs_complementary),
    'ahrs Mahony': with_warmup(ahrs_mahony),
    'ahrs Madgwick': with_warmup(ahrs_madgwick),
    'ahrs EKF': with_warmup(ahrs_ekf),
}


# --------------------------------------------------------------------------- position chain

def position_chain(log: ImuLog, orientation: np.ndarray, params: Optional[dict] = None):
    """Live PositionPipeline with `orientation` replayed in place of its filter (replay_rows;
    the levelling filter is part of the pipeline's orientation filter: off).
    Returns (position (N, 3), orientation actually used (N, 4), stationary (N,))."""
    from imu_position.fusion.pipeline import PositionPipeline
    pipe = PositionPipeline(dict(params or {}, accel_bias_estimation=False), history_limit=0)
    rows = pipe.replay_rows(log.t, log.gyro, log.accel, log.mag, orientation)
    accepted = ~np.isnan(rows[:, 0])
    rows[:np.argmax(accepted) if accepted.any() else len(rows)] = 0.0   # before the first one
    return rows[:, 0:3].copy(), rows[:, 3:7].copy(), rows[:, 13] != 0.0


def timed(fn, *args, **kw):
    t0 = time.perf_counter()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t0
