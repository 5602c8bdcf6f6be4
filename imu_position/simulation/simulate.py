"""Synthesise an x-IMU log (ImuLog, SI, sensor frame) and its exact truth from a trajectory."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import List, Optional, Union

import numpy as np

from imu_position.data import ImuLog
from imu_position.errors import InputError
from imu_position.simulation import rotations as rot
from imu_position.simulation import sensor_model as sm
from imu_position.simulation.scenarios import SCENARIOS
from imu_position.simulation.trajectory import Step, Trajectory, specific_force
from imu_position.units import DEG_TO_RAD, GAUSS_TO_TESLA


@dataclass
class Truth:
    t: np.ndarray                  # (N,) s
    position: np.ndarray           # (N, 3) m, world ENU, starts at 0 for the built-in scenarios
    velocity: np.ndarray           # (N, 3) m/s
    orientation: np.ndarray        # (N, 4) w, x, y, z sensor -> world
    steps: List[Step]
    stationary: np.ndarray         # (N,) bool
    angular_velocity: Optional[np.ndarray] = None   # (N, 3) rad/s sensor frame
    acceleration: Optional[np.ndarray] = None       # (N, 3) m/s^2 world

    @staticmethod
    def from_trajectory(traj: Trajectory) -> 'Truth':
        return Truth(traj.t.copy(), traj.position.copy(), traj.velocity.copy(),
                     traj.orientation.copy(), list(traj.steps), traj.stationary(),
                     traj.angular_velocity.copy(), traj.acceleration.copy())


@dataclass
class SimulationResult:
    log: ImuLog
    truth: Truth
    meta: dict = field(default_factory=dict)


def scenario_trajectory(scenario: Union[str, Trajectory], rate_hz: float) -> Trajectory:
    if isinstance(scenario, Trajectory):
        return scenario
    try:
        make = SCENARIOS[scenario]
    except KeyError:
        raise InputError(f'unknown scenario {scenario!r}; known: {", ".join(SCENARIOS)}') from None
    return make(rate_hz)


def simulate(scenario: Union[str, Trajectory], seed: int = 0, rate_hz: float = 512.0,
             model: Optional[sm.XimuSensorModel] = None, noise_free: bool = False
             ) -> SimulationResult:
    """Simulate the x-IMU on a scenario (name or Trajectory; a Trajectory keeps its own rate).

    noise_free=True uses model.ideal(): exact signals (no noise, bias, scale, misalignment,
    quantisation or iron), still with the magnetometer's own slower rate and range clipping.
    """
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise InputError(f'rate must be a positive number of Hz, got {rate_hz}')
    traj = scenario_trajectory(scenario, rate_hz)
    rate = traj.rate_hz
    model = model or sm.XimuSensorModel()
    if noise_free:
        model = model.ideal()
    rng = np.random.default_rng(seed)
    n = len(traj.t)
    errors = sm.draw_errors(model, rng)

    # ---- gyroscope (°/s)
    gyro_true = np.degrees(traj.angular_velocity)
    gyro = (gyro_true @ errors.gyro_matrix.T + errors.gyro_bias
            + sm.bias_drift(rng, n, rate, model.gyro_bias_instability,
                            model.gyro_bias_correlation_time, model.gyro_rate_random_walk)
            + sm.white_noise(rng, n, model.gyro_noise_density, rate))
    gyro, gyro_clipped = sm.clip_to_range(gyro, model.gyro_full_scale, model.gyro_bits)

    # ---- accelerometer (g)
    accel_true = specific_force(traj, model.g) / model.g
    accel = (accel_true @ errors.accel_matrix.T + errors.accel_bias
             + sm.bias_drift(rng, n, rate, model.accel_bias_instability,
                             model.accel_bias_correlation_time, model.accel_random_walk)
             + sm.white_noise(rng, n, model.accel_noise_density, rate))
    accel, accel_clipped = sm.clip_to_range(accel, model.accel_full_scale, model.accel_bits)

    # ---- magnetometer (G), at its own rate; new readings only where one arrives
    field_world = np.asarray(model.earth_field_enu, dtype=float)
    soft = np.asarray(model.mag_soft_iron, dtype=float).reshape(3, 3)
    hard = np.asarray(model.mag_hard_iron, dtype=float)
    mag_index = np.floor(traj.t * model.mag_rate_hz + 1e-9).astype(np.int64)
    new_mag = np.ones(n, dtype=bool)
    new_mag[1:] = mag_index[1:] != mag_index[:-1]
    mag_body = rot.rotate_inverse(traj.orientation[new_mag], field_world)
    mag_new = mag_body @ soft.T + hard
    if model.mag_noise:
        mag_new = mag_new + rng.normal(0.0, model.mag_noise, mag_new.shape)
    mag_new, mag_clipped = sm.clip_to_range(mag_new, model.mag_full_scale, model.mag_bits)

    if model.packet_quantisation:
        gyro = sm.packet_quantise(sm.quantise(gyro, model.gyro_full_scale, model.gyro_bits),
                                  sm.PACKET_STEP_GYRO_DPS)
        accel = sm.packet_quantise(sm.quantise(accel, model.accel_full_scale, model.accel_bits),
                                   sm.PACKET_STEP_ACCEL_G)
        mag_new = sm.packet_quantise(sm.quantise(mag_new, model.mag_full_scale, model.mag_bits),
                                     sm.PACKET_STEP_MAG_GAUSS)

    mag = np.full((n, 3), np.nan)
    mag_rows = mag_new * GAUSS_TO_TESLA
    mag_rows[mag_clipped.any(axis=1)] = np.nan       # saturated readings are not a field
    mag[new_mag] = mag_rows

    orientation = device_orientation(traj, model, rng)

    name = scenario if isinstance(scenario, str) else (traj.name or 'trajectory')
    log = ImuLog(t=traj.t.copy(), gyro=gyro * DEG_TO_RAD, accel=accel * model.g, mag=mag,
                 sample_rate=rate, orientation=orientation,
                 source=f'simulation:{name} seed={seed}' + (' noise-free' if noise_free else ''))
    meta = {
        'scenario': name, 'seed': int(seed), 'rate_hz': rate, 'noise_free': bool(noise_free),
        'duration_s': float(traj.t[-1]), 'samples': n,
        'model': {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(model).items()},
        'errors': errors.as_dict(),
        'clipped_samples': {'gyro': int(gyro_clipped.any(axis=1).sum()),
                            'accel': int(accel_clipped.any(axis=1).sum()),
                            'mag': int(mag_clipped.any(axis=1).sum())},
    }
    log.meta.update({'simulation': meta})
    return SimulationResult(log=log, truth=Truth.from_trajectory(traj), meta=meta)


def device_orientation(traj: Trajectory, model: sm.XimuSensorModel,
                       rng: np.random.Generator) -> np.ndarray:
    """The x-IMU's on-board AHRS estimate as ImuLog.orientation (ROS convention, ENU).

    Truth with a slowly varying world-frame rotation error (Gauss-Markov per axis), sent every
    `ahrs_rate_divisor` inertial samples after the sample it belongs to and quantised to Q15,
    so each sample holds the latest packet before it (NaN before the first), what io.load_log
    reads back from the .BIN (to within a Q15 step: the writer re-rounds the normalised value).
    """
    n = len(traj.t)
    rate = traj.rate_hz if n > 1 else 1.0
    sigma = np.radians(np.asarray(model.ahrs_error_sigma, dtype=float))
    err = np.zeros((n, 3))
    if np.any(sigma > 0):
        from scipy.signal import lfilter
        phi = math.exp(-1.0 / (rate * model.ahrs_error_correlation_time))
        drive = rng.normal(0.0, 1.0, (n, 3)) * sigma * math.sqrt(1.0 - phi * phi)
        start = rng.normal(0.0, 1.0, 3) * sigma
        err = lfilter([1.0], [1.0, -phi], drive, axis=0, zi=(phi * start)[None, :])[0]
    angle = np.linalg.norm(err, axis=1)
    axis = np.where(angle[:, None] > 0, err / np.maximum(angle, 1e-300)[:, None], [0.0, 0.0, 1.0])
    dq = np.column_stack([np.cos(angle / 2), np.sin(angle / 2)[:, None] * axis])
    q = rot.normalize(rot.multiply(dq, traj.orientation))
    # what the packet carries: device quaternion (Q15), back to ROS the way a reader does
    q = ros_from_device(quantise_device(device_from_ros(q)))
    div = max(1, int(model.ahrs_rate_divisor))
    out = np.full((n, 4), np.nan)
    sent = np.arange(0, n, div)                 # a packet follows each of these samples
    for k, i in enumerate(sent):
        stop = sent[k + 1] + 1 if k + 1 < len(sent) else n
        out[i + 1:stop] = q[i]
    return out


_H = math.sqrt(0.5)
_NWU_TO_ENU = np.array([_H, 0.0, 0.0, _H])


def device_from_ros(q_ros: np.ndarray) -> np.ndarray:
    """ROS orientation (sensor -> ENU) -> x-IMU quaternion (Earth NWU relative to sensor, A10)."""
    return rot.multiply(rot.conjugate(q_ros), _NWU_TO_ENU)


def ros_from_device(q_dev: np.ndarray) -> np.ndarray:
    q = rot.normalize(q_dev)
    return rot.multiply(_NWU_TO_ENU, rot.conjugate(q))


def quantise_device(q_dev: np.ndarray) -> np.ndarray:
    """Q15 elements as the 0x0A packet sends them (the reader normalises)."""
    return np.clip(np.round(np.asarray(q_dev) * 32768.0), -32768, 32767) / 32768.0
