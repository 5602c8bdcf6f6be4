"""`imu-position simulate SCENARIO -o DIR [--seed N] [--rate HZ] [--list]`

Writes <DIR>/<SCENARIO>_seed<N>.BIN (x-IMU log through the protocol encoder), the x-io CSV
exports of it (_CalInertialAndMag.csv, _DateTime.csv), the truth CSV
(t,x,y,z,qw,qx,qy,qz,vx,vy,vz,stationary), the steps CSV for scoring, and a meta JSON.
"""
from __future__ import annotations

import math

from imu_position.errors import InputError


def add_arguments(parser) -> None:
    parser.add_argument('scenario', nargs='?', help='scenario name (see --list)')
    parser.add_argument('-o', '--output', metavar='DIR', help='output directory (created)')
    parser.add_argument('--seed', type=int, default=0, help='seed of the sensor errors (default 0)')
    parser.add_argument('--rate', type=float, default=512.0, metavar='HZ',
                        help='inertial sample rate, an integer number of Hz (default 512)')
    parser.add_argument('--noise-free', action='store_true',
                        help='ideal sensor: no noise, bias, scale, quantisation or iron')
    parser.add_argument('--name', metavar='BASE', help='file base name (default SCENARIO_seedN)')
    parser.add_argument('--list', action='store_true', help='list the scenarios and exit')


def run(args) -> int:
    from imu_position.simulation.scenarios import SCENARIOS, describe
    if args.list:
        width = max(len(n) for n in SCENARIOS)
        for name in SCENARIOS:
            print(f'{name:<{width}}  {describe(name)}')
        return 0
    if not args.scenario:
        raise InputError('give a SCENARIO (or --list)')
    if args.scenario not in SCENARIOS:
        raise InputError(f'unknown scenario {args.scenario!r}; known: {", ".join(SCENARIOS)}')
    if not args.output:
        raise InputError('give an output directory with -o DIR')
    rate = args.rate
    if not (math.isfinite(rate) and rate >= 1 and abs(rate - round(rate)) < 1e-9):
        raise InputError(f'--rate must be a whole number of Hz >= 1 (the .BIN carries 1 Hz '
                         f'date/time packets), got {rate:g}')
    if rate > 4096:
        raise InputError(f'--rate {rate:g} Hz is beyond any x-IMU rate (max 512 Hz)')
    from imu_position.simulation.simulate import simulate
    from imu_position.simulation.writers import write_simulation
    result = simulate(args.scenario, seed=args.seed, rate_hz=float(round(rate)),
                      noise_free=args.noise_free)
    paths = write_simulation(result, args.output, base=args.name)
    m = result.meta
    print(f'{args.scenario}: {m["samples"]} samples at {m["rate_hz"]:g} Hz, {m["duration_s"]:.2f} s, '
          f'{len(result.truth.steps)} steps, seed {args.seed}'
          + (' (noise-free)' if args.noise_free else ''))
    for kind, path in paths.items():
        print(f'  {kind:<5} {path}')
    return 0
