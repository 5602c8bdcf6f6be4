"""`imu-position decode LOG.ximu3`: x-io's CSV export folder from an x-IMU3 logger file.

The folder (`--out-dir DIR`, default `<LOG without .ximu3>/` beside the log) gets one CSV per
message kind present (Inertial.csv, Magnetometer.csv, Quaternion.csv, ..., Notification.csv,
Error.csv) with the header lines of spec B8, and Command.json with the command messages,
so every LOG command then reads the folder as it reads x-io's own export.
"""
from __future__ import annotations

import os

from imu_position.errors import InputError

CHUNK = 1 << 16


def is_ximu3_input(path: str) -> bool:
    if path.lower().endswith('.ximu3'):
        return True
    from imu_position.protocol.detect import XIMU3, detect_device
    with open(path, 'rb') as f:
        return detect_device(f.read(8192)) == XIMU3


def run_ximu3(args) -> int:
    from imu_position.protocol.ximu3 import Ximu3Decoder
    from imu_position.protocol.ximu3_files import (HEADERS, check_is_ximu3_stream,
                                                   write_ximu3_csv_folder)
    path = args.log
    check = Ximu3Decoder()
    with open(path, 'rb') as f:
        while True:
            data = f.read(CHUNK)
            if not data:
                break
            check.feed(data)
    check.finish()
    check_is_ximu3_stream(path, check.stats)
    base = os.path.splitext(path)[0]
    folder = args.out_dir if args.out_dir is not None else base
    if os.path.exists(folder) and not os.path.isdir(folder):
        raise InputError(f'{folder}: exists and is not a directory')
    existing = [n for n in list(HEADERS) + ['Command.json']
                if os.path.exists(os.path.join(folder, n))]
    if existing and not args.force:
        raise InputError(f'{os.path.join(folder, existing[0])}: exists (use --force to overwrite)')
    decoder = Ximu3Decoder()

    def records():
        with open(path, 'rb') as f:
            while True:
                data = f.read(CHUNK)
                if not data:
                    break
                yield from decoder.feed(data)
        decoder.finish()
    newline = '\r\n' if args.line_ending == 'crlf' else '\n'
    written = write_ximu3_csv_folder(records(), folder, newline=newline)
    stats = decoder.stats
    rejected = sum(stats.rejected.values())
    print(f'{path}: x-IMU3, {stats.bytes_in} bytes, {stats.messages} messages, {rejected} '
          'rejected' + (' (' + ', '.join(f'{k} {v}' for k, v in sorted(stats.rejected.items()))
                        + ')' if rejected else ''))
    for file_path, rows in written.items():
        print(f'  {file_path}: {rows} rows')
    return 0
