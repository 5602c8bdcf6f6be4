"""Bounded option types for the subcommands: every number a user types is checked against
a range that says why, before any work starts (argparse reports it as one line, exit 2)."""
from __future__ import annotations

import argparse
import math
from typing import Callable, Optional

# An x-IMU logs at 1-512 Hz; other IMUs reach a few kHz. Beyond this a rate is a typo,
# and it decides every time step: 0.001 Hz makes a 40 s log last 115 days.
SAMPLE_RATE_MIN = 1.0
SAMPLE_RATE_MAX = 10_000.0


def _number(text: str, integer: bool) -> float:
    try:
        value = int(text, 10) if integer else float(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(
            f'{"not a whole number" if integer else "not a number"}: {text!r}') from None
    if not integer and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f'must be a finite number, got {text!r}')
    return value


def bounded(lo: Optional[float], hi: Optional[float], unit: str = '', why: str = '',
            integer: bool = False, lo_open: bool = False) -> Callable[[str], float]:
    """An argparse type: a number in [lo, hi] ((lo, hi] with lo_open), else a one-line
    reason (`why` says where the bounds come from)."""
    suffix = f' {unit}' if unit else ''

    def show(v):
        return str(int(v)) if integer else f'{v:.10g}'

    def parse(text: str):
        value = _number(text, integer)
        below = lo is not None and (value <= lo if lo_open else value < lo)
        above = hi is not None and value > hi
        if below or above:
            if lo is not None and hi is not None:
                span = (f'above {show(lo)} and at most {show(hi)}{suffix}' if lo_open
                        else f'from {show(lo)} to {show(hi)}{suffix}')
            elif lo is not None:
                span = f'{"above" if lo_open else "at least"} {show(lo)}{suffix}'
            else:
                span = f'at most {show(hi)}{suffix}'
            raise argparse.ArgumentTypeError(f'{text} is out of range: must be {span}'
                                             + (f' ({why})' if why else ''))
        return value

    parse.__name__ = 'integer' if integer else 'number'      # argparse names it in errors
    return parse


sample_rate = bounded(SAMPLE_RATE_MIN, SAMPLE_RATE_MAX, 'Hz',
                      'an x-IMU logs at 1-512 Hz: beyond this range a rate is a typo that '
                      'would scale every time step')


def frame_id(text: str) -> str:
    """An argparse type: a frame id by the rule of imu_position.frames."""
    from imu_position.frames import frame_id_problem
    problem = frame_id_problem(text)
    if problem:
        raise argparse.ArgumentTypeError(problem)
    return text


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (prog: error: ...), exit status 2."""

    def error(self, message):
        self.exit(2, f'{self.prog}: error: {message} (see {self.prog} --help)\n')


def log_input_files(log_path: str) -> list:
    """Every file a LOG argument reads: the log itself and, for an x-io CSV export, the
    _Quaternion.csv beside it (an output must not overwrite either)."""
    from imu_position.protocol.xio_csv import companion_quaternion_csv, is_inertial_csv_name
    files = [log_path]
    if is_inertial_csv_name(log_path):
        companion = companion_quaternion_csv(log_path)
        if companion:
            files.append(companion)
    return files


def check_sample_rate_applies(given: Optional[float], log, option: str = '--sample-rate') -> None:
    """A log that states its own rate (a .BIN's date/time packets or registers, a bag's
    stamps) is not re-timed by --sample-rate: refuse a value that disagrees, rather than
    ignore it silently."""
    from imu_position.errors import InputError
    if given is None or log.meta.get('format') == 'xio_csv':
        return
    own = float(log.sample_rate)
    source = log.meta.get('sample_rate_source', '')
    if source == 'sample_rate argument':
        return                                  # a .BIN that states no rate: it was used
    if own > 0 and abs(given - own) <= 0.01 * own:
        return
    if log.meta.get('format') == 'rosbag2':
        why = f'its stamps time every sample ({own:g} Hz)'
    else:
        why = f'it states its own rate, {own:g} Hz' + (f' (from {source})' if source else '')
    raise InputError(f'{option} {given:g} does not apply to {log.source}: {why}; '
                     f'omit {option}')
