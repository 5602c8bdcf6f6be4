"""Load any supported log into an ImuLog (SI units, sensor frame, t from 0).

    load_log(path, sample_rate=None) -> ImuLog

* x-IMU `.BIN` (SD-card log or serial capture): decoded with the protocol decoder. The
  sample rate comes from the 1 Hz date/time packets (median number of inertial packets per
  date/time interval), else from register 69, else from `sample_rate`, else 256 Hz.
* x-io `*_CalInertialAndMag.csv` export (no time column): `sample_rate` or 256 Hz.
  A `*_Quaternion.csv` beside it supplies the device orientation, matched by packet number.
* rosbag2 bags (a directory with metadata.yaml, or a .mcap file): imu_position.bag.

Magnetometer rows are NaN where the reading repeats the previous sample's (the x-IMU
repeats its last, slower magnetometer reading) or where any axis is saturated. `log.meta`
counts 'mag_repeated' (repeats), 'mag_saturated' (new readings that are saturated) and
'mag_new' (valid new readings), the same counts the driver node reports. `orientation`, when the log has
device quaternions, is the latest one at each inertial sample as a ROS quaternion
(w, x, y, z, sensor -> ENU), NaN before the first.
"""
from __future__ import annotations

import logging
import math
import os
import stat
from typing import List, Optional, Sequence, Tuple

import numpy as np

from imu_position.data import ImuLog
from imu_position.errors import InputError
from imu_position.io.files import check_input_file, read_input_file
from imu_position.protocol.bulk import decode_bulk_chunked
from imu_position.protocol.decoder import XimuDecoder
from imu_position.protocol.packets import CAL_SATURATED, DateTimePacket, RawScaling
from imu_position.protocol.registers import (
    REG_DATE_TIME_RATE, REG_INERTIAL_RATE, rate_code_to_hz)
from imu_position.protocol.xio_csv import (
    companion_quaternion_csv, inertial_table, is_inertial_csv_name, read_quaternion_csv)
from imu_position.units import DEG_TO_RAD, GAUSS_TO_TESLA, STANDARD_GRAVITY

LOG = logging.getLogger('imu_position.io')

DEFAULT_SAMPLE_RATE = 256.0      # Hz, the rate of x-io's x-IMU logs (spec A11)
_H = math.sqrt(0.5)


def load_log(path, sample_rate: Optional[float] = None,
             scaling: Optional[RawScaling] = None, mag_scale: Optional[float] = None,
             axes_convention: Optional[str] = None) -> ImuLog:
    """Load a .BIN, a CalInertialAndMag CSV, a rosbag2 bag, an x-IMU3 .ximu3 file or an
    x-IMU3 CSV export folder (mag_scale, axes_convention: imu_position.io.ximu3_logs).
    Bad files raise InputError."""
    path = os.fspath(path)
    if sample_rate is not None:
        sample_rate = float(sample_rate)
        if not (math.isfinite(sample_rate) and sample_rate > 0):
            raise InputError(f'sample rate must be a positive number of Hz, got {sample_rate}')
    if not os.path.lexists(path):
        raise InputError(f'{path}: no such file or directory')
    # a pipe, a device, a link loop: said as such (a FIFO would block the open, /dev/urandom
    # never end), before anything opens it
    st = check_input_file(path, allow_directory=True)
    if not stat.S_ISDIR(st.st_mode) and not path.lower().endswith(('.mcap', '.db3')) and \
            st.st_size == 0:
        raise InputError(f'{path}: empty file')
    kind = load_log_format(path)
    if kind == 'rosbag2':
        return _load_bag(path)
    if kind == 'ximu3_folder':
        from imu_position.io.ximu3_logs import load_ximu3_csv_folder
        folder = path if os.path.isdir(path) else (os.path.dirname(path) or '.')
        return load_ximu3_csv_folder(folder, sample_rate, mag_scale, axes_convention)
    if kind is None:
        raise InputError(f'{path}: is a directory but not a rosbag2 bag (no metadata.yaml) '
                         'nor an x-IMU3 CSV export (no Inertial.csv)')
    if kind == 'ximu3_file':
        from imu_position.io.ximu3_logs import load_ximu3_file
        return load_ximu3_file(path, sample_rate, mag_scale, axes_convention)
    if kind == 'xio_csv':
        return load_xio_csv(path, sample_rate)
    return load_bin(path, sample_rate, scaling)


def load_log_format(path: str) -> Optional[str]:
    """Which reader load_log uses for an existing path: 'rosbag2', 'ximu3_folder',
    'ximu3_file', 'xio_csv' or 'ximu_bin'; None for a directory that is none of them.
    InputError for what is not a regular file or a directory (it reads the first bytes)."""
    check_input_file(path, allow_directory=True)
    if os.path.isdir(path):
        if os.path.isfile(os.path.join(path, 'metadata.yaml')):
            return 'rosbag2'
        from imu_position.protocol.ximu3_files import device_folder
        return 'ximu3_folder' if device_folder(path) is not None else None
    lower = path.lower()
    if lower.endswith('.mcap') or lower.endswith('.db3'):
        return 'rosbag2'
    with open(path, 'rb') as f:
        head = f.read(64)
    if os.path.basename(lower) == 'inertial.csv' and head.lstrip(b'\xef\xbb\xbf').lower(
            ).startswith(b'timestamp'):       # a file of an x-IMU3 export: its folder
        return 'ximu3_folder'
    if lower.endswith('.ximu3') or _is_ximu3_stream(path):
        return 'ximu3_file'
    if lower.endswith('.csv') or head.lstrip(b'\xef\xbb\xbf').lower().startswith(b'packet number'):
        return 'xio_csv'
    return 'ximu_bin'


def _is_ximu3_stream(path: str) -> bool:
    """A capture of the x-IMU3's byte stream under another name (e.g. .bin): by content."""
    if path.lower().endswith(('.csv', '.mcap', '.db3', '.yaml')):
        return False
    from imu_position.protocol.detect import XIMU3, detect_device
    with open(path, 'rb') as f:
        return detect_device(f.read(8192)) == XIMU3


def _load_bag(path: str) -> ImuLog:
    try:
        from imu_position.bag import read_imu_bag
    except ImportError as exc:
        raise InputError(f'{path}: rosbag2 bags cannot be read here ({exc})') from None
    return read_imu_bag(path)


# ------------------------------------------------------------------ orientation
def device_to_ros_orientation(q: np.ndarray) -> np.ndarray:
    """(N, 4) device quaternions (element 0 scalar, Earth relative to sensor, NWU; spec A10)
    -> (N, 4) ROS orientation (w, x, y, z) rotating sensor vectors into ENU."""
    q = np.asarray(q, dtype=float)
    with np.errstate(invalid='ignore', divide='ignore'):
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q[:, 0], -q[:, 1], -q[:, 2], -q[:, 3]      # conjugate: sensor -> NWU
    # (cos45, 0, 0, sin45) (x) (w, x, y, z): +90 deg about z, NWU -> ENU
    return np.column_stack((_H * (w - z), _H * (x - y), _H * (y + x), _H * (z + w)))


def _latest_before(sample_numbers: np.ndarray, q_numbers: np.ndarray,
                   q_values: np.ndarray) -> np.ndarray:
    """For each sample, the row of the latest quaternion packet numbered before it (NaN if none)."""
    idx = np.searchsorted(q_numbers, sample_numbers, side='left') - 1
    out = np.full((len(sample_numbers), 4), np.nan)
    ok = idx >= 0
    out[ok] = q_values[idx[ok]]
    return out


# ------------------------------------------------------------------ magnetometer
def _mag_new_mask(counts: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """(repeated, saturated) boolean masks per sample from magnetometer counts (N, 3)."""
    repeated = np.zeros(len(counts), dtype=bool)
    if len(counts) > 1:
        repeated[1:] = np.all(counts[1:] == counts[:-1], axis=1)
    return repeated, np.zeros(len(counts), dtype=bool)


def _finish_mag(mag: np.ndarray, repeated: np.ndarray, saturated: np.ndarray, meta: dict):
    mag = mag.copy()
    mag[repeated | saturated] = np.nan
    # counted per reading, like the driver: a repeat is not a new reading (even of a
    # saturated one); a saturated count is a new reading that is not a valid field
    meta['mag_repeated'] = int(np.count_nonzero(repeated))
    meta['mag_saturated'] = int(np.count_nonzero(saturated & ~repeated))
    meta['mag_new'] = int(len(mag) - np.count_nonzero(repeated | saturated))
    return mag


# ------------------------------------------------------------------ .BIN
RTC_STEADY_STEP_S = 2.0     # a date/time step of 0-2 s is the RTC ticking (1 s resolution)


def infer_sample_rate(inertial_numbers: np.ndarray, date_times: Sequence[DateTimePacket],
                      registers: dict) -> Tuple[Optional[float], str, List[str]]:
    """Inertial sample rate of a decoded stream, where it came from (None if unknown), and
    notes on what disagrees with the packets' own clock.

    Date/time packets come from the same on-board scheduler as the inertial packets, so the
    number of inertial packets per date/time interval times the date/time rate is the
    inertial rate (spec A11). The date/time rate is the number of intervals per RTC second,
    rounded to a power of two (x-IMU rates are 1..512 Hz), counted over the steps where the
    RTC ticks on (0 to 2 s): a step back (two logs joined, `cat a.BIN a.BIN`: it was read as
    twice the rate) or far ahead (the clock set) is a time jump, left out and noted. With
    under 2 s of RTC time, register 67 says the date/time rate, else 1 Hz is assumed. A
    register that disagrees with the clock is noted (register 67; register 69, the inertial
    rate). The start-up date/time packet (directly followed by the first periodic one) gives
    an empty interval and is skipped.
    """
    counts: List[int] = []
    times = []
    numbers = []
    notes: List[str] = []
    if len(date_times) >= 2:
        dt_numbers = np.array([d.number for d in date_times])
        between = np.diff(np.searchsorted(inertial_numbers, dt_numbers))
        times.append(date_times[0].datetime)
        numbers.append(date_times[0].number)
        for k, c in enumerate(between.tolist()):
            if c > 0:
                counts.append(c)
                times.append(date_times[k + 1].datetime)
                numbers.append(date_times[k + 1].number)
            else:
                times[-1] = date_times[k + 1].datetime      # empty interval: start-up duplicate
                numbers[-1] = date_times[k + 1].number
    code67 = registers.get(REG_DATE_TIME_RATE)
    stated_dt = rate_code_to_hz(code67) if code67 is not None else 0.0
    code69 = registers.get(REG_INERTIAL_RATE)
    stated = rate_code_to_hz(code69) if code69 is not None else 0.0
    if counts:
        steady, elapsed, back, ahead = 0, 0.0, [], []
        for k in range(len(times) - 1):
            a, b = times[k], times[k + 1]
            if a is None or b is None:
                continue
            step = (b - a).total_seconds()
            if 0 <= step <= RTC_STEADY_STEP_S:
                steady += 1
                elapsed += step
            else:
                (back if step < 0 else ahead).append((step, numbers[k + 1]))
        for jumps, how in ((back, 'goes back'), (ahead, 'jumps ahead')):
            if jumps:
                step, number = jumps[0]
                notes.append(f'the date/time packets\' clock {how} {abs(step):g} s at packet '
                             f'{number}' + (f' ({len(jumps)} such jumps)' if len(jumps) > 1 else '')
                             + ' (logs joined, or the clock set): the rate is measured '
                             'without ' + ('them' if len(jumps) > 1 else 'it'))
        dt_rate, how = None, ''
        if elapsed >= 2:
            dt_rate = float(2 ** min(9, max(0, round(math.log2(max(steady, 1) / elapsed)))))
            how = 'RTC'
            if stated_dt and stated_dt != dt_rate:
                notes.append(f'register 67 states a date/time rate of {stated_dt:g} Hz, the '
                             f'RTC ticks at {dt_rate:g} Hz: the RTC is used')
        elif stated_dt:
            dt_rate, how = stated_dt, 'register 67'
        if dt_rate is None:
            dt_rate, how = 1.0, 'assumed 1 Hz'
        median = float(np.median(counts))
        rate = median * dt_rate
        off = np.abs(np.asarray(counts) - median) > 0.05 * median + 1
        if len(counts) >= 4 and off.mean() > 0.1:    # two rates in one log (logs joined?)
            notes.append(f'the inertial packets per date/time interval vary ({min(counts)} to '
                         f'{max(counts)}; {int(off.sum())} of {len(counts)} intervals off the '
                         f'median {median:g}): the rate changes within the log; {rate:g} Hz is '
                         'used throughout')
        if stated and abs(stated - rate) > 0.01 * rate:
            notes.append(f'register 69 states an inertial rate of {stated:g} Hz, the '
                         f'date/time packets count {rate:g} Hz: the packets are used')
        return (rate, f'date/time packets ({len(counts)} intervals, date/time rate '
                      f'{dt_rate:g} Hz from {how})', notes)
    if stated:
        return stated, 'register 69', notes
    return None, '', notes


def _read_bin(path: str) -> bytes:
    if os.path.isdir(path):
        raise InputError(f'{path}: is a directory, not an x-IMU .BIN log')
    data = read_input_file(path)
    if not data:
        raise InputError(f'{path}: empty file')
    return data


def check_is_log(path: str, stats, size: int) -> None:
    if stats.packets == 0:
        raise InputError(f'{path}: not an x-IMU log (no valid packet in {size} bytes)')
    if stats.bytes_rejected > stats.bytes_accepted:
        raise InputError(f'{path}: not an x-IMU log ({stats.bytes_rejected} of {size} bytes '
                         'are in invalid frames)')


def decode_file(path: str, scaling: Optional[RawScaling] = None):
    """Decode a whole .BIN file -> (records, decoder). InputError if it is not an x-IMU log."""
    data = _read_bin(path)
    decoder = XimuDecoder(scaling)
    records = decoder.feed(data)
    decoder.finish()
    check_is_log(path, decoder.stats, len(data))
    return records, decoder


def load_bin(path: str, sample_rate: Optional[float] = None,
             scaling: Optional[RawScaling] = None) -> ImuLog:
    data = _read_bin(path)
    bulk = decode_bulk_chunked(data, scaling)  # as XimuDecoder, vectorised, 1 MiB at a time
    check_is_log(path, bulk.stats, len(data))
    n = len(bulk.inertial_number)
    if n == 0:
        kinds = ', '.join(f'{k} {v}' for k, v in sorted(bulk.stats.accepted.items()))
        raise InputError(f'{path}: x-IMU log without inertial/magnetic packets ({kinds})')
    date_times = [r for r in bulk.other if isinstance(r, DateTimePacket)]
    rate, rate_source, notes = infer_sample_rate(bulk.inertial_number, date_times,
                                                 bulk.registers)
    meta = {'format': 'ximu_bin', 'decoder': bulk.stats.as_dict(),
            'registers': dict(bulk.registers)}
    if notes:
        meta['clock_notes'] = [f'{path}: {note}' for note in notes]
        for note in meta['clock_notes']:
            LOG.warning(note)
    if rate is None:
        rate, rate_source = ((sample_rate, 'sample_rate argument') if sample_rate
                             else (DEFAULT_SAMPLE_RATE, 'default 256 Hz'))
    elif sample_rate and abs(sample_rate - rate) > 1e-9:
        meta['sample_rate_ignored'] = sample_rate     # the stream's own rate wins
    meta['sample_rate_source'] = rate_source
    gyro, accel, mag, saturated_axes = bulk.inertial_si()
    repeated, _ = _mag_new_mask(bulk.inertial_raw[:, 6:9])
    meta['packet_number'] = bulk.inertial_number
    meta['calibrated'] = bool(bulk.inertial_calibrated.all())
    mag = _finish_mag(mag, repeated, saturated_axes.any(axis=1), meta)
    orientation = None
    if len(bulk.quaternion_number):
        q_ros = device_to_ros_orientation(bulk.quaternion_raw.astype(float))
        orientation = _latest_before(bulk.inertial_number, bulk.quaternion_number, q_ros)
    return ImuLog(t=np.arange(n) / rate, gyro=gyro, accel=accel, mag=mag, sample_rate=rate,
                  orientation=orientation, source=path, meta=meta)


# ------------------------------------------------------------------ x-io CSV
def _check_xio_csv_name(path: str) -> None:
    if not is_inertial_csv_name(path):
        lower = os.path.basename(path).lower()
        if '_' in lower and not lower.endswith('calinertialandmag.csv'):
            # any other x-io export (Quaternion, DateTime, ...) has no inertial samples
            try:
                with open(path, 'r', encoding='ascii', errors='replace') as f:
                    header = f.readline().lower()
            except OSError:
                header = ''
            if 'gyroscope' not in header:
                raise InputError(f'{path}: not a CalInertialAndMag export (pass the '
                                 '<base>_CalInertialAndMag.csv file)')


def _xio_csv_blocks(path: str, rate: float, meta: dict, block_rows: int):
    """ImuLog blocks of a CalInertialAndMag export, read block by block (t from the log's
    start; meta['packet_number'] of the block). `meta` gets the counts of the whole file
    once the last block is out."""
    reader = inertial_table(path)
    start = 0               # kept rows so far
    previous_number = -1
    previous_counts = np.full((1, 3), np.iinfo(np.int64).min)
    for key in ('mag_repeated', 'mag_saturated', 'mag_new'):
        meta[key] = 0
    for numbers, values, rows in reader.blocks(block_rows):
        n = len(numbers)
        steps = np.diff(np.concatenate(([previous_number], numbers)))
        if np.any(steps <= 0):
            bad = int(rows[np.flatnonzero(steps <= 0)[0]]) + 2
            raise InputError(f'{path}: line {bad}: packet numbers do not increase')
        mag_gauss = values[:, 6:9]
        counts = np.rint(mag_gauss * 2048).astype(np.int64)
        repeated = _mag_new_mask(np.concatenate((previous_counts, counts)))[0][1:]
        saturated = np.any(np.isin(counts, CAL_SATURATED), axis=1)
        block_meta = {}
        mag = _finish_mag(mag_gauss * GAUSS_TO_TESLA, repeated, saturated, block_meta)
        for key in ('mag_repeated', 'mag_saturated', 'mag_new'):
            meta[key] += block_meta[key]
        # the row index is the sample clock: a row left out leaves a gap, not a shift
        yield ImuLog(t=rows / rate, gyro=values[:, 0:3] * DEG_TO_RAD,
                     accel=values[:, 3:6] * STANDARD_GRAVITY, mag=mag, sample_rate=rate,
                     source=path, meta={'packet_number': numbers})
        start += n
        previous_number = int(numbers[-1])
        previous_counts = counts[-1:]
    reader.finish()
    if reader.rejected:
        meta['rows_rejected'] = reader.rejected
        meta['rows_rejected_note'] = reader.summary()
    if reader.cut_line:
        meta['cut_short'] = (f'{path}: the file ends in the middle of line {reader.cut_line}: '
                             f'that row is ignored, {reader.rows} complete rows kept')
        LOG.warning(meta['cut_short'])


def _xio_csv_meta(path: str, sample_rate: Optional[float]) -> Tuple[float, dict]:
    _check_xio_csv_name(path)
    rate = sample_rate if sample_rate else DEFAULT_SAMPLE_RATE
    return rate, {'format': 'xio_csv', 'sample_rate_source': 'sample_rate argument'
                  if sample_rate else 'default 256 Hz'}


def load_xio_csv(path: str, sample_rate: Optional[float] = None) -> ImuLog:
    rate, meta = _xio_csv_meta(path, sample_rate)
    blocks = list(_xio_csv_blocks(path, rate, meta, LOG_BLOCK_ROWS))
    log = concatenate_blocks(blocks, rate, path, meta)
    meta['packet_number'] = np.concatenate([b.meta['packet_number'] for b in blocks])
    q_path = companion_quaternion_csv(path)
    if q_path is not None:
        q = read_quaternion_csv(q_path)
        order = np.argsort(q.packet_number, kind='stable')
        log.orientation = _latest_before(meta['packet_number'], q.packet_number[order],
                                         device_to_ros_orientation(q.quaternion[order]))
        meta['quaternion_csv'] = q_path
    return log


def concatenate_blocks(blocks: Sequence[ImuLog], rate: float, source: str, meta: dict) -> ImuLog:
    """One ImuLog of consecutive blocks (without their orientation)."""
    return ImuLog(t=np.concatenate([b.t for b in blocks]),
                  gyro=np.concatenate([b.gyro for b in blocks]),
                  accel=np.concatenate([b.accel for b in blocks]),
                  mag=np.concatenate([b.mag for b in blocks]), sample_rate=rate,
                  source=source, meta=meta)


# ------------------------------------------------------------------ in blocks
LOG_BLOCK_ROWS = 16_384


class LogBlocks:
    """A log read block by block (ImuLog blocks, t from the log's start), so that a command
    that streams it (imu-position process) holds one block at a time: x-io CSV and bags are
    read so; other formats are loaded whole (a .BIN is decoded 1 MiB at a time into the
    log's arrays) and handed out in slices.

    sample_rate and meta as an ImuLog's (the counts in meta are complete once every block
    was read); total: the number of samples, or an estimate (from the file) until the end;
    samples: how many were handed out so far."""

    def __init__(self, source: str, sample_rate: float, meta: dict, blocks, total: int):
        self.source = source
        self.sample_rate = float(sample_rate)
        self.meta = meta
        self.total = total
        self.samples = 0
        self._blocks = blocks

    def __iter__(self):
        for block in self._blocks:
            self.samples += len(block)
            yield block
        self.total = self.samples

    @classmethod
    def of_log(cls, log: ImuLog, block_rows: int = LOG_BLOCK_ROWS) -> 'LogBlocks':
        blocks = (ImuLog(log.t[a:a + block_rows], log.gyro[a:a + block_rows],
                         log.accel[a:a + block_rows], log.mag[a:a + block_rows],
                         log.sample_rate, source=log.source)
                  for a in range(0, len(log), block_rows))
        return cls(log.source, log.sample_rate, log.meta, blocks, len(log))


def _count_lines(path: str) -> int:
    lines = 0
    with open(path, 'rb') as f:
        for chunk in iter(lambda: f.read(1 << 20), b''):
            lines += chunk.count(b'\n')
    return lines


def log_blocks(path, sample_rate: Optional[float] = None, block_rows: int = LOG_BLOCK_ROWS,
               **options) -> LogBlocks:
    """The log at `path` in blocks (LogBlocks); the same samples as load_log(path, ...).
    Errors found up front raise InputError here, errors further in while iterating."""
    path = os.fspath(path)
    if os.path.isfile(path) and os.path.getsize(path) > 0 and load_log_format(path) == 'xio_csv':
        rate, meta = _xio_csv_meta(path, sample_rate)
        return LogBlocks(path, rate, meta, _xio_csv_blocks(path, rate, meta, block_rows),
                         max(_count_lines(path) - 1, 0))
    if os.path.exists(path) and load_log_format(path) == 'rosbag2':
        try:
            from imu_position.bag.reader import imu_bag_blocks
        except ImportError:
            return LogBlocks.of_log(load_log(path, sample_rate, **options), block_rows)
        return imu_bag_blocks(path, block_rows)
    return LogBlocks.of_log(load_log(path, sample_rate, **options), block_rows)
