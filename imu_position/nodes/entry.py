"""The console scripts' entry points (setup.py): import a node's module, then run its main().

Importing the estimator's module loads numba and rclpy (about two seconds): a Ctrl-C (or
SIGTERM) in that time is noted and ends the start when the import is done: "interrupted while
starting" (one line, exit 0), never a traceback through numba's import. Nothing here imports more than the standard library.
"""
from __future__ import annotations

import importlib
import signal
import sys

_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _run(name: str, module: str) -> int:
    # While the module imports, a stop signal is only noted: raised there, a KeyboardInterrupt
    # can surface as another error (numba's class set-up wraps it in a RuntimeError).
    received = []
    previous = {sig: signal.signal(sig, lambda signum, _frame: received.append(signum))
                for sig in _STOP_SIGNALS}
    try:
        main = importlib.import_module(module).main
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if received:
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
