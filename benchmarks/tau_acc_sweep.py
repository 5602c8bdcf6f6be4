"""The accelerometer time constant of the default attitude engine, on truth and on a proxy.

    .venv/bin/python benchmarks/tau_acc_sweep.py                 # 3, 2, 1.5, 1 s
    .venv/bin/python benchmarks/tau_acc_sweep.py --taus 3 1

For each `vqf_tau_acc`: the mean 6D inclination RMSE per BROAD group (real IMU, optical truth,
the 12 shipped trials) with the defaults otherwise, and the tilt RMS of x-io's oscillatory log
against the x-IMU's on-board AHRS (a Madgwick-type filter with a fixed gain: a reference, not
truth). A shorter time constant follows the accelerometer faster: it agrees better with a
fixed-gain filter and takes sustained linear acceleration for gravity (BROAD's translation
trials). docs/estimator.md quotes the table.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from imu_position import broad  # noqa: E402
from imu_position.fusion.batch import run_batch  # noqa: E402
from imu_position.motion_scores import orientation_score  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def broad_means(trials, params) -> dict:
    from broad_report import without_mag
    per_group = {}
    for trial in trials:
        q = run_batch(without_mag(trial.log), params).orientation
        per_group.setdefault(trial.group, []).append(
            broad.errors(q, trial)['inclination_rmse_deg'])
    means = {g: float(np.mean(v)) for g, v in per_group.items()}
    means['all'] = float(np.mean([x for v in per_group.values() for x in v]))
    return means


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--taus', type=float, nargs='+', default=[3.0, 2.0, 1.5, 1.0])
    args = parser.parse_args(argv)
    import logging
    logging.getLogger('imu_position').setLevel(logging.ERROR)   # the trials' own warnings
    from motion_report import oscillatory_log
    trials = [broad.load_trial(p)
              for p in broad.trial_paths(os.path.join(ROOT, 'test', 'data', 'broad'))]
    log, ahrs = oscillatory_log()
    groups = sorted({t.group for t in trials})
    print('| vqf_tau_acc s | ' + ' | '.join(f'BROAD {g} 6D °' for g in groups)
          + ' | BROAD all 6D ° | oscillatory tilt vs on-board AHRS ° |')
    print('|' + '---|' * (len(groups) + 3))
    for tau in args.taus:
        params = {'vqf_tau_acc': tau}
        means = broad_means(trials, params)
        tilt = orientation_score(run_batch(log, params).orientation, ahrs)['tilt_rms_deg']
        print(f'| {tau:g} | ' + ' | '.join(f'{means[g]:.2f}' for g in groups)
              + f' | {means["all"]:.2f} | {tilt:.2f} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
