#!/usr/bin/env python3
"""Regenerate the sample data under bags/ (see bags/README.md). Deterministic: the same
code and seed give the same files.

    .venv/bin/python scripts/make_sample_bags.py [--out bags]

Makes
  bags/paper_bench_source/  the simulated paper bench: paper_bench.BIN (x-IMU log through the
                            protocol encoder), paper_bench_truth.csv, paper_bench_truth_steps.csv,
                            paper_bench_meta.json (what the demo's driver replays)
  bags/paper_bench/         rosbag2 (MCAP) of that .BIN with the truth on /ground_truth/pose
  bags/ximu_straight_line/  rosbag2 (MCAP) of the real x-IMU log test/data/ximu/straightLine.BIN
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BENCH_SEED = 1
BENCH_RATE_HZ = 256.0      # the real x-IMU log's rate; keeps the bag small
SIZE_LIMIT = 5 * 1024 * 1024


def tree_size(path: str) -> int:
    if os.path.isfile(path):
        return os.path.getsize(path)
    return sum(os.path.getsize(os.path.join(d, f)) for d, _, files in os.walk(path) for f in files)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', default=os.path.join(REPO, 'bags'), help='output directory')
    args = parser.parse_args(argv)

    from imu_position.bag.conversions import read_truth_csv, write_log_bag
    from imu_position.io.logs import load_log
    from imu_position.simulation.simulate import simulate
    from imu_position.simulation.writers import write_simulation

    os.makedirs(args.out, exist_ok=True)
    made = []

    source_dir = os.path.join(args.out, 'paper_bench_source')
    shutil.rmtree(source_dir, ignore_errors=True)
    result = simulate('paper_bench', seed=BENCH_SEED, rate_hz=BENCH_RATE_HZ)
    paths = write_simulation(result, source_dir, base='paper_bench')
    # Only the .BIN, the truth (with its steps) and the meta are shipped; the x-io CSV
    # exports can be made again from the .BIN with `imu-position decode`.
    keep = {os.path.abspath(paths[k]) for k in ('bin', 'truth', 'steps', 'meta')}
    for name in os.listdir(source_dir):
        if os.path.abspath(os.path.join(source_dir, name)) not in keep:
            os.remove(os.path.join(source_dir, name))
    made.append(source_dir)

    # The bag holds what the .BIN holds (decoded, so packet quantisation is the same).
    bench_bag = os.path.join(args.out, 'paper_bench')
    shutil.rmtree(bench_bag, ignore_errors=True)
    log = load_log(paths['bin'])
    write_log_bag(log, bench_bag, truth=read_truth_csv(paths['truth']))
    made.append(bench_bag)

    real_bag = os.path.join(args.out, 'ximu_straight_line')
    shutil.rmtree(real_bag, ignore_errors=True)
    write_log_bag(load_log(os.path.join(REPO, 'test', 'data', 'ximu', 'straightLine.BIN')),
                  real_bag)
    made.append(real_bag)

    status = 0
    for path in made:
        size = tree_size(path)
        print(f'{os.path.relpath(path, REPO)}: {size / 1e6:.2f} MB')
        if size > SIZE_LIMIT:
            print(f'  larger than {SIZE_LIMIT / 1e6:.0f} MB', file=sys.stderr)
            status = 1
    return status


if __name__ == '__main__':
    sys.exit(main())
