"""Core throughput: imu_position's whole live pipeline against imufusion's per-sample loop.

    .venv/bin/python benchmarks/bench_pipeline_speed.py [--seconds 60] [--repeats 3]

Both run in this process on the same simulated paper-bench samples (512 Hz), one sample per
call, the way a node feeds them: imu_position's PositionPipeline.update(ImuSample) (orientation,
gravity removal, conditioning, stationary detection, ZUPT, drift correction, position) and
imufusion's Bias.update + Ahrs.update_no_magnetometer + get_quaternion (orientation only,
x-io's recommended loop). The ratio of the
two throughputs, measured in the same run, is the figure to report; absolute samples/s depend
on the machine. run_batch (the offline path of `imu-position process`) is timed too.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def make_log(seconds: float):
    from imu_position.data import ImuLog
    from imu_position.simulation.simulate import simulate
    sim = simulate('paper_bench', seed=0)
    log = sim.log
    reps = max(1, int(np.ceil(seconds / log.t[-1])))
    n = len(log)
    idx = np.tile(np.arange(n), reps)
    t = np.arange(len(idx)) / log.sample_rate
    return ImuLog(t, log.gyro[idx], log.accel[idx], log.mag[idx], log.sample_rate)


def time_pipeline(log) -> float:
    from imu_position.estimation.pipeline import PositionPipeline
    samples = list(log.samples())          # message conversion is not the core's cost
    pipe = PositionPipeline()
    update = pipe.update
    t0 = time.perf_counter()
    for s in samples:
        update(s)
    return len(samples) / (time.perf_counter() - t0)


def time_run_batch(log) -> float:
    from imu_position.estimation.pipeline import run_batch
    t0 = time.perf_counter()
    run_batch(log)
    return len(log) / (time.perf_counter() - t0)


def time_imufusion(log) -> float:
    import imufusion
    ahrs = imufusion.Ahrs()
    settings = imufusion.AhrsSettings()
    settings.sample_rate = float(log.sample_rate)
    settings.convention = imufusion.CONVENTION_ENU
    settings.gain = 0.5
    settings.gyroscope_range = 2000.0
    settings.acceleration_rejection = 10.0
    settings.rejection_timeout = 5.0
    ahrs.set_settings(settings)
    bias_settings = imufusion.BiasSettings()
    bias_settings.sample_rate = float(log.sample_rate)
    bias = imufusion.Bias()
    bias.set_settings(bias_settings)
    gyro = np.degrees(log.gyro)
    accel = log.accel / 9.80665
    rows_g = [np.ascontiguousarray(r) for r in gyro]
    rows_a = [np.ascontiguousarray(r) for r in accel]
    t0 = time.perf_counter()
    for g, a in zip(rows_g, rows_a):
        ahrs.update_no_magnetometer(bias.update(g), a)
        ahrs.get_quaternion()
    return len(rows_g) / (time.perf_counter() - t0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=60.0, help='log length (s) at 512 Hz')
    ap.add_argument('--repeats', type=int, default=3, help='best of this many runs')
    args = ap.parse_args(argv)
    log = make_log(args.seconds)
    best = {'pipeline': 0.0, 'run_batch': 0.0, 'imufusion': 0.0}
    for _ in range(args.repeats):
        best['imufusion'] = max(best['imufusion'], time_imufusion(log))
        best['pipeline'] = max(best['pipeline'], time_pipeline(log))
        best['run_batch'] = max(best['run_batch'], time_run_batch(log))
    n = len(log)
    print(f'{n} samples ({n / log.sample_rate:.0f} s at {log.sample_rate:g} Hz), best of '
          f'{args.repeats}, Python {sys.version.split()[0]}')
    print('| loop | samples/s | x real time at 512 Hz | ratio to imufusion |')
    print('|---|---:|---:|---:|')
    for name, label in (('imufusion', 'imufusion Bias + Ahrs.update_no_magnetometer (orientation only)'),
                        ('pipeline', 'PositionPipeline.update (whole chain)'),
                        ('run_batch', 'run_batch live (offline, the whole log)')):
        r = best[name]
        print(f'| {label} | {r:,.0f} | {r / 512:,.0f} | {r / best["imufusion"]:.2f} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
