"""How long the estimator takes to start: from the process start to its "estimating in world
frame" line (its subscriptions exist from then on), with a warm kernel cache.

    python benchmarks/bench_start.py --runs 7 [--executable estimator]

Prints each run's seconds and the median, and the first run's log lines with their times
(engine, kernel loaded from its cache or compiled, ready). Stops each run with SIGINT.
"""
from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import time

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(141 + os.getpid() % 9))


def one_start(executable: str) -> tuple[float, list]:
    t0 = time.monotonic()
    proc = subprocess.Popen([executable], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    lines = []
    try:
        for line in proc.stdout:
            lines.append((time.monotonic() - t0, line.rstrip()))
            if 'estimating in world frame' in line:
                break
        ready = time.monotonic() - t0
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
    return ready, lines


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--runs', type=int, default=7)
    parser.add_argument('--executable', default='estimator')
    args = parser.parse_args(argv)
    exe = os.path.join(os.path.dirname(sys.executable), args.executable)
    times = []
    for i in range(args.runs):
        ready, lines = one_start(exe)
        times.append(ready)
        if i == 0:
            for t, line in lines:
                print(f'{t:6.2f} s  {line[:140]}')
    print('ready after ' + ' '.join(f'{t:.2f}' for t in times)
          + f' s; median {statistics.median(times):.2f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
