"""x-IMU3 recordings (`.ximu3` files, CSV export folders) as an ImuLog (SI, sensor frame).

* t: the device's own timestamps (s from the first inertial message); sample_rate: from the
  median interval between inertial timestamps (a `sample_rate` argument is ignored: the
  stream knows better, as for an x-IMU .BIN).
* gyro rad/s, accel m/s^2 (9.80665 m/s^2 per g).
* mag: the magnetometer has its own, slower messages (20 Hz) with their own timestamps; each
  reading is attached to the first inertial sample at or after it (it is known by then),
  NaN elsewhere. Units: a.u. times `mag_scale` (tesla per a.u.; x-io: 1 a.u. is the
  magnitude of the field during the device's magnetometer calibration, about 50 uT, so
  the default is 5e-5 T), or the export's physical unit when it states one.
* orientation: the latest on-board AHRS quaternion at each inertial sample, as a ROS
  quaternion sensor -> ENU. The device's Earth axes (ahrs_axes_convention) come from the
  recording's settings when it holds them, else from `axes_convention` (default NWU, the
  device's factory setting).
Inertial samples whose timestamp does not increase are dropped and counted.
"""
from __future__ import annotations

import logging
from typing import Optional

import numpy as np

from imu_position.data import ImuLog
from imu_position.errors import InputError
from imu_position.protocol.ximu3 import AXES_CONVENTIONS, to_enu
from imu_position.protocol.ximu3_files import (Ximu3Recording, read_ximu3_csv_folder,
                                               read_ximu3_file)
from imu_position.units import DEG_TO_RAD, STANDARD_GRAVITY

LOG = logging.getLogger('imu_position.io')

DEFAULT_MAG_SCALE = 5.0e-5          # T per a.u. (x-IMU3 manual: 1 a.u. ~ 50 uT)
DEFAULT_AXES_CONVENTION = 'NWU'     # the x-IMU3's factory ahrs_axes_convention


def load_ximu3_file(path: str, sample_rate: Optional[float] = None,
                    mag_scale: Optional[float] = None,
                    axes_convention: Optional[str] = None) -> ImuLog:
    return recording_to_log(read_ximu3_file(path), sample_rate, mag_scale, axes_convention)


def load_ximu3_csv_folder(path: str, sample_rate: Optional[float] = None,
                          mag_scale: Optional[float] = None,
                          axes_convention: Optional[str] = None) -> ImuLog:
    return recording_to_log(read_ximu3_csv_folder(path), sample_rate, mag_scale,
                            axes_convention)


def _to_enu_all(q: np.ndarray, convention: str) -> np.ndarray:
    """to_enu() of every row of (N, 4) quaternions, vectorised (same arithmetic)."""
    aw, ax, ay, az = to_enu((1.0, 0.0, 0.0, 0.0), convention)
    bw, bx, by, bz = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.column_stack((aw * bw - ax * bx - ay * by - az * bz,
                            aw * bx + ax * bw + ay * bz - az * by,
                            aw * by - ax * bz + ay * bw + az * bx,
                            aw * bz + ax * by - ay * bx + az * bw))


def _increasing(us: np.ndarray) -> np.ndarray:
    """Mask of samples whose timestamp is above every earlier one."""
    if len(us) == 0:
        return np.zeros(0, dtype=bool)
    running = np.maximum.accumulate(us)
    keep = np.ones(len(us), dtype=bool)
    keep[1:] = us[1:] > running[:-1]
    return keep


def recording_to_log(rec: Ximu3Recording, sample_rate: Optional[float] = None,
                     mag_scale: Optional[float] = None,
                     axes_convention: Optional[str] = None) -> ImuLog:
    if axes_convention is not None and axes_convention not in AXES_CONVENTIONS:
        raise InputError(f'axes convention must be one of {", ".join(AXES_CONVENTIONS)}, '
                         f'got {axes_convention!r}')
    meta = {'format': rec.format, 'device': dict(rec.device), 'skipped': dict(rec.skipped)}
    if rec.decoder is not None:
        meta['decoder'] = rec.decoder
    keep = _increasing(rec.inertial_us)
    if not keep.all():
        meta['skipped']['inertial timestamps not increasing'] = int((~keep).sum())
        LOG.warning(f'{rec.path}: {int((~keep).sum())} inertial samples with a timestamp '
                    'that does not increase were dropped')
    us = rec.inertial_us[keep]
    n = len(us)
    if n == 0:
        raise InputError(f'{rec.path}: x-IMU3 recording without inertial messages')
    if n >= 2:
        interval = float(np.median(np.diff(us)))
        rate = 1e6 / interval
        meta['sample_rate_source'] = f'timestamps (median interval {interval:g} us)'
    else:
        rate = float(sample_rate) if sample_rate else 100.0
        meta['sample_rate_source'] = 'a single sample: sample_rate argument or 100 Hz'
    if sample_rate and n >= 2 and abs(sample_rate - rate) > 1e-9:
        meta['sample_rate_ignored'] = float(sample_rate)
    t = (us - us[0]) / 1e6
    gyro = rec.gyro_dps[keep] * DEG_TO_RAD
    accel = rec.accel_g[keep] * STANDARD_GRAVITY

    mag = np.full((n, 3), np.nan)
    if rec.mag_unit_tesla is not None:
        scale, meta['mag_scale_source'] = rec.mag_unit_tesla, 'unit of the export'
    else:
        scale = DEFAULT_MAG_SCALE if mag_scale is None else float(mag_scale)
        meta['mag_scale_source'] = 'default 5e-5 T/a.u.' if mag_scale is None else 'argument'
    meta['mag_scale'] = scale
    merged = late = 0
    if len(rec.mag_us):
        order = np.argsort(rec.mag_us, kind='stable')
        m_us, m_val = rec.mag_us[order], rec.mag_values[order]
        idx = np.searchsorted(us, m_us, side='left')
        inside = idx < n
        late = int((~inside).sum())
        idx, m_val = idx[inside], m_val[inside]
        if len(idx):
            last = np.ones(len(idx), dtype=bool)
            last[:-1] = idx[1:] != idx[:-1]          # the latest reading per sample
            merged = int((~last).sum())
            mag[idx[last]] = m_val[last] * scale
    meta['mag_new'] = int(np.isfinite(mag).all(axis=1).sum())
    meta['mag_repeated'] = 0
    meta['mag_saturated'] = 0
    meta['mag_merged'] = merged            # readings replaced by a newer one before a sample
    meta['mag_after_last_sample'] = late

    convention = rec.axes_convention
    if convention is not None:
        meta['axes_convention_source'] = 'recording settings'
        if axes_convention is not None and axes_convention != convention:
            meta['axes_convention_ignored'] = axes_convention
    else:
        convention = axes_convention or DEFAULT_AXES_CONVENTION
        meta['axes_convention_source'] = ('argument' if axes_convention
                                          else 'default NWU (not in the recording)')
    meta['axes_convention'] = convention
    orientation = None
    if len(rec.ahrs_us):
        order = np.argsort(rec.ahrs_us, kind='stable')
        a_us, a_q = rec.ahrs_us[order], rec.ahrs_q[order]
        q_enu = _to_enu_all(a_q, convention)
        idx = np.searchsorted(a_us, us, side='right') - 1
        orientation = np.full((n, 4), np.nan)
        ok = idx >= 0
        orientation[ok] = q_enu[idx[ok]]
    meta['notifications'] = list(rec.notifications)
    meta['device_errors'] = list(rec.errors)
    meta['timestamps_us'] = us
    return ImuLog(t=t, gyro=gyro, accel=accel, mag=mag, sample_rate=rate,
                  orientation=orientation, source=rec.path, meta=meta)
