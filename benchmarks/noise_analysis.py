#!/usr/bin/env python3
"""Measure the real x-IMU's noise at rest and document the simulator's sensor model.

    .venv/bin/python benchmarks/noise_analysis.py [--bin test/data/ximu/straightLine.BIN]
        [--out docs/sensor_model.md] [--figures docs/figures]

Finds the stationary periods of the log with a simple detector (moving rms of the angular
rate and moving standard deviation of |a| over 0.5 s below thresholds, kept when >= 3 s),
then per period and axis: mean, rms about the mean, overlapping Allan deviation (white-noise
density from the -1/2 slope, bias-instability floor from the minimum), Welch PSD density,
magnetometer update rate and noise. Writes docs/sensor_model.md (measured values, then the
model table with the source of each value) and docs/figures/allan_real_log.png.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from imu_position.simulation.allan import allan_deviation, psd_density  # noqa: E402
from imu_position.simulation.sensor_model import XimuSensorModel, describe_model  # noqa: E402

G = 9.80665
RATE = 256.0        # straightLine.BIN: 256 inertial packets per 1 Hz date/time packet (spec A13)


def load_bin(path):
    """gyro °/s, accel g, mag G arrays of the calibrated inertial packets of a .BIN."""
    from imu_position.protocol.decoder import XimuDecoder
    from imu_position.protocol.packets import InertialMagPacket
    dec = XimuDecoder()
    with open(path, 'rb') as f:
        recs = dec.feed(f.read()) + dec.finish()
    ins = [r for r in recs if isinstance(r, InertialMagPacket)]
    raw = np.array([r.raw for r in ins], dtype=float)
    return raw[:, 0:3] / 16.0, raw[:, 3:6] / 2048.0, raw[:, 6:9] / 2048.0


def moving(x, n, fn):
    pad = n // 2
    xp = np.pad(x, (pad, n - 1 - pad), mode='edge')
    win = np.lib.stride_tricks.sliding_window_view(xp, n)
    return fn(win, axis=-1)


def stationary_periods(gyro, accel, rate, window_s=0.5, gyro_rms_max=2.0, accel_std_max=0.02,
                       min_duration_s=3.0, trim_s=0.25):
    """[(i0, i1)] sample ranges at rest: moving rms |ω| < 2 °/s and moving std |a| < 20 mg."""
    n = int(window_s * rate)
    w_rms = np.sqrt(moving(np.sum(gyro ** 2, axis=1), n, np.mean))
    a_std = moving(np.linalg.norm(accel, axis=1), n, np.std)
    still = (w_rms < gyro_rms_max) & (a_std < accel_std_max)
    periods = []
    i = 0
    trim = int(trim_s * rate)
    while i < len(still):
        if still[i]:
            j = i
            while j < len(still) and still[j]:
                j += 1
            if (j - i) / rate >= min_duration_s:
                periods.append((i + trim, j - trim))
            i = j
        else:
            i += 1
    return periods


def analyse(gyro, accel, mag, rate, periods):
    rows = []
    for i0, i1 in periods:
        g, a, m = gyro[i0:i1], accel[i0:i1], mag[i0:i1]
        # magnetometer: a new reading is a change of value (repeats between updates)
        new = np.ones(len(m), bool)
        new[1:] = np.any(np.diff(m, axis=0) != 0, axis=1)
        mn = m[new]
        t_new = np.flatnonzero(new) / rate
        # linear detrend against slow sway before the rms of the mag noise
        coef = np.polyfit(t_new, mn, 1)
        resid = mn - (np.outer(t_new, coef[0]) + coef[1])
        ta, adev_a = allan_deviation(a, rate)
        tg, adev_g = allan_deviation(g, rate)
        short = ta <= 0.1
        rows.append({
            'start_s': i0 / rate, 'end_s': i1 / rate, 'duration_s': (i1 - i0) / rate,
            'gyro_mean': g.mean(0), 'gyro_std': g.std(0),
            'accel_mean': a.mean(0), 'accel_std': a.std(0),
            'accel_norm_mean': float(np.linalg.norm(a, axis=1).mean()),
            # gyro: foot sway shows from τ ≈ 20 ms on, so only the first cluster is used (upper bound)
            'gyro_density_allan': adev_g[0] * math.sqrt(tg[0]),
            'accel_density_allan': np.median(adev_a[short] * np.sqrt(ta[short])[:, None], axis=0),
            'gyro_density_psd': psd_density(g, rate, band=(30.0, 128.0)),
            'accel_density_psd': psd_density(a, rate, band=(10.0, 128.0)),
            'gyro_adev_min': adev_g.min(0), 'gyro_adev_min_tau': tg[np.argmin(adev_g, axis=0)],
            'accel_adev_min': adev_a.min(0), 'accel_adev_min_tau': ta[np.argmin(adev_a, axis=0)],
            'allan': (ta, adev_a, tg, adev_g),
            'mag_rate_hz': new.sum() / ((i1 - i0) / rate),
            'mag_noise': resid.std(0),
            'mag_norm': float(np.linalg.norm(mn, axis=1).mean()),
            'dip_deg': float(np.degrees(np.arcsin(np.clip(
                -np.sum(mn * a[new], axis=1) / np.linalg.norm(mn, axis=1)
                / np.linalg.norm(a[new], axis=1), -1, 1))).mean()),
        })
    return rows


def fmt3(v, f='{:.4f}'):
    return ' / '.join(f.format(x) for x in v)


def write_report(rows, out_path, fig_rel, bin_path, total_samples):
    model = XimuSensorModel()
    w = []
    w.append('# x-IMU sensor model: measured noise and the simulator\'s values\n')
    w.append('Regenerate: `.venv/bin/python benchmarks/noise_analysis.py` '
             '(writes this file and `docs/figures/allan_real_log.png`).\n')
    w.append(f'Data: `{bin_path}` ({total_samples} calibrated inertial packets at 256 Hz, '
             'decoded with `imu_position.protocol`; a foot-mounted x-IMU, so "rest" is a person '
             'standing still — body sway adds low-frequency motion, which is why the white-noise '
             'densities are read at short τ and the drift terms are upper bounds).\n')
    w.append('Stationary detector: moving rms of |ω| < 2 °/s and moving std of |a| < 20 mg over '
             '0.5 s, periods ≥ 3 s kept, 0.25 s trimmed at each end.\n')
    w.append('## Measured at rest (per axis X / Y / Z)\n')
    w.append('| quantity | ' + ' | '.join(f'period {k + 1}: {r["start_s"]:.1f}–{r["end_s"]:.1f} s'
                                          for k, r in enumerate(rows)) + ' |')
    w.append('|---|' + '---|' * len(rows))

    def line(name, key, f='{:.4f}', scale=1.0):
        w.append(f'| {name} | ' + ' | '.join(fmt3(np.atleast_1d(r[key]) * scale, f) for r in rows) + ' |')
    line('gyro mean (°/s)', 'gyro_mean', '{:.3f}')
    line('gyro rms about mean (°/s)', 'gyro_std', '{:.3f}')
    line('gyro white noise, Allan at τ = 1/256 s (°/s/√Hz)', 'gyro_density_allan', '{:.4f}')
    line('gyro white noise, PSD 30–128 Hz (°/s/√Hz)', 'gyro_density_psd', '{:.4f}')
    line('gyro Allan minimum (°/s)', 'gyro_adev_min', '{:.4f}')
    line('gyro τ of the minimum (s)', 'gyro_adev_min_tau', '{:.2f}')
    line('accel mean (mg)', 'accel_mean', '{:.1f}', 1000)
    line('accel rms about mean (mg)', 'accel_std', '{:.2f}', 1000)
    line('accel white noise, Allan τ ≤ 0.1 s (mg/√Hz)', 'accel_density_allan', '{:.3f}', 1000)
    line('accel white noise, PSD 10–128 Hz (mg/√Hz)', 'accel_density_psd', '{:.3f}', 1000)
    line('accel Allan minimum (mg)', 'accel_adev_min', '{:.3f}', 1000)
    line('accel τ of the minimum (s)', 'accel_adev_min_tau', '{:.2f}')
    line('mean ‖a‖ (g)', 'accel_norm_mean', '{:.4f}')
    line('mag new readings per second (Hz)', 'mag_rate_hz', '{:.1f}')
    line('mag noise per reading, detrended (mG)', 'mag_noise', '{:.2f}', 1000)
    line('mean ‖m‖ (G)', 'mag_norm', '{:.3f}')
    line('field dip below horizontal (°)', 'dip_deg', '{:.1f}')
    w.append('')
    ga = np.mean([r['gyro_density_psd'] for r in rows])
    aa = np.mean([r['accel_density_psd'] for r in rows])
    w.append(f'Mean over periods and axes (PSD): gyro white noise **{ga:.4f} °/s/√Hz**, accelerometer '
             f'**{aa * 1000:.2f} mg/√Hz** ({aa * 1000 * math.sqrt(256):.1f} mg rms per sample at '
             f'256 Hz, {aa * 1000 * math.sqrt(512):.1f} mg at 512 Hz). |a| at rest reads '
             f'{np.mean([r["accel_norm_mean"] for r in rows]):.3f} g: a bias/scale error of '
             'about 3 %, which the model covers with turn-on bias and scale-factor draws.\n')
    w.append('Reading the Allan curves: the accelerometer follows the white -1/2 slope from '
             '1/256 s to ~0.3 s; its flattening beyond on a standing person mixes bias instability '
             'with body sway. The gyro leaves the -1/2 slope already at ~20 ms (the foot moves by '
             'tenths of °/s at a few Hz), so its white level is read from the PSD above 30 Hz, '
             'where the spectrum is flat, and the Allan value at τ = 1/256 s is an upper bound. '
             'The model\'s bias-instability values are set at or below the measured minima (which '
             'are upper bounds), and rate random walk cannot be resolved in periods this short.\n')
    w.append(f'![Allan deviation of the real log at rest]({fig_rel})\n')
    w.append('The magnetometer values in this log are the device-calibrated ones; their magnitude '
             'and dip are not a reliable Earth-field reference, so the model uses a documented '
             'local field instead (below).\n')
    w.append('## Model values used by the simulator (`XimuSensorModel` defaults)\n')
    w.append('| parameter | value | unit | source |')
    w.append('|---|---|---|---|')
    for d in describe_model(model):
        v = d['value']
        if isinstance(v, tuple):
            v = '(' + ', '.join(f'{x:g}' for x in v) + ')'
        src = str(d['source']).replace('|', '\\|')
        w.append(f'| `{d["name"]}` | {v} | {d["unit"]} | {src} |')
    w.append('')
    w.append('Chain per inertial sample: M·x + turn-on bias + Gauss-Markov drift + random walk + '
             'white noise → clip at full scale → 16-bit converter step → calibrated-packet fixed '
             'point (Q4 °/s, Q11 g). Magnetometer: S·(Rᵀ·B_earth) + h + noise → clip → 12-bit '
             'step at ±4 G (an exact multiple of the packet\'s 1/2048 G) at its own rate; the '
             'inertial packets repeat the last reading. Seeds draw the turn-on bias, scale and '
             'misalignment per run.\n')
    Path(out_path).write_text('\n'.join(w), encoding='utf-8')


def plot(rows, fig_path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    model = XimuSensorModel()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for k, r in enumerate(rows):
        ta, adev_a, tg, adev_g = r['allan']
        for ax_i, lab in enumerate('XYZ'):
            axes[0].loglog(tg, adev_g[:, ax_i], lw=1, label=f'P{k + 1} {lab}')
            axes[1].loglog(ta, adev_a[:, ax_i] * 1000, lw=1, label=f'P{k + 1} {lab}')
    tau = np.logspace(np.log10(1 / 256), 1, 50)
    axes[0].loglog(tau, model.gyro_noise_density / np.sqrt(tau), 'k--', label='model white')
    axes[1].loglog(tau, model.accel_noise_density * 1000 / np.sqrt(tau), 'k--', label='model white')
    axes[0].set(xlabel='τ (s)', ylabel='Allan deviation (°/s)', title='gyroscope at rest')
    axes[1].set(xlabel='τ (s)', ylabel='Allan deviation (mg)', title='accelerometer at rest')
    for ax in axes:
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(fig_path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--bin', default=str(ROOT / 'test/data/ximu/straightLine.BIN'))
    ap.add_argument('--out', default=str(ROOT / 'docs/sensor_model.md'))
    ap.add_argument('--figures', default=str(ROOT / 'docs/figures'))
    args = ap.parse_args(argv)
    gyro, accel, mag = load_bin(args.bin)
    periods = stationary_periods(gyro, accel, RATE)
    if not periods:
        print('no stationary period found', file=sys.stderr)
        return 1
    rows = analyse(gyro, accel, mag, RATE, periods)
    os.makedirs(args.figures, exist_ok=True)
    fig_path = Path(args.figures) / 'allan_real_log.png'
    plot(rows, fig_path)
    fig_rel = os.path.relpath(fig_path, Path(args.out).parent)
    bin_rel = os.path.relpath(args.bin, ROOT)
    write_report(rows, args.out, fig_rel, bin_rel, len(gyro))
    for r in rows:
        print(f"{r['start_s']:.1f}-{r['end_s']:.1f} s: gyro N {fmt3(r['gyro_density_allan'])} °/s/√Hz,"
              f" accel N {fmt3(r['accel_density_allan'] * 1000, '{:.3f}')} mg/√Hz,"
              f" mag {r['mag_rate_hz']:.1f} Hz noise {fmt3(r['mag_noise'] * 1000, '{:.2f}')} mG,"
              f" gyro mean {fmt3(r['gyro_mean'], '{:.3f}')}")
    print(f'wrote {args.out} and {fig_path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
