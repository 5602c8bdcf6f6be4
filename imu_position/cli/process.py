"""`imu-position process LOG -o OUT.csv`: orientation and position from a log, offline.

Live mode (default) runs the same PositionPipeline as the estimator node, sample by
sample, so each row is what the node would have published at that sample's time (a
drift correction counts from the moment it is made). --corrected writes the corrected
history instead. Paper mode runs the paper's offline chain for comparison.
"""
from __future__ import annotations

import logging
import os
import sys
import time

import numpy as np

from imu_position.cli.options import sample_rate
from imu_position.cli.ximu3_options import add_ximu3_arguments, ximu3_log_options
from imu_position.errors import InputError
from imu_position.fusion.profiles import PROFILES
from imu_position.estimator.health import (field_check_summary, field_summary, rejected_samples,
                                           rejection_summary,
                                           unlearnt_bias_reason_from_stats)

OUTPUT_HEADER = 't,x,y,z,qw,qx,qy,qz,vx,vy,vz,stationary'
PROGRESS_MIN_SAMPLES = 20_000     # shorter logs finish too fast to need a bar
CSV_BLOCK_ROWS = 65_536


def add_arguments(parser) -> None:
    parser.add_argument('log', help='x-IMU .BIN, x-io *_CalInertialAndMag.csv, or a rosbag2 bag '
                        '(directory with metadata.yaml, or .mcap)')
    parser.add_argument('-o', '--output', required=True, metavar='OUT.csv',
                        help='output CSV: ' + OUTPUT_HEADER)
    parser.add_argument('--params', metavar='estimator.yaml',
                        help='ROS 2 params file; the `estimator: ros__parameters:` section is '
                        'used, node-only keys are ignored')
    parser.add_argument('--profile', choices=PROFILES, metavar='NAME',
                        help='motion profile preset (config/profiles/NAME.yaml): '
                        + ', '.join(PROFILES) + '; values in --params still override it')
    parser.add_argument('--calibration', metavar='calibration.yaml',
                        help='apply this calibration (a calibrator file, as written by the '
                        'calibrator node or `imu-position calibrate`) to the raw log first, '
                        'as the calibrator node does before the estimator')
    parser.add_argument('--mode', choices=('live', 'paper'), default='live',
                        help='live: the causal pipeline of the node (default); paper: the '
                        "paper's offline chain")
    parser.add_argument('--sample-rate', type=sample_rate, metavar='HZ',
                        help='sample rate of a CSV log, 1-10000 (default 256 Hz); a .BIN or a '
                        'bag states its own, and a different value is refused')
    parser.add_argument('--corrected', action='store_true',
                        help='live mode: write the drift-corrected history instead of what was '
                        'live at each sample')
    parser.add_argument('--plot', metavar='OUT.png',
                        help='also plot world acceleration and displacement against time')
    parser.add_argument('--no-progress', action='store_true', help='no progress bar on stderr')
    parser.add_argument('--force', action='store_true',
                        help='overwrite an existing log (.BIN, .ximu3, bag, CSV export) with -o '
                        'or --plot; without it such a file is refused')
    add_ximu3_arguments(parser)


def load_params(path: str | None, profile: str | None = None) -> dict:
    """Core parameters from a params file (node-only keys dropped) over the preset of the motion
    profile (`profile`, else the file's motion_profile), validated."""
    from imu_position.fusion.config import ESTIMATOR_PARAMETERS, PARAMETER_NAMES, cross_check
    from imu_position.fusion.profiles import with_profile
    from imu_position.parameters import load_ros_parameters_yaml, validate
    chosen = {'motion_profile': profile} if profile else {}
    if path is None:
        return validate(ESTIMATOR_PARAMETERS, with_profile(chosen), cross_check=cross_check)
    values = load_ros_parameters_yaml(path, 'estimator', require_section=True)
    core = {k: v for k, v in values.items() if k in PARAMETER_NAMES}
    try:
        from imu_position.estimator.config import NODE_PARAMETER_NAMES
    except ImportError:          # the node's specs are optional here
        NODE_PARAMETER_NAMES = frozenset()
    unknown = sorted(k for k in values if k not in PARAMETER_NAMES
                     and k not in NODE_PARAMETER_NAMES and k != 'use_sim_time')
    if unknown:
        # not fatal (other nodes' wildcard keys may be there), but a typo should not pass silently
        names = ', '.join(unknown)
        if len(names) > 200:
            names = names[:200] + f'... ({len(unknown)} names)'
        print(f'imu-position process: note: ignoring unknown parameters in {path}: {names}',
              file=sys.stderr)
    core.update(chosen)
    return validate(ESTIMATOR_PARAMETERS, with_profile(core), cross_check=cross_check)


class ProgressBar:
    """A plain-text bar on stderr, redrawn in place (no dependency)."""

    def __init__(self, label: str, stream=None, width: int = 30):
        self.label = label
        self.stream = stream or sys.stderr
        self.width = width
        self.start = time.monotonic()
        self.last_pct = -1

    def __call__(self, done: int, total: int) -> None:
        pct = int(100 * done / max(total, 1))
        if pct == self.last_pct:
            return
        self.last_pct = pct
        filled = self.width * pct // 100
        elapsed = time.monotonic() - self.start
        self.stream.write(f'\r{self.label} [{"#" * filled}{"." * (self.width - filled)}] '
                          f'{pct:3d}% {done}/{total} samples {elapsed:5.1f} s')
        if done >= total:
            self.stream.write('\n')
        self.stream.flush()


CSV_FORMAT = ','.join(['%.6f'] + ['%.6f'] * 3 + ['%.9f'] * 4 + ['%.6f'] * 3 + ['%d'])


def _write_rows(f, t, position, orientation, velocity, stationary) -> None:
    arr = np.column_stack([t, position, orientation, velocity, stationary.astype(float)])
    keep = np.isfinite(arr[:, 1:11]).all(axis=1)   # rows before the first accepted sample
    np.savetxt(f, arr[keep], delimiter=',', fmt=CSV_FORMAT)


def write_output_csv(f, result) -> None:
    """The output rows into an open text file (an atomic output: see run)."""
    f.write(OUTPUT_HEADER + '\n')
    for a in range(0, len(result.t), CSV_BLOCK_ROWS):    # in blocks: no copy of the whole run
        b = a + CSV_BLOCK_ROWS
        _write_rows(f, result.t[a:b], result.position[a:b], result.orientation[a:b],
                    result.velocity[a:b], result.stationary[a:b])


def stream_live(f, blocks, params: dict, progress=None, calibration=None) -> tuple:
    """Live mode without keeping the run: a log's blocks (io.logs.LogBlocks, or any iterable
    of ImuLog blocks) through one PositionPipeline, each block's rows written at once, so
    memory does not grow with the log, whose blocks are read as they are needed. The rows
    are run_batch's (the pipeline's state carries over between blocks). Returns (last
    position, stats, samples, the magnetometer's hard-iron offset or None)."""
    from imu_position.fusion.pipeline import PositionPipeline
    pipe = PositionPipeline(params, history_limit=0)
    f.write(OUTPUT_HEADER + '\n')
    last = np.full(3, np.nan)
    done = 0
    for log in blocks:
        if calibration is not None:
            from imu_position.calibration.apply import apply_to_log
            log = apply_to_log(calibration, log)
        t = np.asarray(log.t, float)
        for a in range(0, len(t), CSV_BLOCK_ROWS):
            b = min(a + CSV_BLOCK_ROWS, len(t))
            block = None if progress is None else (
                lambda n, _total, start=done + a: progress(start + n, _progress_total(blocks,
                                                                                    start + n)))
            rows = pipe.run_rows(t[a:b], log.gyro[a:b], log.accel[a:b], log.mag[a:b], block)
            _write_rows(f, t[a:b], rows[:, 0:3], rows[:, 3:7], rows[:, 7:10], rows[:, 13] != 0.0)
            last = rows[-1, 0:3]
        done += len(t)
    return last, pipe.stats, done, pipe.field_offset_reason


def _progress_total(blocks, done: int) -> int:
    """The bar's total: the blocks' (an estimate for a CSV until its end), never below what
    is done."""
    return max(getattr(blocks, 'total', done), done)


def plot(path: str, result, title: str, outputs=None) -> None:
    """World acceleration and displacement against time, like the paper's figures 4-5."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from imu_position.io.outputs import savefig_atomic
    fig, (ax_a, ax_p) = plt.subplots(2, 1, sharex=True, figsize=(9, 6))
    labels = ('x', 'y', 'z')
    for i in range(3):
        ax_a.plot(result.t, result.linear_acceleration[:, i], lw=0.8, label=labels[i])
        ax_p.plot(result.t, result.position[:, i] * 100.0, lw=1.0, label=labels[i])
    still = result.stationary
    if still.any():
        ax_p.fill_between(result.t, 0, 1, where=still, transform=ax_p.get_xaxis_transform(),
                          color='0.85', lw=0, label='stationary')
    ax_a.set_ylabel('world acceleration (m/s²)')
    ax_p.set_ylabel('displacement (cm)')
    ax_p.set_xlabel('time (s)')
    ax_a.legend(loc='upper right', fontsize=8)
    ax_p.legend(loc='upper right', fontsize=8)
    ax_a.grid(alpha=0.3)
    ax_p.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    try:
        savefig_atomic(fig, path, outputs, dpi=110)
    finally:
        plt.close(fig)


def _usable_stats(log, params: dict, mode: str = 'live') -> dict:
    """The admission test of the mode's chain over a log (or a block) at once, counted as its
    stats would count it: live, finite and within gyro_range and accel_range; paper, finite.
    A log none of whose samples can be used is refused before the run."""
    g, a = np.abs(np.asarray(log.gyro, float)), np.abs(np.asarray(log.accel, float))
    finite = np.isfinite(g).all(axis=1) & np.isfinite(a).all(axis=1) & np.isfinite(log.t)
    beyond = np.zeros(len(g), dtype=bool)
    if mode == 'live':
        for values, limit in ((g, params['gyro_range']), (a, params['accel_range'])):
            if limit > 0:
                beyond |= (values > limit).any(axis=1)
    out = {'samples': len(g), 'accepted': int((finite & ~beyond).sum()),
           'rejected_nonfinite': int((~finite).sum())}
    if mode == 'live':
        out['rejected_out_of_range'] = int((finite & beyond).sum())
    return out


def _checked_log(log, calibration, params: dict, args):
    """The whole log, calibrated, after the checks of a run: a calibration that makes |g| at
    rest absurd, a log none of whose samples the mode would use (InputError), a log far from
    9.8 m/s^2 at rest (a warning)."""
    from imu_position.calibration.apply import apply_to_log, gravity_problem
    raw, log = log, (apply_to_log(calibration, log) if calibration is not None else log)
    error, warning = gravity_problem(raw, log if calibration is not None else None)
    if error:
        raise InputError(f'--calibration {args.calibration}: {error}')
    usable = _usable_stats(log, params, args.mode)
    if not usable['accepted']:
        raise InputError(_nothing_estimated(args.log, usable, params))
    if warning:
        logging.getLogger('imu_position.process').warning(f'{args.log}: {warning}')
    return log


class _CheckedBlocks:
    """A streamed log's blocks with the checks of _checked_log: the gravity check on the first
    block (a calibration that makes |g| absurd is refused before a row is written), and the
    usable samples counted as the blocks go by. Until one is usable the core's warnings are
    held back: a run of nothing but rejections ends in one line (stream_live's warnings every
    1000 rejections were the output), and a good run shows them a block late."""

    def __init__(self, blocks, calibration, params: dict, args):
        self.blocks, self.calibration, self.params, self.args = blocks, calibration, params, args
        self.usable = {'samples': 0, 'accepted': 0}
        self.total = getattr(blocks, 'total', 0)

    def __getattr__(self, name):            # sample_rate, meta, ... of the blocks
        return getattr(self.blocks, name)

    def __iter__(self):
        from imu_position.calibration.apply import apply_to_log, gravity_problem
        core = logging.getLogger('imu_position.fusion')
        held: list = []
        warning = None
        holder = _Holding(held)
        core.addHandler(holder)
        core.propagate = False
        try:
            for k, block in enumerate(self.blocks):
                calibrated = (apply_to_log(self.calibration, block)
                              if self.calibration is not None else block)
                if k == 0:
                    error, warning = gravity_problem(
                        block, calibrated if self.calibration is not None else None)
                    if error:
                        raise InputError(f'--calibration {self.args.calibration}: {error}')
                for key, n in _usable_stats(calibrated, self.params, 'live').items():
                    self.usable[key] = self.usable.get(key, 0) + n
                yield block
                if self.usable['accepted'] and held is not None:
                    if warning:                  # (held back with the core's as well)
                        logging.getLogger('imu_position.process').warning(
                            f'{self.args.log}: {warning}')
                    _release(core, holder, held)
                    held = None
                self.total = getattr(self.blocks, 'total', self.total)
        finally:
            if held is not None:             # nothing usable: the error line says it all
                core.removeHandler(holder)
                core.propagate = True


class _Holding(logging.Handler):
    def __init__(self, held: list):
        super().__init__(logging.NOTSET)
        self.held = held

    def emit(self, record) -> None:
        self.held.append(record)


def _release(core, holder, held: list) -> None:
    core.removeHandler(holder)
    core.propagate = True
    for record in held:
        core.handle(record)


def _nothing_estimated(log_path: str, stats: dict, params: dict) -> str:
    kinds = rejected_samples(stats)
    why = ', '.join(f'{n} {what}' for what, n in kinds.items()) or 'none estimated'
    hint = ''
    if 'beyond the sensor range' in kinds:
        hint = (f" (gyro_range {params['gyro_range']:g} rad/s, accel_range "
                f"{params['accel_range']:g} m/s^2: a sensor at rest reads 9.8 m/s^2)")
    return (f'{log_path}: no sample was estimated: all {stats.get("samples", 0)} were rejected '
            f'({why}){hint}; nothing written')


def run(args) -> int:
    from imu_position.fusion.batch import run_batch
    from imu_position.fusion.engine import resolve_engine
    from imu_position.io.logs import load_log, log_blocks
    from imu_position.cli.options import check_sample_rate_applies, log_input_files
    from imu_position.io.outputs import (OutputSet, check_distinct, check_output_file,
                                         check_plot_path)
    if args.corrected and args.mode == 'paper':
        raise InputError('--corrected applies to live mode only (paper mode is offline already)')
    # Every output is checked before any work: a run never ends in "cannot write" after
    # minutes of processing, and never overwrites what it reads.
    inputs = log_input_files(args.log) + [p for p in (args.params, args.calibration) if p]
    check_output_file(args.output, inputs, '-o', force=args.force)
    if args.plot:
        check_plot_path(args.plot, inputs, '--plot', force=args.force)
        check_distinct({'-o': args.output, '--plot': args.plot})
    params = load_params(args.params, args.profile)
    calibration = None
    if args.calibration:
        from imu_position.calibration.calibration_file import load_calibration
        try:
            calibration = load_calibration(args.calibration)  # CalibrationError: one line
        except OSError as exc:
            raise InputError(f'cannot read calibration file {args.calibration}: '
                             f'{exc.strerror or exc}') from None
    streamed = args.mode == 'live' and not args.corrected and not args.plot
    if streamed:           # read, run and written block by block: memory flat however long
        log = log_blocks(args.log, sample_rate=args.sample_rate, **ximu3_log_options(args))
    else:
        log = load_log(args.log, sample_rate=args.sample_rate, **ximu3_log_options(args))
        if len(log) < 2:
            raise InputError(f'{args.log}: fewer than 2 inertial samples')
        log = _checked_log(log, calibration, params, args)
    check_sample_rate_applies(args.sample_rate, log)
    total = log.total if streamed else len(log)
    progress = None
    if not args.no_progress and total >= PROGRESS_MIN_SAMPLES:
        progress = ProgressBar(f'{args.mode}')
    with OutputSet() as outputs:         # both files, or neither (atomic renames)
        f = outputs.open(args.output, encoding='ascii', newline='')
        if streamed:
            checked = _CheckedBlocks(log, calibration, params, args)
            final, st, samples, field_offset_said = stream_live(f, checked, params,
                                                                progress, calibration)
            if samples < 2:
                raise InputError(f'{args.log}: fewer than 2 inertial samples')
            if not checked.usable['accepted']:
                raise InputError(_nothing_estimated(args.log, checked.usable, params))
            corrections = st['corrections']
        else:
            result = run_batch(log, params, mode=args.mode, corrected=args.corrected,
                               progress=progress)
            write_output_csv(f, result)
            if args.plot:
                plot(args.plot, result, f'{os.path.basename(args.log)}: {args.mode} mode',
                     outputs)
            final, st, corrections = result.position[-1], result.stats, result.corrections
            samples, field_offset_said = len(log), result.field_offset_reason
        accepted = st.get('accepted', st.get('samples', 0) - sum(rejected_samples(st).values()))
        if accepted <= 0:                # a run that produced nothing: a failure, no file
            raise InputError(_nothing_estimated(args.log, st, params))
    rejected = rejection_summary(st)     # every kind (was: the non-finite ones only)
    engine = (f' ({resolve_engine(params.get("engine", "auto"))} engine)'
              if args.mode == 'live' else '')
    rows_note = log.meta.get('rows_rejected_note')
    if args.mode == 'live' and params.get('gyro_bias_estimation', True):
        fused = int(st.get('rests_fused', 0))
        if fused:
            print(f'imu-position process: the gyro bias was learnt from {fused} rest windows',
                  file=sys.stderr)
        else:
            print('imu-position process: warning: '
                  + unlearnt_bias_reason_from_stats(params, st),
                  file=sys.stderr)
    if field_offset_said is not None:
        print('imu-position process: warning: ' + field_offset_said, file=sys.stderr)
    elif args.mode == 'live' and params.get('use_magnetometer'):
        print('imu-position process: ' + field_check_summary(st), file=sys.stderr)
    if args.mode == 'live' and params.get('use_magnetometer') and \
            params['filter_type'] == 'vqf':
        print('imu-position process: ' + field_summary(st, params), file=sys.stderr)
    print(f'{samples} samples, {samples / log.sample_rate:.1f} s at {log.sample_rate:g} Hz; '
          f'{args.mode} mode{engine}; final position '
          f'({final[0]:+.3f}, {final[1]:+.3f}, {final[2]:+.3f}) m; corrections {corrections}; '
          f'{rejected}; '
          + (f'calibration {args.calibration}; ' if calibration is not None else '')
          + (f'{rows_note}; ' if rows_note else '')
          + f'wrote {args.output}', file=sys.stderr)
    return 0
