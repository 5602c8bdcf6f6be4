"""Live-chain variants on the simulated bench, scored against truth (docs/estimator.md tables).

    .venv/bin/python benchmarks/estimator_ablation.py                    # the ablation table
    .venv/bin/python benchmarks/estimator_ablation.py --scenario square_2d --seeds 5
    .venv/bin/python benchmarks/estimator_ablation.py --params '{"motion_model": "free"}' --steps

Each row: mean over seeds of the mean |per-step error|, the worst step, and the worst over seeds
of return-to-start/end error and lateral/vertical drift; orientation RMS after the first second.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from imu_position import evaluation as ev
from imu_position.fusion.batch import run_batch
from imu_position.simulation import XimuSensorModel, simulate

VARIANTS = [
    ('defaults', {}, 'live'),
    ('rail_constraint: false', {'rail_constraint': False}, 'live'),
    ('motion_model: free', {'motion_model': 'free'}, 'live'),
    ('free, deadband 0', {'motion_model': 'free', 'deadband': 0.0}, 'live'),
    ('free + integrate_filtered', {'motion_model': 'free', 'integrate_filtered': True}, 'live'),
    ('drift_correction: false', {'drift_correction': False}, 'live'),
    ('moving_accel_weight: 1', {'moving_accel_weight': 1.0}, 'live'),
    ('mahony', {'filter_type': 'mahony'}, 'live'),
    ('madgwick', {'filter_type': 'madgwick'}, 'live'),
    ('paper mode', {}, 'paper'),
]


def evaluate(scenario, params, mode, seeds, show_steps=False):
    density = XimuSensorModel().accel_noise_density_si
    scores = []
    for seed in range(seeds):
        sim = simulate(scenario, seed=seed)
        r = run_batch(sim.log, params, mode=mode)
        sc = ev.score(ev.Estimate(r.t, r.position, r.orientation), sim.truth,
                      accel_noise_density=density)
        scores.append(sc)
        if show_steps:
            print(f'  seed {seed}: steps ' + ' '.join(f'{s.along_error_pct:+.1f}' for s in sc.steps)
                  + f' | return {sc.return_to_start_m * 100:.1f} cm, end {sc.end_error_m * 100:.1f} cm')
    return ev.aggregate(scores)


def row(label, agg):
    return (f"| {label} | {agg['mean_abs_step_error_pct']:.2f} | {agg['worst_step_error_pct_max']:.2f} | "
            f"{np.nanmax([agg['return_to_start_m_max'], agg['end_error_m_max']]) * 100:.2f} | "
            f"{agg['lateral_drift_m_max'] * 100:.2f} / {agg['vertical_drift_m_max'] * 100:.2f} | "
            f"{agg['tilt_rms_deg']:.2f} | {agg['heading_rms_deg']:.2f} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--scenario', default='paper_bench')
    ap.add_argument('--seeds', type=int, default=5)
    ap.add_argument('--params', help='one JSON parameter set instead of the ablation list')
    ap.add_argument('--mode', default='live', choices=('live', 'paper'))
    ap.add_argument('--steps', action='store_true', help='print per-step errors per seed')
    args = ap.parse_args(argv)
    variants = VARIANTS if args.params is None else [(args.params, json.loads(args.params), args.mode)]
    t0 = time.time()
    print(f'{args.scenario}, seeds 0-{args.seeds - 1}')
    print('| variant | mean \\|step\\| % | worst step % | return/end max cm | lateral / vertical '
          'max cm | tilt ° | heading ° |')
    print('|---|---:|---:|---:|---:|---:|---:|')
    for label, params, mode in variants:
        agg = evaluate(args.scenario, params, mode, args.seeds, args.steps)
        print(row(label, agg), flush=True)
    print(f'({time.time() - t0:.0f} s)', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
