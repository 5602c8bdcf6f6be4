"""Fault injection on x-IMU byte streams and logs, with the bookkeeping of what stays good.

A "good" packet is one whose frame bytes were not touched by the fault. Every helper
returns the faulty bytes together with the indices of the original frames that were
touched, so a test can demand that the decoder still returns every other frame.
ROS-free and deterministic for a given numpy Generator.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import List, Sequence, Tuple

import numpy as np


def frame_spans(data: bytes) -> List[Tuple[int, int]]:
    """(start, end) of every frame: the bytes up to and including each byte >= 0x80."""
    arr = np.frombuffer(bytes(data), dtype=np.uint8)
    ends = np.flatnonzero(arr & 0x80) + 1
    starts = np.concatenate(([0], ends[:-1]))
    return list(zip(starts.tolist(), ends.tolist()))


@dataclass
class Injected:
    data: bytes                 # the faulty stream
    touched: np.ndarray         # (F,) bool: original frame i was damaged by the fault
    count: int                  # faults injected (flipped bytes, bursts, ...)
    starts: np.ndarray          # (F,) where original frame i starts in `data` (-1: gone)

    @property
    def merged(self) -> np.ndarray:
        """Intact frames that run on from damage before them: the byte before the frame
        is not a terminator (a cleared framing bit, or garbage without one). The protocol
        has no start delimiter, so spec A4 (vectors X3/X4, x-io's reader) drops such a frame
        together with the damage: a loss the protocol imposes, counted separately."""
        arr = np.frombuffer(self.data, dtype=np.uint8)
        s = self.starts
        ok = ~self.touched & (s > 0)
        prev = np.zeros(s.size, dtype=bool)
        prev[ok] = (arr[s[ok] - 1] & 0x80) == 0
        return prev

    @property
    def good(self) -> np.ndarray:
        """Frames a decoder following spec A4 must return: untouched and starting cleanly."""
        return ~self.touched & ~self.merged

    @property
    def good_frames(self) -> int:
        return int(np.count_nonzero(self.good))


def _frame_of(spans: Sequence[Tuple[int, int]]) -> np.ndarray:
    """Index of the frame each byte position belongs to."""
    ends = np.array([e for _, e in spans], dtype=np.int64)
    return ends


def flip_bits(data: bytes, rate: float, rng: np.random.Generator) -> Injected:
    """Flip one random bit in each byte with probability `rate`."""
    spans = frame_spans(data)
    arr = np.frombuffer(bytes(data), dtype=np.uint8).copy()
    hit = np.flatnonzero(rng.random(arr.size) < rate)
    bits = rng.integers(0, 8, hit.size).astype(np.uint8)
    arr[hit] ^= (np.uint8(1) << bits)
    ends = _frame_of(spans)
    touched = np.zeros(len(spans), dtype=bool)
    touched[np.searchsorted(ends, hit, side='right')] = True
    starts = np.array([st for st, _ in spans], dtype=np.int64)
    return Injected(arr.tobytes(), touched, int(hit.size), starts)


def insert_garbage(data: bytes, bursts: int, max_length: int, rng: np.random.Generator,
                   at_frame_boundaries: bool = False) -> Injected:
    """Insert `bursts` bursts of 1..max_length random bytes at random positions.

    A burst inside a frame damages that frame. A burst at a frame boundary damages no
    original frame (the bytes of every frame are intact), although the garbage then runs
    into the start of the next frame: a decoder must find that frame anyway.
    """
    spans = frame_spans(data)
    data = bytes(data)
    if at_frame_boundaries:
        choices = np.array([s for s, _ in spans] + [len(data)])
        positions = np.sort(rng.choice(choices, size=bursts))
    else:
        positions = np.sort(rng.integers(0, len(data) + 1, bursts))
    ends = _frame_of(spans)
    starts = np.array([s for s, _ in spans], dtype=np.int64)
    touched = np.zeros(len(spans), dtype=bool)
    shift = np.zeros(len(spans), dtype=np.int64)   # bytes inserted before frame i starts
    pieces, last = [], 0
    for p in positions.tolist():
        i = int(np.searchsorted(ends, p, side='right'))
        if i < len(spans) and starts[i] < p:
            touched[i] = True          # inserted strictly inside frame i
        garbage = rng.integers(0, 256, int(rng.integers(1, max_length + 1)),
                               dtype=np.uint8).tobytes()
        shift[starts >= p] += len(garbage)
        pieces.append(data[last:p])
        pieces.append(garbage)
        last = p
    pieces.append(data[last:])
    return Injected(b''.join(pieces), touched, int(bursts), starts + shift)


def truncate(data: bytes, keep: int) -> Injected:
    """Cut the stream after `keep` bytes: frames past the cut are lost (touched)."""
    spans = frame_spans(data)
    touched = np.array([e > keep for _, e in spans], dtype=bool)
    starts = np.array([st if e <= keep else -1 for st, e in spans], dtype=np.int64)
    return Injected(bytes(data)[:keep], touched, 1, starts)


def inertial_frames(data: bytes) -> List[Tuple[int, tuple]]:
    """(frame index, raw values) of every inertial/magnetic frame of a clean stream."""
    from imu_position.protocol.decoder import decode_bytes
    from imu_position.protocol.packets import InertialMagPacket
    out = []
    for i, (s, e) in enumerate(frame_spans(data)):
        records, _ = decode_bytes(data[s:e])
        if records and type(records[0]) is InertialMagPacket:
            out.append((i, tuple(records[0].raw)))
    return out


def count_lost(expected: Sequence[tuple], got: Sequence[tuple], window: int = 500) -> int:
    """Expected items (in order) missing from `got`, matched as an ordered subsequence.

    Each expected item is looked for among the next `window` items of `got` after the
    previous match (faulty streams add few extra items, so a window keeps this linear).
    """
    got = list(got)
    lost, pos = 0, 0
    for want in expected:
        for j in range(pos, min(len(got), pos + window)):
            if got[j] == want:
                pos = j + 1
                break
        else:
            lost += 1
    return lost


# ---------------------------------------------------------------------------- bad files
# A 1x1 PNG (signature, IHDR, IDAT, IEND): a real file of the wrong type.
_PNG_1X1 = bytes.fromhex(
    '89504e470d0a1a0a0000000d4948445200000001000000010806000000'
    '1f15c4890000000d49444154789c6360000002000001e221bc330000000049454e44ae426082')


def bad_log_files(directory, real_bin: bytes, real_csv: str) -> dict:
    """Write one broken log per file fault into `directory`; name -> (path, what it is).

    Every one of them must make decode/process/calibrate/to-bag exit with one clear
    line, except the truncated .BIN, whose complete packets are all good data.
    """
    import os
    os.makedirs(directory, exist_ok=True)
    lines = real_csv.splitlines(True)
    header, rows = lines[0], lines[1:]

    def cells(line):
        return line.rstrip('\r\n').split(',')

    def replace_cell(row_index, column, value):
        out = list(rows)
        c = cells(out[row_index])
        c[column] = value
        out[row_index] = ','.join(c) + '\n'
        return header + ''.join(out)

    files = {
        'zero_length.BIN': (b'', 'zero-length .BIN'),
        'zero_length_CalInertialAndMag.csv': (b'', 'zero-length CSV'),
        'truncated.BIN': (real_bin[:len(real_bin) // 2 + 7], '.BIN cut in the middle of a packet'),
        'truncated_CalInertialAndMag.csv': (real_csv[:len(real_csv) // 2 + 13],
                                            'CSV cut in the middle of a row'),
        'png.BIN': (_PNG_1X1, 'a PNG image renamed .BIN'),
        'png_CalInertialAndMag.csv': (_PNG_1X1, 'a PNG image renamed .csv'),
        'text.BIN': ('This is not a log.\n' * 40, 'a text file renamed .BIN'),
        'text_CalInertialAndMag.csv': ('This is not a log.\n' * 40, 'a text file renamed .csv'),
        'header_only_CalInertialAndMag.csv': (header, 'CSV with the header and no rows'),
        'missing_columns_CalInertialAndMag.csv': (
            ''.join(','.join(cells(l)[:-2]) + '\n' for l in lines), 'CSV missing two columns'),
        'missing_cell_CalInertialAndMag.csv': (
            header + ''.join(rows[:500]) + ','.join(cells(rows[500])[:-1]) + '\n'
            + ''.join(rows[501:]), 'CSV with one row short of a cell'),
        'extra_columns_CalInertialAndMag.csv': (
            ''.join(','.join(cells(l) + ['Extra' if i == 0 else '1.0']) + '\n'
                    for i, l in enumerate(lines)), 'CSV with an extra column'),
        'non_numeric_CalInertialAndMag.csv': (replace_cell(500, 2, 'abc'),
                                              'CSV with a non-numeric cell'),
        'nan_cell_CalInertialAndMag.csv': (replace_cell(500, 4, 'nan'), 'CSV with a NaN cell'),
        'inf_cell_CalInertialAndMag.csv': (replace_cell(500, 7, 'inf'), 'CSV with an inf cell'),
        'not_a_bag.mcap': ('hello\n' * 50, 'a text file renamed .mcap'),
    }
    out = {}
    for name, (content, what) in files.items():
        path = os.path.join(directory, name)
        with open(path, 'wb') as f:
            f.write(content if isinstance(content, bytes) else content.encode())
        out[name] = (path, what)
    d = os.path.join(directory, 'directory.BIN')
    os.makedirs(d, exist_ok=True)
    out['directory.BIN'] = (d, 'a directory named .BIN')
    out['missing.BIN'] = (os.path.join(directory, 'does_not_exist.BIN'), 'a file that does not exist')
    return out


# ---------------------------------------------------------------------------- parameters
def invalid_values(spec) -> list:
    """Values of the wrong type, non-finite, out of range, not a choice, or failing the
    spec's own check: every candidate that the spec's validation refuses (the reference
    for "invalid"), so a node must refuse each of them too."""
    from imu_position.parameters import ParameterError
    kind = spec.kind
    candidates: list = []
    if kind is float:
        candidates += ['abc', float('nan'), float('inf'), float('-inf'), True, [1.0]]
    elif kind is int:
        candidates += ['abc', 1.5, True]
    elif kind is bool:
        candidates += ['yes', 1]
    elif kind is str:
        candidates += [5, '', ' padded ', '/leading_slash', 'has space', 'not-a-choice',
                       'x' * 100_000, 'trailing/', 'a//b', 'tab\there']
    else:
        n = len(spec.default)
        candidates += ['abc', [1.0] * (n + 1), [1.0] * max(n - 1, 1), ['a'] * n,
                       [-1.0] * n, [0.0] * n]
    if kind in (int, float):
        if spec.min is not None:
            candidates.append(kind(spec.min) - (1 if kind is int else 1.0 + abs(spec.min)))
        if spec.max is not None:
            candidates.append(kind(spec.max) + (1 if kind is int else 1.0 + abs(spec.max)))
        if spec.choices is not None:
            candidates.append(kind(max(spec.choices)) + kind(1))
    out = []
    for value in candidates:
        try:
            spec.coerce(value)
        except ParameterError:
            out.append(value)
    return out


# ---------------------------------------------------------------------------- command lines
def write_bad_input_files(directory, real_bin: bytes, real_csv: str) -> None:
    """The files the cases of bad_input_cases() need, written into `directory`."""
    import os
    os.makedirs(directory, exist_ok=True)
    header, *rows = real_csv.splitlines(True)

    def with_cell(row, column, value):
        cells = rows[row].rstrip('\r\n').split(',')
        cells[column] = value
        return header + ''.join(rows[:row]) + ','.join(cells) + '\n' + ''.join(rows[row + 1:])

    q_rows = ''.join(f'{r.split(",")[0]},1,0,0,0\n' for r in rows[:50])
    files = {
        'X.BIN': real_bin,
        'walk_CalInertialAndMag.csv': real_csv,
        'walk_Quaternion.csv': 'Packet number,Element 1, Element 2, Element 3, Element 4\n' + q_rows,
        'big_CalInertialAndMag.csv': with_cell(5, 0, str(2 ** 70)),
        'negative_CalInertialAndMag.csv': with_cell(5, 0, '-3'),
        'mag1e300_CalInertialAndMag.csv': header + ''.join(rows[:5]) + ''.join(
            ','.join(r.rstrip('\r\n').split(',')[:9] + ['1e300']) + '\n' for r in rows[5:]),
        'bomb.yaml': alias_bomb(),
        'duplicate.yaml': 'estimator:\n  ros__parameters:\n    alpha: 0.5\n    alpha: 0.9\n',
        'good.yaml': 'estimator:\n  ros__parameters:\n    alpha: 0.5\n',
    }
    files.update(_issue22_files(real_bin, real_csv))
    for name, content in files.items():
        os.makedirs(os.path.dirname(os.path.join(directory, name)), exist_ok=True)
        with open(os.path.join(directory, name), 'wb') as f:
            f.write(content if isinstance(content, bytes) else content.encode())
    for name in ('fifo.BIN', 'fifo.yaml'):
        if not os.path.lexists(os.path.join(directory, name)):
            os.mkfifo(os.path.join(directory, name))
    for link, target in (('link_to_input.csv', 'X.BIN'), ('X_plot.png', 'X.BIN'),
                         ('loop_a.BIN', 'loop_b.BIN'), ('loop_b.BIN', 'loop_a.BIN'),
                         ('broken.BIN', 'gone.BIN')):
        if not os.path.lexists(os.path.join(directory, link)):
            os.symlink(target, os.path.join(directory, link))
    os.makedirs(os.path.join(directory, 'decoded'), exist_ok=True)
    trap = os.path.join(directory, 'decoded', 'X_CalInertialAndMag.csv')
    if not os.path.lexists(trap):
        os.symlink(os.path.join('..', 'X.BIN'), trap)


def _issue22_files(real_bin: bytes, real_csv: str) -> dict:
    """Files of the issue 22 cases: logs an output must not replace, a bag with a broken
    metadata.yaml, settings that reject every sample, absurd calibrations."""
    from imu_position.calibration.calibration_file import format_calibration
    from imu_position.calibration.model import Calibration
    import io
    from mcap.writer import Writer
    mcap = io.BytesIO()                  # an empty but complete MCAP file (it has a summary)
    writer = Writer(mcap)
    writer.start()
    writer.finish()
    header, *rows = real_csv.splitlines(True)
    saturated = header + ''.join(','.join(c if k != 4 else '15.9' for k, c in
                                          enumerate(r.rstrip('\r\n').split(','))) + '\n'
                                 for r in rows)
    return {
        'other.BIN': real_bin,
        'renamed.dat': real_bin,                          # a recording under another name
        'sim/paper_bench_seed0.BIN': real_bin,            # simulate -o sim would replace it
        'bag/metadata.yaml': 'rosbag2_bagfile_information:\n  version: 9\n',
        'bag/bag.mcap': mcap.getvalue(),
        'badmeta/metadata.yaml': ('rosbag2_bagfile_information:\n  version: 9\n'
                                  '  relative_file_paths: [badmeta.mcap\n'
                                  '  duration: {nanoseconds: 5}\n'),
        'badmeta/badmeta.mcap': mcap.getvalue(),
        'range.yaml': 'estimator:\n  ros__parameters:\n    accel_range: 1.0\n',
        'saturated_CalInertialAndMag.csv': saturated,
        'absurd_calibration.yaml': format_calibration(
            Calibration(accel_matrix=[[1000.0, 0, 0], [0, 1000.0, 0], [0, 0, 1000.0]])),
        'biased_calibration.yaml': format_calibration(Calibration(accel_bias=[0.0, 0.0, 4.9])),
    }


def bad_input_cases() -> list:
    """The adversarial command lines of issue 13 (their files: write_bad_input_files).

    Each case is a dict: name, group ('issue' for the rows of the issue, else the
    subcommand), what (the row text), argv (run with the files' folder as the working
    directory) and needle (a piece of the one error line). Every case must exit 2 with
    one line, no traceback, nothing new left in the folder and no file in it changed.
    """
    csv = 'walk_CalInertialAndMag.csv'
    cases = []

    def case(group, name, what, argv, needle):
        cases.append(dict(group=group, name=name, what=what, argv=argv, needle=needle))

    # --- the rows of the issue
    case('issue', 'output_is_input', '`process X.BIN -o X.BIN`',
         ['process', 'X.BIN', '-o', 'X.BIN'], 'is the input')
    case('issue', 'packet_number_over_64_bits', 'a CSV packet number of 2^70',
         ['process', 'big_CalInertialAndMag.csv', '-o', 'out.csv'], 'out of range')
    case('issue', 'waypoint_1e12', '`simulate waypoints --waypoints "0,0,0;1e12,0,0"`',
         ['simulate', 'waypoints', '-o', 'sim', '--waypoints', '0,0,0;1e12,0,0'], 'one day')
    for rate in ('0.001', '1e-300', '1e7', '1e300'):
        case('issue', f'csv_sample_rate_{rate}', f'`--sample-rate {rate}` on a CSV',
             ['process', csv, '-o', 'out.csv', '--sample-rate', rate], '1 to 10000 Hz')
    case('issue', 'bin_sample_rate_999', '`--sample-rate 999` on a .BIN',
         ['process', 'X.BIN', '-o', 'out.csv', '--sample-rate', '999'], 'does not apply')
    case('issue', 'params_alias_bomb', '`--params` with a YAML alias bomb (9 levels of 9)',
         ['process', 'X.BIN', '-o', 'out.csv', '--params', 'bomb.yaml'], 'anchor')
    case('issue', 'params_duplicate_key', '`--params` with a duplicate key',
         ['process', 'X.BIN', '-o', 'out.csv', '--params', 'duplicate.yaml'], 'duplicate key')
    case('issue', 'plot_missing_folder', '`--plot` into a missing folder',
         ['process', 'X.BIN', '-o', 'out.csv', '--plot', 'missing/plot.png'], 'does not exist')
    case('issue', 'mag_1e300', 'a magnetometer cell of 1e300 in most rows (one such row is '
         'left out and the rest used: test/test_cli_process_streaming.py)',
         ['process', 'mag1e300_CalInertialAndMag.csv', '-o', 'out.csv'], 'beyond the range')

    # --- the rows of issue 22 (one row each in docs/reliability.md)
    overwritten = 'it would be overwritten (use --force'
    for name, what, argv, needle in (
            ('all_rejected_params', '`--params` with `accel_range: 1.0` (every sample rejected)',
             ['process', 'X.BIN', '-o', 'out.csv', '--params', 'range.yaml'],
             'no sample was estimated'),
            ('all_rejected_data', 'a CSV whose every sample is beyond the accelerometer range',
             ['process', 'saturated_CalInertialAndMag.csv', '-o', 'out.csv'],
             'no sample was estimated'),
            ('absurd_calibration', '`--calibration` with `accel_matrix` 1000 x identity',
             ['process', 'X.BIN', '-o', 'out.csv', '--calibration', 'absurd_calibration.yaml'],
             'accel_matrix'),
            ('biased_calibration', '`--calibration` whose accel_bias makes |g| at rest 4.7 m/s^2',
             ['process', 'X.BIN', '-o', 'out.csv', '--calibration', 'biased_calibration.yaml'],
             'not gravity'),
            ('fifo_params', 'a FIFO as `--params`',
             ['process', 'X.BIN', '-o', 'out.csv', '--params', 'fifo.yaml'], 'pipe or FIFO'),
            ('fifo_calibration', 'a FIFO as `--calibration`',
             ['process', 'X.BIN', '-o', 'out.csv', '--calibration', 'fifo.yaml'],
             'pipe or FIFO'),
            ('fifo_log', 'a FIFO as the log', ['process', 'fifo.BIN', '-o', 'out.csv'],
             'pipe or FIFO'),
            ('urandom_log', '/dev/urandom as the log',
             ['process', '/dev/urandom', '-o', 'out.csv'], 'character device'),
            ('link_loop_log', 'a symlink loop as the log',
             ['process', 'loop_a.BIN', '-o', 'out.csv'], 'symbolic link loop'),
            ('broken_link_log', 'a broken symlink as the log',
             ['process', 'broken.BIN', '-o', 'out.csv'], 'broken symbolic link'),
            ('output_other_bin', '`process X.BIN -o other.BIN` (another raw log)',
             ['process', 'X.BIN', '-o', 'other.BIN'], overwritten),
            ('output_bag_mcap', '`process -o bag/bag.mcap` (an .mcap in a bag folder)',
             ['process', 'X.BIN', '-o', 'bag/bag.mcap'], overwritten),
            ('output_csv_export', '`process -o` an x-io CSV export',
             ['process', 'X.BIN', '-o', 'walk_CalInertialAndMag.csv'], overwritten),
            ('output_renamed_log', '`process -o` a recording renamed .dat',
             ['process', 'X.BIN', '-o', 'renamed.dat'], overwritten),
            ('calibrate_onto_log', '`calibrate -o other.BIN`',
             ['calibrate', 'X.BIN', '-o', 'other.BIN'], overwritten),
            ('simulate_onto_log', '`simulate -o DIR` onto a .BIN of the same name',
             ['simulate', 'paper_bench', '-o', 'sim'], overwritten),
            ('bag_metadata_malformed', 'a bag whose metadata.yaml is malformed YAML',
             ['process', 'badmeta', '-o', 'out.csv'], 'metadata.yaml is not valid YAML: line')):
        case('issue22', name, what, argv, needle)

    # --- process: every other output path and number
    case('process', 'output_is_link_to_input', '-o a symlink to the input',
         ['process', 'X.BIN', '-o', 'link_to_input.csv'], 'is the input')
    case('process', 'plot_is_input', '--plot a symlink to the input',
         ['process', 'X.BIN', '-o', 'out.csv', '--plot', 'X_plot.png'], 'is the input')
    case('process', 'output_is_params', '-o the --params file',
         ['process', 'X.BIN', '-o', 'good.yaml', '--params', 'good.yaml'], 'is the input')
    case('process', 'output_is_quaternion_companion', '-o the _Quaternion.csv read with a CSV',
         ['process', csv, '-o', 'walk_Quaternion.csv'], 'is the input')
    case('process', 'output_is_plot', '-o and --plot on one file',
         ['process', 'X.BIN', '-o', 'same.png', '--plot', 'same.png'], 'same file')
    case('process', 'output_is_folder', '-o a folder',
         ['process', 'X.BIN', '-o', 'decoded'], 'is a directory')
    case('process', 'plot_type', '--plot of an unknown image type',
         ['process', 'X.BIN', '-o', 'out.csv', '--plot', 'plot.xyz'], 'unsupported image type')
    case('process', 'negative_packet_number', 'a CSV packet number of -3',
         ['process', 'negative_CalInertialAndMag.csv', '-o', 'out.csv'], 'out of range')
    for rate in ('0', '-256', 'nan', 'inf', 'abc'):
        case('process', f'sample_rate_{rate}', f'--sample-rate {rate}',
             ['process', csv, '-o', 'out.csv', '--sample-rate', rate], '--sample-rate')

    # --- calibrate
    case('calibrate', 'output_is_input', '-o the log', ['calibrate', 'X.BIN', '-o', 'X.BIN'],
         'is the input')
    case('calibrate', 'plot_missing_folder', '--plot into a missing folder',
         ['calibrate', 'X.BIN', '-o', 'cal.yaml', '--plot', 'missing/fit.png'], 'does not exist')
    case('calibrate', 'output_missing_folder', '-o into a missing folder',
         ['calibrate', 'X.BIN', '-o', 'missing/cal.yaml'], 'does not exist')
    case('calibrate', 'bin_sample_rate', '--sample-rate 999 on a .BIN',
         ['calibrate', 'X.BIN', '-o', 'cal.yaml', '--sample-rate', '999'], 'does not apply')
    for option, value in (('--sample-rate', '1e-300'), ('--field-magnitude', '49'),
                          ('--field-magnitude', 'nan'), ('--min-coverage', '2'),
                          ('--max-condition', '0.5'), ('--max-condition', 'inf')):
        case('calibrate', f'{option}_{value}', f'{option} {value}',
             ['calibrate', 'X.BIN', '-o', 'cal.yaml', option, value], option)

    # --- decode
    case('decode', 'out_dir_missing_parent', '--out-dir whose parent is missing',
         ['decode', 'X.BIN', '--out-dir', 'missing/sub'], 'does not exist')
    case('decode', 'out_dir_is_a_file', '--out-dir a file',
         ['decode', 'X.BIN', '--out-dir', 'good.yaml'], 'not a directory')
    case('decode', 'output_links_to_input', '--force onto a CSV name that links to the log',
         ['decode', 'X.BIN', '--out-dir', 'decoded', '--force'], 'is the input')
    case('decode', 'sample_rate', '--sample-rate 1e300',
         ['decode', 'X.BIN', '--out-dir', 'out', '--sample-rate', '1e300'], '--sample-rate')

    # --- simulate
    for name, extra, needle in (
            ('output_is_a_file', ['paper_bench', '-o', 'good.yaml'], 'not a directory'),
            ('output_missing_parent', ['paper_bench', '-o', 'missing/sim'], 'does not exist'),
            ('name_is_a_path', ['paper_bench', '-o', 'sim', '--name', '../escape'],
             'plain file name'),
            ('tiny_speed', ['custom_linear', '-o', 'sim', '--speed', '1e-9'], 'one day'),
            ('too_many_samples', ['custom_linear', '-o', 'sim', '--cycles', '2000',
                                  '--rate', '4096'], 'samples'),
            ('rate_fraction', ['paper_bench', '-o', 'sim', '--rate', '100.5'], 'whole number'),
            ('rate_huge', ['paper_bench', '-o', 'sim', '--rate', '1e300'], '--rate'),
            ('seed_negative', ['paper_bench', '-o', 'sim', '--seed', '-1'], '--seed'),
            ('cycles_zero', ['custom_linear', '-o', 'sim', '--cycles', '0'], '--cycles'),
            ('step_zero', ['custom_linear', '-o', 'sim', '--step', '0'], '--step'),
            ('accel_huge', ['custom_linear', '-o', 'sim', '--accel', '1e9'], '--accel'),
            ('pause_negative', ['custom_linear', '-o', 'sim', '--pause', '-1'], '--pause'),
            ('direction_nan', ['custom_linear', '-o', 'sim', '--direction', 'nan'],
             '--direction'),
            ('mount_huge', ['custom_linear', '-o', 'sim', '--mount', '1e9,0'], '--mount'),
            ('waypoint_overflow', ['waypoints', '-o', 'sim', '--waypoints',
                                   '0,0,0;1e308,0,0;-1e308,0,0'], 'one day')):
        what = ' '.join(extra[:1] + (extra[3:] if extra[3:] else extra[1:3]))
        case('simulate', name, what, ['simulate'] + extra, needle)

    # --- to-bag, record, play
    case('to-bag', 'output_holds_input', '-o the folder of the log, --force',
         ['to-bag', 'X.BIN', '-o', '.', '--force'], 'holds the input')
    case('to-bag', 'output_is_input', '-o the log',
         ['to-bag', 'X.BIN', '-o', 'X.BIN'], 'not a directory')
    case('to-bag', 'output_missing_folder', '-o into a missing folder',
         ['to-bag', 'X.BIN', '-o', 'missing/out.mcap'], 'does not exist')
    case('to-bag', 'bin_sample_rate', '--sample-rate 999 on a .BIN',
         ['to-bag', 'X.BIN', '-o', 'out.mcap', '--sample-rate', '999'], 'does not apply')
    case('to-bag', 'start_time_2038', '--start-time beyond int32 seconds',
         ['to-bag', 'X.BIN', '-o', 'out.mcap', '--start-time', '3e9'], '--start-time')
    case('to-bag', 'start_time_end', 'stamps that run past 2038',
         ['to-bag', 'X.BIN', '-o', 'out.mcap', '--start-time', '2147483640'], 'int32')
    case('to-bag', 'frame_id', '--frame-id "/imu link"',
         ['to-bag', 'X.BIN', '-o', 'out.mcap', '--frame-id', '/imu link'], 'frame id')
    case('to-bag', 'frame_id_long', '--frame-id of 100 kB',
         ['to-bag', 'X.BIN', '-o', 'out.mcap', '--frame-id', 'x' * 100_000], 'too long')
    case('record', 'output_missing_folder', '-o into a missing folder',
         ['record', '-o', 'missing/out.mcap', '--duration', '1'], 'does not exist')
    case('record', 'duration_zero', '--duration 0', ['record', '-o', 'r.mcap', '--duration', '0'],
         '--duration')
    case('record', 'duration_nan', '--duration nan',
         ['record', '-o', 'r.mcap', '--duration', 'nan'], '--duration')
    case('record', 'max_messages_zero', '--max-messages 0',
         ['record', '-o', 'r.mcap', '--max-messages', '0'], '--max-messages')
    for option, value in (('--rate', '-1'), ('--rate', 'nan'), ('--clock-rate', '0'),
                          ('--wait-for-subscribers', 'inf')):
        case('play', f'{option}_{value}', f'{option} {value}',
             ['play', 'bag.mcap', option, value], option)
    return cases


def alias_bomb(levels: int = 9, width: int = 9) -> str:
    """A "billion laughs" YAML under a known key: width ** levels strings from 600 bytes."""
    lines = ['a0: &a0 "lol"']
    for i in range(1, levels + 1):
        lines.append(f'a{i}: &a{i} [' + ', '.join([f'*a{i - 1}'] * width) + ']')
    lines.append(f'estimator:\n  ros__parameters:\n    alpha: *a{levels}')
    return '\n'.join(lines) + '\n'


def snapshot(directory) -> dict:
    """{relative path: bytes or link target} of everything in `directory` (to prove that a
    refused command changed nothing)."""
    import os
    out = {}
    for root, dirs, names in os.walk(directory):
        for name in dirs + names:
            path = os.path.join(root, name)
            rel = os.path.relpath(path, directory)
            if os.path.islink(path):
                out[rel] = 'link:' + os.readlink(path)
            elif os.path.isfile(path):
                with open(path, 'rb') as f:
                    out[rel] = f.read()
            else:
                out[rel] = 'dir'
    return out
