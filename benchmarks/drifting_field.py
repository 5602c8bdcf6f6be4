"""The live hard-iron check against a disturbance that drifts with the sensor's place.

    .venv/bin/python benchmarks/drifting_field.py            # 12 seeds of 10-60 uT, about 20 s

A calibrated magnetometer on a sensor tumbling for 120 s (imu_position/testing/tumbling.py)
through a field that drifts from 30 s on (tumbling.drifting_field: amplitude on x and y, half
on z, periods of 48-90 s). Such a field is no hard iron, but over the time a fit needs it can
look like one. Per amplitude: the runs on which the check (calibration/field_check.py) took an
offset off, and for those the 9D heading RMS from 30 s with the defaults and with
mag_hard_iron_correction false. docs/estimator.md's known limits quote it.
"""
from __future__ import annotations

import logging
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from imu_position.evaluation import orientation_errors  # noqa: E402
from imu_position.fusion.pipeline import PositionPipeline  # noqa: E402
from imu_position.testing.tumbling import drifting_field, tumbling_log  # noqa: E402

AMPLITUDES = (10e-6, 20e-6, 30e-6, 45e-6, 60e-6)    # T
SEEDS = 12


def heading_rms(q, truth, keep) -> float:
    """deg: RMS of the heading error of q against the truth (both sensor -> ENU) where keep."""
    heading = orientation_errors(q, truth)[1]
    return float(np.sqrt(np.mean(heading[keep] ** 2)))


def main() -> int:
    logging.disable(logging.WARNING)
    print('| drift µT | runs with an offset taken off | heading RMS from 30 s, defaults / '
          'mag_hard_iron_correction false, °, per such run |')
    print('|---:|---:|---|')
    for amplitude in AMPLITUDES:
        taken = []
        for seed in range(SEEDS):
            log, truth = tumbling_log(seconds=120.0, seed=seed)
            log.mag += drifting_field(log.t, amplitude, seed)
            pipe = PositionPipeline({'use_magnetometer': True}, history_limit=0)
            q = pipe.run_rows(log.t, log.gyro, log.accel, log.mag)[:, 3:7]
            if pipe.hard_iron_removed_t is None:
                continue
            left = PositionPipeline({'use_magnetometer': True,
                                     'mag_hard_iron_correction': False}, history_limit=0)
            q_left = left.run_rows(log.t, log.gyro, log.accel, log.mag)[:, 3:7]
            keep = log.t >= 30.0
            taken.append(f'seed {seed}: {heading_rms(q, truth, keep):.1f} / '
                         f'{heading_rms(q_left, truth, keep):.1f}')
        print(f'| {amplitude * 1e6:.0f} | {len(taken)} of {SEEDS} | {"; ".join(taken) or "-"} |',
              flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
