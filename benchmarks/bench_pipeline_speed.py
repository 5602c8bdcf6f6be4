"""Core throughput: imu_position's whole live pipeline against imufusion's per-sample loop.

    .venv/bin/python benchmarks/bench_pipeline_speed.py [--seconds 60] [--repeats 3] [--pairs 15]

Both run in this process on the same simulated paper-bench samples (512 Hz), one sample per
call, the way a node feeds them: imu_position's PositionPipeline.update(ImuSample) (orientation,
gravity removal, conditioning, stationary detection, ZUPT, drift correction, position) and
imufusion's Bias.update + Ahrs.update_no_magnetometer + get_quaternion (orientation only,
x-io's recommended loop). The ratio of the two throughputs, measured in the same run, is the
figure to report (for run_batch, the median of runs timed back to back, --pairs: best-of-N
figures taken apart can each catch a quiet spell of a shared machine or miss it); absolute
samples/s depend on the machine. run_batch (the offline path of `imu-position process`) and
streaming in blocks (PositionPipeline.run_rows, 64 samples a call, state carried over) are
timed too. Both engines (parameter `engine`: compiled = the numba kernel, python = the same
kernel functions interpreted) are timed when numba imports with JIT on; the compiled one is
warmed up first (its compile or cache load is printed).
"""
from __future__ import annotations

import argparse
import logging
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


def time_pipeline(log, engine: str) -> float:
    from imu_position.fusion.pipeline import PositionPipeline
    samples = list(log.samples())          # message conversion is not the core's cost
    pipe = PositionPipeline({'engine': engine})
    update = pipe.update
    t0 = time.perf_counter()
    for s in samples:
        update(s)
    return len(samples) / (time.perf_counter() - t0)


def time_run_batch(log, engine: str) -> float:
    from imu_position.fusion.batch import run_batch
    t0 = time.perf_counter()
    run_batch(log, {'engine': engine})
    return len(log) / (time.perf_counter() - t0)


BLOCK = 64   # samples per run_rows call in the block-streaming loop (1/8 s at 512 Hz)


def time_blocks(log, engine: str) -> float:
    """Streaming in blocks: one pipeline, PositionPipeline.run_rows over successive blocks."""
    from imu_position.fusion.pipeline import PositionPipeline
    pipe = PositionPipeline({'engine': engine}, history_limit=0)
    t, g, a, m = (np.ascontiguousarray(x, dtype=float) for x in (log.t, log.gyro, log.accel, log.mag))
    t0 = time.perf_counter()
    for i in range(0, len(t), BLOCK):
        pipe.run_rows(t[i:i + BLOCK], g[i:i + BLOCK], a[i:i + BLOCK], m[i:i + BLOCK])
    return len(t) / (time.perf_counter() - t0)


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
    ap.add_argument('--pairs', type=int, default=15,
                    help='run_batch and imufusion timed back to back this many times')
    args = ap.parse_args(argv)
    logging.getLogger('imu_position').setLevel(logging.ERROR)   # the bench's hints, each run
    log = make_log(args.seconds)
    engines = ['python']
    from imu_position.fusion.kernel import jit
    if jit.JIT:
        engines.insert(0, 'compiled')
        from imu_position.fusion.batch import run_batch
        t0 = time.perf_counter()
        run_batch(make_log(1.0), {'engine': 'compiled'})   # compile, or load numba's cache
        warm = time.perf_counter() - t0
    else:
        warm = None
    loops = ['imufusion'] + [f'{kind}/{e}' for e in engines for kind in ('update', 'blocks', 'run_batch')]
    best = dict.fromkeys(loops, 0.0)
    for _ in range(args.repeats):
        best['imufusion'] = max(best['imufusion'], time_imufusion(log))
        for e in engines:
            best[f'update/{e}'] = max(best[f'update/{e}'], time_pipeline(log, e))
            best[f'blocks/{e}'] = max(best[f'blocks/{e}'], time_blocks(log, e))
            best[f'run_batch/{e}'] = max(best[f'run_batch/{e}'], time_run_batch(log, e))
    n = len(log)
    print(f'{n} samples ({n / log.sample_rate:.0f} s at {log.sample_rate:g} Hz), best of '
          f'{args.repeats}, Python {sys.version.split()[0]}'
          + (f'; compiled engine ready in {warm:.1f} s (compile or cache load, 1 s log)'
             if warm is not None else '; numba JIT off: the interpreted engine only'))
    print('| loop | samples/s | x real time at 512 Hz | ratio to imufusion |')
    print('|---|---:|---:|---:|')
    labels = {'imufusion': 'imufusion Bias + Ahrs.update_no_magnetometer (orientation only)',
              'update': 'PositionPipeline.update (whole chain), engine',
              'blocks': f'PositionPipeline.run_rows, streaming in blocks of {BLOCK}, engine',
              'run_batch': 'run_batch live (offline, the whole log), engine'}
    for name in loops:
        kind, _, engine = name.partition('/')
        label = labels[kind] + (f' {engine}' if engine else '')
        r = best[name]
        print(f'| {label} | {r:,.0f} | {r / 512:,.0f} | {r / best["imufusion"]:.2f} |')
    if jit.JIT and args.pairs > 0:
        # Each loop's best of a few runs can each catch a quiet spell of a shared machine or
        # not; a ratio of two runs back to back sees the same spell. Their median is the figure.
        ratios = np.array([time_run_batch(log, 'compiled') / time_imufusion(log)
                           for _ in range(args.pairs)])
        q1, med, q3 = np.percentile(ratios, [25, 50, 75])
        print(f'\nrun_batch (compiled) / imufusion, {args.pairs} runs back to back: median '
              f'{med:.2f} (quartiles {q1:.2f}-{q3:.2f}, range {ratios.min():.2f}-'
              f'{ratios.max():.2f})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
