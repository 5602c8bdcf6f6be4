"""BROAD as other sensors would have recorded it: the defaults against VQF 2.1 on the same trials
perturbed (imu_position.broad.BroadTrial.perturbed), the witnesses for data we do not have.

    .venv/bin/python benchmarks/broad_witnesses.py [--doc docs/accuracy.md] [--json FILE]

Each witness changes one thing about the sensor and keeps the optical truth: the x-IMU's
accelerometer noise, a lower sample rate, a slower magnetometer, an uncalibrated gyro. A rule
tuned to the shipped recordings would show here; so would one that only VQF's tuning suits.
"""
from __future__ import annotations

import argparse
import logging
import math
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, 'benchmarks'))

from imu_position import broad  # noqa: E402

MARKER_BEGIN = '<!-- BROAD witnesses: benchmarks/broad_witnesses.py --doc -->'
MARKER_END = '<!-- /BROAD witnesses -->'
OFF_GYRO = tuple(math.radians(v) for v in (3.0, -2.0, 2.5))
WIDE_LIMIT = {'gyro_bias_limit': math.radians(10.0)}
MAG_OFFSET = (15e-6, -10e-6, 8e-6)

# name, BroadTrial.perturbed's arguments, this package's parameters[, the 6D run keeps the
# log's magnetometer for the rest detector (the defaults on a log with one; BROAD's 6D has none)]
WITNESSES = (
    ('as shipped (285.7 Hz)', {}, {}),
    ('the x-IMU\'s accelerometer noise (0.15 m/s² white added)', {'accel_noise': 0.15}, {}),
    ('95 Hz (every third sample)', {'decimate': 3}, {}),
    ('a reading of the magnetometer every 4th sample (the straightLine log\'s)',
     {'mag_every': 4}, {}),
    ('a reading of the magnetometer every 14th sample (the oscillatory log\'s)',
     {'mag_every': 14}, {}),
    ('accelerometer off by (0.15, −0.10, 0.12) m/s² (the x-IMU model\'s 15 mg turn-on bias)',
     {'accel_offset': (0.15, -0.10, 0.12)}, {}),
    ('magnetometer not calibrated: (15, −10, 8) µT hard iron', {'mag_offset': MAG_OFFSET}, {}),
    ('the gyro warming up: its bias moves by (0.3, −0.3, 0.15) °/s × (1 − e^(−t / 30 s))',
     {'gyro_warmup': broad.WARMING_GYRO}, {}),
    ('gyro off by (3, −2, 2.5) °/s, the defaults', {'gyro_offset': OFF_GYRO}, {}),
    ('gyro off by (3, −2, 2.5) °/s, the defaults, 6D with the magnetometer in the log (read '
     'only by the rest detector)', {'gyro_offset': OFF_GYRO}, {}, True),
    ('gyro off by (3, −2, 2.5) °/s, gyro_bias_limit 10 °/s', {'gyro_offset': OFF_GYRO},
     WIDE_LIMIT),
)


def held(mag: np.ndarray) -> np.ndarray:
    """The latest reading held between readings (zeros before the first), as VQF is fed a
    magnetometer slower than its gyro."""
    out = np.zeros_like(mag)
    last = np.zeros(3)
    for i, m in enumerate(mag):
        if np.isfinite(m).all():
            last = m
        out[i] = last
    return out


def ours(log, params: dict, nine: bool, keep_mag: bool = False):
    """(orientation (N, 4), health reasons) of the defaults on a log, as run_batch runs it
    (6D: without the magnetometer, unless keep_mag)."""
    from broad_report import without_mag
    from imu_position.estimator import health
    from imu_position.fusion.pipeline import PositionPipeline
    if not nine and not keep_mag:
        log = without_mag(log)
    pipe = PositionPipeline({**params, 'use_magnetometer': nine}, history_limit=0)
    rows = pipe.run_rows(log.t, log.gyro, log.accel, log.mag)
    return rows[:, 3:7], health.assess(pipe)[1]


def figures(trial, params: dict, keep_mag: bool = False) -> dict:
    from imu_position.estimator.health import UNLEARNT_BIAS_PREFIX
    from imu_position.calibration.field_check import OFFSET_PREFIX
    from vqf import VQF
    log = trial.log
    q6, said6 = ours(log, params, False, keep_mag)
    q9, said9 = ours(log, params, True)
    out = {'ours 6D': broad.errors(q6, trial)['inclination_rmse_deg'],
           'ours 9D': broad.errors(q9, trial)['total_rmse_deg'],
           'bias unlearnt said': any(r.startswith(UNLEARNT_BIAS_PREFIX) for r in said6),
           'field offset said': any(r.startswith(OFFSET_PREFIX) for r in said9)}
    g, a = np.ascontiguousarray(log.gyro), np.ascontiguousarray(log.accel)
    out['VQF 6D'] = broad.errors(VQF(1.0 / log.sample_rate).updateBatch(g, a)['quat6D'],
                                 trial)['inclination_rmse_deg']
    m = np.ascontiguousarray(held(log.mag) * 1e6)
    out['VQF 9D'] = broad.errors(VQF(1.0 / log.sample_rate).updateBatch(g, a, m)['quat9D'],
                                 trial)['total_rmse_deg']
    return out


def run(trials) -> dict:
    results = {}
    for name, change, params, *keep_mag in WITNESSES:
        rows = {}
        for trial in trials:
            rows[trial.name] = figures(trial.perturbed(seed=trial.number, **change), params,
                                       bool(keep_mag))
        results[name] = rows
        print(f'{name}: done', file=sys.stderr, flush=True)
    return results


def table(results: dict) -> str:
    groups = broad.GROUPS + ('all',)
    lines = ['| witness | ' + ' | '.join(groups) + ' | said: gyro bias not learnt (6D) / '
             'magnetometer not calibrated (9D) |', '|---|' + '---:|' * (len(groups) + 1)]
    for name, rows in results.items():
        cells = []
        for group in groups:
            rs = [r for n, r in rows.items() if group in ('all', broad.group_of(int(n[:2])))]
            mean = {k: float(np.mean([r[k] for r in rs])) for k in
                    ('ours 6D', 'ours 9D', 'VQF 6D', 'VQF 9D')}
            cells.append(f'{mean["ours 6D"]:.2f} / {mean["ours 9D"]:.2f} '
                         f'({mean["VQF 6D"]:.2f} / {mean["VQF 9D"]:.2f})')
        unlearnt = sum(r['bias unlearnt said'] for r in rows.values())
        offset = sum(r['field offset said'] for r in rows.values())
        lines.append(f'| {name} | ' + ' | '.join(cells)
                     + f' | {unlearnt} / {offset} of {len(rows)} |')
    return '\n'.join(lines) + '\n'


def write_doc(path: str, text: str, seconds: float) -> None:
    from broad_report import write_section
    write_section(
        path, MARKER_BEGIN, MARKER_END, 'BROAD as other sensors would have recorded it',
        'The 12 shipped trials as other sensors would have recorded them, the optical truth '
        'unchanged (`BroadTrial.perturbed`). Each cell: the defaults\' 6D inclination / 9D '
        'total RMSE, mean over the group, degrees, and in brackets VQF 2.1\'s with its '
        'defaults on the same data (a slower magnetometer is held between readings for it). '
        'The last column counts the runs whose /diagnostics (and `imu-position process`) say '
        'the gyro bias is not learnt (6D) or the magnetometer is not calibrated (9D).',
        '.venv/bin/python benchmarks/broad_witnesses.py --doc docs/accuracy.md', text, seconds)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--doc', help='rewrite the witnesses section of this markdown file')
    ap.add_argument('--json', help='write the figures here')
    args = ap.parse_args(argv)
    logging.disable(logging.WARNING)
    t0 = time.perf_counter()
    trials = [broad.load_trial(p) for p in broad.trial_paths()]
    results = run(trials)
    from broad_report import emit
    emit(table(results), results, args, write_doc, t0)
    return 0


if __name__ == '__main__':
    sys.exit(main())
