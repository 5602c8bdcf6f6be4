"""`imu-position calibrate LOG -o calibration.yaml`: fit a calibration from a recorded log.

The magnetometer ellipsoid fit is required (unless --no-mag); the gyro bias is fitted when the log holds a
stationary period, the accelerometer when it holds rests on all six faces (else they stay
identity and a note says why). The output is a calibrator `ros__parameters` file.
"""
from __future__ import annotations

import argparse

import numpy as np

from imu_position.cli.options import bounded, sample_rate
from imu_position.cli.ximu3_options import add_ximu3_arguments, ximu3_log_options
from imu_position.errors import InputError

FIELD_MAGNITUDE = bounded(1e-6, 1e-3, 'T', 'outside it, not a field in tesla: the Earth field '
                          'is 2.5e-5 to 6.5e-5 T')
SHARE = bounded(0.0, 1.0, why='a share of the field directions')
CONDITION = bounded(1.0, 1e6, why='a condition number is at least 1; above 1e6 no fit is '
                    'refused')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('log', metavar='LOG', help='.BIN, x-io *_CalInertialAndMag.csv or rosbag2 bag')
    parser.add_argument('-o', '--output', required=True, metavar='calibration.yaml',
                        help='calibration file to write (a calibrator ros__parameters file)')
    parser.add_argument('--sample-rate', type=sample_rate, metavar='HZ',
                        help='sample rate of a CSV log, 1-10000 (default 256 Hz; a .BIN or bag '
                             'states its own, and a different value is refused)')
    parser.add_argument('--plot', metavar='fit.png',
                        help='write a 3D scatter of the readings before and after calibration')
    parser.add_argument('--field-magnitude', type=FIELD_MAGNITUDE, metavar='T',
                        help='local field magnitude in tesla (e.g. 4.9e-5); default: the mean radius')
    parser.add_argument('--min-coverage', type=SHARE, default=None, metavar='SHARE',
                        help='share of field directions the log must cover (default 0.3)')
    parser.add_argument('--no-mag', action='store_true',
                        help='fit only the gyro bias and the accelerometer (magnetometer left at identity)')
    parser.add_argument('--max-condition', type=CONDITION, default=None, metavar='N',
                        help='refuse a fit whose condition number is above N (default 30)')
    parser.add_argument('--force', action='store_true',
                        help='overwrite an existing log (.BIN, .ximu3, bag, CSV export) with -o '
                        'or --plot; without it such a file is refused')
    add_ximu3_arguments(parser)


def run(args) -> int:
    from imu_position.calibration import fit_calibration, save_calibration
    from imu_position.calibration.calibration_file import calibration_summary
    from imu_position.calibration.magnetometer import MAX_CONDITION, MIN_COVERAGE, MIN_POINTS
    from imu_position.io.logs import load_log
    from imu_position.cli.options import check_sample_rate_applies, log_input_files
    from imu_position.io.outputs import (OutputSet, check_distinct, check_output_file,
                                         check_plot_path)

    inputs = log_input_files(args.log)
    check_output_file(args.output, inputs, '-o', force=args.force)
    if args.plot:          # before the (slower) fit, not after it
        check_plot_path(args.plot, inputs, '--plot', force=args.force)
        check_distinct({'-o': args.output, '--plot': args.plot})
    log = load_log(args.log, args.sample_rate, **ximu3_log_options(args))
    check_sample_rate_applies(args.sample_rate, log)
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
    comment = (f'written by imu-position calibrate from {args.log} '
               f'({len(log)} samples at {log.sample_rate:g} Hz, '
               + (f'{result.mag_fit.points} magnetometer readings)' if result.mag_fit
                  else 'magnetometer not fitted)'))
    plotted = bool(args.plot) and result.mag_fit is not None
    with OutputSet() as outputs:         # the calibration and its plot, or neither
        path = save_calibration(args.output, result.calibration, comment=comment,
                                outputs=outputs, force=args.force)
        if plotted:
            from imu_position.calibration.plot import plot_fit
            plot_fit(args.plot, log.mag, result.calibration,
                     title=f'magnetometer calibration: {args.log}', outputs=outputs)
    print(f'wrote {path}')
    print(calibration_summary(result.calibration))
    for note in result.notes:
        print(f'note: {note}')
    if args.plot and not plotted:
        print('note: no plot: the magnetometer was not fitted')
    elif plotted:
        print(f'wrote {args.plot}')
    return 0
