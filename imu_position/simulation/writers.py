"""Write a simulation to disk: truth CSV (+ steps), x-io CalInertialAndMag CSV and x-IMU .BIN.

The .BIN goes through the protocol encoder: the device's start-up date/time packet, then
one calibrated inertial/magnetic (0x09) packet per sample with a 1 Hz date/time packet
after every `rate` inertial packets, as a real log is laid out (spec A11/A13), so a reader
can infer the sample rate from the packet counts. The magnetometer repeats its last
reading between its own updates, as the x-IMU does.
"""
from __future__ import annotations

import contextlib
import datetime as _dt
import json
from pathlib import Path
from typing import List, Optional

import numpy as np

from imu_position.data import ImuLog
from imu_position.errors import InputError
from imu_position.simulation.simulate import SimulationResult, Truth
from imu_position.simulation.trajectory import Step

TRUTH_HEADER = ['t', 'x', 'y', 'z', 'qw', 'qx', 'qy', 'qz', 'vx', 'vy', 'vz', 'stationary']
STEPS_HEADER = ['t_start', 't_end', 'x0', 'y0', 'z0', 'x1', 'y1', 'z1']
LOG_START = _dt.datetime(2000, 1, 1, 0, 0, 0)   # an x-IMU whose clock was never set
# write_simulation's keys for the x-io CSV exports besides 'csv' (_CalInertialAndMag.csv)
CSV_KINDS = {'DateTime': 'datetime', 'CalBattAndTherm': 'battery', 'Quaternion': 'quaternion',
             'RotationMatrix': 'rotation_matrix', 'EulerAngles': 'euler_angles'}


# --------------------------------------------------------------------------- truth

def _text_output(path_or_file):
    """An open text file: the caller's (left open), or the path opened here (closed after)."""
    if hasattr(path_or_file, 'write'):
        return contextlib.nullcontext(path_or_file)
    return open(path_or_file, 'w', newline='', encoding='ascii')


def write_truth_csv(path, truth: Truth) -> None:
    """One row per sample: t,x,y,z,qw,qx,qy,qz,vx,vy,vz,stationary (SI, world ENU).
    `path` may also be an open text file."""
    data = np.column_stack([truth.t, truth.position, truth.orientation, truth.velocity])
    with _text_output(path) as f:
        f.write(','.join(TRUTH_HEADER) + '\n')
        for row, still in zip(data, truth.stationary):
            f.write('%.6f,' % row[0] + ','.join('%.9g' % v for v in row[1:])
                    + (',1\n' if still else ',0\n'))


def write_steps_csv(path, steps: List[Step]) -> None:
    with _text_output(path) as f:
        f.write(','.join(STEPS_HEADER) + '\n')
        for s in steps:
            f.write(','.join('%.9g' % v for v in (s.t_start, s.t_end, *s.start_position,
                                                     *s.end_position)) + '\n')


def read_steps_csv(path) -> List[Step]:
    arr = _read_numeric_csv(path, STEPS_HEADER)
    return [Step(float(r[0]), float(r[1]), r[2:5].copy(), r[5:8].copy()) for r in arr]


def read_truth_csv(path, steps_path=None) -> Truth:
    """Read a truth CSV (and optionally its steps CSV; default: <stem>_steps.csv beside it)."""
    arr = _read_numeric_csv(path, TRUTH_HEADER)
    if steps_path is None:
        candidate = Path(path).with_name(Path(path).stem + '_steps.csv')
        steps_path = candidate if candidate.exists() else None
    steps = read_steps_csv(steps_path) if steps_path else []
    return Truth(arr[:, 0], arr[:, 1:4], arr[:, 8:11], arr[:, 4:8], steps, arr[:, 11] > 0.5)


def _read_numeric_csv(path, expected_header) -> np.ndarray:
    with open(path, 'r', encoding='ascii', errors='replace') as f:
        header = [h.strip() for h in f.readline().strip().split(',')]
        if header[:len(expected_header)] != list(expected_header):
            raise InputError(f'{path}: expected header {",".join(expected_header)}')
        try:
            arr = np.loadtxt(f, delimiter=',', ndmin=2, usecols=range(len(expected_header)))
        except ValueError as exc:
            raise InputError(f'{path}: not numeric CSV ({exc})') from None
    if arr.size == 0:
        arr = arr.reshape(0, len(expected_header))
    return arr


# --------------------------------------------------------------------------- x-io formats

def _forward_filled_mag(log: ImuLog) -> np.ndarray:
    """The x-IMU repeats the last magnetometer reading: fill NaN rows from the previous one."""
    mag = log.mag.copy()
    valid = ~np.isnan(mag).any(axis=1)
    idx = np.where(valid, np.arange(len(mag)), -1)
    idx = np.maximum.accumulate(idx)
    out = np.zeros_like(mag)
    have = idx >= 0
    out[have] = mag[idx[have]]
    return out


def _check_rate(log: ImuLog) -> int:
    rate = log.sample_rate
    if abs(rate - round(rate)) > 1e-9 or rate < 1:
        raise InputError(f'.BIN needs an integer sample rate (got {rate} Hz)')
    return int(round(rate))


def bin_records(log: ImuLog, start: _dt.datetime = LOG_START, battery_voltage: float = 3.99,
                temperature: float = 27.0, battery_rate_hz: float = 4.0,
                quaternion_divisor: int = 2):
    """The packet records of a log laid out like an x-IMU SD-card file (spec A13):
    two date/time packets, one battery/thermometer packet, then the inertial packets, with a
    date/time packet every second, a battery/thermometer packet every rate/battery_rate_hz
    samples, and, when the log has an orientation, a quaternion packet after every
    `quaternion_divisor`-th sample (I Q I I Q ..., the real log's 128 Hz at 256 Hz)."""
    from imu_position.protocol.packets import (CalBatteryThermPacket, DateTimePacket,
                                               InertialMagPacket, QuaternionPacket)
    from imu_position.simulation.simulate import device_from_ros
    rate = _check_rate(log)
    mag = _forward_filled_mag(log)
    batt_every = max(1, int(round(rate / battery_rate_hz))) if battery_rate_hz > 0 else 0
    quat_raw = None
    if log.orientation is not None and quaternion_divisor > 0:
        # the packet after sample i carries what samples i+1 .. hold (see simulate.device_orientation)
        q = np.asarray(log.orientation, dtype=float)
        nxt = np.vstack([q[1:], np.full((1, 4), np.nan)])
        send_quat = (np.arange(len(q)) % quaternion_divisor == 0) & ~np.isnan(nxt).any(axis=1)
        dev = device_from_ros(np.where(np.isnan(nxt), 1.0, nxt))
        quat_raw = np.clip(np.round(dev * 32768.0), -32768, 32767).astype(int)
    number = 0
    # Start-up date/time packet, then the first periodic one (spec A11).
    yield DateTimePacket.from_datetime(start, number)
    number += 1
    yield DateTimePacket.from_datetime(start, number)
    number += 1
    if batt_every:
        yield CalBatteryThermPacket.from_values(battery_voltage, temperature, number)
        number += 1
    for i in range(len(log)):
        if i and i % rate == 0:
            yield DateTimePacket.from_datetime(start + _dt.timedelta(seconds=i // rate), number)
            number += 1
        if batt_every and i and i % batt_every == 0:
            yield CalBatteryThermPacket.from_values(battery_voltage, temperature, number)
            number += 1
        yield InertialMagPacket.from_si(log.gyro[i], log.accel[i], mag[i], number)
        number += 1
        if quat_raw is not None and send_quat[i]:
            yield QuaternionPacket(number, tuple(int(v) for v in quat_raw[i]))
            number += 1


def write_bin(path, log: ImuLog, start: _dt.datetime = LOG_START, **layout) -> int:
    """Encode the log as an x-IMU .BIN through the protocol encoder; returns bytes written.
    `path` may also be an open binary file."""
    from imu_position.protocol.encoder import encode_packet
    chunks = [encode_packet(r) for r in bin_records(log, start, **layout)]
    data = b''.join(chunks)
    if hasattr(path, 'write'):
        path.write(data)
    else:
        with open(path, 'wb') as f:
            f.write(data)
    return len(data)


def write_xio_csv(base, log: ImuLog, start: _dt.datetime = LOG_START, opener=None,
                  **layout) -> dict:
    """x-io's CSV exports of the same packets as write_bin, through the protocol package's
    writer (`<base>_CalInertialAndMag.csv`, `_DateTime.csv`, `_CalBattAndTherm.csv`,
    `_Quaternion.csv`, `_RotationMatrix.csv`, `_EulerAngles.csv`). Returns {path: rows}."""
    from imu_position.protocol.xio_csv import write_csv_files
    return write_csv_files(bin_records(log, start, **layout), str(base), opener=opener)


def simulation_paths(out_dir, base: str) -> dict:
    """{kind: path} of the files write_simulation writes for every scenario (the x-io CSV
    exports besides 'csv' depend on the packets present)."""
    out = Path(out_dir)
    return {'bin': out / f'{base}.BIN', 'csv': out / f'{base}_CalInertialAndMag.csv',
            'truth': out / f'{base}_truth.csv', 'steps': out / f'{base}_truth_steps.csv',
            'meta': out / f'{base}_meta.json'}


def default_base(result: SimulationResult) -> str:
    return f'{result.meta.get("scenario", "sim")}_seed{result.meta.get("seed", 0)}'


def write_simulation(result: SimulationResult, out_dir, base: Optional[str] = None) -> dict:
    """Write <base>.BIN, the x-io CSV exports of it (<base>_CalInertialAndMag.csv: key 'csv';
    the others keyed as in CSV_KINDS), <base>_truth.csv, <base>_truth_steps.csv and
    <base>_meta.json into out_dir; returns {kind: path}.

    out_dir is created if missing (not its parents). All files are written to temporary
    files and renamed into place together at the end: a failure leaves none of them (and
    removes a folder created here)."""
    from imu_position.io.outputs import OutputSet, make_output_dir
    out = Path(out_dir)
    base = base or default_base(result)
    paths = simulation_paths(out, base)
    model = result.meta.get('model', {})
    layout = {k: model[k] for k in ('battery_voltage', 'temperature', 'battery_rate_hz') if k in model}
    if 'ahrs_rate_divisor' in model:
        layout['quaternion_divisor'] = int(model['ahrs_rate_divisor'])
    with OutputSet() as outputs:
        if make_output_dir(str(out)):
            outputs.created_dirs.append(str(out))
        write_bin(outputs.open(str(paths['bin']), binary=True), result.log, **layout)
        written = write_xio_csv(out / base, result.log,
                                opener=lambda p: outputs.open(p, encoding='ascii', newline=''),
                                **layout)
        for csv_path in written:
            suffix = csv_path[len(str(out / base)) + 1:-4]      # e.g. DateTime, Quaternion
            if suffix in CSV_KINDS:
                paths[CSV_KINDS[suffix]] = Path(csv_path)
        write_truth_csv(outputs.open(str(paths['truth']), encoding='ascii', newline=''),
                        result.truth)
        write_steps_csv(outputs.open(str(paths['steps']), encoding='ascii', newline=''),
                        result.truth.steps)
        json.dump(result.meta, outputs.open(str(paths['meta']), encoding='utf-8'), indent=1,
                  default=_json_default)
    return {k: str(v) for k, v in paths.items()}


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    raise TypeError(f'not JSON serialisable: {type(obj)}')
