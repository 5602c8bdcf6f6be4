"""`imu-position to-bag LOG -o BAG`: convert a log (.BIN, x-io CSV, bag) into a rosbag2 MCAP bag.

Topics: /imu/data_raw (sensor_msgs/Imu), /imu/mag (sensor_msgs/MagneticField, new readings
only), /imu/device_orientation (geometry_msgs/QuaternionStamped, when the log has the
device's quaternion) and, with --truth, /ground_truth/pose (geometry_msgs/PoseStamped).
"""
from __future__ import annotations

from imu_position.cli.ximu3_options import add_ximu3_arguments, ximu3_log_options
from imu_position.errors import InputError


def add_arguments(parser) -> None:
    parser.add_argument('log', metavar='LOG', help='.BIN, *_CalInertialAndMag.csv or a bag')
    parser.add_argument('-o', '--output', required=True, metavar='BAG',
                        help='output bag: a directory (rosbag2 with metadata.yaml) '
                             'or a path ending in .mcap (a single MCAP file)')
    parser.add_argument('--sample-rate', type=float, default=None, metavar='HZ',
                        help='sample rate when the log cannot tell (CSV default 256 Hz)')
    parser.add_argument('--truth', metavar='TRUTH.csv', default=None,
                        help='truth CSV (t,x,y,z,qw,qx,qy,qz,...) written as /ground_truth/pose')
    parser.add_argument('--start-time', type=float, default=None, metavar='S',
                        help='stamp of the first sample, seconds since the epoch '
                             '(default 2024-01-01T00:00:00Z, for reproducible bags)')
    parser.add_argument('--frame-id', default='imu_link', help='sensor frame (default imu_link)')
    parser.add_argument('--force', action='store_true', help='overwrite an existing output')
    add_ximu3_arguments(parser)


def run(args) -> int:
    from imu_position.bag.conversions import DEFAULT_START_NS, read_truth_csv, write_log_bag
    from imu_position.io.logs import load_log

    if args.sample_rate is not None and not args.sample_rate > 0:
        raise InputError('--sample-rate must be positive')
    if args.start_time is not None and not args.start_time > 0:
        raise InputError('--start-time must be positive (a zero stamp means "no stamp")')
    log = load_log(args.log, sample_rate=args.sample_rate, **ximu3_log_options(args))
    if len(log) == 0:
        raise InputError(f'{args.log}: no inertial samples')
    truth = read_truth_csv(args.truth) if args.truth else None
    start_ns = DEFAULT_START_NS if args.start_time is None else int(round(args.start_time * 1e9))
    counts = write_log_bag(log, args.output, truth=truth, start_ns=start_ns,
                           overwrite=args.force, frame_id=args.frame_id)
    summary = ', '.join(f'{topic} {n}' for topic, n in counts.items())
    print(f'wrote {args.output}: {summary}')
    return 0
