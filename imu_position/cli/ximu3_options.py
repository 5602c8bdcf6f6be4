"""The x-IMU3 options of every command that reads a log (process, calibrate, to-bag)."""
from __future__ import annotations

import argparse
import math

AXES_CONVENTIONS = ('NWU', 'ENU', 'NED')


def _scale(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not a number: {text!r}') from None
    if not (math.isfinite(value) and 1e-9 <= value <= 1.0):
        raise argparse.ArgumentTypeError(f'must be tesla per unit in [1e-9, 1], got {text!r}')
    return value


def add_ximu3_arguments(parser) -> None:
    group = parser.add_argument_group('x-IMU3 logs (.ximu3 files, CSV export folders)')
    group.add_argument('--mag-scale', type=_scale, default=None, metavar='T',
                       help='tesla per magnetometer a.u. (default 5e-5: 1 a.u. is the field '
                            "during the device's magnetometer calibration, about 50 uT)")
    group.add_argument('--axes-convention', choices=AXES_CONVENTIONS, default=None,
                       help="the device's Earth axes when the log does not record them "
                            '(default NWU, the factory setting)')


def ximu3_log_options(args) -> dict:
    """load_log() keywords from the parsed options."""
    return {'mag_scale': getattr(args, 'mag_scale', None),
            'axes_convention': getattr(args, 'axes_convention', None)}
