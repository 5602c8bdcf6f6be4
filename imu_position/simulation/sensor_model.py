"""An x-IMU (first generation) error model: what turns exact truth signals into readings.

Chain per inertial sensor (gyro in °/s, accelerometer in g, internally):
    reading = Q_packet( Q_adc( clip( M·x + b_turn_on + b_drift(t) + white noise ) ) )
with M = I + diag(scale errors) + misalignment (small off-diagonal terms), b_drift a
first-order Gauss-Markov "bias instability" plus a bias random walk, Q_adc the 16-bit
converter at the full-scale range and Q_packet the fixed-point step of the calibrated
0x09 packet (1/16 °/s, 1/2048 g, 1/2048 G; protocol spec A9), so the samples are exactly
what a .BIN carries.

Magnetometer: Earth field (world ENU) rotated into the sensor frame, soft iron S and hard
iron h (m = S·b + h), white noise, 12-bit quantisation at its full scale, sampled at its own
slower rate; the x-IMU repeats the last reading in each inertial packet (ImuLog.mag is NaN
on the repeats).

Every value carries its unit and its source in the field metadata (`describe_model`);
docs/sensor_model.md (benchmarks/noise_analysis.py) measures the noise values on the real
log test/data/ximu/straightLine.BIN.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Dict, List, Optional, Tuple

import numpy as np


def _f(default, unit: str, source: str):
    return field(default=default, metadata={'unit': unit, 'source': source})


MEASURED = 'the real x-IMU log straightLine.BIN at rest (docs/sensor_model.md)'


@dataclass(frozen=True)
class XimuSensorModel:
    # ---- gyroscope
    gyro_noise_density: float = _f(
        0.0165, '°/s/√Hz', 'flat PSD level 30-128 Hz of ' + MEASURED
        + ' (0.0144-0.0194 per axis; Allan at τ = 1/256 s: 0.016-0.020); the issue quotes '
        '0.01-0.015 °/s/√Hz')
    gyro_bias_sigma: float = _f(
        0.2, '°/s (1σ per axis, turn-on)',
        'residual bias of the device-calibrated gyro: rest-period means of ' + MEASURED
        + ' are -0.36..+0.24 °/s (rms 0.21)')
    gyro_bias_instability: float = _f(
        0.05, '°/s (1σ, Gauss-Markov)', 'below the Allan minima (0.04-0.1 °/s at 1-2 s, sway-'
        'dominated, an upper bound) of ' + MEASURED)
    gyro_bias_correlation_time: float = _f(
        30.0, 's', 'assumed: Allan minimum lies beyond the ~8 s rest periods of the log')
    gyro_rate_random_walk: float = _f(
        0.0005, '°/s/√s', 'assumed, small: not resolvable in 8 s rest periods')
    gyro_scale_sigma: float = _f(
        0.005, '1 (1σ per axis)', 'assumed: x-io factory calibration, typical MEMS residual')
    gyro_misalignment_sigma: float = _f(
        0.003, 'rad (1σ per term)', 'assumed: ~0.2° residual cross-axis after calibration')
    gyro_full_scale: float = _f(2000.0, '°/s', 'x-IMU range used by the paper (±2000 °/s)')
    gyro_bits: int = _f(16, 'bits', 'x-IMU gyro ADC (paper: 16-bit)')
    # ---- accelerometer
    accel_noise_density: float = _f(
        0.00075, 'g/√Hz', 'flat PSD level 10-128 Hz and Allan -1/2 slope (τ ≤ 0.1 s) of '
        + MEASURED + ': 0.66-0.80 mg/√Hz per axis, mean 0.74-0.76 (11.6-12.2 mg rms per '
        'sample at 256 Hz); the issue quotes ≈ 1 mg/√Hz, the benchmark also runs that')
    accel_bias_sigma: float = _f(
        0.015, 'g (1σ per axis, turn-on)',
        'the real log reads |a| = 0.972 g at rest (bias/scale error of a few %); '
        'a horizontal bias of ~20 mg floors the tilt near 1.2°')
    accel_bias_instability: float = _f(
        0.0005, 'g (1σ, Gauss-Markov)', 'at the Allan minima (0.5-1.4 mg at 0.5-2 s, an '
        'upper bound with body sway) of ' + MEASURED)
    accel_bias_correlation_time: float = _f(
        30.0, 's', 'assumed (see gyro)')
    accel_random_walk: float = _f(
        0.00002, 'g/√s', 'assumed, small: not resolvable in 8 s rest periods')
    accel_scale_sigma: float = _f(
        0.01, '1 (1σ per axis)', 'assumed: the real |a| = 0.972 g implies errors of a few %')
    accel_misalignment_sigma: float = _f(
        0.003, 'rad (1σ per term)', 'assumed: ~0.2° residual cross-axis after calibration')
    accel_full_scale: float = _f(8.0, 'g', 'x-IMU range used by the paper (±8 g)')
    accel_bits: int = _f(16, 'bits', 'x-IMU accelerometer ADC (paper: 16-bit)')
    # ---- magnetometer
    earth_field_enu: Tuple[float, float, float] = _f(
        (0.0225, 0.2140, -0.4400), 'G (East, North, Up)',
        'approximate WMM field at Budapest (47.5°N, 19.0°E): F ≈ 49 µT, '
        'inclination ≈ 64°, declination ≈ +6°')
    mag_hard_iron: Tuple[float, float, float] = _f(
        (0.040, -0.025, 0.015), 'G (sensor frame)',
        'assumed: a few µT from the board and battery, to exercise the calibration')
    mag_soft_iron: Tuple[float, ...] = _f(
        (1.04, 0.02, -0.01, 0.02, 0.97, 0.015, -0.01, 0.015, 1.01), '1 (3x3 row-major, symmetric)',
        'assumed: a few % axis gain mismatch and cross-coupling, to exercise the calibration')
    mag_noise: float = _f(
        0.004, 'G (1σ per reading)', 'detrended rms of new readings (3.7-4.9 mG per axis) of '
        + MEASURED)
    mag_rate_hz: float = _f(
        66.5, 'Hz', 'new readings per second (66.4-66.6) of ' + MEASURED
        + ': each value repeats in ~3.85 inertial packets at 256 Hz')
    mag_full_scale: float = _f(4.0, 'G', 'paper: magnetometer ±4 G')
    mag_bits: int = _f(12, 'bits', 'paper: 12-bit magnetometer ADC')
    # ---- on-board AHRS (the x-IMU's own orientation estimate, a reference channel)
    ahrs_error_sigma: Tuple[float, float, float] = _f(
        (0.5, 0.5, 2.0), '° (1σ, Gauss-Markov; roll, pitch, heading about world x, y, z)',
        'assumed: a typical small-AHRS accuracy; only the quaternion packets carry it')
    ahrs_error_correlation_time: float = _f(10.0, 's', 'assumed')
    ahrs_rate_divisor: int = _f(
        2, 'inertial samples per quaternion packet',
        'the real log: quaternion 128 Hz at 256 Hz inertial, interleaved I Q I I Q (spec A13)')
    battery_voltage: float = _f(3.99, 'V', 'the real log: 3.985-3.998 V (spec A13)')
    temperature: float = _f(27.0, '°C', 'the real log: ≈ 27 °C (spec A13)')
    battery_rate_hz: float = _f(4.0, 'Hz', 'the real log: battery/thermometer at 4 Hz (spec A13)')
    # ---- output
    packet_quantisation: bool = _f(
        True, '-', 'calibrated 0x09 packet fixed point: Q4 °/s, Q11 g, Q11 G (protocol spec A9)')
    g: float = _f(9.80665, 'm/s^2', 'standard gravity (x-io states none; spec Part C.4)')

    def ideal(self) -> 'XimuSensorModel':
        """The same ranges and rates with every error switched off."""
        return replace(self, gyro_noise_density=0.0, gyro_bias_sigma=0.0, gyro_bias_instability=0.0,
                       gyro_rate_random_walk=0.0, gyro_scale_sigma=0.0, gyro_misalignment_sigma=0.0,
                       accel_noise_density=0.0, accel_bias_sigma=0.0, accel_bias_instability=0.0,
                       accel_random_walk=0.0, accel_scale_sigma=0.0, accel_misalignment_sigma=0.0,
                       mag_hard_iron=(0.0, 0.0, 0.0),
                       mag_soft_iron=(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
                       mag_noise=0.0, packet_quantisation=False, ahrs_error_sigma=(0.0, 0.0, 0.0))

    # Convenience SI values
    @property
    def accel_noise_density_si(self) -> float:
        """m/s^2/√Hz"""
        return self.accel_noise_density * self.g

    @property
    def gyro_noise_density_si(self) -> float:
        """rad/s/√Hz"""
        return math.radians(self.gyro_noise_density)


def describe_model(model: Optional[XimuSensorModel] = None) -> List[Dict[str, object]]:
    """[{name, value, unit, source}] for documentation."""
    model = model or XimuSensorModel()
    return [{'name': f.name, 'value': getattr(model, f.name), 'unit': f.metadata.get('unit', ''),
             'source': f.metadata.get('source', '')} for f in fields(model)]


# --------------------------------------------------------------------------- error draws

@dataclass
class SensorErrors:
    """One realisation of the per-device/per-run errors (for meta and for tests)."""

    gyro_matrix: np.ndarray        # (3, 3)
    gyro_bias: np.ndarray          # (3,) °/s
    accel_matrix: np.ndarray
    accel_bias: np.ndarray         # (3,) g

    def as_dict(self) -> dict:
        return {k: np.asarray(v).tolist() for k, v in asdict(self).items()}


def draw_errors(model: XimuSensorModel, rng: np.random.Generator) -> SensorErrors:
    def matrix(scale_sigma, mis_sigma):
        m = np.eye(3) + np.diag(rng.normal(0.0, scale_sigma, 3)) if scale_sigma else np.eye(3)
        if mis_sigma:
            off = rng.normal(0.0, mis_sigma, (3, 3))
            np.fill_diagonal(off, 0.0)
            m = m + off
        return m
    return SensorErrors(
        gyro_matrix=matrix(model.gyro_scale_sigma, model.gyro_misalignment_sigma),
        gyro_bias=rng.normal(0.0, model.gyro_bias_sigma, 3) if model.gyro_bias_sigma else np.zeros(3),
        accel_matrix=matrix(model.accel_scale_sigma, model.accel_misalignment_sigma),
        accel_bias=rng.normal(0.0, model.accel_bias_sigma, 3) if model.accel_bias_sigma else np.zeros(3),
    )


# --------------------------------------------------------------------------- processes

def white_noise(rng: np.random.Generator, n: int, density: float, rate_hz: float) -> np.ndarray:
    """(n, 3) white noise with the given density (unit/√Hz): σ per sample = density·√rate."""
    if density == 0.0:
        return np.zeros((n, 3))
    return rng.normal(0.0, density * math.sqrt(rate_hz), (n, 3))


def bias_drift(rng: np.random.Generator, n: int, rate_hz: float, instability: float,
               correlation_time: float, random_walk: float) -> np.ndarray:
    """(n, 3) slowly varying bias: stationary Gauss-Markov (σ = instability) + random walk."""
    out = np.zeros((n, 3))
    dt = 1.0 / rate_hz
    if instability and correlation_time > 0:
        from scipy.signal import lfilter
        phi = math.exp(-dt / correlation_time)
        drive = rng.normal(0.0, instability * math.sqrt(1.0 - phi * phi), (n, 3))
        start = rng.normal(0.0, instability, 3)
        # x[k] = phi·x[k-1] + w[k], with x[-1] = start
        out += lfilter([1.0], [1.0, -phi], drive, axis=0, zi=(phi * start)[None, :])[0]
    if random_walk:
        steps = rng.normal(0.0, random_walk * math.sqrt(dt), (n, 3))
        steps[0] = 0.0
        out += np.cumsum(steps, axis=0)
    return out


def quantise(x: np.ndarray, full_scale: float, bits: int) -> np.ndarray:
    """Signed `bits`-bit converter spanning ±full_scale: round to the step, clip to the codes."""
    step = 2.0 * full_scale / (1 << bits)
    codes = np.clip(np.round(x / step), -(1 << (bits - 1)), (1 << (bits - 1)) - 1)
    return codes * step


def clip_to_range(x: np.ndarray, full_scale: float, bits: int) -> Tuple[np.ndarray, np.ndarray]:
    """Clip to the largest representable reading; also return where it clipped."""
    step = 2.0 * full_scale / (1 << bits)
    lo, hi = -(1 << (bits - 1)) * step, ((1 << (bits - 1)) - 1) * step
    clipped = (x < lo) | (x > hi)
    return np.clip(x, lo, hi), clipped


# Calibrated 0x09 packet fixed-point steps (protocol spec A9).
PACKET_STEP_GYRO_DPS = 1.0 / 16.0
PACKET_STEP_ACCEL_G = 1.0 / 2048.0
PACKET_STEP_MAG_GAUSS = 1.0 / 2048.0


def packet_quantise(x: np.ndarray, step: float) -> np.ndarray:
    return np.clip(np.round(x / step), -32768, 32767) * step
