"""The console scripts' entry points (setup.py): import a node's module, then run its main().

Importing the estimator's module loads numba and rclpy (about two seconds): a Ctrl-C in
that time is part of "interrupted while starting" (one line, exit 0), not a traceback
through numba's import. Nothing here imports more than the standard library.
"""
from __future__ import annotations

import importlib
import sys


def _run(name: str, module: str) -> int:
    try:
        main = importlib.import_module(module).main
    except KeyboardInterrupt:
        print(f'{name}: interrupted while starting', file=sys.stderr)
        return 0
    return main()


def driver() -> int:
    return _run('driver', 'imu_position.nodes.driver')


def calibrator() -> int:
    return _run('calibrator', 'imu_position.nodes.calibrator')


def estimator() -> int:
    return _run('estimator', 'imu_position.nodes.estimator')


def pipeline() -> int:
    return _run('pipeline', 'imu_position.nodes.pipeline')
