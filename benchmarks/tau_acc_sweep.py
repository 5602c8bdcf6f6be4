"""The accelerometer time constant of the default attitude engine, on truth and on a proxy.

    .venv/bin/python benchmarks/tau_acc_sweep.py                 # 3, 2, 1.5, 1 s
    .venv/bin/python benchmarks/tau_acc_sweep.py --taus 3 1
    .venv/bin/python benchmarks/tau_acc_sweep.py --taus --adaptive 80 120   # tried, not kept

For each `vqf_tau_acc`: the mean 6D inclination RMSE per BROAD group (real IMU, optical truth,
the 12 shipped trials) with the defaults otherwise, and on x-io's oscillatory log the tilt RMS
against the x-IMU's on-board AHRS (a Madgwick-type filter with a fixed gain: a reference, not
truth) and the tilt off gravity as its final rest begins (the estimate then against the
accelerometer's mean over the rest's first second: truth, for one instant, of the error the
motion left). A shorter time constant follows the accelerometer faster: it carries less of
the gyro's error out of a fast motion and takes sustained linear acceleration for gravity
(BROAD's translation trials). docs/estimator.md quotes the table.

--adaptive C: plain VQF (its own rest detection, a sample at a time) whose time constant
follows the motion, tau = C · |a_lin| / |ω| (m/s² against °/s, both RMS over the last second,
the linear acceleration from VQF's own attitude) within 1-3 s: the gyro's scale and cross-axis
errors grow with the rate, so trust the accelerometer more where the sensor turns fast and
accelerates little. Printed next to plain VQF at a fixed 3 s.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from imu_position import broad  # noqa: E402
from imu_position.fusion.batch import run_batch  # noqa: E402
from imu_position.motion_scores import (orientation_score, still_spans,  # noqa: E402
                                        tilt_off_gravity)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def broad_means(trials, quaternions) -> dict:
    """Mean 6D inclination RMSE per group and over all trials; quaternions(log) -> (N, 4)."""
    from broad_report import without_mag
    per_group = {}
    for trial in trials:
        q = quaternions(without_mag(trial.log))
        per_group.setdefault(trial.group, []).append(
            broad.errors(q, trial)['inclination_rmse_deg'])
    means = {g: float(np.mean(v)) for g, v in per_group.items()}
    means['all'] = float(np.mean([x for v in per_group.values() for x in v]))
    return means


def adaptive_vqf(log, c: float, t_min: float = 1.0, t_max: float = 3.0,
                 window: float = 1.0) -> np.ndarray:
    """(N, 4) plain VQF's 6D quaternions with the adaptive time constant (module docstring);
    c = 0 is a fixed t_min, c = None a fixed t_max."""
    import math
    from vqf import VQF
    from imu_position import quaternion as Q
    ts = float(np.median(np.diff(log.t)))
    v = VQF(ts, tauAcc=t_max)
    gyro = np.ascontiguousarray(log.gyro, float)
    accel = np.ascontiguousarray(log.accel, float)
    out = np.empty((len(gyro), 4))
    k = 1.0 - math.exp(-ts / window)
    lin2 = rate2 = 0.0
    tau = t_max
    for i, (w, a) in enumerate(zip(gyro, accel)):
        if c is not None:
            lx, ly, lz = Q.rotate(tuple(v.getQuat6D()), tuple(a))
            lz -= 9.80665
            lin2 += k * (lx * lx + ly * ly + lz * lz - lin2)
            rate2 += k * (float(w @ w) - rate2)
            deg = math.degrees(math.sqrt(rate2))
            new = t_max if deg < 1e-6 else min(t_max, max(t_min, c * math.sqrt(lin2) / deg))
            if abs(new - tau) > 0.02 * tau:
                v.setTauAcc(new)
                tau = new
        v.update(w, a)
        out[i] = v.getQuat6D()
    return out


def after_motion(log, q) -> float:
    """The oscillatory log's tilt off gravity as its final rest begins (module docstring)."""
    a, _ = still_spans(log.gyro, log.sample_rate)[-1]
    return tilt_off_gravity(q, log.accel, a, a + int(round(log.sample_rate)), at=a)


def print_table(first: str, groups, rows) -> None:
    """A markdown table: rows of (name, BROAD means by group, oscillatory tilt against the
    on-board AHRS, off gravity after the motion)."""
    print(f'| {first} | ' + ' | '.join(f'BROAD {g} 6D °' for g in groups)
          + ' | BROAD all 6D ° | oscillatory tilt vs on-board AHRS ° '
            '| oscillatory off gravity after the motion ° |')
    print('|' + '---|' * (len(groups) + 4))
    for name, means, tilt, off in rows:
        print(f'| {name} | ' + ' | '.join(f'{means[g]:.2f}' for g in groups)
              + f' | {means["all"]:.2f} | {tilt:.2f} | {off:.2f} |', flush=True)


def adaptive_rows(trials, log, ahrs, constants):
    for c in [None] + list(constants):
        means = broad_means(trials, lambda lg, c=c: adaptive_vqf(lg, c))
        q = adaptive_vqf(log, c)
        yield (('fixed 3 s' if c is None else f'adaptive, C = {c:g}'), means,
               orientation_score(q, ahrs)['tilt_rms_deg'], after_motion(log, q))


def fixed_rows(trials, log, ahrs, taus):
    for tau in taus:
        params = {'vqf_tau_acc': tau}
        means = broad_means(trials, lambda lg, p=params: run_batch(lg, p).orientation)
        q = run_batch(log, params).orientation
        yield f'{tau:g}', means, orientation_score(q, ahrs)['tilt_rms_deg'], after_motion(log, q)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--taus', type=float, nargs='*', default=[3.0, 2.0, 1.5, 1.0])
    parser.add_argument('--adaptive', type=float, nargs='*', default=[],
                        help='constants C of the adaptive time constant (tried, not kept)')
    args = parser.parse_args(argv)
    import logging
    logging.getLogger('imu_position').setLevel(logging.ERROR)   # the trials' own warnings
    from motion_report import oscillatory_log
    trials = [broad.load_trial(p)
              for p in broad.trial_paths(os.path.join(ROOT, 'test', 'data', 'broad'))]
    log, ahrs = oscillatory_log()
    groups = sorted({t.group for t in trials})
    if args.taus:
        print_table('vqf_tau_acc s', groups, fixed_rows(trials, log, ahrs, args.taus))
    if args.adaptive:
        print()
        print_table('plain VQF, tau_acc', groups, adaptive_rows(trials, log, ahrs, args.adaptive))
    return 0


if __name__ == '__main__':
    sys.exit(main())
