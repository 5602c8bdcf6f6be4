"""Synthetic calibration data with known truth, for tests, the benchmark and demos.

The sensor model is x-IMU grade: magnetometer +/-4 G at 12 bits (LSB 8 G / 4096 =
0.195 uT) with 0.4 uT noise per axis (4 mG: what the simulation's sensor model measured on
the real x-IMU log in test/data/ximu, twice the HMC5883L's 2 mG datasheet floor), gyroscope and
accelerometer 16-bit at +/-2000 deg/s and +/-8 g. Rotations use the package's
convention: R rotates sensor vectors into the world frame (ENU), so a world
vector reads R^T v in the sensor frame.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from imu_position.data import ImuLog
from imu_position.units import DEG_TO_RAD, GAUSS_TO_TESLA, STANDARD_GRAVITY

MAG_RANGE = 4.0 * GAUSS_TO_TESLA                  # T
MAG_LSB = 2 * MAG_RANGE / 4096                    # T, 12-bit over +/-4 G
MAG_NOISE = 0.4e-6                                # T, per axis, 1 sigma (measured, see above)
GYRO_LSB = 2 * 2000.0 * DEG_TO_RAD / 65536        # rad/s
GYRO_NOISE = 0.1 * DEG_TO_RAD                     # rad/s
ACCEL_LSB = 2 * 8.0 * STANDARD_GRAVITY / 65536    # m/s^2
ACCEL_NOISE = 0.005 * STANDARD_GRAVITY            # m/s^2

# Budapest (the paper's lab), WMM 2025: about 49 uT, inclination 64 deg down.
FIELD_MAGNITUDE = 49e-6
INCLINATION = 64.0 * DEG_TO_RAD


def world_field(magnitude: float = FIELD_MAGNITUDE, inclination: float = INCLINATION) -> np.ndarray:
    """Earth field in ENU: north component and a downward (negative z) component."""
    return magnitude * np.array([0.0, np.cos(inclination), -np.sin(inclination)])


@dataclass
class MagDistortion:
    offset: np.ndarray        # hard iron b, T
    distortion: np.ndarray    # symmetric soft-iron distortion D: m = D h + b
    field_magnitude: float

    @property
    def true_soft_iron(self) -> np.ndarray:
        """The symmetric correction A = D^-1, so that A (m - b) = h, |h| = field magnitude."""
        return np.linalg.inv(self.distortion)


def random_distortion(rng: np.random.Generator, field_magnitude: float = FIELD_MAGNITUDE,
                      offset_scale: float = 30e-6, scale_spread: float = 0.15,
                      cross_spread: float = 0.06) -> MagDistortion:
    """A plausible hard and soft iron: offsets of tens of uT, axis scales +/-15 %, cross terms."""
    offset = rng.uniform(-offset_scale, offset_scale, 3)
    d = np.diag(1.0 + rng.uniform(-scale_spread, scale_spread, 3))
    cross = rng.uniform(-cross_spread, cross_spread, 3)
    d[0, 1] = d[1, 0] = cross[0]
    d[0, 2] = d[2, 0] = cross[1]
    d[1, 2] = d[2, 1] = cross[2]
    return MagDistortion(offset, d, field_magnitude)


def tumbling_rotations(rng: np.random.Generator, duration: float = 60.0, rate: float = 160.0,
                       speed: float = 1.5, start: Rotation | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A hand-held 'calibration dance': smooth random angular velocity (|w| ~ speed rad/s).

    Returns times (N,) and rotation matrices (N, 3, 3), sensor -> world.
    """
    n = int(round(duration * rate))
    t = np.arange(n) / rate
    # Sum of a few slow sinusoids per axis: smooth, wandering, not periodic over a minute.
    freqs = rng.uniform(0.03, 0.3, (3, 4))
    phases = rng.uniform(0, 2 * np.pi, (3, 4))
    amps = rng.uniform(0.5, 1.0, (3, 4))
    w = np.einsum('ak,akn->na', amps, np.sin(2 * np.pi * freqs[..., None] * t + phases[..., None]))
    w *= speed / np.sqrt(np.mean(np.sum(w ** 2, axis=1)))
    rot = start if start is not None else \
        Rotation.random(random_state=np.random.RandomState(rng.integers(2 ** 31)))
    mats = np.empty((n, 3, 3))
    for i in range(n):
        mats[i] = rot.as_matrix()
        rot = rot * Rotation.from_rotvec(w[i] / rate)   # body-frame angular velocity
    return t, mats


def uniform_rotations(rng: np.random.Generator, count: int) -> np.ndarray:
    return Rotation.random(count, random_state=np.random.RandomState(rng.integers(2 ** 31))).as_matrix()


def limited_tilt_rotations(rng: np.random.Generator, count: int, max_tilt_deg: float) -> np.ndarray:
    """Any heading, with the tilt (angle of sensor z from up) uniform in solid angle up to
    max_tilt_deg: a user who never turns the sensor further over than that."""
    yaw = rng.uniform(0, 2 * np.pi, count)
    tilt = np.arccos(rng.uniform(np.cos(np.radians(max_tilt_deg)), 1.0, count))
    azimuth = rng.uniform(0, 2 * np.pi, count)
    axes = np.column_stack([np.cos(azimuth), np.sin(azimuth), np.zeros(count)])
    return (Rotation.from_rotvec(axes * tilt[:, None]) * Rotation.from_euler('z', yaw[:, None])).as_matrix()


def mag_readings(rotations: np.ndarray, distortion: MagDistortion, rng: np.random.Generator,
                 inclination: float = INCLINATION, noise: float = MAG_NOISE,
                 lsb: float = MAG_LSB, full_scale: float = MAG_RANGE) -> np.ndarray:
    """Raw magnetometer readings (N, 3) in T: distorted, noisy, quantised, NaN where saturated."""
    h = np.einsum('nji,j->ni', rotations, world_field(distortion.field_magnitude, inclination))
    m = h @ distortion.distortion.T + distortion.offset
    m = m + rng.normal(0.0, noise, m.shape)
    m = np.round(m / lsb) * lsb
    m[(np.abs(m) >= full_scale).any(axis=1)] = np.nan
    return m


def inertial_readings(rotations: np.ndarray, angular_velocity: np.ndarray, rng: np.random.Generator,
                      gyro_bias=np.zeros(3), accel_bias=np.zeros(3), accel_distortion=np.eye(3),
                      gyro_noise: float = GYRO_NOISE, accel_noise: float = ACCEL_NOISE
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Gyro (rad/s) and accelerometer (m/s^2) readings of a sensor at these attitudes with no
    linear acceleration. The raw accelerometer reads K f + b_acc, K = accel_distortion."""
    up = np.array([0.0, 0.0, STANDARD_GRAVITY])
    specific_force = np.einsum('nji,j->ni', rotations, up)
    accel = specific_force @ np.asarray(accel_distortion).T + accel_bias
    accel = accel + rng.normal(0.0, accel_noise, accel.shape)
    gyro = angular_velocity + gyro_bias + rng.normal(0.0, gyro_noise, angular_velocity.shape)
    return np.round(gyro / GYRO_LSB) * GYRO_LSB, np.round(accel / ACCEL_LSB) * ACCEL_LSB


def six_orientations(tilt_deg: float = 0.0, rng: np.random.Generator | None = None) -> np.ndarray:
    """Rotations (6, 3, 3) putting +x, -x, +y, -y, +z, -z up, each tilted up to tilt_deg at random."""
    ups = [np.array(v, float) for v in
           ([1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1])]
    out = []
    for axis in ups:
        # A rotation taking the sensor axis `axis` to world up.
        rot, _ = Rotation.align_vectors([[0, 0, 1]], [axis])
        if tilt_deg and rng is not None:
            rot = Rotation.from_rotvec(rng.normal(0, tilt_deg * DEG_TO_RAD / 2, 3)) * rot
        out.append(rot.as_matrix())
    return np.array(out)


def body_rates(rotations: np.ndarray, rate: float) -> np.ndarray:
    """Body-frame angular velocity (N, 3) that moves each attitude to the next one."""
    rots = Rotation.from_matrix(rotations)
    step = (rots[:-1].inv() * rots[1:]).as_rotvec() * rate
    return np.vstack([step, step[-1:]]) if len(step) else np.zeros((len(rotations), 3))


def _move(start: Rotation, end: Rotation, count: int) -> np.ndarray:
    """A smooth (ease in and out) rotation from start to end in `count` steps."""
    s = np.linspace(0.0, 1.0, count + 1)[1:]
    s = 0.5 - 0.5 * np.cos(np.pi * s)
    delta = (start.inv() * end).as_rotvec()
    return (start * Rotation.from_rotvec(s[:, None] * delta)).as_matrix()


@dataclass
class SessionTruth:
    mag: MagDistortion
    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    accel_distortion: np.ndarray     # K: raw = K f + b, so the true correction is K^-1
    rotations: np.ndarray            # (N, 3, 3) sensor -> world


def calibration_session(rng: np.random.Generator, distortion: MagDistortion | None = None,
                        rate: float = 256.0, mag_every: int = 2, tumble: float = 40.0,
                        rest: float = 3.0, move: float = 2.0, gyro_bias=(0.01, -0.02, 0.005),
                        accel_bias=(0.08, -0.05, 0.12), accel_distortion=None, six_faces: bool = True
                        ) -> tuple[ImuLog, SessionTruth]:
    """A whole calibration recording: rest, tumble for `tumble` s, then rest on each of the six
    faces (when six_faces), with smooth moves in between. Magnetometer readings arrive on every
    `mag_every`-th sample (NaN rows between, as ImuLog does)."""
    distortion = distortion or random_distortion(rng)
    if accel_distortion is None:
        accel_distortion = np.array([[1.01, 0.004, -0.003], [0.0, 0.99, 0.006], [0.002, -0.005, 1.015]])
    faces = six_orientations()
    parts = [np.repeat(faces[4][None], int(rest * rate), axis=0)]
    _, tumbling = tumbling_rotations(rng, tumble, rate, start=Rotation.from_matrix(faces[4]))
    parts.append(tumbling)
    if six_faces:
        for face in faces:
            parts.append(_move(Rotation.from_matrix(parts[-1][-1]), Rotation.from_matrix(face),
                               int(move * rate)))
            parts.append(np.repeat(face[None], int(rest * rate), axis=0))
    rotations = np.concatenate(parts)
    n = len(rotations)
    gyro, accel = inertial_readings(rotations, body_rates(rotations, rate), rng,
                                    gyro_bias=np.asarray(gyro_bias), accel_bias=np.asarray(accel_bias),
                                    accel_distortion=accel_distortion)
    mag = np.full((n, 3), np.nan)
    mag[::mag_every] = mag_readings(rotations[::mag_every], distortion, rng)
    log = ImuLog(t=np.arange(n) / rate, gyro=gyro, accel=accel, mag=mag, sample_rate=rate,
                 source='synthetic calibration session')
    return log, SessionTruth(distortion, np.asarray(gyro_bias, float), np.asarray(accel_bias, float),
                             np.asarray(accel_distortion, float), rotations)
