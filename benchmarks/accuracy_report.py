#!/usr/bin/env python3
"""Accuracy report: the estimator's modes and the peers on the simulated bench, against truth.

    .venv/bin/python benchmarks/accuracy_report.py            # writes docs/accuracy.md,
                                                              # docs/accuracy_results.json,
                                                              # docs/figures/accuracy_*.png
    .venv/bin/python benchmarks/accuracy_report.py --quick    # 1 seed, a smoke run

Methods, each on the same simulated logs (imu_position.simulation, x-IMU model measured on the
real log) and scored with imu_position.evaluation:
  live          run_batch(mode='live'), motion_profile rail (the bench's preset): causal, what
                the node publishes with that profile
  live <model>  the same with the other motion_model ('free' integrates everything, 'cruise'
                holds the velocity between acceleration pulses), to show what the model gains
  paper         run_batch(mode='paper'): the paper's offline chain taken literally
  <peer>        a peer filter's orientation (imufusion, ahrs Complementary/Mahony/Madgwick/EKF)
                replayed into the live position chain (benchmarks/peers.py), so that gravity
                removal, stationary detection, ZUPT and drift correction are identical and the
                position differences show the orientation filter's effect
Throughput is measured in the same run on the same logs, as ratios to imufusion's per-sample
update loop (x-io's C library behind a Python call per sample).
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / 'benchmarks'))

from imu_position.evaluation import Estimate, aggregate, score  # noqa: E402
from imu_position.simulation import SCENARIOS, XimuSensorModel, simulate  # noqa: E402
from imu_position.simulation.scenarios import describe  # noqa: E402

import peers as peer_mod  # noqa: E402

RAIL = {'motion_profile': 'rail'}   # the bench's preset, for ours and the peers' chain
REAL_LOGS_MARKER = '<!-- real logs: benchmarks/motion_report.py --doc -->'


def _own_methods():
    """live with the bench's profile (rail), live with the other motion models, paper mode."""
    from imu_position.fusion.config import MOTION_MODELS
    from imu_position.fusion.profiles import with_profile
    rail = RAIL
    default = with_profile(rail)['motion_model']
    out = {'live': ('live', rail)}
    for other in MOTION_MODELS:
        if other not in (default, 'highpass'):     # (highpass: motion about a point)
            out[f'live {other}'] = ('live', dict(rail, motion_model=other))
    out['paper'] = ('paper', {})
    return out, default


OWN_METHODS, DEFAULT_MOTION_MODEL = _own_methods()
ESTIMATOR_MOTION_MODEL = next(s.default for s in __import__(
    'imu_position.fusion.config', fromlist=['ESTIMATOR_PARAMETERS']).ESTIMATOR_PARAMETERS
    if s.name == 'motion_model')
ORIENTATION_PEERS = ('imufusion', 'ahrs Madgwick', 'ahrs Mahony', 'ahrs EKF')  # issue 3's list
TARGETS = {'mean_abs_step_error_pct': 3.5, 'worst_step_error_pct': 9.0,
           'return_to_start_m': 0.045, 'end_error_m': 0.045,
           'lateral_drift_m': 0.03, 'vertical_drift_m': 0.03}


def run_own(log, mode, params):
    from imu_position.fusion.batch import run_batch
    t0 = time.perf_counter()
    b = run_batch(log, params, mode=mode)
    return Estimate(b.t, b.position, b.orientation), time.perf_counter() - t0, b


def run_peer(log, name):
    q, t_orient = peer_mod.timed(peer_mod.PEERS[name], log)
    (pos, quat, _), t_chain = peer_mod.timed(peer_mod.position_chain, log, q, RAIL)
    return Estimate(log.t, pos, q), t_orient, t_chain


def evaluate(scenarios, seeds_for, model, methods, log_progress=print):
    """results[scenario][method] = list of (seed, Score); timing[method] = [samples, seconds]."""
    results, timing, examples = {}, {}, {}
    density = model.accel_noise_density_si
    for scen in scenarios:
        results[scen] = {m: [] for m in methods}
        for seed in seeds_for(scen):
            sim = simulate(scen, seed=seed, model=model)
            n = len(sim.log)
            for m in methods:
                if m in OWN_METHODS:
                    mode, params = OWN_METHODS[m]
                    est, sec, _ = run_own(sim.log, mode, params)
                    timing.setdefault(m, [0, 0.0])
                    timing[m][0] += n
                    timing[m][1] += sec
                else:
                    est, t_orient, t_chain = run_peer(sim.log, m)
                    timing.setdefault(m, [0, 0.0])
                    timing[m][0] += n
                    timing[m][1] += t_orient
                    timing.setdefault('position chain (replay)', [0, 0.0])
                    timing['position chain (replay)'][0] += n
                    timing['position chain (replay)'][1] += t_chain
                sc = score(est, sim.truth, accel_noise_density=density)
                results[scen][m].append((seed, sc))
                if seed == seeds_for(scen)[0]:
                    examples[(scen, m)] = est
            log_progress(f'  {scen} seed {seed}: done')
        examples[(scen, 'truth')] = simulate(scen, seed=seeds_for(scen)[0], model=model).truth
    return results, timing, examples


def random_scenarios(count: int, seed: int = 2024, rate_hz: float = 512.0):
    """Acceptance-style trajectories not in the repo: the paper's pattern with random step
    length, speed, acceleration, mounting and rail heading, and random 2D waypoint paths."""
    from imu_position.simulation.scenarios import linear_bench
    from imu_position.simulation.trajectory import from_waypoints
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        roll, pitch = rng.uniform(-25, 25, 2)
        speed = float(rng.uniform(0.05, 0.3))
        accel = float(rng.uniform(0.5, 1.5))
        if k % 2 == 0:
            step = float(rng.uniform(0.05, 0.3))
            heading = float(rng.uniform(0, 360))
            traj = linear_bench(rate_hz, step_m=step, forward_steps=int(rng.integers(2, 5)),
                                cycles=2, speed=speed, accels=(accel,), direction_deg=heading,
                                mount_rpy_deg=(roll, pitch, 0.0),
                                pause=float(rng.uniform(0.5, 1.5)), name=f'random_linear_{k}')
            text = (f'linear: {step * 100:.0f} cm steps at {speed:.2f} m/s, {accel:.1f} m/s², '
                    f'rail {heading:.0f}°, mount {roll:.0f}°/{pitch:.0f}°')
        else:
            pts = np.vstack([[0, 0, 0], np.cumsum(np.column_stack(
                [rng.uniform(-0.3, 0.3, 5), rng.uniform(-0.3, 0.3, 5), np.zeros(5)]), axis=0)])
            traj = from_waypoints(pts, rate_hz, speed=speed, accel=accel,
                                  pause=float(rng.uniform(0.5, 1.5)), initial_rest=1.5,
                                  final_rest=1.5, mount_rpy_deg=(roll, pitch, 0.0),
                                  name=f'random_2d_{k}')
            text = (f'2D: 5 random moves ≤ 42 cm at {speed:.2f} m/s, {accel:.1f} m/s², mount '
                    f'{roll:.0f}°/{pitch:.0f}° (no turning)')
        out.append((traj, text))
    return out


# --------------------------------------------------------------------------- formatting

def f_pct(v):
    return '—' if not np.isfinite(v) else f'{v:.2f}'


def f_cm(v):
    return '—' if not np.isfinite(v) else f'{v * 100:.2f}'


def f_deg(v):
    return '—' if not np.isfinite(v) else f'{v:.2f}'


def summary_table(per_method, with_targets=False):
    head = ('| method | mean step error % | worst step % (mean / max over seeds) | '
            'return to start cm (max) | end error cm (mean / max) | lateral cm (mean / max) | '
            'vertical cm (mean / max) | tilt RMS ° | heading RMS ° |')
    lines = [head, '|---|---:|---:|---:|---:|---:|---:|---:|---:|']
    for m, scores in per_method.items():
        a = aggregate([s for _, s in scores])
        lines.append(
            f'| {m} | {f_pct(a["mean_abs_step_error_pct"])} | '
            f'{f_pct(a["worst_step_error_pct"])} / {f_pct(a["worst_step_error_pct_max"])} | '
            f'{f_cm(a["return_to_start_m_max"])} | '
            f'{f_cm(a["end_error_m"])} / {f_cm(a["end_error_m_max"])} | '
            f'{f_cm(a["lateral_drift_m"])} / {f_cm(a["lateral_drift_m_max"])} | '
            f'{f_cm(a["vertical_drift_m"])} / {f_cm(a["vertical_drift_m_max"])} | '
            f'{f_deg(a["tilt_rms_deg"])} | {f_deg(a["heading_rms_deg"])} |')
    return '\n'.join(lines)


def target_check(scores):
    """[(target text, measured text, pass)] for the issue-3 targets (live mode)."""
    a = aggregate([s for _, s in scores])
    rows = [
        ('mean abs step error ≤ 3.5 % (mean over seeds)', f'{a["mean_abs_step_error_pct"]:.2f} %',
         a['mean_abs_step_error_pct'] <= 3.5),
        ('worst step ≤ 9 % (mean over seeds of the worst)', f'{a["worst_step_error_pct"]:.2f} % '
         f'(max {a["worst_step_error_pct_max"]:.2f} %)', a['worst_step_error_pct'] <= 9.0),
        ('return to start ≤ 4.5 cm on every seed', f'max {a["return_to_start_m_max"] * 100:.2f} cm',
         a['return_to_start_m_max'] <= 0.045),
        ('end error ≤ 4.5 cm on every seed', f'max {a["end_error_m_max"] * 100:.2f} cm',
         a['end_error_m_max'] <= 0.045),
        ('lateral drift ≤ 3 cm (mean over seeds)', f'{a["lateral_drift_m"] * 100:.2f} cm '
         f'(max {a["lateral_drift_m_max"] * 100:.2f})', a['lateral_drift_m'] <= 0.03),
        ('vertical drift ≤ 3 cm (mean over seeds)', f'{a["vertical_drift_m"] * 100:.2f} cm '
         f'(max {a["vertical_drift_m_max"] * 100:.2f})', a['vertical_drift_m'] <= 0.03),
    ]
    return rows


def per_step_table(per_method, methods):
    """Mean over seeds of |along error| per step, with the 1σ floor."""
    any_scores = per_method[methods[0]]
    n_steps = len(any_scores[0][1].steps)
    lines = ['| step | length m | duration s | 1σ floor % | ' + ' | '.join(methods) + ' |',
             '|---:|---:|---:|---:|' + '---:|' * len(methods)]
    for k in range(n_steps):
        s0 = any_scores[0][1].steps[k]
        row = [f'{k + 1}', f'{s0.length_m:.2f}', f'{s0.t_end - s0.t_start:.2f}', f'{s0.floor_pct:.2f}']
        for m in methods:
            vals = [abs(sc.steps[k].along_error_pct) for _, sc in per_method[m]]
            row.append(f'{np.mean(vals):.2f}')
        lines.append('| ' + ' | '.join(row) + ' |')
    return '\n'.join(lines)


# --------------------------------------------------------------------------- figures

def make_figures(examples, results, fig_dir, methods):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from imu_position.evaluation import orientation_errors
    fig_dir.mkdir(parents=True, exist_ok=True)
    out = {}
    truth = examples[('paper_bench', 'truth')]

    # 1: position along the rail and its error
    fig, axes = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    axes[0].plot(truth.t, truth.position[:, 1], 'k', lw=2, label='truth')
    styles = ['C0', 'C2', 'C3', 'C1', 'C4']
    for m, style in zip([m for m in methods if m.startswith('live') or m == 'paper'] + ['imufusion'],
                        styles):
        if ('paper_bench', m) not in examples:
            continue
        est = examples[('paper_bench', m)]
        y = np.interp(truth.t, est.t, est.position[:, 1])
        axes[0].plot(truth.t, y, style, lw=1, label=m)
        axes[1].plot(truth.t, (y - truth.position[:, 1]) * 100, style, lw=1, label=m)
    axes[0].set(ylabel='y (m), along the rail', title='paper_bench, seed of the first run')
    axes[0].set_ylim(-0.2, 0.6)
    axes[1].set(xlabel='t (s)', ylabel='error along the rail (cm)')
    axes[1].set_ylim(-15, 15)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, ncol=3)
    fig.tight_layout()
    out['position'] = fig_dir / 'accuracy_paper_bench_position.png'
    fig.savefig(out['position'], dpi=110)
    plt.close(fig)

    # 2: per-step errors against the floor
    per = results['paper_bench']
    n_steps = len(per[methods[0]][0][1].steps)
    fig, ax = plt.subplots(figsize=(10, 4.2))
    show = [m for m in methods if m != 'paper']
    width = 0.8 / len(show)
    x = np.arange(n_steps)
    for j, m in enumerate(show):
        vals = np.array([[abs(s.along_error_pct) for s in sc.steps] for _, sc in per[m]])
        ax.bar(x + (j - len(show) / 2) * width + width / 2, vals.mean(0), width, label=m)
    floor = [s.floor_pct for s in per[methods[0]][0][1].steps]
    ax.plot(x, floor, 'k_', ms=20, mew=2, label='1σ noise floor')
    ax.set(xticks=x, xticklabels=[str(k + 1) for k in x], xlabel='step',
           ylabel='mean |error| over seeds (%)', title='paper_bench per-step displacement error')
    ax.set_ylim(0, max(15.0, 1.2 * max(floor)))
    ax.grid(alpha=0.3, axis='y')
    ax.legend(fontsize=7, ncol=4)
    fig.tight_layout()
    out['steps'] = fig_dir / 'accuracy_step_errors.png'
    fig.savefig(out['steps'], dpi=110)
    plt.close(fig)

    # 3: orientation errors over time
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for m in ['live'] + [p for p in peer_mod.PEERS]:
        if ('paper_bench', m) not in examples:
            continue
        est = examples[('paper_bench', m)]
        idx = np.clip(np.searchsorted(est.t, truth.t), 0, len(est.t) - 1)
        tilt, heading = orientation_errors(est.orientation[idx], truth.orientation)
        axes[0].plot(truth.t, tilt, lw=1, label=m)
        axes[1].plot(truth.t, heading, lw=1, label=m)
    axes[0].set(ylabel='tilt error (°)', title='paper_bench orientation error, first seed')
    axes[1].set(xlabel='t (s)', ylabel='heading error (°)')
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    out['orientation'] = fig_dir / 'accuracy_orientation.png'
    fig.savefig(out['orientation'], dpi=110)
    plt.close(fig)
    return out


# --------------------------------------------------------------------------- report

CODE_PATHS = ('imu_position/fusion', 'imu_position/simulation', 'imu_position/evaluation.py',
              'benchmarks/peers.py', 'benchmarks/accuracy_report.py')


def code_version() -> str:
    """HEAD commit and whether the code this report runs differs from it (it runs the tree)."""
    import subprocess
    try:
        head = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=ROOT, text=True,
                              capture_output=True, timeout=10).stdout.strip()
        dirty = subprocess.run(['git', 'status', '--porcelain', '--', *CODE_PATHS], cwd=ROOT,
                               text=True, capture_output=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return 'unknown'
    return head + (' with uncommitted changes to the fusion/simulation code' if dirty else '')


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seeds', type=int, default=5, help='seeds of paper_bench (default 5)')
    ap.add_argument('--other-seeds', type=int, default=3, help='seeds of the other scenarios')
    ap.add_argument('--quick', action='store_true', help='1 seed each, for a smoke run')
    ap.add_argument('--random', type=int, default=8, metavar='N',
                    help='random acceptance-style scenarios (default 8)')
    ap.add_argument('--out', default=str(ROOT / 'docs/accuracy.md'))
    ap.add_argument('--json', default=str(ROOT / 'docs/accuracy_results.json'))
    ap.add_argument('--figures', default=str(ROOT / 'docs/figures'))
    args = ap.parse_args(argv)
    if args.quick:
        args.seeds = args.other_seeds = 1

    model = XimuSensorModel()
    methods = list(OWN_METHODS) + list(peer_mod.PEERS)
    scenarios = list(SCENARIOS)

    def seeds_for(scen):
        return list(range(args.seeds if scen == 'paper_bench' else args.other_seeds))

    t_start = time.time()
    version = code_version()            # at the start: the code that produced the numbers
    print(f'running {len(methods)} methods on {len(scenarios)} scenarios ...')
    results, timing, examples = evaluate(scenarios, seeds_for, model, methods)
    # Stress: the 1 mg/√Hz accelerometer on the paper bench.
    stress_model = replace(model, accel_noise_density=0.001)
    stress, _, _ = evaluate(['paper_bench'], seeds_for, stress_model,
                            [m for m in OWN_METHODS if m != 'paper'] + ['imufusion'])
    randoms = []
    for k, (traj, text) in enumerate(random_scenarios(2 if args.quick else args.random)):
        sim = simulate(traj, seed=100 + k, model=model)
        row = {'name': traj.name, 'text': text, 'duration': float(traj.t[-1])}
        for m in [m for m in OWN_METHODS if m != 'paper']:
            mode, params = OWN_METHODS[m]
            est, _, _ = run_own(sim.log, mode, params)
            row[m] = score(est, sim.truth, accel_noise_density=model.accel_noise_density_si)
        randoms.append(row)
        print(f'  {traj.name}: done')
    elapsed = time.time() - t_start

    figs = make_figures(examples, results, Path(args.figures), methods)
    out_dir = Path(args.out).parent
    rel = {k: str(Path(v).relative_to(out_dir)) if str(v).startswith(str(out_dir))
           else str(v) for k, v in figs.items()}

    pb = results['paper_bench']
    n_seeds = len(seeds_for('paper_bench'))
    floor_pb = pb['live'][0][1]
    w = []
    w.append('# Accuracy on the simulated bench\n')
    w.append('Regenerate (5-10 minutes on 2 shared cores): `.venv/bin/python benchmarks/accuracy_report.py` '
             '— writes this file, `docs/accuracy_results.json` and `docs/figures/accuracy_*.png`.\n')
    w.append(f'Run: {time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}, code {version}, '
             f'Python {platform.python_version()}, {elapsed:.0f} s. Simulator: `imu_position.simulation` '
             f'with the x-IMU model measured on the real log (docs/sensor_model.md): accelerometer '
             f'white noise {model.accel_noise_density * 1000:.2f} mg/√Hz, gyro '
             f'{model.gyro_noise_density:.4f} °/s/√Hz, accelerometer turn-on bias '
             f'{model.accel_bias_sigma * 1000:.0f} mg and scale {model.accel_scale_sigma * 100:.0f} % '
             f'(1σ per axis, drawn per seed), gyro bias {model.gyro_bias_sigma} °/s, bias drift, '
             f'16-bit quantisation, magnetometer at {model.mag_rate_hz} Hz with hard/soft iron. '
             f'Sample rate 512 Hz. Seeds: {n_seeds} on paper_bench, '
             f'{len(seeds_for("tilted_steps"))} on each other scenario.\n')
    others = [m for m in OWN_METHODS if m.startswith('live ')]
    w.append('Methods: **live** = `run_batch(mode="live")` with `motion_profile: rail`, the '
             'bench\'s preset (causal, what the node publishes at each sample with '
             f'`--profile rail`; its motion_model = {DEFAULT_MOTION_MODEL}; the estimator\'s own '
             f'default motion_model is {ESTIMATOR_MOTION_MODEL}); '
             + ''.join(f'**{m}** = the same with `motion_model="{m.split()[1]}"`; ' for m in others)
             + '**paper** = `mode="paper"`, the paper\'s offline chain taken '
             'literally. **Peers** (imufusion = x-io Fusion with x-io\'s recommended settings and its '
             'gyro Bias algorithm; ahrs 0.4 Complementary (gyro weight 0.98 = the paper\'s α), '
             'Mahony, Madgwick and EKF with their defaults) give orientation only: each peer\'s '
             'orientation is **replayed into the same live position chain** (gravity removal, '
             'offset estimation, stationary detector, ZUPT, drift correction; '
             '`benchmarks/peers.py`), so position differences between the live row and a peer row '
             'come from the orientation filter alone. Peers run without the magnetometer (as the '
             'live default) on gyro readings minus the mean of the first second (at rest), and '
             'their initial heading is removed (yaw 0 at the first sample, the package convention).\n')
    w.append('Scoring (`imu_position.evaluation`): a step\'s displacement is read at the end of the '
             'rest after it, error = along-track error / step length; return to start = worst '
             '|error| at the end of each return move; drift = max over the run of the horizontal '
             'error perpendicular to the current step, and of the vertical error; orientation RMS '
             'after the first second. Noise floor of a step = N·√(T³/12) for white acceleration '
             f'noise N = {model.accel_noise_density_si * 1000:.2f} mm/s²/√Hz and step duration T.\n')

    w.append('## Headline (paper_bench, mean over seeds)\n')
    w.append('| | live (default) | ' + ' | '.join(m for m in OWN_METHODS if m != 'live')
             + ' | imufusion + same chain | 1σ noise floor |')
    w.append('|---|---:|' + '---:|' * (len(OWN_METHODS) - 1) + '---:|---:|')
    heads = [('mean step error %', 'mean_abs_step_error_pct', f_pct, 'floor_mean_step_pct'),
             ('worst step % (max over seeds)', 'worst_step_error_pct_max', f_pct, None),
             ('end error cm (max over seeds)', 'end_error_m_max', f_cm, 'floor_end_m'),
             ('lateral drift cm', 'lateral_drift_m', f_cm, None),
             ('vertical drift cm', 'vertical_drift_m', f_cm, None),
             ('tilt RMS °', 'tilt_rms_deg', f_deg, None),
             ('heading RMS °', 'heading_rms_deg', f_deg, None)]
    aggs = {m: aggregate([s for _, s in results['paper_bench'][m]])
            for m in list(OWN_METHODS) + ['imufusion']}
    for label, key, fmt, floor_key in heads:
        cells = [fmt(aggs[m][key]) for m in list(OWN_METHODS) + ['imufusion']]
        floor = fmt(aggs['live'][floor_key]) if floor_key else ''
        w.append(f'| {label} | ' + ' | '.join(cells) + f' | {floor} |')
    w.append('')
    w.append('## paper_bench (4 × 10 cm forward, 40 cm back, twice; 0.1 m/s; 25.7 s)\n')
    w.append(f'Noise floor (1σ): mean over steps **{floor_pb.floor_mean_step_pct:.2f} %** '
             f'(10 cm steps {floor_pb.steps[0].floor_pct:.2f} %, 40 cm returns '
             f'{floor_pb.steps[4].floor_pct:.2f} %), whole run (quadrature sum) '
             f'**{floor_pb.floor_end_m * 100:.2f} cm**.\n')
    w.append(summary_table(pb))
    w.append('')
    w.append('### Targets of issue 3 (live mode)\n')
    for m in [m for m in OWN_METHODS if m != 'paper']:
        w.append(f'**{m}**\n')
        w.append('| target | measured | met |')
        w.append('|---|---|---|')
        for text, val, ok in target_check(pb[m]):
            w.append(f'| {text} | {val} | {"yes" if ok else "**no**"} |')
        w.append('')
    a_live = aggregate([s for _, s in pb['live']])
    a_paper = aggregate([s for _, s in pb['paper']])
    best = min(ORIENTATION_PEERS, key=lambda p: aggregate([s for _, s in pb[p]])['tilt_rms_deg'])
    a_best = aggregate([s for _, s in pb[best]])
    best_h = min(ORIENTATION_PEERS, key=lambda p: aggregate([s for _, s in pb[p]])['heading_rms_deg'])
    a_best_h = aggregate([s for _, s in pb[best_h]])
    tilt_ok = a_live['tilt_rms_deg'] <= a_best['tilt_rms_deg']
    head_ok = a_live['heading_rms_deg'] <= a_best_h['heading_rms_deg']
    w.append(f'Orientation (target: no worse than the best of {", ".join(ORIENTATION_PEERS)}): '
             f'live tilt RMS {a_live["tilt_rms_deg"]:.2f}° vs best peer {best} '
             f'{a_best["tilt_rms_deg"]:.2f}° ({"met" if tilt_ok else "**not met**"}); '
             f'live heading RMS {a_live["heading_rms_deg"]:.2f}° vs best peer {best_h} '
             f'{a_best_h["heading_rms_deg"]:.2f}° ({"met" if head_ok else "**not met**"}).\n')
    if np.isfinite(a_paper['mean_abs_step_error_pct']) and a_live['mean_abs_step_error_pct'] > 0:
        ratio = a_paper['mean_abs_step_error_pct'] / a_live['mean_abs_step_error_pct']
        w.append(f'Paper mode vs live: mean step error {a_paper["mean_abs_step_error_pct"]:.1f} % vs '
                 f'{a_live["mean_abs_step_error_pct"]:.2f} % (ratio {ratio:.1f}×); end error '
                 f'{a_paper["end_error_m"] * 100:.1f} cm vs {a_live["end_error_m"] * 100:.2f} cm. '
                 f'The paper itself reported 25 % on its worst step; its chain taken literally gives '
                 f'{a_paper["worst_step_error_pct"]:.0f} % (mean of the worst step over seeds) on this '
                 'twin: α = 0.98 at 512 Hz is a 0.1 s time constant, so the tilt follows every '
                 'acceleration pulse, and zeroing the acceleration never resets the velocity.\n')
    for m in [m for m in OWN_METHODS if m.startswith('live ')]:
        a_other = aggregate([s for _, s in pb[m]])
        w.append(f'Motion model: the rail profile\'s ({DEFAULT_MOTION_MODEL}) vs {m}: mean step error '
                 f'{a_live["mean_abs_step_error_pct"]:.2f} % vs {a_other["mean_abs_step_error_pct"]:.2f} %, '
                 f'worst {a_live["worst_step_error_pct"]:.2f} % vs {a_other["worst_step_error_pct"]:.2f} %, '
                 f'end error {a_live["end_error_m"] * 100:.2f} cm vs {a_other["end_error_m"] * 100:.2f} cm, '
                 f'lateral drift {a_live["lateral_drift_m"] * 100:.2f} vs {a_other["lateral_drift_m"] * 100:.2f} cm.\n')
    w.append(f'Against the noise floor: live mean step error {a_live["mean_abs_step_error_pct"]:.2f} % = '
             f'{a_live["mean_abs_step_error_pct"] / floor_pb.floor_mean_step_pct:.2f} × the mean 1σ '
             f'floor; end error {a_live["end_error_m"] * 100:.2f} cm = '
             f'{a_live["end_error_m"] / floor_pb.floor_end_m:.2f} × the whole-run floor. (A mean '
             '|error| of a Gaussian is 0.8 σ; below 1 × needs more than zero-velocity updates, '
             'e.g. the cruise model.)\n')
    w.append('### Per-step error (mean |error| over seeds, %)\n')
    w.append(per_step_table(pb, methods))
    w.append('')
    w.append(f'![position along the rail]({rel["position"]})\n')
    w.append(f'![per-step errors]({rel["steps"]})\n')
    w.append(f'![orientation errors]({rel["orientation"]})\n')

    w.append('### Stress: the issue\'s 1 mg/√Hz accelerometer on paper_bench\n')
    st_floor = stress['paper_bench']['live'][0][1]
    w.append(f'Floor: mean step {st_floor.floor_mean_step_pct:.2f} %, whole run '
             f'{st_floor.floor_end_m * 100:.2f} cm (1σ).\n')
    w.append(summary_table(stress['paper_bench']))
    w.append('')

    w.append('## Other scenarios\n')
    for scen in scenarios:
        if scen == 'paper_bench':
            continue
        floor = results[scen]['live'][0][1]
        w.append(f'### {scen}\n')
        w.append(describe(scen) + '\n')
        if floor.steps:
            w.append(f'Noise floor (1σ): mean step {floor.floor_mean_step_pct:.2f} %, whole run '
                     f'{floor.floor_end_m * 100:.2f} cm.\n')
        w.append(summary_table(results[scen]))
        w.append('')

    if randoms:
        live_methods = [m for m in OWN_METHODS if m != 'paper']
        w.append('## Random acceptance-style scenarios (one seed each)\n')
        w.append('Generated by `random_scenarios()` in this script (fixed seed): trajectories that '
                 'are not among the named scenarios, like the ones acceptance is checked on.\n')
        w.append('| scenario | ' + ' | '.join(f'{m}: mean / worst step %, end cm, lateral / vertical cm'
                                             for m in live_methods) + ' | floor step %, end cm |')
        w.append('|---|' + '---|' * len(live_methods) + '---|')
        for row in randoms:
            cells = []
            for m in live_methods:
                sc = row[m]
                cells.append(f'{f_pct(sc.mean_abs_step_error_pct)} / {f_pct(sc.worst_step_error_pct)}, '
                             f'{f_cm(sc.end_error_m)}, {f_cm(sc.lateral_drift_m)} / '
                             f'{f_cm(sc.vertical_drift_m)}')
            fl = row[live_methods[0]]
            w.append(f'| {row["text"]} ({row["duration"]:.0f} s) | ' + ' | '.join(cells)
                     + f' | {f_pct(fl.floor_mean_step_pct)}, {f_cm(fl.floor_end_m)} |')
        w.append('')
    w.append('## Orientation on every scenario (RMS after the first second, mean over seeds)\n')
    w.append('| scenario | live tilt ° | best peer tilt ° | live heading ° | best peer heading ° |')
    w.append('|---|---:|---:|---:|---:|')
    for scen in scenarios:
        per = results[scen]
        al = aggregate([s for _, s in per['live']])
        peers_a = {p: aggregate([s for _, s in per[p]]) for p in ORIENTATION_PEERS}
        bt = min(peers_a, key=lambda p: peers_a[p]['tilt_rms_deg'])
        bh = min(peers_a, key=lambda p: peers_a[p]['heading_rms_deg'])
        w.append(f'| {scen} | {al["tilt_rms_deg"]:.2f} | {peers_a[bt]["tilt_rms_deg"]:.2f} ({bt}) | '
                 f'{al["heading_rms_deg"]:.2f} | {peers_a[bh]["heading_rms_deg"]:.2f} ({bh}) |')
    w.append('')
    w.append('## Throughput (same run, same logs)\n')
    ref = timing['imufusion'][0] / timing['imufusion'][1]
    w.append('| what | samples/s | ratio to imufusion\'s per-sample loop |')
    w.append('|---|---:|---:|')
    for m, (n, sec) in timing.items():
        rate = n / sec
        what = {'live': 'live: whole pipeline (orientation + position), run_batch',
                'paper': 'paper: offline chain',
                'imufusion': 'imufusion: orientation, per-sample Python loop (reference)',
                'position chain (replay)': 'position chain with a replayed orientation'
                }.get(m, f'{m}: whole pipeline' if m.startswith('live ')
                      else f'{m}: orientation only (batch call)')
        w.append(f'| {what} | {rate:,.0f} | {rate / ref:.2f} |')
    w.append('')
    w.append('Notes: imufusion is C code called once per sample; the ahrs filters are pure '
             'Python/numpy loops; live is a pure-Python streaming object. The ratio for "live" '
             'compares a whole orientation + position pipeline against an orientation-only loop.\n')
    # the real-log section below REAL_LOGS_MARKER comes from benchmarks/motion_report.py: kept
    text = '\n'.join(w)
    old = Path(args.out).read_text(encoding='utf-8') if Path(args.out).exists() else ''
    if REAL_LOGS_MARKER in old:
        text = text.rstrip('\n') + '\n\n' + old[old.index(REAL_LOGS_MARKER):]
    Path(args.out).write_text(text, encoding='utf-8')

    dump = {scen: {m: [dict(seed=seed, **sc.as_dict()) for seed, sc in lst]
                   for m, lst in per.items()} for scen, per in results.items()}
    dump['_stress_1mg'] = {m: [dict(seed=seed, **sc.as_dict()) for seed, sc in lst]
                           for m, lst in stress['paper_bench'].items()}
    dump['_random'] = [{'name': r['name'], 'text': r['text'],
                        **{m: r[m].as_dict() for m in r if m not in ('name', 'text', 'duration')}}
                       for r in randoms]
    dump['_throughput_samples_per_s'] = {m: n / sec for m, (n, sec) in timing.items()}
    with open(args.json, 'w', encoding='utf-8') as f:
        json.dump(dump, f, indent=1, default=lambda o: float(o) if isinstance(o, np.floating) else str(o))
    print(f'wrote {args.out}, {args.json} and {len(figs)} figures in {elapsed:.0f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
