"""x-IMU3 decoding throughput: the streaming decoder on binary and ASCII streams, and
load_log on a .ximu3 file and on a CSV export folder (test/ximu3_simulator.make_stream).

    .venv/bin/python benchmarks/bench_ximu3.py [--seconds 60]
"""
import argparse
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'test'))

from ximu3_simulator import make_stream  # noqa: E402

from imu_position.io.logs import load_log  # noqa: E402
from imu_position.protocol.ximu3 import Ximu3Decoder  # noqa: E402
from imu_position.protocol.ximu3_files import write_ximu3_csv_folder  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument('--seconds', type=float, default=60.0, help='of a 400 Hz recording')
    args = parser.parse_args()
    for binary in (True, False):
        messages = make_stream(args.seconds, rate=400.0, binary=binary)
        data = b''.join(m.data for m in messages)
        start = time.perf_counter()
        dec = Ximu3Decoder()
        for i in range(0, len(data), 4096):
            dec.feed(data[i:i + 4096])
        dt = time.perf_counter() - start
        name = 'binary' if binary else 'ASCII'
        print(f'{name}: {dec.stats.messages} messages, {len(data)} bytes in {dt:.3f} s: '
              f'{dec.stats.messages / dt:,.0f} messages/s, {len(data) / dt / 1e6:.1f} MB/s '
              f'({dec.stats.messages / args.seconds / (dec.stats.messages / dt) * 100:.1f} % '
              'of a core for this 400 Hz device)')
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, 'Log.ximu3')
            with open(path, 'wb') as f:
                f.write(data)
            start = time.perf_counter()
            log = load_log(path)
            t_file = time.perf_counter() - start
            folder = os.path.join(tmp, 'folder')
            write_ximu3_csv_folder([m.record for m in messages], folder)
            start = time.perf_counter()
            load_log(folder)
            t_folder = time.perf_counter() - start
        print(f'  load_log: .ximu3 {len(log) / t_file:,.0f} samples/s, CSV folder '
              f'{len(log) / t_folder:,.0f} samples/s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
