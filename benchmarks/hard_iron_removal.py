"""A hard iron taken off the magnetometer's readings once the live check has found it.

    .venv/bin/python benchmarks/hard_iron_removal.py

BROAD's 12 shipped trials, 9D with the defaults (use_magnetometer on), with (15, -10, 8) uT
added to every reading (benchmarks/broad_witnesses.py's hard-iron witness). Per trial: when the
check (calibration/field_check.py) first found the offset and the estimator began to take it
off (mag_hard_iron_correction), how far the final centre is from the added offset, and the 9D
total RMSE over BROAD's movement mask from 30 s after that: the trial as recorded, with the hard
iron taken off (the defaults), and with it left in (mag_hard_iron_correction: false). Trials
where it is never found (too little turning, or a magnet that fits no sphere) say so. The whole
trial's figures are in docs/accuracy.md's witness table. About 5 s.
"""
from __future__ import annotations

import logging
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from imu_position import broad  # noqa: E402
from imu_position.fusion.pipeline import PositionPipeline  # noqa: E402

OFFSET = np.array([15e-6, -10e-6, 8e-6])      # T, as broad_witnesses.MAG_OFFSET
SETTLE_S = 30.0


def nine_d(log, correction: bool):
    pipe = PositionPipeline({'use_magnetometer': True, 'mag_hard_iron_correction': correction},
                            history_limit=0)
    return pipe.run_rows(log.t, log.gyro, log.accel, log.mag)[:, 3:7], pipe


def main() -> int:
    logging.disable(logging.WARNING)
    print('| trial | taken off from s | centre error uT | 9D from 30 s after: as recorded | '
          'taken off | left in |')
    print('|---|---:|---:|---:|---:|---:|')
    for path in broad.trial_paths():
        trial = broad.load_trial(path)
        iron = trial.perturbed(mag_offset=OFFSET).log
        q_taken, pipe = nine_d(iron, True)
        t0 = pipe.hard_iron_removed_t
        if t0 is None:
            print(f'| {trial.name} | never | - | - | - | - |')
            continue
        q_recorded, _ = nine_d(trial.log, True)
        q_left, _ = nine_d(iron, False)
        late = broad.BroadTrial(trial.name, trial.log, trial.quat, trial.position,
                                trial.movement & (trial.log.t > t0 + SETTLE_S))
        e = [broad.errors(q, late)['total_rmse_deg'] for q in (q_recorded, q_taken, q_left)]
        err = np.linalg.norm(pipe.field_fit.centre - OFFSET) * 1e6
        print(f'| {trial.name} | {t0:.1f} | {err:.1f} | {e[0]:.2f} | {e[1]:.2f} | {e[2]:.2f} |',
              flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
