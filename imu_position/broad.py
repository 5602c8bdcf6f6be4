"""BROAD trials (ROS-free): loading, and the benchmark's own error definitions.

BROAD (Laidig, Caruso, Cereatti, Seel, "BROAD - A Benchmark for Robust Inertial Orientation
Estimation", Data 6(7), 2021; CC BY 4.0) is real IMU data (myon aktos-t, 285.714 Hz) with
optical motion-capture truth. test/data/broad/ holds 12 of its trials as float32 .npz
(test/data/broad/SOURCE.md).

Errors, as BROAD defines them: the error quaternion in the earth frame q_imu ⊗ q_opt⁻¹; total
error its rotation angle, heading error its rotation about the vertical, inclination error the
rest; RMSE over the trial's movement mask (samples where the markers were lost are left out).
Without a magnetometer (6D) the heading is arbitrary: the inclination error is the 6D figure.

Position at rests (this package's addition, for the trials with breaks): the estimate against
the optical position at every rest of at least 3 s after the first, both taken from their mean
over the first rest, after one rotation about the vertical fitted over all those samples (a 6D
heading is arbitrary). In the shipped trials with breaks the truth is back where it started at
every rest (within millimetres: the IMU goes back to its holder), so the figure measures how far
the estimate drifted, not how well it tracked the motion between.

Gyro bias at rests (also this package's): over a rest of at least 3 s the sensor is still by the
optical mask, so the gyro's mean over the middle half of the rest (its ends left out: a touch or
a move's first motion before the mask sees it) is the bias there. The estimate is read 1 s after
the rest ends, what the motion that follows is integrated with.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import List, Tuple

import numpy as np

from imu_position import quaternion as Q
from imu_position.data import ImuLog
from imu_position.evaluation import turned_onto

HERE = os.path.dirname(os.path.abspath(__file__))
DATA_DIR = os.path.join(os.path.dirname(HERE), 'test', 'data', 'broad')
GROUPS = ('rotation', 'translation', 'combined', 'disturbed')
WITH_BREAKS = (4, 5, 8, 9, 13, 14, 17, 18, 30, 31)     # BROAD's trials with rests inside
MIN_REST_S = 3.0
# Starts (samples, 0-0.6 s) to average a 9D figure over: a rest's gyro mean is handed over every
# bias_rest_time, so where those windows fall moves with the start, and with it the bias a rest
# ends with, by a few 0.001 deg/s; through VQF's 9 s magnetometer time constant that moves a
# trial's 9D figure by up to 0.1 deg. VQF's own rest detection works per sample and does not move.
STARTS = (0, 57, 114, 171)
# A gyro warming up (BroadTrial.perturbed's gyro_warmup): its bias moves by this change (rad/s)
# with this time constant (s) from the first sample; a witness of broad_witnesses.py and test_broad
WARMING_GYRO = (tuple(math.radians(v) for v in (0.3, -0.3, 0.15)), 30.0)


@dataclass
class BroadTrial:
    name: str
    log: ImuLog                  # SI: rad/s, m/s², T (the .npz has µT)
    quat: np.ndarray             # (N, 4) sensor -> ENU, NaN where the markers were lost
    position: np.ndarray         # (N, 3) m
    movement: np.ndarray         # (N,) bool: the samples BROAD scores

    @property
    def number(self) -> int:
        return int(self.name[:2])

    @property
    def group(self) -> str:
        return group_of(self.number)

    @property
    def with_breaks(self) -> bool:
        return self.number in WITH_BREAKS

    def perturbed(self, decimate: int = 1, accel_noise: float = 0.0, mag_every: int = 1,
                  gyro_offset=(0.0, 0.0, 0.0), accel_offset=(0.0, 0.0, 0.0),
                  mag_offset=(0.0, 0.0, 0.0), gyro_warmup=None,
                  seed: int = 0) -> 'BroadTrial':
        """The trial as another sensor would have recorded it (same truth): every decimate-th
        sample (a lower rate), white noise of accel_noise m/s² added to the accelerometer (the
        x-IMU's is about 0.15 a sample), a magnetometer reading only every mag_every-th sample
        (NaN between: a slower magnetometer), a constant gyro_offset (rad/s, an uncalibrated
        gyro), accel_offset (m/s², an uncalibrated accelerometer) or mag_offset (T, a hard
        iron), or a gyro warming up: gyro_warmup = (change (3,) rad/s, time constant s), its
        bias moving by change·(1 − exp(−t / time constant)) from the first sample. For the
        witnesses of benchmarks/broad_witnesses.py."""
        log = self.log
        k = slice(None, None, int(decimate))
        gyro = log.gyro[k] + np.asarray(gyro_offset, float)
        if gyro_warmup is not None:
            change, tau = gyro_warmup
            t = log.t[k] - log.t[0]
            gyro = gyro + np.asarray(change, float) * (1.0 - np.exp(-t / float(tau)))[:, None]
        accel = log.accel[k] + np.asarray(accel_offset, float)
        mag = log.mag[k] + np.asarray(mag_offset, float)
        n = len(gyro)
        if accel_noise > 0.0:
            accel = accel + np.random.default_rng(seed).normal(0.0, accel_noise, (n, 3))
        if mag_every > 1:
            mag = mag.copy()
            mag[np.arange(n) % int(mag_every) != 0] = np.nan
        rate = log.sample_rate / int(decimate)
        return BroadTrial(self.name, ImuLog(np.arange(n) / rate, gyro, accel, mag, rate,
                                            source=log.source),
                          self.quat[k], self.position[k], self.movement[k])

    def starting_at(self, k: int) -> 'BroadTrial':
        """The trial from sample k on: where a filter's windows fall moves with its start."""
        log = self.log
        return BroadTrial(self.name, ImuLog(log.t[k:], log.gyro[k:], log.accel[k:], log.mag[k:],
                                            log.sample_rate, source=log.source),
                          self.quat[k:], self.position[k:], self.movement[k:])


def group_of(number: int) -> str:
    if number <= 9:
        return 'rotation'
    if number <= 18:
        return 'translation'
    if number <= 23:
        return 'combined'
    return 'disturbed'


def trial_paths(folder: str = DATA_DIR) -> List[str]:
    return sorted(os.path.join(folder, f) for f in os.listdir(folder) if f.endswith('.npz'))


def load_trial(path: str) -> BroadTrial:
    d = np.load(path)
    rate = float(d['sampling_rate'])
    gyro = np.asarray(d['imu_gyr'], float)
    n = len(gyro)
    log = ImuLog(np.arange(n) / rate, gyro, np.asarray(d['imu_acc'], float),
                 np.asarray(d['imu_mag'], float) * 1e-6, rate,
                 source=os.path.basename(path))
    return BroadTrial(os.path.splitext(os.path.basename(path))[0], log,
                      np.asarray(d['opt_quat'], float), np.asarray(d['opt_pos'], float),
                      np.asarray(d['movement'], bool).ravel())


def errors(q_est: np.ndarray, trial: BroadTrial) -> dict:
    """BROAD's RMSEs in degrees: inclination, heading and total, over the movement mask."""
    q = np.asarray(q_est, float)
    q = q / np.linalg.norm(q, axis=1)[:, None]
    ref = trial.quat / np.linalg.norm(trial.quat, axis=1)[:, None]
    e = Q.multiply_array(q, ref * np.array([1.0, -1.0, -1.0, -1.0]))
    e /= np.linalg.norm(e, axis=1)[:, None]
    total = 2.0 * np.arccos(np.clip(np.abs(e[:, 0]), 0.0, 1.0))
    with np.errstate(divide='ignore', invalid='ignore'):
        heading = 2.0 * np.arctan(np.abs(e[:, 3] / e[:, 0]))
    inclination = 2.0 * np.arccos(np.clip(np.sqrt(e[:, 0] ** 2 + e[:, 3] ** 2), 0.0, 1.0))
    m = trial.movement

    def rmse(x):
        return float(np.degrees(np.sqrt(np.nanmean(x[m] ** 2))))
    return {'inclination_rmse_deg': rmse(inclination), 'heading_rmse_deg': rmse(heading),
            'total_rmse_deg': rmse(total)}


def rests(trial: BroadTrial, min_s: float = MIN_REST_S) -> List[Tuple[int, int]]:
    """[start, end) of every stretch outside the movement mask lasting min_s or more."""
    still = ~trial.movement
    edges = np.diff(np.concatenate([[0], still.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    n_min = int(min_s * trial.log.sample_rate)
    return [(int(a), int(b)) for a, b in zip(starts, ends) if b - a >= n_min]


BIAS_READ_AFTER_S = 1.0


def bias_checkpoints(trial: BroadTrial) -> List[Tuple[int, np.ndarray]]:
    """(sample BIAS_READ_AFTER_S after a rest ends, the gyro's mean over the middle half of
    that rest, rad/s) for every rest of MIN_REST_S or more that the log outlasts by that time."""
    after = int(round(BIAS_READ_AFTER_S * trial.log.sample_rate))
    out = []
    for a, b in rests(trial):
        if b + after < len(trial.log):
            q = (b - a) // 4
            out.append((b + after, trial.log.gyro[a + q:b - q].mean(axis=0)))
    return out


def bias_errors_deg_s(trial: BroadTrial, bias_at) -> List[float]:
    """|bias − the rest's gyro mean| in °/s at each of bias_checkpoints(trial); bias_at(k): the
    bias (rad/s, sensor frame) a method holds at sample k, asked for at increasing k."""
    return [math.degrees(float(np.linalg.norm(np.asarray(bias_at(k), float) - mean)))
            for k, mean in bias_checkpoints(trial)]


def defaults_bias_at(trial: BroadTrial, params: dict | None = None):
    """bias_at for bias_errors_deg_s: the gyro bias PositionPipeline holds (6D, live, the log
    without its magnetometer) after sample k."""
    from imu_position.fusion.pipeline import PositionPipeline
    log = trial.log
    pipe = PositionPipeline(params or {}, history_limit=0)
    no_mag = np.full((len(log), 3), np.nan)
    done = [0]

    def bias_at(k: int):
        a, b = done[0], k + 1
        pipe.run_rows(log.t[a:b], log.gyro[a:b], log.accel[a:b], no_mag[a:b])
        done[0] = b
        return pipe.gyro_bias
    return bias_at


def rest_position_errors(position: np.ndarray, trial: BroadTrial) -> dict:
    """Position at the rests after the first (see the module docstring): the RMS over their
    samples (m) and each rest's mean error (m)."""
    spans = rests(trial)
    if len(spans) < 2:
        raise ValueError(f'{trial.name}: fewer than two rests of {MIN_REST_S:g} s')
    first, later = spans[0], spans[1:]
    truth = trial.position
    t0 = np.nanmean(truth[first[0]:first[1]], axis=0)
    p0 = np.mean(position[first[0]:first[1]], axis=0)
    idx = np.concatenate([np.arange(a, b) for a, b in later])
    idx = idx[np.isfinite(truth[idx]).all(axis=1)]
    est = np.asarray(position, float)[idx] - p0
    ref = truth[idx] - t0
    turned, angle = turned_onto(est, ref)
    err = turned - ref
    per_rest = [float(np.linalg.norm(err[(idx >= a) & (idx < b)].mean(axis=0))) for a, b in later]
    # how far the truth itself is from the first rest: BROAD puts the IMU back in its holder at
    # every break, so a position that never moved would score this
    truth_moved = [float(np.linalg.norm(ref[(idx >= a) & (idx < b)].mean(axis=0)))
                   for a, b in later]
    return {'rest_rms_m': float(np.sqrt(np.mean(np.sum(err ** 2, axis=1)))),
            'per_rest_m': per_rest, 'truth_moved_m': truth_moved,
            'yaw_fit_deg': math.degrees(angle)}
