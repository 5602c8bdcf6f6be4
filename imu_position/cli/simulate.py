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
    g = parser.add_argument_group('custom_linear / waypoints scenarios')
    g.add_argument('--step', type=float, default=0.10, metavar='M', help='step length (m)')
    g.add_argument('--forward-steps', type=int, default=4, metavar='N')
    g.add_argument('--cycles', type=int, default=2, metavar='N')
    g.add_argument('--speed', type=float, default=0.10, metavar='V', help='cruise speed (m/s)')
    g.add_argument('--accel', type=float, default=1.0, metavar='A',
                   help='peak acceleration of the pulses (m/s^2)')
    g.add_argument('--direction', type=float, default=90.0, metavar='DEG',
                   help='rail heading from world +x (90 = +y, the sensor Y axis)')
    g.add_argument('--mount', default='2.5,-1.5', metavar='ROLL,PITCH',
                   help='sensor mounting tilt in degrees (yaw is 0 by convention)')
    g.add_argument('--pause', type=float, default=0.5, metavar='S', help='rest between moves (s)')
    g.add_argument('--rest', type=float, default=1.5, metavar='S', help='rest at both ends (s)')
    g.add_argument('--waypoints', metavar='"x,y,z;..."', help='world-frame points (m)')


BUILT = {'custom_linear': "the paper's pattern with --step/--speed/--accel/--mount/... values",
         'waypoints': 'straight moves between the --waypoints points, resting in between'}


def _floats(text: str, n: int, what: str):
    try:
        vals = [float(v) for v in text.split(',')]
    except ValueError:
        vals = []
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise InputError(f'{what} needs {n} comma-separated numbers, got {text!r}')
    return vals


def _positive(value: float, name: str, allow_zero: bool = False) -> None:
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise InputError(f'{name} must be {"non-negative" if allow_zero else "positive"}, got {value:g}')


def build_scenario(args, rate: float):
    """A Trajectory for custom_linear / waypoints from the options."""
    from imu_position.simulation.scenarios import linear_bench
    from imu_position.simulation.trajectory import from_waypoints
    roll, pitch = _floats(args.mount, 2, '--mount')
    for name in ('speed', 'accel'):
        _positive(getattr(args, name), '--' + name)
    for name in ('pause', 'rest'):
        _positive(getattr(args, name), '--' + name, allow_zero=True)
    if args.scenario == 'custom_linear':
        _positive(args.step, '--step')
        if args.forward_steps < 1 or args.cycles < 1:
            raise InputError('--forward-steps and --cycles must be at least 1')
        if args.forward_steps * args.cycles > 10000:
            raise InputError('too many moves (forward-steps x cycles > 10000)')
        return linear_bench(rate, step_m=args.step, forward_steps=args.forward_steps,
                            cycles=args.cycles, speed=args.speed, accels=(args.accel,),
                            direction_deg=args.direction, mount_rpy_deg=(roll, pitch, 0.0),
                            initial_rest=args.rest, pause=args.pause, final_rest=args.rest,
                            name='custom_linear')
    if not args.waypoints:
        raise InputError('waypoints needs --waypoints "x,y,z;x,y,z;..."')
    points = [_floats(p, 3, 'each waypoint') for p in args.waypoints.split(';') if p.strip()]
    if len(points) < 2:
        raise InputError('--waypoints needs at least two points')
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
    if not (math.isfinite(rate) and rate >= 1 and abs(rate - round(rate)) < 1e-9):
        raise InputError(f'--rate must be a whole number of Hz >= 1 (the .BIN carries 1 Hz '
                         f'date/time packets), got {rate:g}')
    if rate > 4096:
        raise InputError(f'--rate {rate:g} Hz is beyond any x-IMU rate (max 512 Hz)')
    from imu_position.simulation.simulate import simulate
    from imu_position.simulation.writers import write_simulation
    rate = float(round(rate))
    scenario = build_scenario(args, rate) if args.scenario in BUILT else args.scenario
    result = simulate(scenario, seed=args.seed, rate_hz=rate, noise_free=args.noise_free)
    paths = write_simulation(result, args.output, base=args.name)
    m = result.meta
    print(f'{args.scenario}: {m["samples"]} samples at {m["rate_hz"]:g} Hz, {m["duration_s"]:.2f} s, '
          f'{len(result.truth.steps)} steps, seed {args.seed}'
          + (' (noise-free)' if args.noise_free else ''))
    for kind, path in paths.items():
        print(f'  {kind:<5} {path}')
    return 0
