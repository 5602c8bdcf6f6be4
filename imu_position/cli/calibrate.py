"""`imu-position calibrate LOG -o calibration.yaml`: fit a calibration from a recorded log.

The magnetometer ellipsoid fit is required (unless --no-mag); the gyro bias is fitted when the log holds a
stationary period, the accelerometer when it holds rests on all six faces (else they stay
identity and a note says why). The output is a calibrator `ros__parameters` file.
"""
from __future__ import annotations

import argparse
import math

import numpy as np

from imu_position.cli.ximu3_options import add_ximu3_arguments, ximu3_log_options
from imu_position.errors import InputError


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not a number: {text!r}') from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f'must be a positive number, got {text!r}')
    return value


def _share(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not a number: {text!r}') from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f'must be between 0 and 1, got {text!r}')
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('log', metavar='LOG', help='.BIN, x-io *_CalInertialAndMag.csv or rosbag2 bag')
    parser.add_argument('-o', '--output', required=True, metavar='calibration.yaml',
                        help='calibration file to write (a calibrator ros__parameters file)')
    parser.add_argument('--sample-rate', type=_positive, metavar='HZ',
                        help='sample rate of a CSV log (default 256 Hz; a .BIN states its own)')
    parser.add_argument('--plot', metavar='fit.png',
                        help='write a 3D scatter of the readings before and after calibration')
    parser.add_argument('--field-magnitude', type=_positive, metavar='T',
                        help='local field magnitude in tesla (e.g. 4.9e-5); default: the mean radius')
    parser.add_argument('--min-coverage', type=_share, default=None, metavar='SHARE',
                        help='share of field directions the log must cover (default 0.3)')
    parser.add_argument('--no-mag', action='store_true',
                        help='fit only the gyro bias and the accelerometer (magnetometer left at identity)')
    parser.add_argument('--max-condition', type=_positive, default=None, metavar='N',
                        help='refuse a fit whose condition number is above N (default 30)')
    add_ximu3_arguments(parser)


def run(args) -> int:
    from imu_position.calibration import fit_calibration, save_calibration
    from imu_position.calibration.calibration_file import calibration_summary
    from imu_position.calibration.magnetometer import MAX_CONDITION, MIN_COVERAGE, MIN_POINTS
    from imu_position.io.logs import load_log

    if args.field_magnitude is not None and not 1e-6 <= args.field_magnitude <= 1e-3:
        raise InputError(f'--field-magnitude {args.field_magnitude:g} is not a field in tesla '
                         '(the Earth field is 2.5e-5 to 6.5e-5 T)')
    if args.plot:
        _check_plot_path(args.plot)
    log = load_log(args.log, args.sample_rate, **ximu3_log_options(args))
    if len(log) == 0:
        raise InputError(f'{args.log}: no samples')
    readings = int(np.isfinite(log.mag).all(axis=1).sum())
    if not args.no_mag and readings < MIN_POINTS:
        raise InputError(f'{args.log}: only {readings} magnetometer readings (need {MIN_POINTS}); '
                         'use --no-mag to fit only the gyro bias and the accelerometer')
    result = fit_calibration(log.mag, log.gyro, log.accel, log.sample_rate, fit_mag=not args.no_mag,
                             field_magnitude=args.field_magnitude,
                             min_coverage=MIN_COVERAGE if args.min_coverage is None else args.min_coverage,
                             max_condition=MAX_CONDITION if args.max_condition is None else args.max_condition)
    path = save_calibration(args.output, result.calibration,
                            comment=f'written by imu-position calibrate from {args.log} '
                                    f'({len(log)} samples at {log.sample_rate:g} Hz, '
                                    + (f'{result.mag_fit.points} magnetometer readings)' if result.mag_fit
                                       else 'magnetometer not fitted)'))
    print(f'wrote {path}')
    print(calibration_summary(result.calibration))
    for note in result.notes:
        print(f'note: {note}')
    if args.plot and result.mag_fit is None:
        print('note: no plot: the magnetometer was not fitted')
    elif args.plot:
        from imu_position.calibration.plot import plot_fit
        plot_fit(args.plot, log.mag, result.calibration, title=f'magnetometer calibration: {args.log}')
        print(f'wrote {args.plot}')
    return 0


def _check_plot_path(path: str) -> None:
    """Refuse an unsupported image type before the (slower) fit, not after it."""
    import os
    ext = os.path.splitext(path)[1].lstrip('.').lower()
    from matplotlib.figure import Figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    supported = FigureCanvasAgg(Figure()).get_supported_filetypes()
    if ext not in supported:
        raise InputError(f'--plot {path}: unsupported image type {ext or "(none)"!r}; use one of '
                         + ', '.join(sorted(supported)))
