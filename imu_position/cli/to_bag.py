"""`imu-position to-bag LOG -o BAG`: convert a log (.BIN, x-io CSV, bag) into a rosbag2 MCAP bag.

Topics: /imu/data_raw (sensor_msgs/Imu), /imu/mag (sensor_msgs/MagneticField, new readings
only), /imu/device_orientation (geometry_msgs/QuaternionStamped, when the log has the
device's quaternion) and, with --truth, /ground_truth/pose (geometry_msgs/PoseStamped).
"""
from __future__ import annotations

from imu_position.cli.options import bounded, frame_id, sample_rate
from imu_position.cli.ximu3_options import add_ximu3_arguments, ximu3_log_options
from imu_position.errors import InputError

# builtin_interfaces/Time.sec is an int32: no stamp beyond 2038-01-19.
MAX_STAMP_S = 2 ** 31 - 1
START_TIME = bounded(0.0, MAX_STAMP_S, 's', 'seconds since the epoch; zero means "no stamp" '
                     'and a ROS stamp ends in 2038 (int32 seconds)', lo_open=True)


def add_arguments(parser) -> None:
    parser.add_argument('log', metavar='LOG', help='.BIN, *_CalInertialAndMag.csv or a bag')
    parser.add_argument('-o', '--output', required=True, metavar='BAG',
                        help='output bag: a directory (rosbag2 with metadata.yaml) '
                             'or a path ending in .mcap (a single MCAP file)')
    parser.add_argument('--sample-rate', type=sample_rate, default=None, metavar='HZ',
                        help='sample rate when the log cannot tell, 1-10000 (CSV default '
                             '256 Hz); a .BIN or bag states its own, and a different value is '
                             'refused')
    parser.add_argument('--truth', metavar='TRUTH.csv', default=None,
                        help='truth CSV (t,x,y,z,qw,qx,qy,qz,...) written as /ground_truth/pose')
    parser.add_argument('--start-time', type=START_TIME, default=None, metavar='S',
                        help='stamp of the first sample, seconds since the epoch '
                             '(default 2024-01-01T00:00:00Z, for reproducible bags)')
    parser.add_argument('--frame-id', type=frame_id, default='imu_link',
                        help='sensor frame, a ROS name (default imu_link)')
    parser.add_argument('--force', action='store_true', help='overwrite an existing output')
    add_ximu3_arguments(parser)


def run(args) -> int:
    from imu_position.bag.conversions import DEFAULT_START_NS, read_truth_csv, write_log_bag
    from imu_position.cli.options import check_sample_rate_applies, log_input_files
    from imu_position.io.logs import load_log
    from imu_position.io.outputs import check_bag_output

    inputs = log_input_files(args.log) + ([args.truth] if args.truth else [])
    check_bag_output(args.output, inputs, args.force)
    log = load_log(args.log, sample_rate=args.sample_rate, **ximu3_log_options(args))
    check_sample_rate_applies(args.sample_rate, log)
    if len(log) == 0:
        raise InputError(f'{args.log}: no inertial samples')
    truth = read_truth_csv(args.truth) if args.truth else None
    start_ns = DEFAULT_START_NS if args.start_time is None else int(round(args.start_time * 1e9))
    last_s = start_ns * 1e-9 + max(float(log.t[-1]),
                                   float(truth['t'].max()) if truth is not None else 0.0)
    first_s = start_ns * 1e-9 + (float(truth['t'].min()) if truth is not None else 0.0)
    if last_s > MAX_STAMP_S or first_s <= 0:
        raise InputError(f'the stamps would run from {first_s:.0f} s to {last_s:.0f} s: a ROS '
                         f'stamp lies in (0, {MAX_STAMP_S}] s (int32 seconds); choose another '
                         '--start-time')
    counts = write_log_bag(log, args.output, truth=truth, start_ns=start_ns,
                           overwrite=args.force, frame_id=args.frame_id)
    summary = ', '.join(f'{topic} {n}' for topic, n in counts.items())
    print(f'wrote {args.output}: {summary}')
    return 0
