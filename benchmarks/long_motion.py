"""Motion that never rests: memory and per-sample time of the estimator over long logs.

    .venv/bin/python benchmarks/long_motion.py [--minutes 5,30] [--rate 256] [--json OUT]

A synthetic hand-held motion (the sensor turns about all axes at up to about 1 rad/s and
accelerates by up to 0.5 m/s², never still) is generated for each duration. Each duration runs
in a fresh process:
  batch   run_batch(log) with the defaults, what `imu-position process` does: peak RSS of the
          process (ru_maxrss), and what it adds over the RSS with the log loaded (the output
          arrays, one row per sample, and the estimator's buffers);
  stream  PositionPipeline.update sample by sample, as the node does: the slowest single update
          and the 99.9th percentile (perf_counter around each call);
  process `imu-position process LOG -o OUT.csv` on the same motion written as an x-IMU .BIN,
          and made from it into an x-io CSV (`decode`) and a bag (`to-bag`), --formats: its
          peak RSS (the command as a user runs it, reading and writing files).
Reported: the peak RSS growth from the shortest to the longest log (target ≤ +25 %) and the slowest
update (target ≤ 5 ms). Timings on a shared machine are noisy: read them as orders of
magnitude; the memory figures are exact.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
G = 9.80665


def never_resting(minutes: float, rate: float, seed: int = 0):
    """An ImuLog of `minutes` of continuous turning and accelerating (no rest after the first
    second, which lets the estimator align)."""
    from imu_position.data import ImuLog
    rng = np.random.default_rng(seed)
    n = int(minutes * 60.0 * rate)
    t = np.arange(n) / rate
    freqs = rng.uniform(0.1, 0.5, (3, 3))
    amps = rng.uniform(0.2, 0.5, (3, 3))
    gyro = np.zeros((n, 3))
    lin = np.zeros((n, 3))
    for k in range(3):
        gyro[:, k] = (amps[k] * np.sin(2 * math.pi * freqs[k] * t[:, None])).sum(axis=1)
        lin[:, k] = 0.5 * np.sin(2 * math.pi * (0.7 + 0.3 * k) * t)
    gyro[t < 1.0] = 0.0
    lin[t < 1.0] = 0.0
    # gravity and the linear acceleration in the sensor frame along the true attitude
    accel = np.empty((n, 3))
    qw, qx, qy, qz = 1.0, 0.0, 0.0, 0.0
    dt = 1.0 / rate
    for i in range(n):
        wx, wy, wz = gyro[i]
        # world -> sensor of (lin + g up): rotate by the conjugate of q
        vx, vy, vz = lin[i, 0], lin[i, 1], lin[i, 2] + G
        # v' = q* v q
        tx = 2.0 * (qy * vz - qz * vy)
        ty = 2.0 * (qz * vx - qx * vz)
        tz = 2.0 * (qx * vy - qy * vx)
        accel[i, 0] = vx - qw * tx + (qy * tz - qz * ty)
        accel[i, 1] = vy - qw * ty + (qz * tx - qx * tz)
        accel[i, 2] = vz - qw * tz + (qx * ty - qy * tx)
        # q <- q ⊗ exp(ω dt / 2)
        h = 0.5 * dt
        dw, dx, dy, dz = 1.0, wx * h, wy * h, wz * h
        qw, qx, qy, qz = (qw * dw - qx * dx - qy * dy - qz * dz,
                          qw * dx + qx * dw + qy * dz - qz * dy,
                          qw * dy - qx * dz + qy * dw + qz * dx,
                          qw * dz + qx * dy - qy * dx + qz * dw)
        norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw, qx, qy, qz = qw / norm, qx / norm, qy / norm, qz / norm
    accel += rng.normal(0.0, 0.02, accel.shape)
    gyro = gyro + rng.normal(0.0, 0.003, gyro.shape)
    return ImuLog(t, gyro, accel, np.full((n, 3), np.nan), rate)


def _rss_mib() -> float:
    with open('/proc/self/status') as f:
        return next(int(line.split()[1]) for line in f if line.startswith('VmRSS:')) / 1024.0


def child(mode: str, minutes: float, rate: float) -> dict:
    import logging
    logging.getLogger('imu_position').setLevel(logging.ERROR)
    from imu_position.data import ImuSample
    from imu_position.fusion.batch import run_batch
    from imu_position.fusion.pipeline import PositionPipeline
    PositionPipeline()                       # load the kernel before measuring
    log = never_resting(minutes, rate)
    base = _rss_mib()
    out = {'mode': mode, 'minutes': minutes, 'samples': len(log), 'rss_loaded_mib': base}
    if mode == 'batch':
        t0 = time.perf_counter()
        result = run_batch(log)
        out['seconds'] = time.perf_counter() - t0
        out['end_m'] = float(np.linalg.norm(result.position[-1]))
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        out['rss_peak_mib'] = peak
        out['rss_added_mib'] = peak - base
    else:
        pipe = PositionPipeline()
        times = np.empty(len(log))
        cpu = np.empty(len(log))
        clock, cpu_clock = time.perf_counter, time.thread_time
        for i in range(len(log)):
            s = ImuSample(log.t[i], log.gyro[i], log.accel[i])
            c0 = cpu_clock()
            t0 = clock()
            pipe.update(s)
            times[i] = clock() - t0
            cpu[i] = cpu_clock() - c0
        # wall time includes the moments the OS ran something else; CPU time does not
        out['update_max_ms'] = float(times.max() * 1e3)
        out['update_cpu_max_ms'] = float(cpu.max() * 1e3)
        out['update_cpu_p999_ms'] = float(np.percentile(cpu, 99.9) * 1e3)
        out['update_p999_ms'] = float(np.percentile(times, 99.9) * 1e3)
        out['update_median_us'] = float(np.median(times) * 1e6)
        out['rss_end_mib'] = _rss_mib()
        out['stats'] = {k: v for k, v in pipe.stats.items() if v}
    return out


CLI = [sys.executable, '-c', 'import sys; from imu_position.cli import main; sys.exit(main())']


def run_process(minutes: float, rate: float, fmt: str = 'bin') -> dict:
    """`imu-position process` on the motion written as a .BIN (or made from it into an x-io
    CSV or a bag): its own peak RSS (os.wait4 on that child alone; the files are written by
    other children, so no big parent is forked)."""
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, 'long.BIN')
        subprocess.run([sys.executable, __file__, '--rate', str(rate), '--write', path,
                        str(minutes)], check=True)
        if fmt == 'csv':
            subprocess.run(CLI + ['decode', path, '--out-dir', os.path.join(d, 'csv')],
                           check=True, capture_output=True)
            path = os.path.join(d, 'csv', 'long_CalInertialAndMag.csv')
        elif fmt == 'bag':
            subprocess.run(CLI + ['to-bag', path, '-o', os.path.join(d, 'bag')], check=True,
                           capture_output=True)
            path = os.path.join(d, 'bag')
        t0 = time.perf_counter()
        proc = subprocess.Popen(CLI + ['process', path, '-o', os.path.join(d, 'o.csv'),
                                       '--no-progress'],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        if proc.returncode != 0:
            raise RuntimeError(f'imu-position process exited {proc.returncode}')
        return {'mode': 'process', 'format': fmt, 'minutes': minutes,
                'seconds': time.perf_counter() - t0, 'rss_peak_mib': usage.ru_maxrss / 1024.0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--minutes', default='5,30', help='comma-separated durations')
    ap.add_argument('--rate', type=float, default=256.0)
    ap.add_argument('--json', help='write the figures here')
    ap.add_argument('--formats', default='bin,csv,bag',
                    help='inputs of `imu-position process`: bin, csv, bag (comma-separated)')
    ap.add_argument('--child', nargs=2, metavar=('MODE', 'MINUTES'), help=argparse.SUPPRESS)
    ap.add_argument('--write', nargs=2, metavar=('PATH', 'MINUTES'), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.write:
        from imu_position.simulation.writers import write_bin
        write_bin(args.write[0], never_resting(float(args.write[1]), args.rate))
        return 0
    if args.child:
        print(json.dumps(child(args.child[0], float(args.child[1]), args.rate)))
        return 0
    minutes = [float(m) for m in args.minutes.split(',')]
    rows = []
    formats = args.formats.split(',')
    for m in minutes:
        for fmt in formats:
            rows.append(run_process(m, args.rate, fmt))
            print(rows[-1], flush=True)
        for mode in ('batch', 'stream'):
            done = subprocess.run([sys.executable, __file__, '--rate', str(args.rate),
                                   '--child', mode, str(m)], capture_output=True, text=True,
                                  check=True)
            rows.append(json.loads(done.stdout.strip().splitlines()[-1]))
            print(rows[-1], flush=True)
    batch = {r['minutes']: r for r in rows if r['mode'] == 'batch'}
    proc = {(r['format'], r['minutes']): r for r in rows if r['mode'] == 'process'}
    stream = [r for r in rows if r['mode'] == 'stream']
    lo, hi = min(batch), max(batch)
    growth = batch[hi]['rss_peak_mib'] / batch[lo]['rss_peak_mib'] - 1.0
    process_growth = {f: proc[f, hi]['rss_peak_mib'] / proc[f, lo]['rss_peak_mib'] - 1.0
                      for f in formats}
    slowest = max(r['update_max_ms'] for r in stream)
    slowest_cpu = max(r['update_cpu_max_ms'] for r in stream)
    print(f'\n| log | samples | process: peak RSS MiB ({", ".join(formats)}) | run_batch: peak '
          f'RSS MiB | of it added | batch s | stream: median µs | p99.9 ms | max ms |\n'
          f'|---|---|---|---|---|---|---|---|---|')
    for m in minutes:
        b = batch[m]
        s = next(r for r in stream if r['minutes'] == m)
        peaks = ' / '.join(f"{proc[f, m]['rss_peak_mib']:.0f}" for f in formats)
        print(f"| {m:g} min | {b['samples']} | {peaks} | "
              f"{b['rss_peak_mib']:.0f} | {b['rss_added_mib']:.1f} | "
              f"{b['seconds']:.1f} | "
              f"{s['update_median_us']:.1f} | {s['update_p999_ms']:.3f} | "
              f"{s['update_max_ms']:.2f} |")
    growths = ', '.join(f'{f} {100 * g:+.0f} %' for f, g in process_growth.items())
    print(f'\npeak RSS, {lo:g} -> {hi:g} min: imu-position process {growths}, '
          f'run_batch {100 * growth:+.0f} % (target <= +25 %; the log and the per-sample output '
          f'arrays included); slowest update {slowest:.2f} ms wall, {slowest_cpu:.2f} ms CPU '
          f'(target <= 5 ms)')
    if args.json:
        with open(args.json, 'w') as f:
            json.dump({'rows': rows, 'rss_growth': growth, 'process_rss_growth': process_growth,
                   'slowest_update_ms': slowest, 'slowest_update_cpu_ms': slowest_cpu}, f,
                      indent=1)
    return 0


if __name__ == '__main__':
    sys.exit(main())
