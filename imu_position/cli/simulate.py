"""`imu-position simulate SCENARIO -o DIR [--seed N] [--rate HZ] [--list]`

SCENARIO is a named scenario (--list), or one built from options:
  custom_linear  --step M --forward-steps N --cycles N --speed V --accel A --direction DEG
                 --mount ROLL,PITCH --pause S --rest S   (the paper's pattern, other values)
  waypoints      --waypoints "x,y,z;x,y,z;..." --speed V --accel A --mount ROLL,PITCH
                 --pause S --rest S   (straight moves between world-frame points, m, taken
                 relative to the first point so that the truth starts at 0)

Writes <DIR>/<SCENARIO>_seed<N>.BIN (x-IMU log through the protocol encoder), the x-io CSV
exports of it (_CalInertialAndMag.csv, _DateTime.csv), the truth CSV
(t,x,y,z,qw,qx,qy,qz,vx,vy,vz,stationary), the steps CSV for scoring, and a meta JSON.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

from imu_position.cli.options import bounded
from imu_position.errors import InputError

SEED = bounded(0, 2 ** 32 - 1, integer=True, why='a seed of the sensor errors')
RATE = bounded(1, 4096, 'Hz', 'a whole number of Hz: the .BIN carries 1 Hz date/time packets; '
               'an x-IMU logs at up to 512 Hz')
COUNT = bounded(1, 10_000, integer=True, why='a count of moves')
STEP = bounded(0.0, 100.0, 'm', 'a step along a bench rail', lo_open=True)
SPEED = bounded(0.0, 10.0, 'm/s', 'a cruise speed of a bench or a walk', lo_open=True)
ACCEL = bounded(0.0, 100.0, 'm/s^2', 'the x-IMU measures up to 8 g (78 m/s^2)', lo_open=True)
DIRECTION = bounded(-360.0, 360.0, 'deg', 'a heading')
SECONDS = bounded(0.0, 3600.0, 's', 'a rest or pause of up to an hour')
MAX_MOUNT_DEG = 180.0
MAX_WAYPOINTS = 10_000


def add_arguments(parser) -> None:
    parser.add_argument('scenario', nargs='?', help='scenario name (see --list)')
    parser.add_argument('-o', '--output', metavar='DIR',
                        help='output directory (created if missing, but not its parents)')
    parser.add_argument('--seed', type=SEED, default=0, help='seed of the sensor errors (default 0)')
    parser.add_argument('--rate', type=RATE, default=512.0, metavar='HZ',
                        help='inertial sample rate, an integer number of Hz, 1-4096 (default 512)')
    parser.add_argument('--noise-free', action='store_true',
                        help='ideal sensor: no noise, bias, scale, quantisation or iron')
    parser.add_argument('--name', metavar='BASE', help='file base name (default SCENARIO_seedN)')
    parser.add_argument('--list', action='store_true', help='list the scenarios and exit')
    parser.add_argument('--force', action='store_true',
                        help='replace an existing .BIN or CSV export of the same name in DIR')
    g = parser.add_argument_group('custom_linear / waypoints scenarios (the whole simulation is '
                                  'bounded to one day and 10 million samples)')
    g.add_argument('--step', type=STEP, default=0.10, metavar='M', help='step length (m)')
    g.add_argument('--forward-steps', type=COUNT, default=4, metavar='N')
    g.add_argument('--cycles', type=COUNT, default=2, metavar='N')
    g.add_argument('--speed', type=SPEED, default=0.10, metavar='V', help='cruise speed (m/s)')
    g.add_argument('--accel', type=ACCEL, default=1.0, metavar='A',
                   help='peak acceleration of the pulses (m/s^2)')
    g.add_argument('--direction', type=DIRECTION, default=90.0, metavar='DEG',
                   help='rail heading from world +x (90 = +y, the sensor Y axis)')
    g.add_argument('--mount', default='2.5,-1.5', metavar='ROLL,PITCH',
                   help='sensor mounting tilt in degrees, each within +-180 (yaw is 0 by '
                        'convention)')
    g.add_argument('--pause', type=SECONDS, default=0.5, metavar='S', help='rest between moves (s)')
    g.add_argument('--rest', type=SECONDS, default=1.5, metavar='S', help='rest at both ends (s)')
    g.add_argument('--waypoints', metavar='"x,y,z;..."', help='world-frame points (m)')


BUILT = {'custom_linear': "the paper's pattern with --step/--speed/--accel/--mount/... values",
         'waypoints': 'straight moves between the --waypoints points, resting in between'}


def _floats(text: str, n: int, what: str, bound: float):
    try:
        vals = [float(v) for v in text.split(',')]
    except ValueError:
        vals = []
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise InputError(f'{what} needs {n} comma-separated numbers, got {_short(text)}')
    if any(abs(v) > bound for v in vals):
        raise InputError(f'{what} {_short(text)}: each number must be within +-{bound:g}')
    return vals


def _short(text: str, limit: int = 60) -> str:
    return repr(text if len(text) <= limit else text[:limit] + '...')


def _check_name(name: str) -> None:
    """--name is a file base name: never a path that leads out of the output directory."""
    if (not name or name in ('.', '..') or '/' in name or '\\' in name or '\0' in name
            or name.strip() != name or len(name) > 200):
        raise InputError(f'--name {_short(name)}: must be a plain file name (no folder, at '
                         'most 200 characters)')


def build_scenario(args, rate: float):
    """A Trajectory for custom_linear / waypoints from the options."""
    from imu_position.simulation.scenarios import linear_bench
    from imu_position.simulation.trajectory import from_waypoints
    roll, pitch = _floats(args.mount, 2, '--mount', MAX_MOUNT_DEG)
    if args.scenario == 'custom_linear':
        if args.forward_steps * args.cycles > 10000:
            raise InputError('too many moves (forward-steps x cycles > 10000)')
        return linear_bench(rate, step_m=args.step, forward_steps=args.forward_steps,
                            cycles=args.cycles, speed=args.speed, accels=(args.accel,),
                            direction_deg=args.direction, mount_rpy_deg=(roll, pitch, 0.0),
                            initial_rest=args.rest, pause=args.pause, final_rest=args.rest,
                            name='custom_linear')
    if not args.waypoints:
        raise InputError('waypoints needs --waypoints "x,y,z;x,y,z;..."')
    texts = [p for p in args.waypoints.split(';') if p.strip()]
    if len(texts) > MAX_WAYPOINTS:
        raise InputError(f'--waypoints: {len(texts)} points, at most {MAX_WAYPOINTS}')
    points = [_floats(p, 3, 'each waypoint', math.inf) for p in texts]
    if len(points) < 2:
        raise InputError('--waypoints needs at least two points')
    # Bound the duration from the path length first, in plain floats (numpy would warn
    # on overflow): the moves alone take length / speed.
    from imu_position.simulation.trajectory import MAX_DURATION_S
    length = math.fsum(math.dist(a, b) for a, b in zip(points, points[1:]))
    if not length / args.speed <= MAX_DURATION_S:
        raise InputError(f'--waypoints: the path is {length:.4g} m long, {length / args.speed:.4g} s '
                         f'at --speed {args.speed:g} m/s: longer than the bound of the simulator, '
                         f'one day ({MAX_DURATION_S:g} s)')
    # Truth positions start at 0 (the output convention): the path is relative to its first point.
    points = [[c - c0 for c, c0 in zip(p, points[0])] for p in points]
    return from_waypoints(points, rate, speed=args.speed, accel=args.accel, pause=args.pause,
                          initial_rest=args.rest, final_rest=args.rest,
                          mount_rpy_deg=(roll, pitch, 0.0), name='waypoints')


def run(args) -> int:
    from imu_position.simulation.scenarios import SCENARIOS, describe
    if args.list:
        width = max(len(n) for n in list(SCENARIOS) + list(BUILT))
        for name in SCENARIOS:
            print(f'{name:<{width}}  {describe(name)}')
        for name, text in BUILT.items():
            print(f'{name:<{width}}  {text}')
        return 0
    if not args.scenario:
        raise InputError('give a SCENARIO (or --list)')
    if args.scenario not in SCENARIOS and args.scenario not in BUILT:
        raise InputError(f'unknown scenario {args.scenario!r}; known: '
                         f'{", ".join(list(SCENARIOS) + list(BUILT))}')
    if not args.output:
        raise InputError('give an output directory with -o DIR')
    rate = args.rate
    if abs(rate - round(rate)) > 1e-9:
        raise InputError(f'--rate must be a whole number of Hz (the .BIN carries 1 Hz '
                         f'date/time packets), got {rate:g}')
    if args.name is not None:
        _check_name(args.name)
    from imu_position.io.outputs import check_output_dir, check_output_file
    from imu_position.simulation.simulate import simulate
    from imu_position.simulation.writers import simulation_paths, write_simulation
    check_output_dir(args.output, option='-o')
    base = args.name or f'{args.scenario}_seed{args.seed}'
    from imu_position.protocol.xio_csv import SUFFIX_ORDER, csv_path
    exports = [Path(csv_path(os.path.join(args.output, base), s)) for s in SUFFIX_ORDER]
    for path in list(simulation_paths(args.output, base).values()) + exports:
        if path.exists() or path.is_symlink():        # it is replaced: it must be replaceable
            check_output_file(str(path), option='-o', force=args.force)
    rate = float(round(rate))
    scenario = build_scenario(args, rate) if args.scenario in BUILT else args.scenario
    result = simulate(scenario, seed=args.seed, rate_hz=rate, noise_free=args.noise_free)
    paths = write_simulation(result, args.output, base=base)
    m = result.meta
    print(f'{args.scenario}: {m["samples"]} samples at {m["rate_hz"]:g} Hz, {m["duration_s"]:.2f} s, '
          f'{len(result.truth.steps)} steps, seed {args.seed}'
          + (' (noise-free)' if args.noise_free else ''))
    for kind, path in paths.items():
        print(f'  {kind:<5} {path}')
    return 0
