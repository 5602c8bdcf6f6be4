#!/usr/bin/env python3
"""Motions nobody tuned on: the profiles on random linear units and random foot-mounted walks.

Acceptance uses data we do not have, so the profiles are probed on motions drawn at random
from wide ranges, not on the shipped logs or the named scenarios:

* rail units: `accuracy_report.random_scenarios` (the paper's pattern and 2D waypoint paths
  with random step, speed, acceleration, mounting and heading) with seeds it does not use,
  at 512 and 256 Hz and with the 1 mg/√Hz accelerometer of the stress test. A run is
  flagged when its mean step error is more than twice its noise floor; the column "said"
  counts the warnings the run logged (a cruise longer than the timeout, no rest for long).
* foot walks: `motions.walk` with a random gait and mounting (`motions.random_gait`: stance
  0.25-0.7 s, swing 0.45-0.9 s, toe-off 20-50°, heel strike 10-30°, roll and pitch ±20° on
  the shoe, any yaw), level and stairs;
  the worst stance height error and the end error after one fitted yaw, the foot profile
  against x-io's gait tracking (offline) and the defaults.

    .venv/bin/python benchmarks/held_out.py [--units 24] [--walks 12] [--doc docs/accuracy.md]
"""
from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from dataclasses import replace

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))

from imu_position.evaluation import Estimate, score, turned_onto  # noqa: E402
from imu_position.fusion.batch import run_batch  # noqa: E402
from imu_position.simulation import XimuSensorModel, motions, simulate  # noqa: E402

MARKER = '<!-- held-out: benchmarks/held_out.py --doc -->'
END_MARKER = '<!-- /held-out -->'
UNIT_RUNS = (   # (seed of random_scenarios, rate Hz, accelerometer noise g/√Hz or None)
    (7, 512.0, None), (11, 256.0, None), (23, 512.0, None), (5, 512.0, 0.001))


class _Said(logging.Handler):
    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages = []

    def emit(self, record):
        self.messages.append(record.getMessage())


def rail_units(count: int) -> list:
    import accuracy_report
    rows = []
    # the kernel compiles (and says so) at its first run after a change: not a run's warning
    run_batch(simulate('long_static', seed=0).log)
    said = _Said()
    fusion_log = logging.getLogger('imu_position.fusion')
    fusion_log.addHandler(said)
    fusion_log.setLevel(logging.WARNING)
    fusion_log.propagate = False        # counted here, not printed
    for seed, rate, noise in UNIT_RUNS:
        model = XimuSensorModel()
        if noise:
            model = replace(model, accel_noise_density=noise)
        for k, (traj, text) in enumerate(accuracy_report.random_scenarios(count, seed=seed,
                                                                           rate_hz=rate)):
            sim = simulate(traj, seed=1000 + k, model=model)
            said.messages.clear()
            b = run_batch(sim.log, {'motion_profile': 'rail'})
            sc = score(Estimate(b.t, b.position, b.orientation), sim.truth,
                       accel_noise_density=model.accel_noise_density_si)
            rows.append({'seed': seed, 'rate': rate, 'noise': noise, 'k': k, 'text': text,
                         'mean': sc.mean_abs_step_error_pct, 'floor': sc.floor_mean_step_pct,
                         'end_m': sc.end_error_m, 'said': len(said.messages),
                         'timed_out': b.stats.get('cruises_timed_out', 0)})
    fusion_log.removeHandler(said)
    fusion_log.propagate = True
    return rows


def foot_walks(count: int, seed: int = 1, rate: float = 256.0) -> list:
    import xio_methods
    rng = np.random.default_rng(seed)
    rows = []
    for k in range(count):
        gait = motions.random_gait(rng)
        kind = 'level' if k % 2 == 0 else 'stairs'
        traj = motions.walk(rate, variant=k, kind=kind, **gait)
        sim = simulate(traj, seed=500 + k, rate_hz=rate)
        row = {'k': k, 'kind': kind, **gait}
        for name in ('foot', 'x-io', 'defaults'):
            if name == 'x-io':
                pos = xio_methods.gait_tracking(sim.log)[0]
            else:
                b = run_batch(sim.log, {'motion_profile': 'foot'} if name == 'foot' else {})
                pos = b.position
                if name == 'defaults':
                    row['defaults name foot'] = bool(b.stats.get('walks_seen', 0))
            at = [int(round((s.t_end + min(0.2, 0.5 * gait['stance_s'])) * rate))
                  for s in traj.steps]
            e = turned_onto(pos[at], traj.position[at])[0] - traj.position[at]
            row[name] = (float(np.abs(e[:, 2]).max()), float(np.linalg.norm(e[-1])))
        rows.append(row)
    return rows


def unit_table(rows: list) -> list:
    lines = ['| runs (seed, rate, accelerometer noise) | units | mean step error %, median '
             '(worst) | over twice the noise floor | of those, said | runs that said anything |',
             '|---|---:|---|---:|---:|---:|']
    for seed, rate, noise in UNIT_RUNS:
        rs = [r for r in rows if (r['seed'], r['rate'], r['noise']) == (seed, rate, noise)]
        bad = [r for r in rs if r['mean'] > 2 * r['floor']]
        sensor = f'{noise * 1e3:.2f} mg/√Hz' if noise else 'x-IMU 0.75 mg/√Hz'
        lines.append(
            f'| {seed}, {rate:.0f} Hz, {sensor} '
            f'| {len(rs)} | {np.median([r["mean"] for r in rs]):.1f} '
            f'({max(r["mean"] for r in rs):.1f}) | {len(bad)} | '
            f'{sum(1 for r in bad if r["said"])} | {sum(1 for r in rs if r["said"])} |')
    lines.append('')
    bad = [r for r in rows if r['mean'] > 2 * r['floor']]
    if bad:
        lines.append('Over twice the floor:')
        lines.append('')
        for r in bad:
            noise = f', {r["noise"] * 1e3:.2f} mg/√Hz' if r['noise'] else ''
            why = ('a cruise longer than the timeout, said' if r['timed_out']
                   else 'said' if r['said'] else 'not said')
            lines.append(f'* seed {r["seed"]} #{r["k"]} ({r["rate"]:.0f} Hz{noise}): '
                         f'{r["text"]}: {r["mean"]:.1f} % (floor {r["floor"]:.1f} %), {why}')
        lines.append('')
    return lines


def walk_table(rows: list) -> list:
    lines = ['| walk | gait: stance / swing s, toe-off / heel strike ° | mount roll / pitch / '
             'yaw ° | foot: worst height m, end m | x-io gait tracking | defaults | the '
             'defaults name foot |',
             '|---|---|---|---|---|---|---|']
    for r in rows:
        m = r['mount_rpy_deg']
        lines.append(f'| {r["k"]} {r["kind"]} | {r["stance_s"]:.2f} / {r["swing_s"]:.2f}, '
                     f'{r["toe_off_pitch_deg"]:.0f} / {r["heel_strike_pitch_deg"]:.0f} | '
                     f'{m[0]:.0f} / {m[1]:.0f} / {m[2]:.0f} | '
                     + ' | '.join(f'{r[n][0]:.2f}, {r[n][1]:.2f}' for n in ('foot', 'x-io',
                                                                           'defaults'))
                     + f' | {"yes" if r["defaults name foot"] else "no"} |')
    foot_h = [r['foot'][0] for r in rows]
    lines += ['', f'Foot profile: worst stance height {max(foot_h):.2f} m; height worse than '
              f'x-io on {sum(r["foot"][0] > r["x-io"][0] for r in rows)} of {len(rows)}, end '
              f'error worse on {sum(r["foot"][1] > r["x-io"][1] for r in rows)} of {len(rows)}. '
              f'The defaults name foot on {sum(r["defaults name foot"] for r in rows)} of '
              f'{len(rows)}.',
              '']
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--units', type=int, default=24, help='random units per run (4 runs)')
    ap.add_argument('--walks', type=int, default=12, help='random walks')
    ap.add_argument('--doc', help='write the tables as the held-out section of this file')
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    t0 = time.time()
    from accuracy_report import code_version
    version = code_version()
    units = rail_units(args.units)
    walks = foot_walks(args.walks)
    lines = [MARKER, '## Held-out motions: random rail units and foot walks', '',
             'Motions drawn at random from wide ranges, none of them tuned on '
             '(benchmarks/held_out.py has the ranges). Regenerate: `.venv/bin/python '
             f'benchmarks/held_out.py --units {args.units} --walks {args.walks} --doc '
             f'docs/accuracy.md` (code {version}, '
             f'{time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}, {time.time() - t0:.0f} s).',
             '',
             '### Random linear and 2D units, `--profile rail`', '']
    lines += unit_table(units)
    lines += [f'### Random foot-mounted walks ({args.walks}, 256 Hz), after one fitted yaw', '']
    lines += walk_table(walks)
    lines.append(END_MARKER)
    text = '\n'.join(lines)
    print(text)
    if args.doc:
        with open(args.doc, encoding='utf-8') as f:
            doc = f.read()
        if MARKER in doc:
            head, rest = doc.split(MARKER, 1)
            tail = rest.split(END_MARKER, 1)[1] if END_MARKER in rest else ''
            doc = head + text + tail
        else:
            doc = doc.rstrip('\n') + '\n\n' + text + '\n'
        with open(args.doc, 'w', encoding='utf-8') as f:
            f.write(doc)
    return 0


if __name__ == '__main__':
    sys.exit(main())
