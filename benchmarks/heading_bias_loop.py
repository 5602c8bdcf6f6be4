"""Tried and not kept: the gyro's bias about the vertical from VQF's magnetometer correction.

    .venv/bin/python benchmarks/heading_bias_loop.py                  # gains 0, 0.25, 1
    .venv/bin/python benchmarks/heading_bias_loop.py --gains 0 0.1 0.25 0.5 1 2

VQF estimates the bias in motion from its inclination corrections only, so the part about the
vertical, which the accelerometer cannot see, is left to rests; with a bias b about the vertical
the 9D heading lags the field by b·tauMag. The magnetometer does see that axis: a proportional-
integral heading loop (Mahony's integral term, on that axis alone) integrates VQF's heading
disagreement into the bias along the world vertical in the sensor frame, I = gain / (2·tauMag)²
(gain 1: critically damped). Plain VQF 2.1 with its defaults, a sample at a time, the loop only
while VQF sees no magnetic disturbance; BROAD's 12 shipped trials, 9D total RMSE (degrees).

What it shows: the gain 1 that the loop's own design gives takes the translation group 1.61 ->
1.20° but the disturbed one 3.75 -> 3.88°, and trial 10's heading at its end 0.2 -> 1.2° off: a
heading error that comes from the field (a laboratory's field varies from place to place, and
the translation trials move through it) is integrated into the bias, and stays there after
the field is right again. Every gain makes the disturbed group worse (3.78° at 0.25, 3.76 at
0.1), so none stays at or under VQF on every group. 18 s; docs/estimator.md quotes it.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from imu_position import broad  # noqa: E402


def vqf_with_loop(log, gain: float) -> np.ndarray:
    """(N, 4) plain VQF's 9D quaternions, with the heading loop of the given gain (0: none)."""
    from vqf import VQF
    ts = 1.0 / log.sample_rate
    v = VQF(ts)
    gyro = np.ascontiguousarray(log.gyro, float)
    accel = np.ascontiguousarray(log.accel, float)
    mag = np.ascontiguousarray(np.nan_to_num(log.mag * 1e6), float)   # µT, 0: no reading
    tau = ts / v.coeffs['kMag']
    integral = gain / (4.0 * tau * tau)
    out = np.empty((len(gyro), 4))
    for i in range(len(gyro)):
        v.update(gyro[i], accel[i], mag[i])
        if gain and mag[i].any() and not v.getMagDistDetected():
            w, x, y, z = v.getQuat6D()
            up = np.array((2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))
            bias, _ = v.getBiasEstimate()
            step = integral * v.state['lastMagDisAngle'] * ts
            v.setBiasEstimate(np.asarray(bias) + step * up, -1.0)     # -1: VQF's P kept
        out[i] = v.getQuat9D()
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--gains', type=float, nargs='+', default=[0.0, 0.25, 1.0])
    args = ap.parse_args(argv)
    rows = {}
    for path in broad.trial_paths():
        trial = broad.load_trial(path)
        rows[trial.name] = [broad.errors(vqf_with_loop(trial.log, g), trial)['total_rmse_deg']
                            for g in args.gains]
    head = ' | '.join(f'gain {g:g}' for g in args.gains)
    print(f'| trial | {head} |\n|---|' + '---:|' * len(args.gains))
    for name, r in rows.items():
        print(f'| {name} | ' + ' | '.join(f'{x:.2f}' for x in r) + ' |')
    for group in broad.GROUPS + ('all',):
        sel = [r for n, r in rows.items() if group in ('all', broad.group_of(int(n[:2])))]
        print(f'| **{group}** | ' + ' | '.join(f'{x:.3f}' for x in np.mean(sel, axis=0))
              + ' |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
