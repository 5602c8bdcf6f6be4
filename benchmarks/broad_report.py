"""Orientation (and position at rests) on BROAD's real trials with optical truth.

    .venv/bin/python benchmarks/broad_report.py [--doc docs/accuracy.md] [--json docs/broad_results.json]
                                                [--only 04,14]

Every trial of test/data/broad/ (12 of BROAD's 39; imu_position/broad.py has the error
definitions) through:
  defaults          imu_position with no parameter given: 6D (the log without the magnetometer)
                    and 9D (use_magnetometer: true), live (what the node publishes)
  profile free      the profile for hand-held motion (the defaults without the no-rest warning)
  complementary     filter_type complementary: the paper's filter with this package's gating and
                    levelling (the default before VQF)
  VQF 2.1           the vqf package, online, its defaults (6D quat6D, 9D quat9D)
  imufusion         x-io's Fusion (imufusion), its default settings, ENU, 6D and 9D
and, for the trials with breaks, the position at every rest after the first: the defaults live,
against x-io's offline gait-tracking position chain on VQF's attitude (benchmarks/xio_methods.py);
and on every trial the gyro bias the defaults and VQF hold after each rest, against the rest's own
gyro mean (imu_position/broad.py).
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, 'benchmarks'))

from imu_position import broad  # noqa: E402
from imu_position.data import ImuLog  # noqa: E402

MARKER_BEGIN = '<!-- BROAD: benchmarks/broad_report.py --doc -->'
MARKER_END = '<!-- /BROAD -->'
OURS = (('defaults', {}), ('profile free', {'motion_profile': 'free'}),
        ('complementary', {'filter_type': 'complementary'}))


def without_mag(log: ImuLog) -> ImuLog:
    return ImuLog(log.t, log.gyro, log.accel, np.full_like(log.mag, np.nan), log.sample_rate)


def ours(log: ImuLog, params: dict, nine: bool):
    from imu_position.fusion.batch import run_batch
    if nine:
        return run_batch(log, {**params, 'use_magnetometer': True})
    return run_batch(without_mag(log), params)


def vqf_quats(log: ImuLog, nine: bool) -> np.ndarray:
    from vqf import VQF
    v = VQF(1.0 / log.sample_rate)
    g = np.ascontiguousarray(log.gyro)
    a = np.ascontiguousarray(log.accel)
    if nine:
        return v.updateBatch(g, a, np.ascontiguousarray(log.mag * 1e6))['quat9D']
    return v.updateBatch(g, a)['quat6D']


def imufusion_quats(log: ImuLog, nine: bool) -> np.ndarray:
    """imufusion with its default settings (gain 0.5, its rejection and recovery), ENU."""
    import imufusion
    settings = imufusion.AhrsSettings()
    settings.convention = imufusion.CONVENTION_ENU
    settings.sample_rate = float(log.sample_rate)
    ahrs = imufusion.Ahrs()
    ahrs.set_settings(settings)
    gyro = np.ascontiguousarray(np.degrees(log.gyro))
    acc = np.ascontiguousarray(log.accel / 9.80665)
    mag = np.ascontiguousarray(log.mag * 1e6)
    out = np.empty((len(log), 4))
    for i in range(len(log)):
        if nine:
            ahrs.update(gyro[i], acc[i], mag[i])
        else:
            ahrs.update_no_magnetometer(gyro[i], acc[i])
        out[i] = ahrs.get_quaternion()
    return out


def bias_errors(log: ImuLog, trial) -> dict:
    """The gyro bias the defaults (6D, live) and VQF 2.1 hold 1 s after each rest, against
    the rest's own gyro mean (broad.bias_errors_deg_s): |difference| in deg/s, per rest."""
    from vqf import VQF
    v = VQF(1.0 / log.sample_rate)
    vqf_bias = v.updateBatch(np.ascontiguousarray(log.gyro),
                             np.ascontiguousarray(log.accel))['bias']
    return {'defaults': broad.bias_errors_deg_s(trial, broad.defaults_bias_at(trial)),
            'VQF 2.1': broad.bias_errors_deg_s(trial, lambda k: vqf_bias[k])}


def trial_rows(trial) -> dict:
    import xio_methods
    log = trial.log
    row = {'group': trial.group, 'with_breaks': trial.with_breaks}
    for name, params in OURS:
        r6 = ours(log, params, False)
        r9 = ours(log, params, True)
        row[name] = {'6D': broad.errors(r6.orientation, trial)['inclination_rmse_deg'],
                     '9D': broad.errors(r9.orientation, trial)['total_rmse_deg']}
        if name == 'defaults':
            # start 0 is the trial itself, whose figure is the one above
            later = [trial.starting_at(k) for k in broad.STARTS if k]
            row[name]['9D over starts'] = float(np.mean(
                [row[name]['9D']] + [broad.errors(ours(t.log, params, True).orientation, t)
                                     ['total_rmse_deg'] for t in later]))
        if name == 'defaults' and trial.with_breaks:
            row['rest_position'] = {'defaults': broad.rest_position_errors(r6.position, trial)}
    for name, fn in (('VQF 2.1', vqf_quats), ('imufusion', imufusion_quats)):
        row[name] = {'6D': broad.errors(fn(log, False), trial)['inclination_rmse_deg'],
                     '9D': broad.errors(fn(log, True), trial)['total_rmse_deg']}
    row['rest_bias_deg_s'] = bias_errors(log, trial)
    if trial.with_breaks:
        pos, _ = xio_methods.gait_position(log, vqf_quats(log, False))
        row['rest_position']['x-io offline on VQF'] = broad.rest_position_errors(pos, trial)
    return row


METHODS = [name for name, _ in OURS] + ['VQF 2.1', 'imufusion']


def tables(results: dict) -> str:
    lines = []
    head = '| trial | group | ' + ' | '.join(f'{m} 6D / 9D' for m in METHODS) + ' |'
    lines += ['### Per trial: 6D inclination RMSE / 9D total RMSE, degrees', '', head,
              '|' + '---|' * (len(METHODS) + 2)]
    for name, row in results.items():
        cells = [f'{row[m]["6D"]:.2f} / {row[m]["9D"]:.2f}' for m in METHODS]
        lines.append(f'| {name} | {row["group"]} | ' + ' | '.join(cells) + ' |')
    lines += ['', '### Per group: mean over its trials, degrees', '',
              '| group | trials | ' + ' | '.join(f'{m} 6D / 9D' for m in METHODS) + ' |',
              '|' + '---|' * (len(METHODS) + 2)]
    for group in broad.GROUPS + ('all',):
        rows = [r for r in results.values() if group in ('all', r['group'])]
        if not rows:
            continue
        cells = [f'{np.mean([r[m]["6D"] for r in rows]):.2f} / '
                 f'{np.mean([r[m]["9D"] for r in rows]):.2f}' for m in METHODS]
        lines.append(f'| {group} | {len(rows)} | ' + ' | '.join(cells) + ' |')
    lines += ['', '### 9D per group over four starts (imu_position.broad.STARTS, 0-0.6 s)', '',
              'Where a rest\'s windows fall moves with the start of the log, and with it the gyro '
              'bias a rest ends with by a few 0.001 °/s; through VQF\'s 9 s magnetometer time '
              'constant that moves a trial\'s 9D figure by up to 0.02° (0.1° until a rest\'s '
              'scatter had to be constant: rest_bias.scatter_changes). VQF\'s own detector '
              'works per sample and does not move. test_broad.py holds the defaults here to '
              'VQF + 0.005°.',
              '', '| group | defaults 9D, one start | defaults 9D, mean over the starts | VQF 2.1 9D |',
              '|---|---:|---:|---:|']
    for group in broad.GROUPS + ('all',):
        rows = [r for r in results.values() if group in ('all', r['group'])]
        if rows:
            lines.append(f'| {group} | {np.mean([r["defaults"]["9D"] for r in rows]):.3f} | '
                         f'{np.mean([r["defaults"]["9D over starts"] for r in rows]):.3f} | '
                         f'{np.mean([r["VQF 2.1"]["9D"] for r in rows]):.3f} |')
    lines += ['', '### Gyro bias at the rests (6D, live)', '',
              'The bias each method holds 1 s after a rest of 3 s or more ends, against the '
              'gyro\'s mean over the middle half of that rest (imu_position/broad.py): '
              '|difference| in °/s, RMS over the trial\'s rests.', '',
              '| trial | rests | defaults | VQF 2.1 |', '|---|---:|---:|---:|']
    every = {'defaults': [], 'VQF 2.1': []}
    for name, r in results.items():
        b = r['rest_bias_deg_s']
        for m in every:
            every[m] += b[m]
        cells = ' | '.join(f'{np.sqrt(np.mean(np.square(b[m]))):.4f}' if b[m] else '-'
                           for m in every)
        lines.append(f'| {name} | {len(b["defaults"])} | {cells} |')
    if every['defaults']:
        lines.append(f'| all | {len(every["defaults"])} | '
                     + ' | '.join(f'{np.sqrt(np.mean(np.square(every[m]))):.4f}' for m in every)
                     + ' |')
    breaks = {k: r for k, r in results.items() if 'rest_position' in r}
    if breaks:
        lines += ['', '### Trials with breaks: position at the rests after the first (6D, live)',
                  '', '| trial | truth from the first rest, max m | defaults, RMS m | per rest m '
                  '| x-io offline on VQF\'s attitude, RMS m | per rest m |',
                  '|---|---:|---:|---|---:|---|']
        for name, r in breaks.items():
            a, b = r['rest_position']['defaults'], r['rest_position']['x-io offline on VQF']
            lines.append(f'| {name} | {max(a["truth_moved_m"]):.3f} | {a["rest_rms_m"]:.2f} | '
                         + ', '.join(f'{x:.2f}' for x in a['per_rest_m'])
                         + f' | {b["rest_rms_m"]:.2f} | '
                         + ', '.join(f'{x:.2f}' for x in b['per_rest_m']) + ' |')
    return '\n'.join(lines) + '\n'


def write_section(path: str, begin: str, end: str, heading: str, intro: str, command: str,
                  text: str, seconds: float) -> None:
    """Replace the part of the markdown file `path` between the markers begin and end with
    intro, how to regenerate it (command, the code's revision, when, how long) and text; a
    file without them gets the section appended under heading."""
    import subprocess
    rev = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=ROOT, capture_output=True,
                         text=True).stdout.strip()
    block = (f'{begin}\n{intro}\n\nRegenerate: `{command}` (code {rev}, '
             f'{time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}, {seconds:.0f} s).\n\n'
             + text + f'{end}\n')
    with open(path, encoding='utf-8') as f:
        doc = f.read()
    if begin in doc:
        a = doc.index(begin)
        b = doc.index(end) + len(end) + 1
        doc = doc[:a] + block + doc[b:]
    else:
        doc = doc.rstrip('\n') + f'\n\n## {heading}\n\n' + block
    with open(path, 'w', encoding='utf-8') as f:
        f.write(doc)


def write_doc(path: str, text: str, seconds: float) -> None:
    write_section(
        path, MARKER_BEGIN, MARKER_END, 'BROAD: real motion with optical truth',
        'BROAD (Laidig, Caruso, Cereatti, Seel, Data 6(7), 2021; CC BY 4.0): real IMU data '
        'with optical motion-capture truth, 12 of its 39 trials in test/data/broad/. Errors '
        'by BROAD\'s own definitions (imu_position/broad.py) over its movement mask: 6D '
        '(no magnetometer) inclination RMSE, 9D total RMSE. Each trial runs as a user would '
        'run it: the defaults, live; VQF 2.1 (the vqf package) online with its defaults; '
        'imufusion with its default settings. Position at rests: the trials with breaks, '
        'every rest of 3 s or more after the first, after one fitted yaw; in these trials '
        'the IMU is back in its holder at every rest (the truth column), so a position that '
        'never moved would score that: the figure is the drift of dead reckoning. Gyro bias '
        'at rests: the sensor is still over a rest, so the gyro\'s mean over its middle half '
        'is the bias there; each method\'s estimate is read 1 s after the rest ends.',
        '.venv/bin/python benchmarks/broad_report.py --doc docs/accuracy.md', text, seconds)


def emit(text: str, results: dict, args, write_doc, t0: float) -> None:
    """A BROAD report's output: the tables on stdout, the figures to --json, the section of
    --doc (write_doc(path, text, seconds since t0))."""
    print(text)
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as f:
            json.dump(results, f, indent=1)
    if args.doc:
        write_doc(args.doc, text, time.perf_counter() - t0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--doc', help='rewrite the BROAD section of this markdown file')
    ap.add_argument('--json', help='write the figures here')
    ap.add_argument('--only', help='trial numbers, comma-separated (e.g. 04,14)')
    args = ap.parse_args(argv)
    logging.disable(logging.WARNING)
    wanted = set(args.only.split(',')) if args.only else None
    t0 = time.perf_counter()
    results = {}
    for path in broad.trial_paths():
        trial = broad.load_trial(path)
        if wanted and trial.name[:2] not in wanted:
            continue
        results[trial.name] = trial_rows(trial)
        print(f'{trial.name}: done', file=sys.stderr, flush=True)
    emit(tables(results), results, args, write_doc, t0)
    return 0


if __name__ == '__main__':
    sys.exit(main())
