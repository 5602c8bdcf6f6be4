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


QUIET_RATE = 0.1              # rad/s: slower, the sensor is taken as at rest for the |g| check
PLAUSIBLE_GRAVITY = (0.8 * 9.80665, 1.25 * 9.80665)   # m/s^2 (ACCEL_SCALE_LIMITS of a fit)


def gravity_at_rest(gyro: np.ndarray, accel: np.ndarray) -> Optional[float]:
    """The median |a| (m/s^2) where the sensor turns slower than QUIET_RATE (all samples when
    none does); None without a finite sample. At rest it is g, whatever the orientation."""
    g = np.linalg.norm(np.asarray(accel, dtype=float), axis=1)
    w = np.linalg.norm(np.asarray(gyro, dtype=float), axis=1)
    ok = np.isfinite(g) & np.isfinite(w)
    quiet = ok & (w < QUIET_RATE)
    pick = g[quiet] if quiet.any() else g[ok]
    return float(np.median(pick)) if len(pick) else None


def gravity_problem(raw: ImuLog, calibrated: Optional[ImuLog] = None) -> tuple:
    """(error, warning) about the accelerometer at rest, each a sentence or None: an error when
    the calibration turns a plausible |g| into an absurd one (it does not fit this sensor: a
    1000 x identity matrix made every sample 9800 m/s^2, all of them rejected); a warning
    when the log itself is far from 9.8 m/s^2 (a unit mistake?)."""
    lo, hi = PLAUSIBLE_GRAVITY
    before = gravity_at_rest(raw.gyro, raw.accel)
    plausible = before is not None and lo <= before <= hi
    if calibrated is not None:
        after = gravity_at_rest(calibrated.gyro, calibrated.accel)
        if plausible and after is not None and not lo <= after <= hi:
            return (f'the calibrated accelerometer reads {after:.3g} m/s^2 at rest ({before:.3g} '
                    'before): not gravity; the calibration does not fit this sensor', None)
    if before is not None and not plausible:
        return None, (f'the accelerometer reads {before:.3g} m/s^2 at rest, not 9.8: in '
                      'another unit (g?), or not an accelerometer at rest')
    return None, None


def apply_to_log(cal: Calibration, log: ImuLog) -> ImuLog:
    """A corrected copy of `log` (NaN magnetometer rows stay NaN; orientation is untouched)."""
    meta = dict(log.meta)
    meta['calibration'] = cal.date or 'identity'
    return dataclasses.replace(log, gyro=cal.correct_gyro(log.gyro), accel=cal.correct_accel(log.accel),
                               mag=cal.correct_mag(log.mag), meta=meta)


@dataclass
class FitResult:
    calibration: Calibration
    mag_fit: Optional[MagnetometerFit]      # None when the magnetometer was not fitted
    notes: list = field(default_factory=list)    # why a part was not fitted


def utc_now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%dT%H:%M:%SZ')


def fit_calibration(mag: Optional[np.ndarray], gyro: Optional[np.ndarray] = None,
                    accel: Optional[np.ndarray] = None, sample_rate: float = 0.0,
                    field_magnitude: Optional[float] = None, min_coverage: float = MIN_COVERAGE,
                    min_points: int = MIN_POINTS, max_condition: float = MAX_CONDITION,
                    previous: Optional[Calibration] = None, fit_mag: bool = True) -> FitResult:
    """Fit everything a recording allows.

    The magnetometer fit is required unless fit_mag is False (CalibrationError when it
    fails). The gyro bias needs a stationary period and the accelerometer all six
    orientations at rest; when a recording lacks them, those parts are kept from
    `previous` (or identity) and a note says why. With fit_mag False at least one of
    them must succeed.
    """
    base = previous if previous is not None else Calibration()
    kept = 'kept the previous values' if previous is not None else 'left at identity'
    notes = []
    mag_fit = None
    cal = dataclasses.replace(base, date=utc_now())
    if fit_mag:
        try:
            mag_fit = fit_ellipsoid(mag, field_magnitude=field_magnitude or None,
                                    min_coverage=min_coverage, min_points=min_points,
                                    max_condition=max_condition)
        except CalibrationError as exc:
            text = str(exc)
            raise CalibrationError(text if text.startswith('magnetometer') else f'magnetometer: {text}') from None
        cal = dataclasses.replace(
            cal, mag_offset=mag_fit.offset, mag_soft_iron=mag_fit.soft_iron, mag_calibrated=True,
            mag_field_magnitude=mag_fit.radius, mag_residual_rms=mag_fit.residual_rms,
            mag_coverage=mag_fit.coverage, mag_condition_number=mag_fit.condition_number)
    else:
        notes.append(f'magnetometer: not fitted (as asked); {kept}')
    fitted_inertial = False
    have_inertial = (gyro is not None and accel is not None and len(gyro) > 0 and sample_rate > 0)
    if not have_inertial:
        notes.append(f'gyroscope and accelerometer: no inertial data; {kept}')
    else:
        gyro = np.asarray(gyro, dtype=float)
        accel = np.asarray(accel, dtype=float)
        try:
            bias = estimate_gyro_bias(gyro, accel, sample_rate)
            cal = dataclasses.replace(cal, gyro_bias=bias.bias, gyro_calibrated=True,
                                      gyro_noise_rms=bias.noise_rms)
            fitted_inertial = True
        except CalibrationError as exc:
            notes.append(f'gyroscope: not fitted ({exc}); {kept}')
        try:
            acc = calibrate_accelerometer(gyro, accel, sample_rate)
            cal = dataclasses.replace(cal, accel_matrix=acc.matrix, accel_bias=acc.bias,
                                      accel_calibrated=True, accel_residual_rms=acc.residual_rms)
            fitted_inertial = True
        except CalibrationError as exc:
            notes.append(f'accelerometer: not fitted ({exc}); {kept}')
    if not fit_mag and not fitted_inertial:
        raise CalibrationError('nothing to calibrate: ' + '; '.join(notes[1:]))
    return FitResult(cal, mag_fit, notes)
