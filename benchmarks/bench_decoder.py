#!/usr/bin/env python3
"""x-IMU decoder throughput on the shipped log, against trivial baselines from the same run.

    .venv/bin/python benchmarks/bench_decoder.py [--bin test/data/ximu/straightLine.BIN]
                                                 [--repeats 7] [--copies 4]

The log is repeated `--copies` times (a longer stream, same content) so each timing is well
above timer resolution. Every row is the best (and the median) of `--repeats` runs; the
machine is shared, so the best run is the least disturbed one. Rows:

  baseline: split (python)   bytes split into frames at every byte >= 0x80 with re.finditer
                             and a slice per frame: the least a pure-Python streaming
                             decoder must do, no unpacking, no checks, no records
  XimuDecoder, 4 KiB chunks  the streaming decoder as the serial driver uses it
  XimuDecoder, whole buffer  one feed() call (slower than chunks: ~60k live records make
                             the garbage collector's full passes expensive)
  baseline: split (numpy)    np.flatnonzero(arr >= 0x80): frame boundaries only
  decode_bulk (numpy)        the whole-buffer numpy decoder (all checks, numbering, stats)
  load_log(.BIN)             decode_bulk + SI arrays, mag rules, orientation, rate inference

Ratios: each Python row against the Python split baseline, each numpy row against the
numpy split baseline (a ratio of 3 = three times as long as just finding the frames).
"""
from __future__ import annotations

import argparse
import gc
import os
import re
import statistics
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from imu_position.io.logs import load_log  # noqa: E402
from imu_position.protocol import XimuDecoder  # noqa: E402
from imu_position.protocol.bulk import decode_bulk  # noqa: E402

_TERMINATOR = re.compile(rb'[\x80-\xff]')


def split_python(data):
    frames, start = [], 0
    for m in _TERMINATOR.finditer(data):
        frames.append(data[start:m.end()])
        start = m.end()
    return len(frames)


def split_numpy(data):
    return len(np.flatnonzero(np.frombuffer(data, np.uint8) >= 0x80))


def stream_chunks(data, chunk=4096):
    dec = XimuDecoder()
    n = 0
    for i in range(0, len(data), chunk):
        n += len(dec.feed(data[i:i + chunk]))
    dec.finish()
    return n


def stream_whole(data):
    dec = XimuDecoder()
    n = len(dec.feed(data))
    dec.finish()
    return n


def bulk(data):
    return decode_bulk(data).stats.packets


def timed(fn, arg, repeats):
    fn(arg)                                  # warm-up (imports, caches)
    gc.collect()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = fn(arg)
        times.append(time.perf_counter() - t0)
    # best of N: on a shared machine the minimum is the least disturbed measurement
    return min(times), statistics.median(times), result


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--bin', default=os.path.join(os.path.dirname(HERE), 'test', 'data',
                                                      'ximu', 'straightLine.BIN'))
    parser.add_argument('--repeats', type=int, default=7)
    parser.add_argument('--copies', type=int, default=4)
    args = parser.parse_args(argv)
    with open(args.bin, 'rb') as f:
        one = f.read()
    data = one * args.copies
    packets = stream_whole(data)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, 'bench.BIN')
        with open(path, 'wb') as f:
            f.write(data)
        rows = [
            ('baseline: split (python)', split_python, data, 'py'),
            ('XimuDecoder, 4 KiB chunks', stream_chunks, data, 'py'),
            ('XimuDecoder, whole buffer', stream_whole, data, 'py'),
            ('baseline: split (numpy)', split_numpy, data, 'np'),
            ('decode_bulk (numpy)', bulk, data, 'np'),
            ('load_log(.BIN)', load_log, path, 'np'),
        ]
        results = []
        for name, fn, arg, family in rows:
            seconds, median, result = timed(fn, arg, args.repeats)
            results.append((name, family, seconds, median))
    base = {f: s for n, f, s, _ in results if n.startswith('baseline')}
    mb = len(data) / 1e6
    print(f'input: {os.path.basename(args.bin)} x {args.copies} = {len(data)} bytes, '
          f'{packets} packets; best of {args.repeats} runs; python {sys.version.split()[0]}, '
          f'numpy {np.__version__}')
    print(f'| {"method":<27} | {"time (ms)":>9} | {"median ms":>9} | {"packets/s":>11} | '
          f'{"MB/s":>7} | {"x baseline":>10} |')
    print(f'|{"-" * 29}|{"-" * 10}:|{"-" * 10}:|{"-" * 12}:|{"-" * 8}:|{"-" * 11}:|')
    for name, family, seconds, median in results:
        print(f'| {name:<27} | {seconds * 1e3:9.2f} | {median * 1e3:9.2f} | '
              f'{packets / seconds:11,.0f} | {mb / seconds:7.1f} | '
              f'{seconds / base[family]:10.2f} |')
    py_stream = next(s for n, f, s, _ in results if 'chunks' in n)
    np_bulk = next(s for n, f, s, _ in results if n.startswith('decode_bulk'))
    print(f'decode_bulk is {py_stream / np_bulk:.1f}x faster than the streaming decoder (4 KiB chunks); '
          f'a live 256 Hz x-IMU (~7.5 kB/s) needs '
          f'{7.5e3 / (len(data) / py_stream) * 100:.3f} % '
          'of one core for decoding')
    return 0


if __name__ == '__main__':
    sys.exit(main())
