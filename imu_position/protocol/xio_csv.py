"""x-io's CSV export format for the original x-IMU (spec A12): writers and readers.

Writers reproduce x-io's converter: file `<base>_<Suffix>.csv` per packet kind, its exact
header line, the running packet number in the first column, and non-integers printed as
single-precision values with 7 significant digits (`format_number`).

Readers accept `*_CalInertialAndMag.csv` (and the older `_CalInertialMagnetic.csv`),
LF or CRLF line endings, header names matched case-insensitively, and `*_Quaternion.csv`.
Malformed files are an error, not a skipped row: the row index is the sample clock of a
CSV log (no time column), so dropping a row would silently shift every later sample in
time. The InputError names the file, the line and the column. Blank lines are ignored.
The one exception is a value beyond the format's range (a corrupt cell): that row is left
out, counted and logged once, as the .BIN decoder drops a corrupt packet, and the rows
after it keep their times; a file where most rows are so is refused (TableReader).
"""
from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from decimal import ROUND_HALF_UP, Context, Decimal
from typing import Callable, Dict, Iterable, List, Optional, Sequence, TextIO, Tuple

import numpy as np

from imu_position.errors import InputError
from imu_position.protocol.packets import (
    CalADXL345Packet, CalAnalogueInputPacket, CalBatteryThermPacket, CommandPacket,
    DateTimePacket, DigitalIOPacket, ErrorPacket, InertialMagPacket, Packet, PWMPacket,
    Q_ACCEL, Q_GYRO, Q_MAG, QuaternionPacket, RawADXL345Packet, RawAnalogueInputPacket,
    RawBatteryThermPacket, RegisterPacket)

LOG = logging.getLogger('imu_position.io')

# ------------------------------------------------------------------ number format
_CONTEXT = Context(prec=7, rounding=ROUND_HALF_UP)      # ROUND_HALF_UP = ties away from zero
_FORMAT_CACHE: Dict[float, str] = {}


def format_number(value: float) -> str:
    """A number as x-io prints it: the single-precision value, 7 significant digits, ties
    away from zero, trailing zeros trimmed; E-notation (`3.051758E-05`) only when the decimal
    exponent is below -4 or above 6. NaN -> `NaN`, zero (also -0) -> `0`."""
    v = float(np.float32(value))
    cached = _FORMAT_CACHE.get(v)
    if cached is not None:
        return cached
    if math.isnan(v):
        text = 'NaN'
    elif math.isinf(v):
        text = 'Infinity' if v > 0 else '-Infinity'
    elif v == 0.0:
        text = '0'
    else:
        text = _format_nonzero(v)
    if len(_FORMAT_CACHE) < 1_000_000:
        _FORMAT_CACHE[v] = text
    return text


def _format_nonzero(v: float) -> str:
    sign, digits, exp = _CONTEXT.plus(Decimal(v)).as_tuple()
    digits = list(digits)
    while len(digits) > 1 and digits[-1] == 0:      # trim trailing zeros
        digits.pop()
        exp += 1
    exponent = exp + len(digits) - 1                # decimal exponent of the first digit
    text_digits = ''.join(map(str, digits))
    if exponent < -4 or exponent > 6:
        mantissa = text_digits[0] + ('.' + text_digits[1:] if len(text_digits) > 1 else '')
        body = f'{mantissa}E{"-" if exponent < 0 else "+"}{abs(exponent):02d}'
    elif exponent < 0:
        body = '0.' + '0' * (-exponent - 1) + text_digits
    elif len(text_digits) <= exponent + 1:
        body = text_digits + '0' * (exponent + 1 - len(text_digits))
    else:
        body = text_digits[:exponent + 1] + '.' + text_digits[exponent + 1:]
    return ('-' if sign else '') + body


# ------------------------------------------------------------------ orientation (A10)
def normalised_quaternion_f32(raw: Sequence[int]) -> Tuple[np.float32, ...]:
    """The packet quaternion normalised in single precision, as x-io's software prints it."""
    q = [np.float32(v) / np.float32(32768.0) for v in raw]
    norm = np.sqrt(np.float32(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]))
    if norm == 0:
        return tuple(np.float32('nan') for _ in q)
    return tuple(np.float32(v / norm) for v in q)


def rotation_matrix_f32(q) -> Tuple[float, ...]:
    """Row-major R11..R33 of A10 from the normalised quaternion (x-io's formulas)."""
    q0, q1, q2, q3 = (float(v) for v in q)
    return (2 * q0 * q0 - 1 + 2 * q1 * q1, 2 * (q1 * q2 + q0 * q3), 2 * (q1 * q3 - q0 * q2),
            2 * (q1 * q2 - q0 * q3), 2 * q0 * q0 - 1 + 2 * q2 * q2, 2 * (q2 * q3 + q0 * q1),
            2 * (q1 * q3 + q0 * q2), 2 * (q2 * q3 - q0 * q1), 2 * q0 * q0 - 1 + 2 * q3 * q3)


def euler_angles_deg(q) -> Tuple[float, float, float]:
    """Roll, pitch, yaw in degrees per A10 (pitch as x-io evaluates it, via atan)."""
    q0, q1, q2, q3 = (float(v) for v in q)
    roll = math.atan2(2 * (q2 * q3 - q0 * q1), 2 * q0 * q0 - 1 + 2 * q3 * q3)
    s = 2 * (q1 * q3 + q0 * q2)
    s = max(-1.0, min(1.0, s))
    pitch = -math.atan(s / math.sqrt(1 - s * s)) if abs(s) < 1 else -math.copysign(math.pi / 2, s)
    yaw = math.atan2(2 * (q1 * q2 - q0 * q3), 2 * q0 * q0 - 1 + 2 * q1 * q1)
    return math.degrees(roll), math.degrees(pitch), math.degrees(yaw)


# ------------------------------------------------------------------ writers
_AX = [f'AX{i}' for i in range(8)]
_ADXL_G = ('ADXL345 A X (g), ADXL345 A Y (g), ADXL345 A Z (g),ADXL345 B X (g), ADXL345 B Y (g), '
           'ADXL345 B Z (g),ADXL345 C X (g), ADXL345 C Y (g), ADXL345 C Z (g),ADXL345 D X (g), '
           'ADXL345 D Y (g), ADXL345 D Z (g)')

# suffix -> header line (A12, exact text)
HEADERS: Dict[str, str] = {
    'Errors': 'Packet number,Error code,Error message',
    'Commands': 'Packet number,Command code,Command message',
    'Registers': 'Packet number,Address,Value,Fixed-point value,Name',
    'DateTime': 'Packet number,Year,Month,Day,Hours,Minutes,Seconds',
    'RawBattAndTherm': 'Packet number,Battery voltage (lsb),Thermometer (lsb)',
    'CalBattAndTherm': 'Packet number,Battery voltage (V),Thermometer (degrees C)',
    'RawInertialAndMag': ('Packet number,Gyroscope X (lsb),Gyroscope Y (lsb),Gyroscope Z (lsb),'
                          'Accelerometer X (lsb),Accelerometer Y (lsb),Accelerometer Z (lsb),'
                          'Magnetometer X (lsb),Magnetometer Y (lsb),Magnetometer Z (lsb)'),
    'CalInertialAndMag': ('Packet number,Gyroscope X (deg/s),Gyroscope Y (deg/s),'
                          'Gyroscope Z (deg/s),Accelerometer X (g),Accelerometer Y (g),'
                          'Accelerometer Z (g),Magnetometer X (G),Magnetometer Y (G),'
                          'Magnetometer Z (G)'),
    'Quaternion': 'Packet number,Element 1, Element 2, Element 3, Element 4',
    'RotationMatrix': ('Packet number,Element 11, Element 12, Element 13, Element 21, '
                       'Element 22, Element 23, Element 31, Element 32, Element 33'),
    'EulerAngles': ('Packet number,Roll | Phi | X (degrees), Pitch | Theta | Y (degrees), '
                    'Yaw | Psi | Z (degrees)'),
    'DigitalIO': ('Packet number,' + ', '.join(f'{a} direction' for a in _AX) + ', '
                  + ', '.join(f'{a} state' for a in _AX) + ','),
    'RawAnalogueInput': 'Packet number,' + ','.join(f'{a} (lsb)' for a in _AX),
    'CalAnalogueInput': 'Packet number,' + ','.join(f'{a} (V)' for a in _AX),
    'PWMoutput': 'Packet number,AX0,AX2,AX4,AX6',
    'RawADXL345bus': 'Packet number,' + _ADXL_G.replace('(g)', '(lsb)'),
    'CalADXL345bus': 'Packet number,' + _ADXL_G,
}

# Order in which the decode command writes files (and lists them)
SUFFIX_ORDER = tuple(HEADERS)


def _ints(values) -> str:
    return ','.join(str(int(v)) for v in values)


def _nums(values) -> str:
    return ','.join(format_number(v) for v in values)


def csv_rows(record: Packet) -> List[Tuple[str, str]]:
    """(suffix, row text without line ending) for one record; a quaternion gives three."""
    n = record.number
    if isinstance(record, InertialMagPacket):
        if record.calibrated:
            r = record.raw
            return [('CalInertialAndMag', f'{n},' + _nums((r[0] / 16, r[1] / 16, r[2] / 16)) + ','
                     + _nums([v / 2048 for v in r[3:9]]))]
        return [('RawInertialAndMag', f'{n},' + _ints(record.raw))]
    if isinstance(record, QuaternionPacket):
        q = normalised_quaternion_f32(record.raw)
        return [('Quaternion', f'{n},' + _nums(q)),
                ('RotationMatrix', f'{n},' + _nums(rotation_matrix_f32(q))),
                ('EulerAngles', f'{n},' + _nums(euler_angles_deg(q)))]
    if isinstance(record, CalBatteryThermPacket):
        return [('CalBattAndTherm', f'{n},{format_number(record.voltage)},'
                 f'{format_number(record.temperature)}')]
    if isinstance(record, DateTimePacket):
        return [('DateTime', f'{n},{record.year},{record.month},{record.day},{record.hours},'
                 f'{record.minutes},{record.seconds}')]
    if isinstance(record, ErrorPacket):
        return [('Errors', f'{n},{record.code},{record.message}')]
    if isinstance(record, CommandPacket):
        return [('Commands', f'{n},{record.code},{record.message}')]
    if isinstance(record, RegisterPacket):
        fixed = record.fixed_point_value
        return [('Registers', f'{n},{record.address},{record.value},'
                 f'{"NaN" if fixed is None else format_number(fixed)},{record.name}')]
    if isinstance(record, RawBatteryThermPacket):
        return [('RawBattAndTherm', f'{n},{record.battery_raw},{record.thermometer_raw}')]
    if isinstance(record, DigitalIOPacket):
        return [('DigitalIO', f'{n},' + _ints(record.direction_bits + record.state_bits) + ',')]
    if isinstance(record, RawAnalogueInputPacket):
        return [('RawAnalogueInput', f'{n},' + _ints(record.raw))]
    if isinstance(record, CalAnalogueInputPacket):
        return [('CalAnalogueInput', f'{n},' + _nums(record.voltages))]
    if isinstance(record, PWMPacket):
        return [('PWMoutput', f'{n},' + _ints(record.duty))]
    if isinstance(record, RawADXL345Packet):
        return [('RawADXL345bus', f'{n},' + _ints(record.raw))]
    if isinstance(record, CalADXL345Packet):
        return [('CalADXL345bus', f'{n},' + _nums(record.accel_device))]
    raise TypeError(f'no CSV export for {type(record).__name__}')


def csv_path(base: str, suffix: str) -> str:
    return f'{base}_{suffix}.csv'


def write_csv_files(records: Iterable[Packet], base: str, newline: str = '\n',
                    opener: Optional[Callable[[str], TextIO]] = None) -> Dict[str, int]:
    """Write one x-io CSV per packet kind present, `<base>_<Suffix>.csv`.

    Returns {path: data rows}. Files are opened lazily: a kind that never occurs gets no file.
    `opener(path)` gives a text file opened with newline='' (e.g. an atomic output, which
    the caller then commits or discards); without it the files are opened, and closed, here.
    """
    files: Dict[str, TextIO] = {}
    counts: Dict[str, int] = {}
    try:
        for record in records:
            for suffix, row in csv_rows(record):
                f = files.get(suffix)
                if f is None:
                    path = csv_path(base, suffix)
                    f = files[suffix] = (opener(path) if opener is not None else
                                         open(path, 'w', encoding='ascii', newline=''))
                    f.write(HEADERS[suffix] + newline)
                    counts[suffix] = 0
                f.write(row + newline)
                counts[suffix] += 1
    finally:
        if opener is None:
            for f in files.values():
                f.close()
    return {csv_path(base, s): counts[s] for s in SUFFIX_ORDER if s in counts}


# ------------------------------------------------------------------ readers
INERTIAL_SUFFIXES = ('_CalInertialAndMag.csv', '_CalInertialMagnetic.csv')
QUATERNION_SUFFIX = '_Quaternion.csv'


@dataclass
class InertialCsv:
    """A CalInertialAndMag export in the device's units (deg/s, g, gauss)."""

    path: str
    packet_number: np.ndarray        # (N,) int64
    gyro_dps: np.ndarray             # (N, 3)
    accel_g: np.ndarray              # (N, 3)
    mag_gauss: np.ndarray            # (N, 3)
    cut_line: int = 0                # the partial last line that was dropped, 0 if none
    rejected: int = 0                # rows with a value beyond the format's range (NaN rows)
    rejected_summary: str = ''       # TableReader.summary()


@dataclass
class QuaternionCsv:
    path: str
    packet_number: np.ndarray        # (N,) int64
    quaternion: np.ndarray           # (N, 4) normalised device quaternion, element 1 scalar


MAX_PACKET_NUMBER = 2 ** 63 - 1
# The x-IMU's calibrated values are signed 16-bit fixed point (packets.Q_*): gyroscope
# 1/16 deg/s, accelerometer and magnetometer 1/2048 g and G; nothing in the format goes beyond.
INERTIAL_LIMITS = (((32768 >> Q_GYRO), 'gyroscope, deg/s'),) * 3 \
    + ((32768 / (1 << Q_ACCEL), 'accelerometer, g'),) * 3 \
    + ((32768 / (1 << Q_MAG), 'magnetometer, G'),) * 3
# a normalised quaternion, printed in single precision
QUATERNION_LIMITS = ((1.001, 'normalised quaternion element'),) * 4


def _cell(cell: str, limit: int = 40) -> str:
    text = cell.strip()
    return repr(text if len(text) <= limit else text[:limit] + '...')


def _norm_header(cell: str) -> str:
    return ' '.join(cell.strip().lower().split())


class TableReader:
    """A CSV of packet numbers and `columns - 1` float values, read and strictly checked one
    block of rows at a time (memory stays that of one block however long the file):

        reader = TableReader(path, 10, check_header, limits)
        for numbers, values, rows in reader.blocks():   # (n,) int64, (n, columns - 1), (n,)
            ...
        reader.finish()        # InputError when no row, or most rows, could be used

    Packet numbers are counters from 0 that fit the int64 they are kept in. `limits`, per
    value column, is (largest magnitude, what it is). A row with a value beyond what the
    format can carry is left out, as the .BIN decoder drops a corrupt packet: it is counted
    (`rejected`), the first one is logged with its line and column (`first_rejected`), and
    a file where most rows are so is refused. `rows` gives each kept row's index among the
    data rows, the sample clock of a CSV log, so that no later sample shifts in time. Any
    other malformed row refuses the file, with its line.

    A file that does not end with a line break was cut short (a copy or logger that
    stopped mid-row): its last line may be partial even if it parses (a number cut to
    fewer digits), so it is dropped and reported (`cut_line`), and every complete row is
    kept."""

    def __init__(self, path: str, columns: int, check_header,
                 limits: Optional[Sequence[Tuple[float, str]]] = None):
        self.path = path
        self.columns = columns
        self.check_header = check_header
        self.limits = limits
        self.rows = 0                   # data rows read, rejected ones included
        self.rejected = 0
        self.first_rejected = ''        # 'line L, column C: ...' of the first rejected row
        self.cut_line = 0

    def _lines(self):
        """(line number, text) of every line, as str.splitlines of the whole file numbers
        them; the cut last line (no line break at the end of the file) is left out."""
        path = self.path
        try:
            f = open(path, 'rb')
        except FileNotFoundError:
            raise InputError(f'{path}: no such file') from None
        except IsADirectoryError:
            raise InputError(f'{path}: is a directory, not a CSV file') from None
        line_no = 0
        offset = 0
        pending = None                  # the last line, held until the next one shows it ends
        with f:
            for raw in f:
                try:
                    text = raw.decode('ascii')
                except UnicodeDecodeError as exc:
                    raise InputError(f'{path}: not a text CSV file (byte {offset + exc.start} '
                                     'is not ASCII)') from None
                offset += len(raw)
                for part in text.splitlines(True):
                    if pending is not None:
                        yield pending
                    line_no += 1
                    pending = (line_no, part)
        if pending is None:
            raise InputError(f'{path}: empty file, not an x-io CSV export')
        number, text = pending
        if not text.endswith(('\n', '\r')) and number > 1:
            self.cut_line = number
            return
        yield pending

    def blocks(self, block_rows: int = 16_384):
        path, columns, limits = self.path, self.columns, self.limits
        lines = self._lines()
        header_seen = False
        blank_header = False
        numbers: List[int] = []
        values: List[List[float]] = []
        indices: List[int] = []
        for line_no, line in lines:
            line = line.rstrip('\r\n')
            if not header_seen:
                if line_no == 1 and not line.strip():
                    blank_header = True         # an error unless nothing but blanks follows
                    continue
                header_seen = True
                if blank_header:
                    line = ''
                elif line.startswith('\ufeff'):
                    line = line[1:]
                problem = self.check_header([_norm_header(c) for c in line.split(',')])
                if problem:
                    raise InputError(f'{path}: line 1: {problem}')
                if not blank_header:
                    continue
            if not line.strip():
                continue
            cells = line.split(',')
            if len(cells) != columns:
                raise InputError(f'{path}: line {line_no}: {len(cells)} columns, expected {columns}')
            try:
                number = int(cells[0])
            except ValueError:
                raise InputError(f'{path}: line {line_no}, column 1: packet number '
                                 f'{_cell(cells[0])} is not an integer') from None
            if not 0 <= number <= MAX_PACKET_NUMBER:
                raise InputError(f'{path}: line {line_no}, column 1: packet number '
                                 f'{_cell(cells[0])} is out of range (0 to 2^63-1)')
            row = []
            bad = False
            for col, cell in enumerate(cells[1:], start=2):
                try:
                    v = float(cell)
                except ValueError:
                    raise InputError(f'{path}: line {line_no}, column {col}: {_cell(cell)} '
                                     'is not a number') from None
                if not math.isfinite(v):
                    raise InputError(f'{path}: line {line_no}, column {col}: {_cell(cell)} '
                                     'is not a finite number')
                if limits is not None and abs(v) > limits[col - 2][0] and not bad:
                    largest, what = limits[col - 2]
                    self._reject(f'line {line_no}, column {col}: {_cell(cell)} is beyond the '
                                 f'range of the format ({what}: at most {largest:g} in '
                                 'magnitude)')
                    bad = True
                row.append(v)
            self.rows += 1
            if bad:
                continue
            numbers.append(number)
            values.append(row)
            indices.append(self.rows - 1)
            if len(numbers) >= block_rows:
                yield self._block(numbers, values, indices)
                numbers, values, indices = [], [], []
        if numbers:
            yield self._block(numbers, values, indices)
        if not header_seen:
            raise InputError(f'{path}: empty file, not an x-io CSV export')

    def _block(self, numbers, values, indices):
        return (np.asarray(numbers, dtype=np.int64),
                np.asarray(values, dtype=float).reshape(len(numbers), self.columns - 1),
                np.asarray(indices, dtype=np.int64))

    def _reject(self, problem: str) -> None:
        self.rejected += 1
        if self.rejected == 1:
            self.first_rejected = problem

    def finish(self) -> None:
        """After the blocks: refuse a file without a usable row, or where most rows were
        rejected; else log the rejected rows in one warning (only now: a refused file gets
        its error line alone)."""
        path = self.path
        if not self.rows:
            raise InputError(f'{path}: ' + ('no complete data row (the file ends in the middle '
                                            f'of line {self.cut_line})' if self.cut_line else
                                            'header only, no data rows'))
        if self.rejected * 2 > self.rows:
            raise InputError(f'{path}: {self.rejected} of {self.rows} rows have a value beyond '
                             f'the range of the format, the first at {self.first_rejected}')
        if self.rejected:
            LOG.warning(f'{path}: {self.first_rejected}: row left out, the rest is used'
                        + (f' ({self.rejected} rows like it in all)' if self.rejected > 1
                           else ''))

    def summary(self) -> str:
        """One line on the rejected rows ('' when there were none)."""
        if not self.rejected:
            return ''
        return (f'{self.path}: {self.rejected} of {self.rows} rows rejected (a value beyond '
                f'the range of the format; the first at {self.first_rejected})')


def _read_table(path: str, columns: int, check_header,
                limits: Optional[Sequence[Tuple[float, str]]] = None) -> Tuple[np.ndarray, np.ndarray, 'TableReader']:
    """The whole table at once (TableReader's blocks joined)."""
    reader = TableReader(path, columns, check_header, limits)
    blocks = list(reader.blocks())
    reader.finish()
    if not blocks:
        raise InputError(f'{path}: {reader.summary()}')
    return (np.concatenate([b[0] for b in blocks]),
            np.concatenate([b[1] for b in blocks]), reader)


def _inertial_header_problem(header: List[str]) -> Optional[str]:
    if len(header) != 10:
        return (f'header has {len(header)} columns, expected 10 '
                '(packet number, gyroscope XYZ, accelerometer XYZ, magnetometer XYZ)')
    if header[0] != 'packet number':
        return f'first column is {header[0]!r}, expected "Packet number"'
    for cols, word in ((header[1:4], 'gyr'), (header[4:7], 'acc'), (header[7:10], 'mag')):
        for c in cols:
            if word not in c:
                return f'column {c!r} is not a {word}... column; not a CalInertialAndMag export'
    if any('lsb' in c for c in header):
        return 'a raw (lsb) export; expected the calibrated CalInertialAndMag file'
    return None


def _quaternion_header_problem(header: List[str]) -> Optional[str]:
    if len(header) != 5 or header[0] != 'packet number':
        return 'not a Quaternion export (expected "Packet number" and four elements)'
    return None


def inertial_table(path: str) -> TableReader:
    """A CalInertialAndMag export, to read in blocks (values: gyro deg/s, accel g, mag G)."""
    return TableReader(path, 10, _inertial_header_problem, INERTIAL_LIMITS)


def read_inertial_csv(path: str) -> InertialCsv:
    numbers, values, reader = _read_table(path, 10, _inertial_header_problem, INERTIAL_LIMITS)
    return InertialCsv(path, numbers, values[:, 0:3], values[:, 3:6], values[:, 6:9],
                       reader.cut_line, reader.rejected, reader.summary())


def read_quaternion_csv(path: str) -> QuaternionCsv:
    numbers, values, _ = _read_table(path, 5, _quaternion_header_problem, QUATERNION_LIMITS)
    return QuaternionCsv(path, numbers, values)


def is_inertial_csv_name(path: str) -> bool:
    lower = os.path.basename(path).lower()
    return any(lower.endswith(s.lower()) for s in INERTIAL_SUFFIXES)


def companion_quaternion_csv(inertial_path: str) -> Optional[str]:
    """`<base>_Quaternion.csv` beside an inertial export (name matched case-insensitively)."""
    folder = os.path.dirname(inertial_path) or '.'
    name = os.path.basename(inertial_path)
    for suffix in INERTIAL_SUFFIXES:
        if name.lower().endswith(suffix.lower()):
            wanted = (name[:-len(suffix)] + QUATERNION_SUFFIX).lower()
            try:
                for entry in os.listdir(folder):
                    if entry.lower() == wanted:
                        return os.path.join(folder, entry)
            except OSError:
                return None
    return None
