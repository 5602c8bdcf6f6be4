"""Applying a calibration to samples and logs, and fitting one from a recording."""
from __future__ import annotations

import dataclasses
import datetime
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from imu_position.calibration.accelerometer import calibrate_accelerometer
from imu_position.calibration.gyroscope import estimate_gyro_bias
from imu_position.calibration.magnetometer import (MAX_CONDITION, MIN_COVERAGE, MIN_POINTS, MagnetometerFit,
                                                   fit_ellipsoid)
from imu_position.calibration.model import Calibration, CalibrationError
from imu_position.data import ImuLog, ImuSample


def apply_to_sample(cal: Calibration, sample: ImuSample) -> ImuSample:
    return ImuSample(sample.t, cal.correct_gyro(sample.gyro), cal.correct_accel(sample.accel),
                     None if sample.mag is None else cal.correct_mag(sample.mag))


def apply_to_log(cal: Calibration, log: ImuLog) -> ImuLog:
    """A corrected copy of `log` (NaN magnetometer rows stay NaN; orientation is untouched)."""
    meta = dict(log.meta)
    meta['calibration'] = cal.date or 'identity'
    return dataclasses.replace(log, gyro=cal.correct_gyro(log.gyro), accel=cal.correct_accel(log.accel),
                               mag=cal.correct_mag(log.mag), meta=meta)


@dataclass
class FitResult:
    calibration: Calibration
    mag_fit: MagnetometerFit
    notes: list = field(default_factory=list)    # why a part was not fitted


def utc_now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%dT%H:%M:%SZ')


def fit_calibration(mag: np.ndarray, gyro: Optional[np.ndarray] = None, accel: Optional[np.ndarray] = None,
                    sample_rate: float = 0.0, field_magnitude: Optional[float] = None,
                    min_coverage: float = MIN_COVERAGE, min_points: int = MIN_POINTS,
                    max_condition: float = MAX_CONDITION,
                    previous: Optional[Calibration] = None) -> FitResult:
    """Fit everything a recording allows.

    The magnetometer fit is required (CalibrationError when it fails). The gyro bias
    needs a stationary period and the accelerometer all six orientations at rest;
    when a recording lacks them, those parts are kept from `previous` (or identity)
    and a note says why.
    """
    mag_fit = fit_ellipsoid(mag, field_magnitude=field_magnitude or None,
                            min_coverage=min_coverage, min_points=min_points,
                            max_condition=max_condition)
    base = previous if previous is not None else Calibration()
    cal = dataclasses.replace(
        base, mag_offset=mag_fit.offset, mag_soft_iron=mag_fit.soft_iron, date=utc_now(),
        mag_calibrated=True, mag_field_magnitude=mag_fit.radius, mag_residual_rms=mag_fit.residual_rms,
        mag_coverage=mag_fit.coverage, mag_condition_number=mag_fit.condition_number)
    notes = []
    have_inertial = gyro is not None and accel is not None and len(gyro) and sample_rate > 0
    if not have_inertial:
        notes.append('gyroscope and accelerometer: no inertial data, kept as before')
        return FitResult(cal, mag_fit, notes)
    gyro = np.asarray(gyro, dtype=float)
    accel = np.asarray(accel, dtype=float)
    try:
        bias = estimate_gyro_bias(gyro, accel, sample_rate)
        cal = dataclasses.replace(cal, gyro_bias=bias.bias, gyro_calibrated=True,
                                  gyro_noise_rms=bias.noise_rms)
    except CalibrationError as exc:
        notes.append(f'gyroscope: kept as before: {exc}')
    try:
        acc = calibrate_accelerometer(gyro, accel, sample_rate)
        cal = dataclasses.replace(cal, accel_matrix=acc.matrix, accel_bias=acc.bias, accel_calibrated=True,
                                  accel_residual_rms=acc.residual_rms)
    except CalibrationError as exc:
        notes.append(f'accelerometer: kept as before: {exc}')
    return FitResult(cal, mag_fit, notes)
