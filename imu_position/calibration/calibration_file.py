"""The calibration file: readable YAML that is also a `calibrator: ros__parameters:` file.

    calibrator:
      ros__parameters:
        calibration_date: "2026-12-13T12:00:00Z"
        mag_offset: [2.1e-05, -1.4e-05, 3.0e-05]      # T
        mag_soft_iron: [ ... 9 numbers, row-major ... ]
        ...

Every number is written as a YAML float (a ROS double), so the file can also be
given to the node with `--ros-args --params-file`. Loading checks every key and
names the one that is wrong, missing or unknown.
"""
from __future__ import annotations

import math
import os
from typing import Any

import numpy as np
from imu_position.calibration.config import CALIBRATION_PARAMETERS, CALIBRATOR_PARAMETERS
from imu_position.calibration.model import Calibration, CalibrationError
from imu_position.errors import InputError
from imu_position.parameters import ParameterError, short_repr

NODE_NAME = 'calibrator'
_SPECS = {s.name: s for s in CALIBRATOR_PARAMETERS}
_CALIBRATION_KEYS = [s.name for s in CALIBRATION_PARAMETERS]
# Values without which a file is not a calibration; the quality keys are optional.
REQUIRED_KEYS = ('mag_offset', 'mag_soft_iron', 'gyro_bias', 'accel_bias', 'accel_matrix')


def calibration_to_parameters(cal: Calibration) -> dict:
    """The calibration as calibrator parameter values (plain floats, lists, bools, str)."""
    return {
        'calibration_date': cal.date,
        'mag_calibrated': bool(cal.mag_calibrated),
        'mag_offset': [float(v) for v in cal.mag_offset],
        'mag_soft_iron': [float(v) for v in cal.mag_soft_iron.ravel()],
        'mag_field_magnitude': float(cal.mag_field_magnitude),
        'mag_residual_rms': float(cal.mag_residual_rms),
        'mag_coverage': float(cal.mag_coverage),
        'mag_condition_number': float(cal.mag_condition_number),
        'gyro_calibrated': bool(cal.gyro_calibrated),
        'gyro_bias': [float(v) for v in cal.gyro_bias],
        'gyro_noise_rms': float(cal.gyro_noise_rms),
        'accel_calibrated': bool(cal.accel_calibrated),
        'accel_bias': [float(v) for v in cal.accel_bias],
        'accel_matrix': [float(v) for v in cal.accel_matrix.ravel()],
        'accel_residual_rms': float(cal.accel_residual_rms),
    }


def calibration_from_parameters(values: dict, where: str = 'calibration') -> Calibration:
    """Build a Calibration from parameter values, validating each; errors name the key."""
    checked = {}
    for name in _CALIBRATION_KEYS:
        spec = _SPECS[name]
        value = values.get(name, spec.default)
        try:
            checked[name] = spec.coerce(value)
        except ParameterError as exc:
            raise CalibrationError(f'{where}: bad key {exc}') from None
    return Calibration(
        mag_offset=checked['mag_offset'], mag_soft_iron=checked['mag_soft_iron'],
        gyro_bias=checked['gyro_bias'], accel_bias=checked['accel_bias'],
        accel_matrix=checked['accel_matrix'], date=checked['calibration_date'],
        mag_calibrated=checked['mag_calibrated'], gyro_calibrated=checked['gyro_calibrated'],
        accel_calibrated=checked['accel_calibrated'],
        mag_field_magnitude=checked['mag_field_magnitude'],
        mag_residual_rms=checked['mag_residual_rms'], mag_coverage=checked['mag_coverage'],
        mag_condition_number=checked['mag_condition_number'],
        gyro_noise_rms=checked['gyro_noise_rms'], accel_residual_rms=checked['accel_residual_rms'])


def _num(value: float) -> str:
    """A float YAML (1.1, as PyYAML and ROS read it) always parses as a float: '2.0e-05', '1.0'."""
    if not math.isfinite(value):
        raise CalibrationError(f'cannot save a non-finite number {value!r}')
    text = f'{value:.10g}'
    mantissa, _, exponent = text.partition('e')
    if '.' not in mantissa:
        mantissa += '.0'
    return mantissa + ('e' + exponent if exponent else '')


def _vec(values) -> str:
    return '[' + ', '.join(_num(float(v)) for v in values) + ']'


def _mat(values, indent: int) -> str:
    rows = [', '.join(_num(float(v)) for v in values[i:i + 3]) for i in (0, 3, 6)]
    pad = ',\n' + ' ' * (indent + 1)
    return '[' + pad.join(rows) + ']'


def format_calibration(cal: Calibration, comment: str = '') -> str:
    p = calibration_to_parameters(cal)
    ind = ' ' * 4
    key_indent = len(ind) + len('mag_soft_iron: ')
    lines = ['# imu_position calibration: m_cal = A (m - b), w_cal = w - b_gyro, a_cal = M (a - b_acc).',
             '# SI units in the sensor frame. Load it as the calibrator\'s calibration_file, or with',
             '# --ros-args --params-file. Quality: residual relative to the sphere radius,',
             '# coverage = share of field directions sampled, condition number of the fit.']
    lines += [f'# {line}' for line in comment.splitlines() if line.strip()]
    lines += [f'{NODE_NAME}:', '  ros__parameters:',
              f'{ind}calibration_date: "{p["calibration_date"]}"',
              f'{ind}mag_calibrated: {str(p["mag_calibrated"]).lower()}',
              f'{ind}mag_offset: {_vec(p["mag_offset"])}    # T'
              f'  ({", ".join(f"{v * 1e6:.2f}" for v in p["mag_offset"])} uT)',
              f'{ind}mag_soft_iron: {_mat(p["mag_soft_iron"], key_indent)}',
              f'{ind}mag_field_magnitude: {_num(p["mag_field_magnitude"])}    # T'
              f'  ({p["mag_field_magnitude"] * 1e6:.2f} uT)',
              f'{ind}mag_residual_rms: {_num(p["mag_residual_rms"])}',
              f'{ind}mag_coverage: {_num(p["mag_coverage"])}',
              f'{ind}mag_condition_number: {_num(p["mag_condition_number"])}',
              f'{ind}gyro_calibrated: {str(p["gyro_calibrated"]).lower()}',
              f'{ind}gyro_bias: {_vec(p["gyro_bias"])}    # rad/s'
              f'  ({", ".join(f"{math.degrees(v):.3f}" for v in p["gyro_bias"])} deg/s)',
              f'{ind}gyro_noise_rms: {_num(p["gyro_noise_rms"])}    # rad/s',
              f'{ind}accel_calibrated: {str(p["accel_calibrated"]).lower()}',
              f'{ind}accel_bias: {_vec(p["accel_bias"])}    # m/s^2',
              f'{ind}accel_matrix: {_mat(p["accel_matrix"], len(ind) + len("accel_matrix: "))}',
              f'{ind}accel_residual_rms: {_num(p["accel_residual_rms"])}    # m/s^2']
    return '\n'.join(lines) + '\n'


def save_calibration(path: str, cal: Calibration, comment: str = '', outputs=None,
                     force: bool = False) -> str:
    """Write the file atomically (never a half-written calibration); returns the full path.

    The folder must exist (none is created). The file is written to a temporary file beside
    the target, fsynced and renamed over it: through a symlink onto the file it points at, with
    an existing file's permissions kept and a new one's from the umask, as any new file. With
    `outputs` (an io.outputs.OutputSet) the rename waits for the set's commit. An existing
    log (a .BIN, a bag, a CSV export: io.outputs.log_like) is replaced only with `force`.
    """
    from imu_position.errors import InputError
    from imu_position.io.outputs import AtomicFile, log_like
    path = os.path.abspath(os.path.expanduser(path))
    text = format_calibration(cal, comment)
    directory = os.path.dirname(os.path.realpath(path))
    if not os.path.isdir(directory):
        raise CalibrationError(f'cannot write {path}: directory {directory} does not exist '
                               '(it is not created)')
    if os.path.isdir(path):
        raise CalibrationError(f'cannot write {path}: is a directory')
    kind = None if force else log_like(path)
    if kind:
        raise CalibrationError(f'cannot write {path}: it exists and is {kind}, not a '
                               'calibration; it is not overwritten')
    try:
        if outputs is not None:
            outputs.open(path, encoding='utf-8').write(text)
        else:
            with AtomicFile(path, encoding='utf-8') as f:
                f.write(text)
    except InputError as exc:
        raise CalibrationError(str(exc)) from None
    return path


def load_calibration(path: str) -> Calibration:
    """Read a calibration file. Raises CalibrationError naming the file and the bad key;
    FileNotFoundError when the file does not exist (callers decide whether that is fine)."""
    from imu_position.safe_yaml import load_yaml_file
    full = os.path.expanduser(path)
    try:
        doc = load_yaml_file(full, 'calibration file')
    except InputError as exc:
        raise CalibrationError(str(exc)) from None
    if not isinstance(doc, dict):
        raise CalibrationError(f'{path}: expected a "{NODE_NAME}: ros__parameters:" mapping')
    values: dict[str, Any] = {}
    found = False
    for key in ('/**', '**', NODE_NAME, '/' + NODE_NAME):
        if key not in doc:
            continue
        section = doc[key]
        params = section.get('ros__parameters') if isinstance(section, dict) else None
        if not isinstance(params, dict):
            raise CalibrationError(f'{path}: section {short_repr(key)} must hold a '
                                   'ros__parameters mapping')
        values.update(params)
        found = True
    if not found:
        raise CalibrationError(f'{path}: no "{NODE_NAME}: ros__parameters:" section')
    for name in values:
        if name not in _SPECS:
            raise CalibrationError(f'{path}: unknown key {short_repr(name)}')
    for name, value in values.items():     # present keys first: the most specific message
        try:
            _SPECS[name].coerce(value)
        except ParameterError as exc:
            raise CalibrationError(f'{path}: bad key {exc}') from None
    for name in REQUIRED_KEYS:
        if name not in values:
            raise CalibrationError(f'{path}: missing key {name!r}')
    return calibration_from_parameters(values, where=path)


def calibration_summary(cal: Calibration) -> str:
    """A few readable lines for logs and the command line."""
    lines = []
    if cal.mag_calibrated:
        lines.append(f'magnetometer: offset [{", ".join(f"{v * 1e6:.2f}" for v in cal.mag_offset)}] uT, '
                     f'radius {cal.mag_field_magnitude * 1e6:.2f} uT, residual {cal.mag_residual_rms:.2%}, '
                     f'coverage {cal.mag_coverage:.0%}, condition {cal.mag_condition_number:.1f}')
    else:
        lines.append('magnetometer: not calibrated (identity)')
    if cal.gyro_calibrated:
        lines.append(f'gyroscope: bias [{", ".join(f"{math.degrees(v):.3f}" for v in cal.gyro_bias)}] deg/s, '
                     f'noise {math.degrees(cal.gyro_noise_rms):.3f} deg/s')
    else:
        lines.append('gyroscope: not calibrated (zero bias)')
    if cal.accel_calibrated:
        scale = np.linalg.norm(cal.accel_matrix, axis=1)
        lines.append(f'accelerometer: bias [{", ".join(f"{v:.4f}" for v in cal.accel_bias)}] m/s^2, '
                     f'row scales [{", ".join(f"{v:.4f}" for v in scale)}], '
                     f'residual {cal.accel_residual_rms:.4f} m/s^2')
    else:
        lines.append('accelerometer: not calibrated (identity)')
    return '\n'.join(lines)
