"""ImuLog (and bench truth) -> ROS messages as rosbags objects, and whole-log bag writing.

The messages follow REP 145 and what the driver node publishes: imu/data_raw
(sensor_msgs/Imu without orientation: orientation_covariance[0] = -1), imu/mag
(sensor_msgs/MagneticField in tesla, only new readings), imu/device_orientation
(geometry_msgs/QuaternionStamped, the x-IMU's on-board AHRS), stamps from the
sample clock: start_time + t.
"""
from __future__ import annotations

from typing import Iterator, Optional, Tuple

import numpy as np

from imu_position.bag.writer import BagWriter, jazzy_typestore
from imu_position.data import ImuLog

IMU_TOPIC = '/imu/data_raw'
MAG_TOPIC = '/imu/mag'
ORIENTATION_TOPIC = '/imu/device_orientation'
TRUTH_TOPIC = '/ground_truth/pose'
IMU_TYPE = 'sensor_msgs/msg/Imu'
MAG_TYPE = 'sensor_msgs/msg/MagneticField'
QUATERNION_TYPE = 'geometry_msgs/msg/QuaternionStamped'
POSE_TYPE = 'geometry_msgs/msg/PoseStamped'

# A fixed, non-zero start (2024-01-01T00:00:00Z) keeps bags reproducible; a zero stamp
# would read as "no stamp" to consumers.
DEFAULT_START_NS = 1_704_067_200 * 1_000_000_000


def _types():
    return jazzy_typestore().types


def _header(t_ns: int, frame_id: str):
    T = _types()
    return T['std_msgs/msg/Header'](
        stamp=T['builtin_interfaces/msg/Time'](sec=int(t_ns // 1_000_000_000),
                                               nanosec=int(t_ns % 1_000_000_000)),
        frame_id=frame_id)


def _vec(v):
    return _types()['geometry_msgs/msg/Vector3'](x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _quat(q):
    return _types()['geometry_msgs/msg/Quaternion'](w=float(q[0]), x=float(q[1]),
                                                    y=float(q[2]), z=float(q[3]))


def _diag(stddev: Optional[float]) -> np.ndarray:
    # REP 145: all zeros = covariance unknown.
    cov = np.zeros(9)
    if stddev:
        cov[[0, 4, 8]] = stddev ** 2
    return cov


def sample_stamps_ns(log: ImuLog, start_ns: int = DEFAULT_START_NS) -> np.ndarray:
    return start_ns + np.round(np.asarray(log.t, dtype=float) * 1e9).astype(np.int64)


def imu_message(t_ns: int, gyro, accel, frame_id: str = 'imu_link',
                gyro_stddev: Optional[float] = None, accel_stddev: Optional[float] = None):
    T = _types()
    no_orientation = np.zeros(9)
    no_orientation[0] = -1.0
    return T[IMU_TYPE](header=_header(t_ns, frame_id), orientation=_quat((1.0, 0.0, 0.0, 0.0)),
                       orientation_covariance=no_orientation,
                       angular_velocity=_vec(gyro), angular_velocity_covariance=_diag(gyro_stddev),
                       linear_acceleration=_vec(accel),
                       linear_acceleration_covariance=_diag(accel_stddev))


def mag_message(t_ns: int, field, frame_id: str = 'imu_link', stddev: Optional[float] = None):
    return _types()[MAG_TYPE](header=_header(t_ns, frame_id), magnetic_field=_vec(field),
                              magnetic_field_covariance=_diag(stddev))


def quaternion_message(t_ns: int, q, frame_id: str = 'odom'):
    return _types()[QUATERNION_TYPE](header=_header(t_ns, frame_id), quaternion=_quat(q))


def pose_message(t_ns: int, position, q, frame_id: str = 'odom'):
    T = _types()
    pose = T['geometry_msgs/msg/Pose'](
        position=T['geometry_msgs/msg/Point'](x=float(position[0]), y=float(position[1]),
                                              z=float(position[2])),
        orientation=_quat(q))
    return T[POSE_TYPE](header=_header(t_ns, frame_id), pose=pose)


def log_messages(log: ImuLog, start_ns: int = DEFAULT_START_NS, frame_id: str = 'imu_link',
                 world_frame_id: str = 'odom', gyro_stddev: Optional[float] = None,
                 accel_stddev: Optional[float] = None, mag_stddev: Optional[float] = None
                 ) -> Iterator[Tuple[str, int, str, object]]:
    """Yield (topic, t_ns, msgtype, message) for a log, in time order.

    Magnetometer messages only where a new reading arrived (non-NaN rows); device
    orientation only where it changed (the x-IMU sends quaternions at their own rate).
    """
    stamps = sample_stamps_ns(log, start_ns)
    last_q = None
    for i, t_ns in enumerate(stamps):
        t_ns = int(t_ns)
        yield IMU_TOPIC, t_ns, IMU_TYPE, imu_message(t_ns, log.gyro[i], log.accel[i], frame_id,
                                                     gyro_stddev, accel_stddev)
        m = log.mag[i]
        if not np.isnan(m).any():
            yield MAG_TOPIC, t_ns, MAG_TYPE, mag_message(t_ns, m, frame_id, mag_stddev)
        if log.orientation is not None:
            q = log.orientation[i]
            if not np.isnan(q).any() and (last_q is None or not np.array_equal(q, last_q)):
                last_q = q
                yield ORIENTATION_TOPIC, t_ns, QUATERNION_TYPE, quaternion_message(
                    t_ns, q, world_frame_id)


def truth_messages(t, position, orientation, start_ns: int = DEFAULT_START_NS,
                   world_frame_id: str = 'odom') -> Iterator[Tuple[str, int, str, object]]:
    stamps = start_ns + np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64)
    for i, t_ns in enumerate(stamps):
        yield TRUTH_TOPIC, int(t_ns), POSE_TYPE, pose_message(int(t_ns), position[i],
                                                             orientation[i], world_frame_id)


def read_truth_csv(path) -> dict:
    """Read a truth/output CSV (header t,x,y,z,qw,qx,qy,qz,vx,vy,vz,stationary) into arrays."""
    from imu_position.errors import InputError
    from imu_position.io.files import check_input_file
    check_input_file(path)
    try:
        data = np.genfromtxt(path, delimiter=',', names=True, dtype=float)
    except OSError as exc:
        raise InputError(f'cannot read truth CSV {path}: {exc}') from None
    except ValueError as exc:
        raise InputError(f'{path}: malformed truth CSV: {exc}') from None
    names = data.dtype.names or ()
    need = ('t', 'x', 'y', 'z', 'qw', 'qx', 'qy', 'qz')
    missing = [n for n in need if n not in names]
    if missing:
        raise InputError(f'{path}: truth CSV lacks columns {", ".join(missing)}')
    data = np.atleast_1d(data)
    if any(np.isnan(data[n]).any() for n in need):
        raise InputError(f'{path}: truth CSV has non-numeric or empty cells')
    if not all(np.isfinite(data[n]).all() for n in need):
        raise InputError(f'{path}: truth CSV has an infinite value')
    out = {n: np.asarray(data[n], dtype=float) for n in names}
    out['position'] = np.column_stack([out['x'], out['y'], out['z']])
    out['orientation'] = np.column_stack([out['qw'], out['qx'], out['qy'], out['qz']])
    return out


def write_log_bag(log: ImuLog, path, truth: Optional[dict] = None,
                  start_ns: int = DEFAULT_START_NS, overwrite: bool = False,
                  frame_id: str = 'imu_link', world_frame_id: str = 'odom',
                  **stddevs) -> dict:
    """Write a log (and optionally the truth as PoseStamped) into an MCAP bag.

    truth: dict with 't', 'position' (N,3), 'orientation' (N,4), e.g. read_truth_csv().
    Returns the message count per topic.
    """
    import heapq
    streams = [log_messages(log, start_ns, frame_id, world_frame_id, **stddevs)]
    if truth is not None:
        streams.append(truth_messages(truth['t'], truth['position'], truth['orientation'],
                                      start_ns, world_frame_id))
    with BagWriter(path, overwrite=overwrite) as bag:
        # Topics in a fixed order, so bags are reproducible.
        for topic, msgtype in ((IMU_TOPIC, IMU_TYPE), (MAG_TOPIC, MAG_TYPE)):
            bag.add_topic(topic, msgtype)
        if log.orientation is not None and not np.isnan(log.orientation).all():
            bag.add_topic(ORIENTATION_TOPIC, QUATERNION_TYPE)
        if truth is not None:
            bag.add_topic(TRUTH_TOPIC, POSE_TYPE)
        for topic, t_ns, msgtype, msg in heapq.merge(*streams, key=lambda item: item[1]):
            bag.write(topic, t_ns, msg, msgtype)
        return dict(bag.counts)
