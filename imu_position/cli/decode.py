"""`imu-position decode LOG.BIN --out-dir DIR`: x-io's CSV export, on any platform.

Writes `<DIR>/<base>_<Suffix>.csv`, one file per packet kind present, with x-io's file
names, header lines, packet numbering and number format (spec A12). Without --out-dir the
files go beside the .BIN, as x-io's converter does. The log is streamed through the
decoder in 64 KiB chunks, so memory stays flat for long logs.
"""
from __future__ import annotations

import os
import sys

from imu_position.cli.options import sample_rate
from imu_position.errors import InputError

CHUNK = 1 << 16


def add_arguments(parser):
    parser.add_argument('log', metavar='LOG.BIN', help='x-IMU SD-card log or serial capture, '
                        'or an x-IMU3 .ximu3 logger file (written as a CSV export folder)')
    parser.add_argument('--out-dir', metavar='DIR', default=None,
                        help='folder for the CSV files (created if missing, but not its '
                             'parents; default: beside LOG)')
    parser.add_argument('--sample-rate', metavar='HZ', type=sample_rate, default=None,
                        help='accepted for uniformity with other LOG commands (1-10000); x-io '
                             'CSV files carry packet numbers, not times, so it does not change '
                             'the output (a note says so)')
    parser.add_argument('--line-ending', choices=('lf', 'crlf'), default='lf',
                        help="line ending of the CSV files (x-io's Windows software: crlf)")
    parser.add_argument('--force', action='store_true', help='overwrite existing CSV files')


def run(args) -> int:
    from imu_position.io.files import check_input_file
    from imu_position.io.logs import check_is_log
    from imu_position.protocol.bulk import stream_stats
    from imu_position.protocol.decoder import XimuDecoder
    from imu_position.protocol.xio_csv import SUFFIX_ORDER, csv_path, write_csv_files

    from imu_position.io.outputs import (OutputSet, check_not_an_input, check_output_dir,
                                         check_output_file, make_output_dir)

    path = args.log
    if os.path.isdir(path):
        from imu_position.protocol.ximu3_files import is_ximu3_csv_folder
        if is_ximu3_csv_folder(path):
            raise InputError(f'{path}: is an x-IMU3 CSV export already (decode turns .BIN and '
                             '.ximu3 files into CSV; process, calibrate and to-bag read it)')
        raise InputError(f'{path}: is a directory; decode takes an x-IMU .BIN file')
    st = check_input_file(path)          # a pipe, a device, a link loop: said so
    if path.lower().endswith(('.csv', '.mcap', '.db3', '.yaml')):
        raise InputError(f'{path}: decode takes an x-IMU .BIN file, not a CSV export or bag')
    if st.st_size == 0:
        raise InputError(f'{path}: empty file')
    from imu_position.cli.decode_ximu3 import is_ximu3_input, run_ximu3
    if is_ximu3_input(path):            # an x-IMU3 logger file: x-io's CSV folder
        return run_ximu3(args)
    out_dir = args.out_dir if args.out_dir is not None else (os.path.dirname(path) or '.')
    check_output_dir(out_dir, option='--out-dir')
    base = os.path.join(out_dir, os.path.splitext(os.path.basename(path))[0])
    targets = [csv_path(base, s) for s in SUFFIX_ORDER]
    for target in targets:            # a link named like an output must not reach the log
        check_not_an_input(target, [path], '--out-dir')
    existing = [t for t in targets if os.path.lexists(t)]
    if existing and not args.force:
        raise InputError(f'{existing[0]}: exists (use --force to overwrite)')
    for target in existing:
        check_output_file(target, [path], '--out-dir', force=True)   # --force given
    # A statistics-only pass first, so a file that is not an x-IMU log (by the same rule
    # as load_log) leaves no CSV files behind; at numpy speed, in chunks (100 MB of 0xFF:
    # 45 s in the streaming decoder)
    stats = stream_stats(_chunks(path, 1 << 18))
    check_is_log(path, stats, stats.bytes_in)
    if args.sample_rate is not None:
        print(f'imu-position decode: note: --sample-rate {args.sample_rate:g} does not change '
              'the x-io CSV files '
              '(they carry packet numbers, not times)', file=sys.stderr)

    decoder = XimuDecoder()

    def records():
        for data in _chunks(path):
            yield from decoder.feed(data)
        decoder.finish()

    newline = '\r\n' if args.line_ending == 'crlf' else '\n'
    # Every CSV goes to a temporary file and is renamed into place at the end: an error
    # or Ctrl-C halfway leaves no partial export (and a folder made here is removed).
    with OutputSet() as outputs:
        if make_output_dir(out_dir):
            outputs.created_dirs.append(out_dir)
        written = write_csv_files(records(), base, newline=newline,
                                  opener=lambda p: outputs.open(p, encoding='ascii', newline=''))
    # --force: an export of another kind left from an earlier decode would pass for part of
    # this one (a stale _Quaternion.csv is read as this log's orientation): remove it.
    stale = [t for t in existing if t not in written]
    for t in stale:
        os.unlink(t)
    stats = decoder.stats
    print(f'{path}: {stats.bytes_in} bytes, {stats.packets} packets, '
          f'{stats.rejected_frames} frames rejected'
          + (' (' + ', '.join(f'{k} {v}' for k, v in sorted(stats.rejected.items())) + ')'
             if stats.rejected else ''))
    for file_path, rows in written.items():
        print(f'  {file_path}: {rows} rows')
    for file_path in stale:
        print(f'  {file_path}: removed (left from an earlier decode; no such packets now)')
    return 0


def _chunks(path, size=CHUNK):
    from imu_position.io.sources import BinFileSource, SourceClosed
    with BinFileSource(path, chunk=size) as source:
        while True:
            try:
                yield source.read(size)
            except SourceClosed:
                return
