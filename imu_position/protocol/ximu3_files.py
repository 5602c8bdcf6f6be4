"""x-IMU3 recordings on disk (spec B8): `.ximu3` data-logger files and x-io's CSV export
folder, read into one Ximu3Recording (device units, device timestamps); and the folder
written back (the `decode` command, test data).

* `.ximu3`: the device's own byte stream (B2-B6), decoded by Ximu3Decoder; bad messages are
  counted and skipped. The logger writes a ping response, the time and one write-setting
  command per setting first, so `ahrs_axes_convention` is usually known.
* CSV folder: one folder per device (`x-IMU3 <serial> (<interface>)`) with `Inertial.csv`,
  `Magnetometer.csv`, `Quaternion.csv` (or another AHRS file), `Notification.csv`,
  `Error.csv`, `Command.json`, ... A folder holding exactly one such device folder is
  accepted too. Columns are taken by position and checked by unit words, not by exact text
  (the header wording changed between x-io software versions). Rows carry timestamps, so a
  malformed row is skipped and counted (unlike the x-IMU's CSV, where the row index is the
  clock); a last line without a line break is a cut row and dropped.
"""
from __future__ import annotations

import json
import logging
import math
import os
from dataclasses import dataclass, field
from typing import Dict, Iterable, List, Optional, Tuple

import numpy as np

from imu_position.errors import InputError
from imu_position.io.files import read_input_file
from imu_position.protocol.ximu3 import (
    AHRS_KINDS, AXES_SETTING_KEY, EMPTY, MAX_TIMESTAMP_US, Ximu3Command, Ximu3Decoder,
    Ximu3Message, axes_convention_of, device_quaternion, normalise_key)

LOG = logging.getLogger('imu_position.io')

EXTENSION = '.ximu3'
MAX_COMMAND_FILE_BYTES = 16 << 20   # the commands of a recording: a few kB
INERTIAL_CSV = 'Inertial.csv'
MAGNETOMETER_CSV = 'Magnetometer.csv'
# AHRS files in order of preference; their first four values after the timestamp are the
# quaternion, except RotationMatrix (9 values) and EulerAngles (3)
AHRS_CSVS = ('Quaternion.csv', 'LinearAcceleration.csv', 'EarthAcceleration.csv',
             'RotationMatrix.csv', 'EulerAngles.csv')
_AHRS_KIND_OF_CSV = {'Quaternion.csv': 'quaternion', 'LinearAcceleration.csv':
                     'linear_acceleration', 'EarthAcceleration.csv': 'earth_acceleration',
                     'RotationMatrix.csv': 'rotation_matrix', 'EulerAngles.csv': 'euler_angles'}

# file -> header line as x-io's software writes it (spec B8), for the writer
HEADERS: Dict[str, str] = {
    'Inertial.csv': ('Timestamp (us),Gyroscope X (deg/s),Gyroscope Y (deg/s),'
                     'Gyroscope Z (deg/s),Accelerometer X (g),Accelerometer Y (g),'
                     'Accelerometer Z (g)'),
    'Magnetometer.csv': 'Timestamp (us),X (a.u.),Y (a.u.),Z (a.u.)',
    'Quaternion.csv': 'Timestamp (us),W,X,Y,Z',
    'RotationMatrix.csv': 'Timestamp (us),XX,XY,XZ,YX,YY,YZ,ZX,ZY,ZZ',
    'EulerAngles.csv': 'Timestamp (us),Roll (deg),Pitch (deg),Yaw (deg)',
    'LinearAcceleration.csv': ('Timestamp (us),Quaternion W,Quaternion X,Quaternion Y,'
                               'Quaternion Z,Acceleration X (g),Acceleration Y (g),'
                               'Acceleration Z (g)'),
    'EarthAcceleration.csv': ('Timestamp (us),Quaternion W,Quaternion X,Quaternion Y,'
                              'Quaternion Z,Acceleration X (g),Acceleration Y (g),'
                              'Acceleration Z (g)'),
    'AhrsStatus.csv': ('Timestamp (us),Initialising,Angular Rate Recovery,'
                       'Acceleration Recovery,Magnetic Recovery'),
    'HighGAccelerometer.csv': 'Timestamp (us),X (g),Y (g),Z (g)',
    'Temperature.csv': 'Timestamp (us),Temperature (degC)',
    'Battery.csv': 'Timestamp (us),Percentage (%),Voltage (V),Charging Status',
    'Rssi.csv': 'Timestamp (us),Percentage (%),Power (dBm)',
    'SerialAccessory.csv': 'Timestamp (us),String',
    'Notification.csv': 'Timestamp (us),String',
    'Error.csv': 'Timestamp (us),String',
}
CSV_OF_KIND = {'inertial': 'Inertial.csv', 'magnetometer': 'Magnetometer.csv',
               'quaternion': 'Quaternion.csv', 'rotation_matrix': 'RotationMatrix.csv',
               'euler_angles': 'EulerAngles.csv', 'linear_acceleration': 'LinearAcceleration.csv',
               'earth_acceleration': 'EarthAcceleration.csv', 'ahrs_status': 'AhrsStatus.csv',
               'high_g_accelerometer': 'HighGAccelerometer.csv', 'temperature': 'Temperature.csv',
               'battery': 'Battery.csv', 'rssi': 'Rssi.csv',
               'serial_accessory': 'SerialAccessory.csv', 'notification': 'Notification.csv',
               'error': 'Error.csv'}
TEXT_KINDS = ('serial_accessory', 'notification', 'error')

# magnetometer column unit -> tesla per unit; a.u. has no fixed scale (None: the caller's)
_MAG_UNITS = (('(a.u.)', None), ('(ut)', 1e-6), ('(µt)', 1e-6), ('(gauss)', 1e-4),
              ('(g)', 1e-4), ('(mg)', 1e-7), ('(t)', 1.0))


@dataclass
class Ximu3Recording:
    """Everything the estimator, calibrator and driver use from an x-IMU3 recording."""

    path: str
    format: str                                   # 'ximu3_file' | 'ximu3_csv'
    inertial_us: np.ndarray                       # (N,) int64, device microseconds
    gyro_dps: np.ndarray                          # (N, 3)
    accel_g: np.ndarray                           # (N, 3)
    mag_us: np.ndarray                            # (M,) int64
    mag_values: np.ndarray                        # (M, 3) in mag_unit_tesla units
    mag_unit_tesla: Optional[float] = None        # T per unit; None = a.u. (caller's scale)
    ahrs_us: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    ahrs_q: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))  # device quaternions
    notifications: List[Tuple[int, str]] = field(default_factory=list)
    errors: List[Tuple[int, str]] = field(default_factory=list)
    commands: List[dict] = field(default_factory=list)     # {key: value} as received
    axes_convention: Optional[str] = None          # from an ahrs_axes_convention setting
    device: Dict[str, str] = field(default_factory=dict)   # ping answer: name, serial, interface
    skipped: Dict[str, int] = field(default_factory=dict)  # rows/messages dropped, by reason
    decoder: Optional[dict] = None                 # Ximu3Stats.as_dict() for a .ximu3 file


# ------------------------------------------------------------------ commands
def _apply_command(rec: Ximu3Recording, key: str, value) -> None:
    key = normalise_key(key)
    if key == AXES_SETTING_KEY:
        convention = axes_convention_of(value)
        if convention is not None:
            rec.axes_convention = convention
    elif key == 'ping' and isinstance(value, dict):
        for k in ('name', 'sn', 'interface', 'serial_number'):
            if k in value and isinstance(value[k], (str, int)):
                rec.device['serial' if k in ('sn', 'serial_number') else k] = str(value[k])
    elif key in ('serialnumber', 'devicename') and isinstance(value, str):
        rec.device['serial' if key == 'serialnumber' else 'name'] = value


# ------------------------------------------------------------------ .ximu3 files
def is_ximu3_file(path: str) -> bool:
    return str(path).lower().endswith(EXTENSION)


def records_to_recording(records: Iterable, path: str, fmt: str) -> Ximu3Recording:
    """Decoded messages (Ximu3Message / Ximu3Command, stream order) -> a recording."""
    inertial: List[tuple] = []
    mag: List[tuple] = []
    ahrs: List[tuple] = []
    rec = Ximu3Recording(path, fmt, np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)),
                         np.zeros(0, np.int64), np.zeros((0, 3)))
    skipped: Dict[str, int] = {}
    for r in records:
        if isinstance(r, Ximu3Command):
            rec.commands.append({r.raw_key: r.value})
            _apply_command(rec, r.key, r.value)
            continue
        kind = r.kind
        if kind == 'inertial':
            if all(math.isfinite(v) for v in r.values):
                inertial.append((r.timestamp_us,) + tuple(r.values))
            else:
                skipped['inertial_not_finite'] = skipped.get('inertial_not_finite', 0) + 1
        elif kind == 'magnetometer':
            if all(math.isfinite(v) for v in r.values):
                mag.append((r.timestamp_us,) + tuple(r.values))
            else:
                skipped['magnetometer_not_finite'] = skipped.get('magnetometer_not_finite', 0) + 1
        elif kind in AHRS_KINDS:
            q = device_quaternion(r)
            if q is not None:
                ahrs.append((r.timestamp_us,) + q)
            else:       # not finite, or all zero: no orientation (counted, as the driver does)
                skipped['orientation_invalid'] = skipped.get('orientation_invalid', 0) + 1
        elif kind == 'notification':
            rec.notifications.append((r.timestamp_us, r.text or ''))
        elif kind == 'error':
            rec.errors.append((r.timestamp_us, r.text or ''))
    if inertial:
        a = np.array(inertial, dtype=np.float64)
        rec.inertial_us = a[:, 0].astype(np.int64)
        rec.gyro_dps, rec.accel_g = a[:, 1:4], a[:, 4:7]
    if mag:
        a = np.array(mag, dtype=np.float64)
        rec.mag_us, rec.mag_values = a[:, 0].astype(np.int64), a[:, 1:4]
    if ahrs:
        a = np.array(ahrs, dtype=np.float64)
        rec.ahrs_us, rec.ahrs_q = a[:, 0].astype(np.int64), a[:, 1:5]
    rec.skipped.update(skipped)
    return rec


def read_ximu3_file(path: str) -> Ximu3Recording:
    """Decode a `.ximu3` logger file (or any capture of the x-IMU3 byte stream)."""
    if os.path.isdir(path):
        raise InputError(f'{path}: is a directory, not an x-IMU3 .ximu3 file')
    data = read_input_file(path)
    if not data:
        raise InputError(f'{path}: empty file')
    rec, stats = decode_recording(data, path)
    check_is_ximu3_stream(path, stats)
    rec.decoder = stats.as_dict()
    return rec


# binary messages read in bulk (numpy) when they hold no escape sequence: id -> (kind, floats)
_BULK = {0x80 + ord('I'): ('inertial', 6), 0x80 + ord('M'): ('magnetometer', 3),
         0x80 + ord('Q'): ('quaternion', 4)}


def decode_recording(data: bytes, path: str = '', fmt: str = 'ximu3_file',
                     chunk_bytes: int = 1 << 20):
    """(Ximu3Recording, Ximu3Stats) of a whole byte stream: the same result as feeding it to
    Ximu3Decoder and records_to_recording, with the common binary messages (inertial,
    magnetometer, quaternion without an escape sequence) decoded by numpy in bulk, about
    chunk_bytes at a time (and empty messages only counted)."""
    arr = np.frombuffer(data, dtype=np.uint8)
    decoder = Ximu3Decoder()
    rest = []                                   # (message index, record) of the others
    parts = {kind: [] for kind, _ in _BULK.values()}
    bulk_accepted = {kind: [0, 0] for kind, _ in _BULK.values()}   # messages, bytes
    empty = 0
    first_index = 0                             # of the chunk's first message in the stream
    for a, b in _chunks_after_lf(arr, chunk_bytes):
        chunk = arr[a:b]
        lf = np.flatnonzero(chunk == 0x0A)
        starts = np.concatenate(([0], lf[:-1] + 1)).astype(np.int64) if len(lf) else \
            np.zeros(0, np.int64)
        lengths = lf - starts
        esc = np.concatenate(([0], np.cumsum(chunk == 0xDB, dtype=np.int64)))
        clean = (esc[lf] - esc[starts]) == 0
        last = max(len(chunk) - 1, 0)
        first = np.where(lengths > 0, chunk[np.minimum(starts, last)], 0)
        taken = (lengths == 0) | ((lengths == 1) & (first == 0x0D))     # empty: counted below
        empty += int(taken.sum())
        # the timestamp's top byte (offset 8): from 0x80 on the decoder rejects it (2^63 us on)
        top = np.where(lengths >= 9, chunk[np.minimum(starts + 8, last)], 0xFF)
        for ident, (kind, count) in _BULK.items():
            mask = clean & (first == ident) & (lengths == 9 + 4 * count) & (top < 0x80)
            taken |= mask
            where = np.flatnonzero(mask)
            rows = chunk[starts[where][:, None] + np.arange(1, 9 + 4 * count)]
            stamps = rows[:, :8].copy().view('<u8').ravel().astype(np.int64)
            values = rows[:, 8:].copy().view('<f4').reshape(len(where), count).astype(np.float64)
            parts[kind].append((where + first_index, stamps, values))
            bulk_accepted[kind][0] += len(where)
            bulk_accepted[kind][1] += int(lengths[where].sum()) + len(where)
        for i in np.flatnonzero(~taken):
            for r in decoder.feed(data[a + starts[i]:a + lf[i] + 1]):
                rest.append((first_index + int(i), r))
        if b == len(arr):
            tail = data[a + int(lf[-1]) + 1:b] if len(lf) else data[a:b]
            if tail:
                decoder.feed(tail)
        first_index += len(lf)
    decoder.finish()
    stats = decoder.stats
    if empty:
        stats.rejected[EMPTY] += empty
    bulk_of = {}
    for kind, chunks in parts.items():
        bulk_of[kind] = tuple(np.concatenate([c[k] for c in chunks]) for k in range(3))
        if bulk_accepted[kind][0]:
            stats.accepted[kind] += bulk_accepted[kind][0]
            stats.bytes_accepted += bulk_accepted[kind][1]
    stats.bytes_in = len(data)

    rec = records_to_recording([r for _, r in rest], path, fmt)
    # merge the bulk messages with the others of their kind, in stream order
    for kind in ('inertial', 'magnetometer'):
        where, stamps, values = bulk_of[kind]
        finite = np.isfinite(values).all(axis=1)
        if not finite.all():
            key = f'{kind}_not_finite'
            rec.skipped[key] = rec.skipped.get(key, 0) + int((~finite).sum())
        slow = [i for i, r in rest if not isinstance(r, Ximu3Command) and r.kind == kind
                and all(math.isfinite(v) for v in r.values)]
        order = np.argsort(np.concatenate((where[finite], np.asarray(slow, dtype=np.int64))),
                           kind='stable')
        if kind == 'inertial':
            merged = np.vstack((values[finite], np.hstack((rec.gyro_dps, rec.accel_g))))[order]
            rec.inertial_us = np.concatenate((stamps[finite], rec.inertial_us))[order]
            rec.gyro_dps, rec.accel_g = merged[:, 0:3], merged[:, 3:6]
        else:
            rec.mag_values = np.vstack((values[finite], rec.mag_values))[order]
            rec.mag_us = np.concatenate((stamps[finite], rec.mag_us))[order]
    where, stamps, values = bulk_of['quaternion']
    q0, q1, q2, q3 = values.T
    norm = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    ok = np.isfinite(norm) & (norm > 1e-6)
    if not ok.all():
        rec.skipped['orientation_invalid'] = (rec.skipped.get('orientation_invalid', 0)
                                              + int((~ok).sum()))
    slow = [i for i, r in rest if not isinstance(r, Ximu3Command) and r.kind in AHRS_KINDS
            and device_quaternion(r) is not None]
    order = np.argsort(np.concatenate((where[ok], np.asarray(slow, dtype=np.int64))),
                       kind='stable')
    rec.ahrs_q = np.vstack((values[ok] / norm[ok, None], rec.ahrs_q))[order]
    rec.ahrs_us = np.concatenate((stamps[ok], rec.ahrs_us))[order]
    return rec, stats


def _chunks_after_lf(arr: np.ndarray, size: int = 1 << 20):
    """(start, end) of pieces of about `size` bytes, each ending right after an LF (the last at
    the end of the data): the bulk decoding's arrays stay a piece's size (a file of LFs only
    was 10 arrays of 8 bytes per byte of the file: 1.1 GB for 20 MB)."""
    from imu_position.protocol.bulk import find_from
    start = 0
    while len(arr) - start > size:
        end = find_from(arr, start + size, lambda window: window == 0x0A)
        if end < 0:
            break
        yield start, end + 1
        start = end + 1
    yield start, len(arr)


def check_is_ximu3_stream(path: str, stats) -> None:
    if stats.messages == 0:
        raise InputError(f'{path}: not an x-IMU3 log (no valid message in {stats.bytes_in} '
                         'bytes)')
    if stats.bytes_rejected > stats.bytes_accepted:
        raise InputError(f'{path}: not an x-IMU3 log ({stats.bytes_rejected} of '
                         f'{stats.bytes_in} bytes are in invalid messages)')


# ------------------------------------------------------------------ CSV folders
def _find_file(folder: str, name: str) -> Optional[str]:
    wanted = name.lower()
    try:
        for entry in os.listdir(folder):
            if entry.lower() == wanted and os.path.isfile(os.path.join(folder, entry)):
                return os.path.join(folder, entry)
    except OSError:
        return None
    return None


def is_ximu3_csv_folder(path: str) -> bool:
    return device_folder(path) is not None


def device_folder(path: str) -> Optional[str]:
    """The device folder of an export: `path` itself when it holds Inertial.csv, or its
    only subfolder that does. None when neither."""
    if not os.path.isdir(path):
        return None
    if _find_file(path, INERTIAL_CSV):
        return path
    try:
        subs = sorted(os.path.join(path, e) for e in os.listdir(path)
                      if os.path.isdir(os.path.join(path, e)))
    except OSError:
        return None
    devices = [s for s in subs if _find_file(s, INERTIAL_CSV)]
    if len(devices) == 1:
        return devices[0]
    if len(devices) > 1:
        raise InputError(f'{path}: an export of {len(devices)} devices (' + ', '.join(
            os.path.basename(d) for d in devices) + '); pass one device folder')
    return None


def _read_lines(path: str) -> Tuple[List[str], int]:
    """The lines of a text file and the number of a cut last line that was dropped (0: none)."""
    raw = read_input_file(path)
    text = raw.decode('utf-8', errors='replace')
    if text.startswith('\ufeff'):
        text = text[1:]
    lines = text.splitlines()
    cut = 0
    if lines and len(lines) > 1 and not text.endswith(('\n', '\r')):
        cut = len(lines)
        lines = lines[:-1]
    return lines, cut


def _header(path: str, lines: List[str]) -> List[str]:
    if not lines or not lines[0].strip():
        raise InputError(f'{path}: empty file, not an x-IMU3 CSV export')
    header = [' '.join(c.strip().strip('"').lower().split()) for c in lines[0].split(',')]
    if 'timestamp' not in header[0]:
        raise InputError(f'{path}: line 1: first column is {header[0]!r}, expected '
                         '"Timestamp (us)"')
    return header


def _numeric_table(path: str, columns: int, skipped: Dict[str, int]) -> Tuple[np.ndarray, np.ndarray, List[str]]:
    """(timestamps int64, values (n, columns-1), header) of a numeric x-IMU3 CSV file.
    Malformed rows are skipped and counted; more bad rows than good ones is an error."""
    lines, cut = _read_lines(path)
    header = _header(path, lines)
    if len(header) == columns + 1 and header[-1] == '':
        # a trailing comma on every line (some spreadsheet tools write one)
        header = header[:-1]
        lines = [ln.rstrip().rstrip(',') for ln in lines]
    if len(header) != columns:
        raise InputError(f'{path}: line 1: {len(header)} columns, expected {columns}')
    body = [ln for ln in lines[1:] if ln.strip()]
    name = os.path.basename(path)
    if cut:
        skipped[f'{name}: cut last line'] = 1
        LOG.warning(f'{path}: the file ends in the middle of line {cut}: that row is ignored')
    values = None
    if body:
        try:                                     # fast path: every row well-formed
            values = np.loadtxt(body, delimiter=',', dtype=np.float64, ndmin=2)
            if values.shape[1] != columns or not np.isfinite(values).all():
                values = None
        except ValueError:
            values = None
    if values is None:
        rows, bad, first_bad = [], 0, None
        for line_no, line in enumerate(lines[1:], start=2):
            if not line.strip():
                continue
            cells = line.split(',')
            try:
                if len(cells) != columns:
                    raise ValueError
                row = [float(c) for c in cells]
                if not all(math.isfinite(v) for v in row):
                    raise ValueError
            except ValueError:
                bad += 1
                first_bad = first_bad or line_no
                continue
            rows.append(row)
        if bad:
            skipped[f'{name}: malformed rows'] = bad
            LOG.warning(f'{path}: {bad} malformed row(s) skipped (first: line {first_bad})')
        if bad > len(rows):
            raise InputError(f'{path}: {bad} of {bad + len(rows)} rows are malformed '
                             f'(first: line {first_bad}); not an x-IMU3 CSV export')
        values = np.asarray(rows, dtype=np.float64).reshape(len(rows), columns)
    stamps = values[:, 0]
    ok = stamps == np.floor(stamps)
    if not ok.all():
        skipped[f'{name}: non-integer timestamps'] = int((~ok).sum())
        values, stamps = values[ok], stamps[ok]
    inside = (stamps >= 0) & (stamps < float(MAX_TIMESTAMP_US))   # int64 microseconds
    if not inside.all():
        skipped[f'{name}: timestamps out of range'] = int((~inside).sum())
        LOG.warning(f'{path}: {int((~inside).sum())} row(s) with a timestamp outside 0 to '
                    '2^63 us skipped')
        values = values[inside]
    return values[:, 0].astype(np.int64), values[:, 1:], header


def _check_words(path: str, header: List[str], groups) -> None:
    for cols, words, what in groups:
        for c in cols:
            if not any(w in header[c] for w in words):
                raise InputError(f'{path}: line 1: column {c + 1} {header[c]!r} is not '
                                 f'a {what} column')


def _unit_factor(path: str, cells: List[str], units) -> float:
    factors = set()
    for c in cells:
        for unit, factor in units:
            if unit in c:
                factors.add(factor)
                break
        else:
            factors.add(None if units is _MAG_UNITS else units[0][1])
    if len(factors) != 1:
        raise InputError(f'{path}: line 1: mixed units in {cells}')
    return factors.pop()


def _text_rows(path: str) -> List[Tuple[int, str]]:
    lines, _ = _read_lines(path)
    _header(path, lines)
    out = []
    for line in lines[1:]:
        stamp, sep, text = line.partition(',')
        try:
            us = int(float(stamp))
        except (ValueError, OverflowError):           # 'inf' too
            continue
        if not 0 <= us <= MAX_TIMESTAMP_US:
            continue
        text = text.strip()
        if len(text) >= 2 and text[0] == text[-1] == '"':
            text = text[1:-1].replace('""', '"')
        out.append((us, text))
    return out


def read_ximu3_csv_folder(path: str) -> Ximu3Recording:
    folder = device_folder(path)
    if folder is None:
        raise InputError(f'{path}: not an x-IMU3 CSV export folder (no {INERTIAL_CSV})')
    skipped: Dict[str, int] = {}
    inertial_path = _find_file(folder, INERTIAL_CSV)
    us, values, header = _numeric_table(inertial_path, 7, skipped)
    _check_words(inertial_path, header, (((1, 2, 3), ('gyr',), 'gyroscope'),
                                         ((4, 5, 6), ('acc',), 'accelerometer')))
    gyro_factor = _unit_factor(inertial_path, header[1:4],
                               (('(deg/s)', 1.0), ('(°/s)', 1.0), ('(rad/s)', 180.0 / math.pi)))
    accel_factor = _unit_factor(inertial_path, header[4:7],
                                (('(g)', 1.0), ('(m/s^2)', 1.0 / 9.80665),
                                 ('(m/s²)', 1.0 / 9.80665)))
    if len(us) == 0:
        raise InputError(f'{inertial_path}: header only, no data rows')
    rec = Ximu3Recording(folder, 'ximu3_csv', us, values[:, 0:3] * gyro_factor
                         if gyro_factor != 1.0 else values[:, 0:3],
                         values[:, 3:6] * accel_factor if accel_factor != 1.0
                         else values[:, 3:6], np.zeros(0, np.int64), np.zeros((0, 3)))
    mag_path = _find_file(folder, MAGNETOMETER_CSV)
    if mag_path:
        m_us, m_values, m_header = _numeric_table(mag_path, 4, skipped)
        rec.mag_us, rec.mag_values = m_us, m_values
        rec.mag_unit_tesla = _unit_factor(mag_path, m_header[1:4], _MAG_UNITS)
    for name in AHRS_CSVS:
        p = _find_file(folder, name)
        if not p:
            continue
        width = {'RotationMatrix.csv': 10, 'EulerAngles.csv': 4}.get(name, 8)
        if name == 'Quaternion.csv':
            width = 5
        a_us, a_values, _ = _numeric_table(p, width, skipped)
        kind = _AHRS_KIND_OF_CSV[name]
        qs = []
        keep = []
        for i, v in enumerate(a_values):
            q = device_quaternion(Ximu3Message(kind, int(a_us[i]), tuple(v)))
            if q is not None:
                qs.append(q)
                keep.append(i)
        rec.ahrs_us = a_us[keep]
        rec.ahrs_q = np.asarray(qs, dtype=np.float64).reshape(len(qs), 4)
        rec.device['ahrs_file'] = name
        break
    for name, target in (('Notification.csv', rec.notifications), ('Error.csv', rec.errors)):
        p = _find_file(folder, name)
        if p:
            target.extend(_text_rows(p))
    command_path = _find_file(folder, 'Command.json')
    if command_path:
        try:
            commands = json.loads(read_input_file(command_path, MAX_COMMAND_FILE_BYTES,
                                                  'Command.json').decode('utf-8', 'replace'))
        except (InputError, ValueError, RecursionError) as exc:   # [[[[...: too deep
            skipped['Command.json: unreadable'] = 1
            LOG.warning(f'{command_path}: ignored ({exc})')
            commands = []
        for c in commands if isinstance(commands, list) else []:
            if isinstance(c, dict):
                rec.commands.append(c)
                for k, v in c.items():
                    _apply_command(rec, str(k), v)
    rec.skipped = skipped
    return rec


# ------------------------------------------------------------------ writer
def _format_row(timestamp_us: int, values) -> str:
    return str(int(timestamp_us)) + ''.join(f',{v:.6f}' for v in values)


def write_ximu3_csv_folder(records: Iterable, folder: str, newline: str = '\n') -> Dict[str, int]:
    """Decoded messages -> x-io's export layout in `folder` (created): one CSV per message
    kind present, with the header lines of spec B8, timestamps as integers, numbers with 6
    decimals, and Command.json with the command messages. Returns {path: rows}."""
    os.makedirs(folder, exist_ok=True)
    files = {}
    counts: Dict[str, int] = {}
    commands = []
    try:
        for r in records:
            if isinstance(r, Ximu3Command):
                commands.append({r.raw_key: r.value})
                continue
            name = CSV_OF_KIND.get(r.kind)
            if name is None:
                continue
            f = files.get(name)
            if f is None:
                f = files[name] = open(os.path.join(folder, name), 'w', encoding='utf-8',
                                       newline='')
                f.write(HEADERS[name] + newline)
                counts[name] = 0
            if r.kind in TEXT_KINDS:
                f.write(f'{int(r.timestamp_us)},{r.text or ""}{newline}')
            else:
                f.write(_format_row(r.timestamp_us, r.values) + newline)
            counts[name] += 1
    finally:
        for f in files.values():
            f.close()
    out = {os.path.join(folder, n): counts[n] for n in HEADERS if n in counts}
    if commands:
        p = os.path.join(folder, 'Command.json')
        with open(p, 'w', encoding='utf-8') as f:
            json.dump(commands, f, indent=2)
        out[p] = len(commands)
    return out
