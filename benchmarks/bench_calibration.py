"""Magnetometer calibration benchmark against known hard and soft iron.

Each seed draws a hard iron (tens of uT), a symmetric soft iron (axis scales +/-15 %,
cross terms +/-6 %) and a 60 s hand-held 'calibration dance' sampled at 66.5 Hz (the new
magnetometer readings per second measured in the real x-IMU log; the data sheet's 160 Hz
only helps), with x-IMU-grade noise (0.4 uT, measured) and 12-bit quantisation at +/-4 G.
It fits the ellipsoid (field magnitude known, 49 uT) and the offset-only sphere baseline,
and scores:
  offset error      |b_fit - b| / F
  soft-iron error   ||A_fit - A||_F / ||A||_F, A = D^-1 the symmetric truth
  heading error     RMS over 360 headings of a level sensor, tilt-compensated heading
                    vs truth; 'calibration' uses exact readings (the fit's own error),
                    'per reading' adds the sensor noise and quantisation (its floor is
                    noise / horizontal field), '16-average' averages 16 noisy readings
                    per heading (a quarter second, as any filter does)
Then a partial-coverage sweep: the same, with the tilt of the sensor limited, and three
single turns about x, y and z (the classic procedure, well determined at only ~43 % coverage).

    .venv/bin/python benchmarks/bench_calibration.py [--seeds 10] [--json out.json] [--figure fit.png]

Exits 1 when a target (offset < 1 %, soft iron < 1 %, heading < 1 deg RMS) is missed.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
import time

import numpy as np
from scipy.spatial.transform import Rotation

from imu_position.calibration import synthetic as sim
from imu_position.calibration.magnetometer import fit_ellipsoid, sphere_baseline
from imu_position.calibration.model import CalibrationError
from imu_position.units import RAD_TO_DEG

F = sim.FIELD_MAGNITUDE
MAG_RATE = 66.5


def heading(mag_sensor: np.ndarray, up_sensor: np.ndarray) -> np.ndarray:
    """Tilt-compensated heading (ENU yaw of the sensor x axis, rad) from field and up vectors."""
    up = up_sensor / np.linalg.norm(up_sensor, axis=1)[:, None]
    east = np.cross(mag_sensor, up)
    east /= np.linalg.norm(east, axis=1)[:, None]
    north = np.cross(up, east)
    return np.arctan2(north[:, 0], east[:, 0])


def heading_rms(correct, distortion, rng, noisy: bool, average: int = 1) -> float:
    yaw = np.radians(np.arange(360.0))
    rot = Rotation.from_euler('z', yaw[:, None]).as_matrix()
    if noisy:
        raw = np.mean([sim.mag_readings(rot, distortion, rng) for _ in range(average)], axis=0)
    else:
        h = np.einsum('nji,j->ni', rot, sim.world_field(F))
        raw = h @ distortion.distortion.T + distortion.offset
    up = np.tile([0.0, 0.0, 1.0], (360, 1))      # level: gravity along sensor z
    err = np.angle(np.exp(1j * (heading(correct(raw), up) - yaw)))
    return float(np.sqrt(np.mean(err ** 2)) * RAD_TO_DEG)


def score(fit, truth, rng) -> dict:
    a = truth.true_soft_iron
    return {
        'offset_err': float(np.linalg.norm(fit.offset - truth.offset) / F),
        'soft_err': float(np.linalg.norm(fit.soft_iron - a) / np.linalg.norm(a)),
        'heading_cal': heading_rms(fit.correct, truth, rng, noisy=False),
        'heading_noisy': heading_rms(fit.correct, truth, rng, noisy=True),
        'heading_avg16': heading_rms(fit.correct, truth, rng, noisy=True, average=16),
        'coverage': float(fit.coverage),
        'residual': float(fit.residual_rms),
    }


def uncalibrated(truth, rng) -> dict:
    return {'heading_cal': heading_rms(lambda m: m, truth, rng, noisy=False)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seeds', type=int, default=10)
    parser.add_argument('--json', help='also write the per-seed numbers here')
    parser.add_argument('--figure', help="write seed 0's before/after scatter (the paper's figure 3) here")
    args = parser.parse_args(argv)

    rows, started = [], time.perf_counter()
    for seed in range(args.seeds):
        rng = np.random.default_rng(seed)
        truth = sim.random_distortion(rng)
        _, rot = sim.tumbling_rotations(rng, duration=60.0, rate=MAG_RATE)
        raw = sim.mag_readings(rot, truth, rng)
        t0 = time.perf_counter()
        ellipsoid = fit_ellipsoid(raw, field_magnitude=F)
        fit_seconds = time.perf_counter() - t0
        rows.append({'seed': seed, 'points': int(np.isfinite(raw).all(axis=1).sum()),
                     'fit_seconds': fit_seconds,
                     'ellipsoid': score(ellipsoid, truth, rng),
                     'sphere': score(sphere_baseline(raw, F), truth, rng),
                     'none': uncalibrated(truth, rng)})

    if args.figure:
        from imu_position.calibration.apply import fit_calibration
        from imu_position.calibration.plot import plot_fit
        rng = np.random.default_rng(0)
        truth = sim.random_distortion(rng)
        _, rot = sim.tumbling_rotations(rng, duration=60.0, rate=MAG_RATE)
        raw = sim.mag_readings(rot, truth, rng)
        plot_fit(args.figure, raw, fit_calibration(raw, field_magnitude=F).calibration,
                 title='simulated 60 s calibration, seed 0: readings before and after calibration')

    def stat(method, key):
        v = np.array([r[method][key] for r in rows])
        return v.mean(), v.max()

    print(f'{args.seeds} seeds, 60 s tumbling with {MAG_RATE:g} magnetometer readings/s each '
          f'(~{np.mean([r["points"] for r in rows]):.0f} readings), F = {F * 1e6:g} uT, '
          f'noise {sim.MAG_NOISE * 1e6:g} uT, LSB {sim.MAG_LSB * 1e6:.3f} uT; '
          f'fit {np.mean([r["fit_seconds"] for r in rows]) * 1e3:.0f} ms mean\n')
    print('| method | offset error (% of F) mean / max | soft-iron error (%) mean / max '
          '| heading RMS, calibration (deg) mean / max | heading RMS, per reading (deg) mean / max '
          '| heading RMS, 16-average (deg) mean / max |')
    print('|---|---|---|---|---|---|')
    for method, name in (('ellipsoid', 'ellipsoid fit'), ('sphere', 'offset-only sphere (baseline)')):
        o, s, hc, hn, ha = (stat(method, k) for k in ('offset_err', 'soft_err', 'heading_cal',
                                                       'heading_noisy', 'heading_avg16'))
        print(f'| {name} | {o[0]:.3%} / {o[1]:.3%} | {s[0]:.3%} / {s[1]:.3%} '
              f'| {hc[0]:.3f} / {hc[1]:.3f} | {hn[0]:.3f} / {hn[1]:.3f} | {ha[0]:.3f} / {ha[1]:.3f} |')
    hu = stat('none', 'heading_cal')
    print(f'| no calibration | | | {hu[0]:.2f} / {hu[1]:.2f} | | |')
    cov = stat('ellipsoid', 'coverage')
    print(f'\ncoverage of the collections: mean {cov[0]:.0%}, min '
          f'{min(r["ellipsoid"]["coverage"] for r in rows):.0%}')

    print('\nPartial coverage (any heading, tilt limited, 1000 readings; or 3 x 400 readings turning once '
          'about x, y and z; 10 seeds). Errors are those of the fit forced through with the checks off '
          '(mean / max); "refused" counts seeds the default checks (coverage >= 30 %, condition <= 30) '
          'refuse:\n')
    print('| collection | coverage | condition number | offset error (% of F) | soft-iron error (%) '
          '| heading RMS, calibration (deg) | refused by default |')
    print('|---|---|---|---|---|---|---|')
    turn = np.linspace(0, 2 * np.pi, 400)[:, None]
    three_turns = np.concatenate([Rotation.from_euler(axis, turn).as_matrix() for axis in 'xyz'])
    patterns = [(f'tilt <= {t:g} deg', (lambda t: lambda rng: sim.limited_tilt_rotations(rng, 1000, t))(t))
                for t in (180.0, 90.0, 60.0, 45.0, 30.0)]
    patterns.append(('three turns (x, y, z)', lambda rng: three_turns))
    sweep = []
    for name, make in patterns:
        results, refused, reasons = [], 0, set()
        for seed in range(10):
            rng = np.random.default_rng(1000 + seed)
            truth = sim.random_distortion(rng)
            raw = sim.mag_readings(make(rng), truth, rng)
            try:
                fit_ellipsoid(raw, field_magnitude=F)
            except CalibrationError as exc:
                refused += 1
                reasons.add(re.sub(r'\s*\(.*', '', str(exc).split(':')[0]))
            try:
                forced = fit_ellipsoid(raw, field_magnitude=F, min_coverage=0.0, max_condition=np.inf,
                                       max_residual=np.inf)
                results.append({**score(forced, truth, rng), 'condition': forced.condition_number})
            except CalibrationError:
                pass        # not even an ellipsoid
        line = {'collection': name, 'refused': refused, 'reasons': sorted(reasons), 'fitted': len(results)}
        cells = []
        for key, fmt in (('coverage', '{:.0%}'), ('condition', '{:.0f}'), ('offset_err', '{:.2%}'),
                         ('soft_err', '{:.2%}'), ('heading_cal', '{:.3f}')):
            if results:
                v = np.array([r[key] for r in results])
                line[key] = (float(np.median(v)) if key == 'condition' else float(v.mean()), float(v.max()))
                cells.append(fmt.format(line[key][0]) if key in ('coverage', 'condition')
                             else f'{fmt.format(line[key][0])} / {fmt.format(line[key][1])}')
            else:
                cells.append('no ellipsoid')
        if len(results) < 10:
            cells[0] += f' ({10 - len(results)} not even an ellipsoid)'
        print(f'| {name} | ' + ' | '.join(cells) + f' | {refused}/10'
              + (f' ({"; ".join(sorted(reasons))})' if reasons else '') + ' |')
        sweep.append(line)

    worst = {k: max(r['ellipsoid'][k] for r in rows)
             for k in ('offset_err', 'soft_err', 'heading_cal', 'heading_avg16')}
    passed = (worst['offset_err'] < 0.01 and worst['soft_err'] < 0.01 and worst['heading_cal'] < 1.0
              and worst['heading_avg16'] < 1.0)
    print(f'\ntargets (worst seed): offset {worst["offset_err"]:.3%} < 1 %, soft iron '
          f'{worst["soft_err"]:.3%} < 1 %, heading {worst["heading_cal"]:.3f} deg (calibration) and '
          f'{worst["heading_avg16"]:.3f} deg (16-average) < 1 deg: '
          f'{"PASS" if passed else "FAIL"}  ({time.perf_counter() - started:.1f} s)')
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as f:
            json.dump({'seeds': rows, 'partial_coverage': sweep, 'passed': passed}, f, indent=1)
    return 0 if passed else 1


if __name__ == '__main__':
    sys.exit(main())
