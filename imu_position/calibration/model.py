"""The calibration model shared by the fits, the file format, the node and the CLI.

Corrections, all in the sensor frame and SI units:
    magnetometer   m_cal = A_mag (m_raw - b_mag)      A_mag symmetric (soft iron), b_mag tesla
    gyroscope      w_cal = w_raw - b_gyro             rad/s
    accelerometer  a_cal = M_acc (a_raw - b_acc)      M_acc scale + misalignment, b_acc m/s^2
The identity calibration leaves every reading unchanged.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from imu_position.errors import InputError


class CalibrationError(InputError):
    """A calibration could not be computed or loaded; the message says why, in one line."""


@dataclass
class Calibration:
    mag_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))      # T
    mag_soft_iron: np.ndarray = field(default_factory=lambda: np.eye(3))     # dimensionless
    gyro_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))       # rad/s
    accel_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))      # m/s^2
    accel_matrix: np.ndarray = field(default_factory=lambda: np.eye(3))      # dimensionless
    date: str = ''                      # ISO 8601 UTC of the fit, '' for identity
    # Which parts were actually fitted (the others are identity or carried over).
    mag_calibrated: bool = False
    gyro_calibrated: bool = False
    accel_calibrated: bool = False
    # Fit quality, 0 when unknown (not fitted).
    mag_field_magnitude: float = 0.0     # T, radius of the calibrated sphere
    mag_residual_rms: float = 0.0        # RMS radial residual / radius
    mag_coverage: float = 0.0            # share of directions sampled, 0..1
    mag_condition_number: float = 0.0    # of the geometric fit's scaled Jacobian
    gyro_noise_rms: float = 0.0          # rad/s, in the stationary window used
    accel_residual_rms: float = 0.0      # m/s^2, | |a| - g | RMS over stationary windows

    def __post_init__(self):
        self.mag_offset = np.asarray(self.mag_offset, dtype=float).reshape(3)
        self.mag_soft_iron = np.asarray(self.mag_soft_iron, dtype=float).reshape(3, 3)
        self.gyro_bias = np.asarray(self.gyro_bias, dtype=float).reshape(3)
        self.accel_bias = np.asarray(self.accel_bias, dtype=float).reshape(3)
        self.accel_matrix = np.asarray(self.accel_matrix, dtype=float).reshape(3, 3)

    # Vectorised: each accepts (3,) or (N, 3); NaN rows stay NaN.
    def correct_mag(self, mag: np.ndarray) -> np.ndarray:
        return (np.asarray(mag, dtype=float) - self.mag_offset) @ self.mag_soft_iron.T

    def correct_gyro(self, gyro: np.ndarray) -> np.ndarray:
        return np.asarray(gyro, dtype=float) - self.gyro_bias

    def correct_accel(self, accel: np.ndarray) -> np.ndarray:
        return (np.asarray(accel, dtype=float) - self.accel_bias) @ self.accel_matrix.T

    def is_identity(self) -> bool:
        return (not self.mag_offset.any() and not self.gyro_bias.any()
                and not self.accel_bias.any()
                and np.array_equal(self.mag_soft_iron, np.eye(3))
                and np.array_equal(self.accel_matrix, np.eye(3)))


class ScalarCorrection:
    """A Calibration applied to one reading at a time on plain floats (a stream's per-message
    path: numpy's per-call overhead on 3-vectors costs more than the arithmetic). Same
    formulas as Calibration.correct_*; *_identity: whether a covariance passes unchanged."""

    def __init__(self, cal: Calibration):
        self.source = cal
        self.gyro_bias = tuple(float(v) for v in cal.gyro_bias)
        self.accel_bias = tuple(float(v) for v in cal.accel_bias)
        self.accel_rows = tuple(tuple(float(v) for v in row) for row in cal.accel_matrix)
        self.mag_offset = tuple(float(v) for v in cal.mag_offset)
        self.mag_rows = tuple(tuple(float(v) for v in row) for row in cal.mag_soft_iron)
        self.accel_identity = bool(np.array_equal(cal.accel_matrix, np.eye(3)))
        self.mag_identity = bool(np.array_equal(cal.mag_soft_iron, np.eye(3)))

    def gyro(self, x: float, y: float, z: float) -> tuple:
        b = self.gyro_bias
        return x - b[0], y - b[1], z - b[2]

    def accel(self, x: float, y: float, z: float) -> tuple:
        b = self.accel_bias
        return _apply(self.accel_rows, x - b[0], y - b[1], z - b[2], self.accel_identity)

    def mag(self, x: float, y: float, z: float) -> tuple:
        b = self.mag_offset
        return _apply(self.mag_rows, x - b[0], y - b[1], z - b[2], self.mag_identity)


def _apply(rows, dx: float, dy: float, dz: float, identity: bool) -> tuple:
    if identity:
        return dx, dy, dz
    r0, r1, r2 = rows
    return (r0[0] * dx + r0[1] * dy + r0[2] * dz,
            r1[0] * dx + r1[1] * dy + r1[2] * dz,
            r2[0] * dx + r2[1] * dy + r2[2] * dz)


def check_matrix(matrix: np.ndarray) -> Optional[str]:
    """Reason why `matrix` cannot be a correction matrix, or None when it can."""
    m = np.asarray(matrix, dtype=float)
    if m.shape != (3, 3) or not np.isfinite(m).all():
        return 'must be 9 finite numbers (3x3, row-major)'
    det = np.linalg.det(m)
    if not det > 0:
        return f'matrix has determinant {det:.3g}: it must be invertible and not a reflection'
    if np.linalg.cond(m) > 1e3:
        return f'matrix is nearly singular (condition number {np.linalg.cond(m):.3g})'
    return None
