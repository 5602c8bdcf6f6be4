"""The estimator on real logs and on motions unlike the bench, next to simple peers.

    .venv/bin/python benchmarks/motion_report.py [--variants 6] [--json docs/motion_results.json]
                                                 [--only walk,oscillatory,...]

Cases (each prints a table; the figures in docs/accuracy.md "Real logs and other motions" come
from here):
  walk          test/data/ximu/straightLine.BIN (a real foot-mounted walk, no truth): defaults,
                --profile foot and x-io's gait-tracking method, scored at the same stances
                (imu_position.motion_scores.walk_score); and the same log with one checksum-valid
                sample of 1e30 g in the middle of the walk.
  oscillatory   x-io's oscillatory log (real, with the x-IMU's on-board AHRS): orientation against
                the on-board quaternion for defaults, with the (saturated) magnetometer on,
                --profile oscillating, imufusion and ahrs Madgwick; the final rest detected?
  turns         simulated calibration dances and hand-held turns (hand sway and tremor), defaults
                against imufusion and ahrs Madgwick on the same runs: tilt RMS and max.
  oscillation   simulated continuous oscillation (±5 cm, 1-2 Hz): position error of --profile
                oscillating, defaults and x-io's oscillatory method (offline, zero phase).
  walks         simulated foot-mounted walks (level and stairs): --profile foot and x-io's method,
                error of every stance position against the truth.
  late_start    the paper bench from 1.6 s on (the carriage already moving): rests found after
                the start, end against the start, defaults and --profile rail.
  slow_hand     simulated 27 s of a hand turning the sensor slowly, never at rest
                (imu_position.testing.slow_turns; 0.5-2 °/s about the vertical, swings of
                0.5-1.5 °/s, tremor): heading RMS of the defaults against the same run with
                gyro_bias_estimation off (what the unknown bias alone does), 4 seeds a row.
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, 'benchmarks'))

DATA = os.path.join(ROOT, 'test', 'data', 'ximu')
G = 9.80665


BASE: dict = {}     # --set: as if these were the defaults (under a profile's preset)


def _params(params):
    from imu_position.fusion.config import PARAMETER_NAMES
    from imu_position.fusion.profiles import with_profile
    values = {**BASE, **with_profile(params)}
    if 'motion_profile' not in PARAMETER_NAMES:      # before the profiles existed
        values.pop('motion_profile', None)
    return values


def run(log, params):
    from imu_position.fusion.batch import run_batch
    return run_batch(log, _params(params), corrected=True)


GYRO_OFF = np.radians([3.0, -2.0, 2.5])    # rad/s: an uncalibrated gyro, beyond gyro_bias_limit


def run_live(log, params):
    from imu_position.fusion.batch import run_batch
    return run_batch(log, _params(params))


def table(title, header, rows):
    print(f'\n### {title}\n')
    print('| ' + ' | '.join(header) + ' |')
    print('|' + '|'.join('---' for _ in header) + '|')
    for r in rows:
        print('| ' + ' | '.join(str(c) for c in r) + ' |')


# --------------------------------------------------------------------------- real walk
def case_walk(args):
    from imu_position.data import ImuLog
    from imu_position.io.logs import load_log
    from imu_position.motion_scores import reference_stances, walk_score
    import xio_methods
    log = load_log(os.path.join(DATA, 'straightLine.BIN'))
    stances = reference_stances(log.gyro, log.accel, log.sample_rate)
    out = {}
    rows = []
    for name, params in (('defaults', {}), ('profile foot', {'motion_profile': 'foot'})):
        r = run(log, params)
        out[name] = walk_score(r.position, stances, r.stationary)
    pos, still = xio_methods.gait_tracking(log)
    out["x-io gait tracking (offline)"] = walk_score(pos, stances, still)
    # the same walk with an uncalibrated gyro: its magnetometer (not calibrated, 4 uT across
    # gravity at the first rest) cannot show a rest still, so the defaults say so instead
    off = ImuLog(log.t, log.gyro + GYRO_OFF, log.accel, log.mag, log.sample_rate)
    for name, params in (('defaults, gyro (3, −2, 2.5) °/s off', {}),
                         ('profile foot, gyro (3, −2, 2.5) °/s off', {'motion_profile': 'foot'})):
        r = run(off, params)
        out[name] = walk_score(r.position, stances, r.stationary)
        out[name]['bias_learnt_s'] = _first_learnt(off, params)
    # one checksum-valid sample of 1e30 g in mid-walk
    spiked = ImuLog(log.t.copy(), log.gyro.copy(), log.accel.copy(), log.mag.copy(),
                    log.sample_rate)
    k = len(log) // 2
    spiked.accel[k] = (1e30 * G, 0.0, 0.0)
    for name, params in (('defaults', {}), ('profile foot', {'motion_profile': 'foot'})):
        clean = run(log, params).position[-1]
        dirty = run(spiked, params).position[-1]
        out[name]['spike_end_shift_m'] = float(np.linalg.norm(dirty - clean))
    for name, s in out.items():
        learnt = s.get('bias_learnt_s', '')
        rows.append([name, f'{s["detected"]}/{s["stances"]}' if 'detected' in s else '-',
                     f'{s["path_m"]:.2f}', f'{s["height_m"]:+.2f}', f'{s["lateral_pct"]:.1f}',
                     f'{s["end_angle_deg"]:+.1f}',
                     f'{s["spike_end_shift_m"]:.3f}' if 'spike_end_shift_m' in s else '-',
                     '-' if learnt == '' else ('never' if learnt is None else f'{learnt:.1f}')])
    table('straightLine.BIN (real foot-mounted walk; 14 stances, about 18.8 m)',
          ['method', 'stances detected', 'path m', 'height m', 'lateral %', 'end angle °',
           '1e30 g spike: end moves m', 'gyro off: bias learnt at s'], rows)
    return out


def _first_learnt(log, params):
    """s into the log when the first rest teaches the gyro bias (None: never), fed in blocks."""
    from imu_position.fusion.pipeline import PositionPipeline
    pipe = PositionPipeline(_params(params), history_limit=0)
    for a in range(0, len(log), 64):
        b = min(a + 64, len(log))
        pipe.run_rows(log.t[a:b], log.gyro[a:b], log.accel[a:b], log.mag[a:b])
        if pipe.gyro_bias_learnt:
            return float(log.t[b - 1] - log.t[0])
    return None


# --------------------------------------------------------------------------- real oscillatory
def oscillatory_log():
    from imu_position.io.logs import load_log
    folder = os.path.join(DATA, 'oscillatory')
    log = load_log(os.path.join(folder, 'LoggedData_CalInertialAndMag.csv'), 256.0)
    from imu_position.motion_scores import xio_ahrs_reference
    return log, xio_ahrs_reference(os.path.join(folder, 'LoggedData_Quaternion.csv'))


def case_oscillatory(args):
    import peers
    from imu_position.data import ImuLog
    from imu_position.motion_scores import orientation_score, still_spans, tilt_off_gravity
    log, ref = oscillatory_log()
    final = log.t > log.t[-1] - 3.0        # the last 3 s are still
    # truth without the reference: gravity where the sensor is still, before and after the
    # motion; the final rest's first second shows the tilt error the motion left
    spans = still_spans(log.gyro, log.sample_rate)
    (first_a, first_b), (last_a, last_b) = spans[0], spans[-1]
    second = int(round(log.sample_rate))

    def off_gravity(q, s):
        s['off_gravity_first_rest_deg'] = tilt_off_gravity(q, log.accel, first_a, first_b)
        s['off_gravity_after_motion_deg'] = tilt_off_gravity(q, log.accel, last_a,
                                                             last_a + second, at=last_a)
        s['off_gravity_final_rest_end_deg'] = tilt_off_gravity(q, log.accel, last_b - 3 * second,
                                                               last_b)
        return s
    # an uncalibrated gyro (as in case_walk): the on-board AHRS stays the reference
    off = ImuLog(log.t, log.gyro + GYRO_OFF, log.accel, log.mag, log.sample_rate)
    out = {}
    for name, params, data in (
            ('defaults', {}, log), ('defaults, use_magnetometer', {'use_magnetometer': True}, log),
            ('profile oscillating', {'motion_profile': 'oscillating'}, log),
            ('profile free', {'motion_profile': 'free'}, log),
            ('defaults, gyro (3, −2, 2.5) °/s off', {}, off)):
        r = run_live(data, params)
        s = off_gravity(r.orientation, orientation_score(r.orientation, ref))
        s['final_rest_detected'] = bool(r.stationary[final].mean() > 0.5)
        out[name] = s
    for name in ('imufusion', 'ahrs Madgwick', 'ahrs Mahony'):
        q = peers.PEERS[name](log)
        out[name] = off_gravity(q, orientation_score(q, ref))
    out['on-board AHRS (the reference)'] = off_gravity(ref, orientation_score(ref, ref))
    rows = [[k, f'{s["tilt_rms_deg"]:.2f}', f'{s["tilt_max_deg"]:.2f}', f'{s["heading_rms_deg"]:.2f}',
             f'{s["heading_max_deg"]:.2f}', f'{s["off_gravity_first_rest_deg"]:.2f}',
             f'{s["off_gravity_after_motion_deg"]:.2f}', f'{s["off_gravity_final_rest_end_deg"]:.2f}',
             ('yes' if s['final_rest_detected'] else 'NO') if 'final_rest_detected' in s else '-']
            for k, s in out.items()]
    table('Oscillatory log (real, against the x-IMU on-board AHRS; magnetometer saturated). '
          'Off gravity: the tilt against the accelerometer\'s mean direction where the gyro '
          f'shows the sensor still (below 3 °/s): the first rest ({log.t[first_a] - log.t[0]:.1f}-'
          f'{log.t[first_b - 1] - log.t[0]:.1f} s), the estimate as the final rest begins '
          f'({log.t[last_a] - log.t[0]:.1f} s: the error the motion left) against the rest\'s '
          'first second, and the final rest\'s last 3 s',
          ['method', 'tilt RMS °', 'tilt max °', 'heading RMS °', 'heading max °',
           'off gravity, first rest °', 'off gravity, after the motion °',
           'off gravity, final rest\'s end °', 'final rest seen'], rows)
    return out


# --------------------------------------------------------------------------- simulated turns
def case_turns(args):
    import peers
    from imu_position.motion_scores import orientation_score
    from imu_position.simulation import motions
    from imu_position.simulation.simulate import simulate
    out = {}
    rows = []
    for scenario in ('calibration_dance', 'hand_held'):
        runs = []
        for v in range(args.variants):
            sim = simulate(getattr(motions, scenario)(args.rate, variant=v), seed=v,
                           rate_hz=args.rate)
            truth = sim.truth.orientation
            ours = orientation_score(run_live(sim.log, {}).orientation, truth)
            best = min(orientation_score(peers.PEERS[k](sim.log), truth)['tilt_rms_deg']
                       for k in ('imufusion', 'ahrs Madgwick'))
            runs.append({'variant': v, 'tilt_rms_deg': ours['tilt_rms_deg'],
                         'tilt_max_deg': ours['tilt_max_deg'], 'best_peer_tilt_rms_deg': best,
                         'ratio': ours['tilt_rms_deg'] / best})
        ratios = np.array([r['ratio'] for r in runs])
        out[scenario] = {'runs': runs, 'mean_ratio': float(ratios.mean()),
                         'max_ratio': float(ratios.max()),
                         'worst_tilt_deg': float(max(r['tilt_max_deg'] for r in runs))}
        rows.append([scenario, args.variants,
                     f'{np.mean([r["tilt_rms_deg"] for r in runs]):.2f}',
                     f'{np.mean([r["best_peer_tilt_rms_deg"] for r in runs]):.2f}',
                     f'{ratios.mean():.2f} ({ratios.min():.2f}-{ratios.max():.2f})',
                     f'{out[scenario]["worst_tilt_deg"]:.1f}'])
    table(f'Simulated turns by hand, defaults ({args.rate:g} Hz)',
          ['scenario', 'runs', 'tilt RMS ° (ours)', 'best peer tilt RMS °',
           'ratio to best peer, mean (range)', 'worst tilt °'], rows)
    # 9-axis: the same motions with a calibrated magnetometer (no hard or soft iron)
    from imu_position.simulation.sensor_model import XimuSensorModel
    clean = XimuSensorModel(mag_hard_iron=(0.0, 0.0, 0.0),
                            mag_soft_iron=(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0))
    rows = []
    for scenario in ('calibration_dance', 'hand_held'):
        ours_h, peer_h, ours_t = [], [], []
        for v in range(args.variants):
            sim = simulate(getattr(motions, scenario)(args.rate, variant=v), seed=v,
                           rate_hz=args.rate, model=clean)
            truth = sim.truth.orientation
            s = orientation_score(run_live(sim.log, {'use_magnetometer': True}).orientation, truth)
            ours_h.append(s['heading_rms_deg'])
            ours_t.append(s['tilt_rms_deg'])
            peer_h.append(orientation_score(peers.imufusion_fusion_mag(sim.log),
                                            truth)['heading_rms_deg'])
        out[scenario + ' 9-axis'] = {'heading_rms_deg': ours_h, 'imufusion_heading_rms_deg': peer_h,
                                     'tilt_rms_deg': ours_t}
        rows.append([scenario, args.variants, f'{np.mean(ours_h):.2f} ({max(ours_h):.2f})',
                     f'{np.mean(peer_h):.2f} ({max(peer_h):.2f})', f'{np.mean(ours_t):.2f}'])
    table('The same turns with a calibrated magnetometer, use_magnetometer: true (9-axis)',
          ['scenario', 'runs', 'heading RMS ° ours, mean (worst)',
           'imufusion 9-axis heading RMS °, mean (worst)', 'tilt RMS ° ours'], rows)
    return out


# --------------------------------------------------------------------------- simulated oscillation
def case_oscillation(args):
    import xio_methods
    from imu_position.motion_scores import position_score
    from imu_position.simulation import motions
    from imu_position.simulation.simulate import simulate
    out = {'profile oscillating': [], 'defaults': [], "x-io oscillatory (offline)": []}
    for v in range(args.variants):
        sim = simulate(motions.oscillation(args.rate, variant=v), seed=v, rate_hz=args.rate)
        truth = sim.truth.position
        out['profile oscillating'].append(position_score(
            run_live(sim.log, {'motion_profile': 'oscillating'}).position, truth))
        out['defaults'].append(position_score(run_live(sim.log, {}).position, truth))
        out["x-io oscillatory (offline)"].append(
            position_score(xio_methods.oscillatory(sim.log)[0], truth))
    rows = [[k, f'{100 * np.mean([s["position_rms_m"] for s in v]):.1f}',
             f'{100 * max(s["position_max_m"] for s in v):.1f}'] for k, v in out.items()]
    table(f'Simulated oscillation ±5 cm, 1-2 Hz, 10 s ({args.variants} runs, live output)',
          ['method', 'position RMS cm (mean)', 'position max cm (worst)'], rows)
    return out


# --------------------------------------------------------------------------- simulated walks
def case_walks(args):
    import xio_methods
    from imu_position.simulation import motions
    from imu_position.simulation.simulate import simulate
    out = {}
    rows = []
    for kind in ('level', 'stairs'):
        for name in ('profile foot', "x-io gait tracking (offline)"):
            errs = []
            for v in range(args.variants):
                traj = motions.walk(args.rate, variant=v, kind=kind)
                sim = simulate(traj, seed=v, rate_hz=args.rate)
                if name == 'profile foot':
                    pos = run(sim.log, {'motion_profile': 'foot'}).position
                else:
                    pos = xio_methods.gait_tracking(sim.log)[0]
                # every stance: from the end of a swing to the start of the next
                at = [int(round((s.t_end + 0.2) * args.rate)) for s in traj.steps]
                e = pos[at] - traj.position[at]
                errs.append({'height_max_m': float(np.abs(e[:, 2]).max()),
                             'end_m': float(np.linalg.norm(e[-1])),
                             'end_horizontal_pct': float(100 * np.linalg.norm(e[-1, :2]) / 19.5)})
            out[f'{kind}/{name}'] = errs
            rows.append([kind, name, f'{np.mean([x["height_max_m"] for x in errs]):.2f}',
                         f'{max(x["height_max_m"] for x in errs):.2f}',
                         f'{np.mean([x["end_m"] for x in errs]):.2f}'])
    table(f'Simulated foot-mounted walks ({args.variants} runs each)',
          ['walk', 'method', 'worst stance height error m (mean)', '(worst run)',
           'end error m (mean)'], rows)
    return out


# --------------------------------------------------------------------------- late start
def case_late_start(args):
    from imu_position.data import ImuLog
    from imu_position.motion_scores import intervals
    from imu_position.simulation.simulate import simulate
    out = {}
    rows = []
    for name, params in (('defaults', {}), ('profile rail', {'motion_profile': 'rail'})):
        runs = []
        for seed in range(args.variants):
            sim = simulate('paper_bench', seed=seed, rate_hz=512.0)
            log, truth = sim.log, sim.truth
            k = int(1.6 * log.sample_rate)
            cut = ImuLog(log.t[k:] - log.t[k], log.gyro[k:], log.accel[k:], log.mag[k:],
                         log.sample_rate)
            r = run(cut, params)
            still = truth.stationary[k:]
            true_rests = [iv for iv in intervals(still, int(0.3 * log.sample_rate))]
            found = sum(r.stationary[a:b].mean() > 0.3 for a, b in true_rests)
            end = float(np.linalg.norm(r.position[-1] - (truth.position[-1] - truth.position[k])))
            runs.append({'rests': len(true_rests), 'found': int(found), 'end_error_m': end})
        out[name] = runs
        rows.append([name, f'{min(x["found"] for x in runs)}-{max(x["found"] for x in runs)} of '
                     f'{runs[0]["rests"]}', f'{100 * max(x["end_error_m"] for x in runs):.1f}'])
    table('Paper bench started 1.6 s in (carriage moving)',
          ['parameters', 'rests found', 'end error cm (worst)'], rows)
    return out


class Tee:
    def __init__(self, *streams):
        self.streams = streams

    def write(self, text):
        for s in self.streams:
            s.write(text)

    def flush(self):
        for s in self.streams:
            s.flush()


MARKER = '<!-- real logs: benchmarks/motion_report.py --doc -->'
BROAD_BEGIN = '<!-- BROAD: benchmarks/broad_report.py --doc -->'
BROAD_END = '<!-- /BROAD -->'


def write_doc(path, tables, args):
    """Replace the section after MARKER in `path` (docs/accuracy.md) with these tables."""
    with open(path, encoding='utf-8') as f:
        text = f.read()
    # the BROAD sections (benchmarks/broad_report.py, then broad_witnesses.py) stay after this
    broad_block = ''
    if BROAD_BEGIN in text and BROAD_END in text:
        a = text.rfind('\n## ', 0, text.index(BROAD_BEGIN))
        broad_block = text[a + 1:].rstrip('\n') + '\n'
    if MARKER in text:
        text = text[:text.index(MARKER)]
    head = (f'{MARKER}\n## Real logs and other motions\n\n'
            f'Regenerate: `.venv/bin/python benchmarks/motion_report.py --variants '
            f'{args.variants} --doc docs/accuracy.md` (figures also in docs/motion_results.json '
            f'with `--json`). The real logs are x-io\'s straightLine.BIN (a foot-mounted walk, no '
            f'truth: scored at the 14 stances found offline, motion_scores.reference_stances) and '
            f'x-io\'s oscillatory log (against the x-IMU\'s on-board AHRS quaternion); the other '
            f'motions are simulated with the x-IMU sensor model (imu_position/simulation/motions.py). '
            f'Peers: x-io\'s Gait-Tracking and Oscillatory-Motion-Tracking methods re-implemented '
            f'from their descriptions (benchmarks/xio_methods.py, offline and zero-phase: they see '
            f'the whole log), imufusion (x-io Fusion) and ahrs Madgwick/Mahony for orientation. '
            f'"defaults" = no motion_profile.\n')
    with open(path, 'w', encoding='utf-8') as f:
        f.write(text.rstrip('\n') + '\n\n' + head + tables
                + ('\n' + broad_block if broad_block else ''))


# --------------------------------------------------------------------------- simulated slow hand
def case_slow_hand(args):
    from imu_position.evaluation import orientation_errors
    from imu_position.testing.slow_turns import slow_hand_turn

    def heading_rms(log, truth, params):
        _, h = orientation_errors(run_live(log, params).orientation, truth)
        return float(np.sqrt(np.mean(h ** 2)))
    out, rows = [], []
    for mean in (0.5, 1.0, 2.0):
        for swing in (0.5, 1.5):
            runs = []
            for seed in range(4):
                log, truth = slow_hand_turn(mean, swing, seed)
                with_mag, _ = slow_hand_turn(mean, swing, seed, mag_every=2)
                runs.append((heading_rms(log, truth, {}),
                             heading_rms(log, truth, {'gyro_bias_estimation': False}),
                             heading_rms(with_mag, truth, {}),
                             heading_rms(with_mag, truth, {'use_magnetometer': True})))
            out.append({'mean_dps': mean, 'swing_dps': swing, 'runs': runs})
            rows.append([f'{mean:g} ± {swing:g}', ', '.join(f'{r[0]:.1f}' for r in runs),
                         ', '.join(f'{r[1]:.1f}' for r in runs),
                         sum(r[0] > r[1] + 0.5 for r in runs),
                         ', '.join(f'{r[2]:.1f}' for r in runs),
                         sum(r[2] > r[1] + 0.5 for r in runs),
                         ', '.join(f'{r[3]:.1f}' for r in runs)])
    bad = sum(r[3] for r in rows)
    bad_mag = sum(r[5] for r in rows)
    table(f'Simulated slow hand-held turns, never at rest (27 s; {bad} of 24 runs with the heading '
          f'more than 0.5° worse than without bias learning; {bad_mag} of 24 with a magnetometer '
          'in the log, read only by the rest detector; 9D: VQF takes no field below 20 °/s, '
          'and says so, so the heading follows it at half rate)',
          ['rate °/s', 'defaults: heading RMS ° per seed', 'gyro_bias_estimation off',
           'runs worse by > 0.5°', 'defaults, a magnetometer in the log (0.4 µT noise, 128 Hz)',
           'runs worse by > 0.5°', 'use_magnetometer (9D)'], rows)
    return out


CASES = {'walk': case_walk, 'oscillatory': case_oscillatory, 'turns': case_turns,
         'oscillation': case_oscillation, 'walks': case_walks, 'late_start': case_late_start,
         'slow_hand': case_slow_hand}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--variants', type=int, default=6, help='simulated runs per case')
    ap.add_argument('--rate', type=float, default=256.0, help='simulated rate (Hz)')
    ap.add_argument('--only', default='', help='comma-separated cases: ' + ', '.join(CASES))
    ap.add_argument('--json', help='write every figure to this JSON file')
    ap.add_argument('--doc', metavar='docs/accuracy.md',
                    help='also write the tables as the "Real logs and other motions" section '
                    'at the end of this file (replacing the one there)')
    ap.add_argument('--set', action='append', default=[], metavar='NAME=YAML',
                    help='run ours as if this were the default (a profile still overrides it)')
    args = ap.parse_args(argv)
    import yaml
    for item in args.set:
        name, _, value = item.partition('=')
        BASE[name] = yaml.safe_load(value)
    logging.getLogger('imu_position').setLevel(logging.ERROR)
    chosen = [c for c in args.only.split(',') if c] or list(CASES)
    results = {}
    import contextlib
    import io
    captured = io.StringIO()
    for name in chosen:
        with contextlib.redirect_stdout(Tee(sys.stdout, captured)):
            results[name] = CASES[name](args)
    if args.doc:
        write_doc(args.doc, captured.getvalue(), args)
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(results, f, indent=1)
    return 0


if __name__ == '__main__':
    sys.exit(main())
