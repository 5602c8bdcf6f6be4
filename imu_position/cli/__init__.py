"""The `imu-position` command line.

Each subcommand is its own module with `add_arguments(parser)` and `run(args) -> int`,
imported only when used, so that decode/process/calibrate never import rclpy.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import sys

from imu_position.cli.options import OneLineParser
from imu_position.errors import InputError

# name -> (module, one-line help)
SUBCOMMANDS = {
    'decode': ('imu_position.cli.decode', 'decode an x-IMU .BIN into x-io CSV exports'),
    'process': ('imu_position.cli.process', 'estimate orientation and position from a log'),
    'calibrate': ('imu_position.cli.calibrate', 'fit a magnetometer/gyro/accel calibration'),
    'simulate': ('imu_position.cli.simulate', "simulate the paper's bench (or another scenario)"),
    'to-bag': ('imu_position.cli.to_bag', 'convert a log into a rosbag2 (MCAP) bag'),
    'play': ('imu_position.cli.play', 'publish a bag with its recorded timing (needs rclpy)'),
    'record': ('imu_position.cli.record', 'record topics into an MCAP bag (needs rclpy)'),
    'demo': ('imu_position.cli.demo', 'the main job: replay shipped data through the nodes'),
}


class CliError(InputError):
    """An expected failure: printed as one line, exit code 2."""


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = OneLineParser(prog='imu-position', description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if only is None or only == name:
            try:
                module = importlib.import_module(module_name)
            except ModuleNotFoundError as exc:
                if exc.name != module_name:
                    raise
                continue
            module.add_arguments(p)
            p.set_defaults(_module=module)
    return parser


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    # Import only the module of the chosen subcommand (fast start, no rclpy).
    only = argv[0] if argv and argv[0] in SUBCOMMANDS else None
    parser = build_parser(only)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:       # a usage error (one line, see OneLineParser) or --help
        return exc.code if isinstance(exc.code, int) else 2
    if args.command is None or not hasattr(args, '_module'):
        parser.print_help()
        return 2 if args.command is None else 1
    # The core reports what it salvaged or skipped (a cut file, a gap) through logging:
    # one line each, in the same form as the errors.
    warnings = logging.StreamHandler(sys.stderr)
    warnings.setLevel(logging.WARNING)
    warnings.setFormatter(logging.Formatter(f'imu-position {args.command}: warning: %(message)s'))
    core_logger = logging.getLogger('imu_position')
    core_logger.addHandler(warnings)
    try:
        code = int(args._module.run(args) or 0)
        sys.stdout.flush()
        return code
    except BrokenPipeError:             # `imu-position ... | head`: no traceback
        from imu_position.errors import closed_stdout
        return closed_stdout()
    except InputError as exc:
        print(f'imu-position {args.command}: error: {exc}', file=sys.stderr)
        return 2
    except OSError as exc:
        where = f': {exc.filename}' if getattr(exc, 'filename', None) else ''
        print(f'imu-position {args.command}: error: {exc.strerror or exc}{where}', file=sys.stderr)
        return 2
    except MemoryError:        # a log too large for this machine: say so, no traceback
        print(f'imu-position {args.command}: error: out of memory: the input is too large for '
              'the memory this process may use', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    finally:
        core_logger.removeHandler(warnings)


if __name__ == '__main__':
    sys.exit(main())
