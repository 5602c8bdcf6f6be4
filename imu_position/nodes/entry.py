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
    code = main()
    _bound_the_exit()
    return code


EXIT_TIMEOUT = 10.0     # s: the interpreter's own exit after main() (well under 1 s)


def _bound_the_exit() -> None:
    """Whatever the interpreter still tears down after main() (module globals, a handle the
    garbage collector frees last) cannot hang the process: after EXIT_TIMEOUT s faulthandler's
    thread, which needs no GIL, dumps every thread's stack to stderr and exits 1. Armed only
    here, in a console script about to exit: run_node's own teardown has its bound too."""
    import faulthandler
    faulthandler.dump_traceback_later(EXIT_TIMEOUT, exit=True, file=2)


def driver() -> int:
    return _run('driver', 'imu_position.nodes.driver')


def calibrator() -> int:
    return _run('calibrator', 'imu_position.nodes.calibrator')


def estimator() -> int:
    return _run('estimator', 'imu_position.nodes.estimator')


def pipeline() -> int:
    return _run('pipeline', 'imu_position.nodes.pipeline')
