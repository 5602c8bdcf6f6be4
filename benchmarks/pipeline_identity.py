"""Does a change to the live pipeline keep its outputs? Save them before, compare after.

    .venv/bin/python benchmarks/pipeline_identity.py save /tmp/before.pkl     # on the old code
    .venv/bin/python benchmarks/pipeline_identity.py compare /tmp/before.pkl  # on the new code
    ... compare /tmp/before.pkl --engine both   # compiled (default), python or both

Engines: compiled (numba) and python (the same kernel functions interpreted by CPython).
save runs --engine (default compiled); compare runs the engine(s) asked for against the
file, each with its own report.

For speed work, where every output must stay the same bit for bit. Runs run_batch (live, and
with corrected=True) on the simulated scenarios paper_bench, square_2d, rotation_sweep,
long_static, fast_bench (seeds 0-1) with the default parameters, the profiles rail and
oscillating, the
magnetometer on, Mahony and Madgwick with the magnetometer, NED with a time constant and
a moving accelerometer weight, and integrate_filtered; on the real log
test/data/ximu/straightLine.BIN with motion_profile foot; and on a simulated log with
injected faults (NaN and inf samples, NaN and inf magnetometer rows, a gap, a long gap, a repeated
stamp, time going back). For some cases it also streams PositionPipeline.update and keeps
every Estimate field, the corrections, the corrected history, the stats and the biases.
compare prints every array that differs (max abs difference) and exits 1 if any does.
"""
from __future__ import annotations

import math
import os
import pickle
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENARIOS = ('paper_bench', 'square_2d', 'rotation_sweep', 'long_static', 'fast_bench')
STREAMED = {'paper_bench/0/default', 'square_2d/0/mag', 'rotation_sweep/0/ned_tc',
            'straightLine/foot', 'faulty/default', 'paper_bench/0/rail', 'fast_bench/0/madgwick_mag',
            'long_static/0/mahony_mag'}


def with_faults(log):
    from imu_position.data import ImuLog
    t, g, a, m = log.t.copy(), log.gyro.copy(), log.accel.copy(), log.mag.copy()
    g[1000] = np.nan
    a[2000, 1] = np.inf
    m[3000:3005] = np.nan       # no new magnetometer reading
    m[3100] = (np.inf, 0.0, 0.0)  # a bad reading: rejected
    t[4000:] += 0.05            # a gap: integrated with the nominal step
    t[6000:] += 2.0             # a long gap: re-aligns
    t[8000] = t[7999]           # dt = 0
    t[9000:] -= 0.5             # time goes back
    return ImuLog(t, g, a, m, log.sample_rate)


def cases(load: bool = True):
    """(name, log, params) of every case (with load False: logs None, for the names)."""
    from imu_position.cli.process import load_params
    from imu_position.io.logs import load_log
    from imu_position.simulation.simulate import simulate
    for name in SCENARIOS:
        for seed in (0, 1):
            log = simulate(name, seed=seed).log if load else None
            yield f'{name}/{seed}/default', log, {}
            yield f'{name}/{seed}/rail', log, {'motion_profile': 'rail'}
            if seed == 0:
                yield f'{name}/{seed}/mag', log, {'use_magnetometer': True}
                yield f'{name}/{seed}/mahony_mag', log, {'filter_type': 'mahony',
                                                         'use_magnetometer': True,
                                                         'mahony_ki': 0.1}
                yield f'{name}/{seed}/madgwick_mag', log, {'filter_type': 'madgwick',
                                                           'use_magnetometer': True}
                yield f'{name}/{seed}/ned_tc', log, {'world_frame': 'ned', 'time_constant': 0.5,
                                                     'moving_accel_weight': 0.3}
                yield f'{name}/{seed}/oscillating', log, {'motion_profile': 'oscillating'}
                yield f'{name}/{seed}/filtint', log, {'integrate_filtered': True,
                                                      'motion_model': 'free',
                                                      'zupt_velocity_threshold': 0.0}
    gait = {'motion_profile': 'foot'}
    real_log = os.path.join(ROOT, 'test', 'data', 'ximu', 'straightLine.BIN')
    real = load_log(real_log) if load else None
    yield 'straightLine/foot', real, gait
    yield 'straightLine/default', real, {}
    yield 'straightLine/foot_mag', real, dict(gait, use_magnetometer=True)
    bad = with_faults(simulate('paper_bench', seed=0).log) if load else None
    yield 'faulty/default', bad, {}
    yield 'faulty/free_mag', bad, {'motion_model': 'free', 'use_magnetometer': True}


def run_case(name, log, params, engine='compiled') -> dict:
    from imu_position.fusion.batch import run_batch
    from imu_position.fusion.pipeline import PositionPipeline
    params = dict(params, engine=engine)
    out = {}
    r = run_batch(log, params)
    for k in ('position', 'orientation', 'velocity', 'stationary', 'linear_acceleration'):
        out[f'{name}|batch|{k}'] = getattr(r, k)
    out[f'{name}|batch|stats'] = sorted(r.stats.items())
    out[f'{name}|corrected|position'] = run_batch(log, params, corrected=True).position
    if name not in STREAMED:
        return out
    pipe = PositionPipeline(params)
    rows, corrections = [], []
    for sample in log.samples():
        e = pipe.update(sample)
        if e is None:
            rows.append([math.nan] * 27)
            continue
        rows.append([e.t, *e.orientation, *e.orientation_covariance.ravel(), *e.angular_velocity,
                     *e.linear_acceleration, *e.position, *e.velocity, float(e.stationary)])
        if e.correction is not None:
            corrections.append(np.column_stack([e.correction.t, e.correction.position]))
    out[f'{name}|update|estimates'] = np.array(rows)
    out[f'{name}|update|corrections'] = (np.concatenate(corrections) if corrections
                                         else np.zeros((0, 4)))
    th, ph = pipe.corrected_history()
    out[f'{name}|update|history'] = np.column_stack([th, ph])
    out[f'{name}|update|stats'] = sorted(pipe.stats.items())
    out[f'{name}|update|biases'] = np.array(list(pipe.gyro_bias) + list(pipe.acc_offset))
    return out


def compare(ref: dict, new: dict) -> int:
    if set(ref) != set(new):
        print('different cases:', sorted(set(ref) ^ set(new)))
        return 1
    differ = 0
    for key, a in ref.items():
        b = new[key]
        if isinstance(a, list):
            if a != b:
                print(f'DIFF {key}: {a} != {b}')
                differ += 1
            continue
        if a.shape != b.shape:
            print(f'DIFF {key}: shape {a.shape} != {b.shape}')
            differ += 1
        elif not np.array_equal(a, b, equal_nan=True):
            a, b = a.astype(float), b.astype(float)
            nan = ' (NaN in different places)' if (np.isnan(a) != np.isnan(b)).any() else ''
            print(f'DIFF {key}: max abs {np.nanmax(np.abs(a - b)):g}{nan}')
            differ += 1
    print(f'{len(ref) - differ} of {len(ref)} outputs bit-identical, {differ} differ')
    return 1 if differ else 0


def main(argv=None) -> int:
    import argparse
    import logging
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('action', choices=('save', 'compare'))
    ap.add_argument('file')
    ap.add_argument('--engine', choices=('compiled', 'python', 'both'), default='compiled',
                    help='engine(s) to run: compiled (numba), python (interpreted) or both '
                    '(save: one of the first two)')
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    if args.action == 'save' and args.engine == 'both':
        ap.error('save runs one engine')
    logging.getLogger('imu_position').setLevel(logging.ERROR)   # the fault case's warnings
    engines = ['compiled', 'python'] if args.engine == 'both' else [args.engine]
    status = 0
    for engine in engines:
        results = {}
        for name, log, params in cases():
            results.update(run_case(name, log, params, engine))
        if args.action == 'save':
            with open(args.file, 'wb') as f:
                pickle.dump(results, f)
            print(f'saved {len(results)} outputs to {args.file}')
            return 0
        with open(args.file, 'rb') as f:
            print(f'engine {engine}:')
            status |= compare(pickle.load(f), results)
    return status


if __name__ == '__main__':
    sys.exit(main())
