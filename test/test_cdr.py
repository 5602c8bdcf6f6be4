"""The estimator's outputs packed as CDR bytes (imu_position/estimator/cdr.py) are what rclpy
serialises for the same message, for every frame id length (the paddings differ) and for
non-ASCII frame ids: the same length, the same bytes but for alignment padding (which rclpy
leaves uninitialised and we write as zeros), and they read back as the message."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip('rclpy')

from builtin_interfaces.msg import Time  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import Imu  # noqa: E402

from imu_position.estimator.cdr import (IMU_DOUBLES, ODOMETRY_DOUBLES,  # noqa: E402
                                        POSE_STAMPED_DOUBLES, StampedDoubles)

FRAME_IDS = ['', 'm', 'map', 'odom', 'imu_link', 'a' * 7, 'b' * 8, 'c' * 9, 'föld_ñ']
STAMP = (1_704_067_200, 999_999_999)


def _values(count: int, seed: int) -> list:
    """Distinct values, so that a field out of place changes the bytes."""
    return np.random.default_rng(seed).normal(size=count).tolist()


def assert_same_message(packed: bytes, msg) -> None:
    expected = serialize_message(msg)
    assert len(packed) == len(expected)
    assert deserialize_message(packed, type(msg)) == msg
    differing = [i for i, (a, b) in enumerate(zip(packed, expected)) if a != b]
    # only padding may differ: zeros here, at most 3 after a string and 7 before the doubles
    assert all(packed[i] == 0 for i in differing)
    assert len(differing) <= 7 + 3 * 2


def _stamp():
    return Time(sec=STAMP[0], nanosec=STAMP[1])


@pytest.mark.parametrize('frame_id', FRAME_IDS)
def test_pose_stamped_bytes_equal_rclpy_serialisation(frame_id):
    v = _values(POSE_STAMPED_DOUBLES, 1)
    msg = PoseStamped()
    msg.header.stamp = _stamp()
    msg.header.frame_id = frame_id
    p, o = msg.pose.position, msg.pose.orientation
    p.x, p.y, p.z, o.x, o.y, o.z, o.w = v
    packed = StampedDoubles(POSE_STAMPED_DOUBLES).pack(*STAMP, (frame_id,), v)
    assert_same_message(packed, msg)


@pytest.mark.parametrize('frame_id', FRAME_IDS)
def test_imu_bytes_equal_rclpy_serialisation(frame_id):
    v = _values(IMU_DOUBLES, 2)
    msg = Imu()
    msg.header.stamp = _stamp()
    msg.header.frame_id = frame_id
    o = msg.orientation
    o.x, o.y, o.z, o.w = v[0:4]
    msg.orientation_covariance[:] = v[4:13]
    w = msg.angular_velocity
    w.x, w.y, w.z = v[13:16]
    msg.angular_velocity_covariance[:] = v[16:25]
    a = msg.linear_acceleration
    a.x, a.y, a.z = v[25:28]
    msg.linear_acceleration_covariance[:] = v[28:37]
    packed = StampedDoubles(IMU_DOUBLES).pack(*STAMP, (frame_id,), v)
    assert_same_message(packed, msg)


@pytest.mark.parametrize('frame_id, child', [(f, c) for f in FRAME_IDS[:6]
                                             for c in ('', 'x', 'imu_link', 'abcdefg', 'ü')])
def test_odometry_bytes_equal_rclpy_serialisation(frame_id, child):
    v = _values(ODOMETRY_DOUBLES, 3)
    msg = Odometry()
    msg.header.stamp = _stamp()
    msg.header.frame_id = frame_id
    msg.child_frame_id = child
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    p.x, p.y, p.z, o.x, o.y, o.z, o.w = v[0:7]
    msg.pose.covariance[:] = v[7:43]
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    lin.x, lin.y, lin.z, ang.x, ang.y, ang.z = v[43:49]
    msg.twist.covariance[:] = v[49:85]
    packed = StampedDoubles(ODOMETRY_DOUBLES, extra_strings=1).pack(*STAMP, (frame_id, child), v)
    assert_same_message(packed, msg)
    back = deserialize_message(packed, Odometry)
    assert back.child_frame_id == child
    assert back.twist.covariance[-1] == v[-1]


def test_layouts_are_cached_per_frame_id_and_bounded():
    pose = StampedDoubles(POSE_STAMPED_DOUBLES)
    v = _values(POSE_STAMPED_DOUBLES, 4)
    first = pose.pack(*STAMP, ('map',), v)
    for i in range(40):                       # more frame ids than are kept
        pose.pack(*STAMP, (f'frame_{i}',), v)
    assert len(pose._layouts) <= 16
    assert pose.pack(*STAMP, ('map',), v) == first


def test_wrong_counts_are_refused():
    pose = StampedDoubles(POSE_STAMPED_DOUBLES)
    with pytest.raises(ValueError, match='7 float64'):
        pose.pack(*STAMP, ('map',), [0.0] * 6)
    with pytest.raises(ValueError, match='1 strings'):
        pose.pack(*STAMP, ('map', 'odom'), [0.0] * 7)
