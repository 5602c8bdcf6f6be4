"""The `estimator` node with real rclpy: stationary tilt, a known move, reset, run-time
parameters, bad input, zero stamps, and sample-for-sample agreement with run_batch and
with `imu-position process`.

Samples are fed in small bursts (at most the sensor-data QoS depth) and the test waits
until the node has taken each burst, so best-effort delivery loses nothing and no test
depends on timing.
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from nav_msgs.msg import Odometry, Path  # noqa: E402
from rcl_interfaces.srv import SetParameters, SetParametersAtomically  # noqa: E402
from sensor_msgs.msg import Imu, MagneticField  # noqa: E402
from std_msgs.msg import Bool  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

import ros_helpers  # noqa: E402
from ros_helpers import wait_for, wait_for_match  # noqa: E402

from imu_position.data import ImuLog  # noqa: E402
from imu_position.estimator.health import UNLEARNT_BIAS_PREFIX  # noqa: E402
from imu_position.fusion.batch import run_batch  # noqa: E402
from imu_position.nodes.common import RELIABLE_SENSOR_QOS, LATCHED_QOS  # noqa: E402
from imu_position.estimator.outputs import rotate_into_sensor  # noqa: E402
from imu_position.estimator.stream import SampleClock  # noqa: E402
from imu_position.nodes.common import make_executor  # noqa: E402
from imu_position.nodes.estimator import EstimatorNode  # noqa: E402

G = 9.80665
RATE = 256.0
STAMP0_NS = 1_700_000_000 * 1_000_000_000   # a wall-clock-like first stamp
BURST = 4                                  # < sensor-data QoS depth (5)


# ----------------------------------------------------------------------------- truth
def quat_from_euler_zyx(roll, pitch, yaw):
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def quat_angle(p, q):
    """Angle (rad) of the rotation between two unit quaternions."""
    d = abs(float(np.dot(p, q)))
    return 2.0 * math.acos(min(1.0, d))


def stationary_log(seconds, roll=0.0, pitch=0.0, noise=0.0, seed=0, rate=RATE):
    """At rest at a tilt: specific force = R^T (0, 0, g)."""
    n = int(seconds * rate)
    q = quat_from_euler_zyx(roll, pitch, 0.0)
    f_sensor = np.array(rotate_into_sensor(q, (0.0, 0.0, G)))
    rng = np.random.default_rng(seed)
    accel = np.tile(f_sensor, (n, 1)) + rng.normal(0, noise, (n, 3))
    gyro = rng.normal(0, noise * 0.1, (n, 3))
    return ImuLog(np.arange(n) / rate, gyro, accel, np.full((n, 3), np.nan), rate), q


def linear_move_log(rest=2.0, speed=0.1, ramp=0.4, cruise=1.6, rest_after=2.5, noise=0.0,
                    seed=0, rate=RATE):
    """Level sensor moved along x like a linear unit: a half-sine acceleration pulse up to
    `speed`, a cruise, a mirrored stop pulse, then rest. Moves speed * (ramp + cruise) m."""
    t = np.arange(int((rest + 2 * ramp + cruise + rest_after) * rate)) / rate
    peak = speed * math.pi / (2 * ramp)          # half-sine area = speed
    ax = np.zeros_like(t)
    up = (t >= rest) & (t < rest + ramp)
    ax[up] = peak * np.sin(math.pi * (t[up] - rest) / ramp)
    t_stop = rest + ramp + cruise
    down = (t >= t_stop) & (t < t_stop + ramp)
    ax[down] = -peak * np.sin(math.pi * (t[down] - t_stop) / ramp)
    n = len(t)
    rng = np.random.default_rng(seed)
    accel = np.column_stack([ax, np.zeros(n), np.full(n, G)]) + rng.normal(0, noise, (n, 3))
    gyro = rng.normal(0, noise * 0.1, (n, 3))
    log = ImuLog(t, gyro, accel, np.full((n, 3), np.nan), rate)
    return log, speed * (ramp + cruise)


# ----------------------------------------------------------------------------- harness
def Spinner(context, *nodes, executor='events'):
    """ros_helpers.Spinner with an executor the node's console script offers (events by
    default, like the script): a MultiThreadedExecutor costs about a millisecond per
    callback here, which made feeding a few thousand samples take tens of seconds."""
    return ros_helpers.Spinner(context, *nodes, executor=make_executor(executor, context=context))

class Collector:
    """Every message of a topic, with a condition to wait on."""

    def __init__(self, node, msg_type, topic, qos=None):
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        self.messages = []
        self._cond = threading.Condition()
        self.sub = node.create_subscription(
            msg_type, topic, self._cb,
            qos or QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))

    def _cb(self, msg):
        with self._cond:
            self.messages.append(msg)
            self._cond.notify_all()

    def wait_count(self, n, timeout=20.0):
        with self._cond:
            return self._cond.wait_for(lambda: len(self.messages) >= n, timeout)

    def __len__(self):
        with self._cond:
            return len(self.messages)


def stamp_ns(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def imu_message(t_ns, gyro, accel, frame='imu_link', accel_var=0.0):
    msg = Imu()
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(t_ns), 1_000_000_000)
    msg.orientation_covariance[0] = -1.0
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = (float(v) for v in gyro)
    msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = (
        float(v) for v in accel)
    for i in (0, 4, 8):
        msg.linear_acceleration_covariance[i] = accel_var
        msg.angular_velocity_covariance[i] = 1e-6
    return msg


class Rig:
    """One estimator node plus a test node that feeds it and listens to everything."""

    def __init__(self, context, overrides=None, executor='events'):
        params = [Parameter(k, value=v) for k, v in (overrides or {}).items()]
        self.node = EstimatorNode(context=context, parameter_overrides=params)
        self.peer = rclpy.create_node('estimator_test_peer', context=context)
        self.imu_pub = self.peer.create_publisher(Imu, 'imu/data_raw', RELIABLE_SENSOR_QOS)
        self.mag_pub = self.peer.create_publisher(MagneticField, 'imu/mag', RELIABLE_SENSOR_QOS)
        self.pose = Collector(self.peer, PoseStamped, 'pose')
        self.odom = Collector(self.peer, Odometry, 'odom')
        self.imu_data = Collector(self.peer, Imu, 'imu/data')
        self.path = Collector(self.peer, Path, 'path', LATCHED_QOS)
        self.stationary = Collector(self.peer, Bool, 'stationary', LATCHED_QOS)
        self.diagnostics = Collector(self.peer, DiagnosticArray, '/diagnostics')
        self.spinner = Spinner(context, self.node, self.peer, executor=executor)
        self.sent = 0

    def __enter__(self):
        self.spinner.__enter__()
        assert wait_for_match(self.imu_pub, 1), 'estimator never subscribed to imu/data_raw'
        assert wait_for_match(self.pose.sub, 1), 'pose publisher never matched'
        assert wait_for_match(self.imu_data.sub, 1)
        assert wait_for_match(self.odom.sub, 1)
        return self

    def __exit__(self, *exc):
        self.spinner.__exit__(*exc)
        self.node.destroy_node()
        self.peer.destroy_node()

    def taken(self):
        return self.node.counters['imu_messages']

    def publish(self, msg):
        self.imu_pub.publish(msg)
        self.sent += 1
        if self.sent % BURST == 0:
            assert wait_for(lambda: self.taken() >= self.sent, timeout=10, interval=0.0005), \
                f'estimator took {self.taken()} of {self.sent} messages'

    def feed(self, log, stamp0_ns=STAMP0_NS, accel_var=0.0, zero_stamps=False):
        for i in range(len(log)):
            t_ns = 0 if zero_stamps else stamp0_ns + int(round(log.t[i] * 1e9))
            if not np.isnan(log.mag[i]).any():
                m = MagneticField()
                m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
                m.magnetic_field.x, m.magnetic_field.y, m.magnetic_field.z = (
                    float(v) for v in log.mag[i])
                # Two topics have no mutual order: let the node take every earlier Imu
                # message, then this reading, so that it joins this sample as it does in
                # the log (and in run_batch).
                assert wait_for(lambda: self.taken() >= self.sent, timeout=10, interval=0.0005)
                expected = self.node.counters['mag_messages'] + 1
                self.mag_pub.publish(m)
                assert wait_for(lambda: self.node.counters['mag_messages'] >= expected,
                                timeout=10, interval=0.0005)
            self.publish(imu_message(t_ns, log.gyro[i], log.accel[i], accel_var=accel_var))
        self.settle()

    def settle(self):
        """Wait until the node took everything and every estimate reached us."""
        assert wait_for(lambda: self.taken() >= self.sent, timeout=10, interval=0.001)
        estimates = self.node.counters['estimates']
        assert self.pose.wait_count(estimates), f'{len(self.pose)} poses of {estimates}'
        assert self.odom.wait_count(estimates)
        assert self.imu_data.wait_count(estimates)

    def call(self, srv_type, name, request, timeout=10.0):
        client = self.peer.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=timeout), f'{name} not offered'
        future = client.call_async(request)
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        assert done.wait(timeout), f'{name} did not answer'
        self.peer.destroy_client(client)
        return future.result()

    def set_parameters(self, values: dict, atomically=False):
        msgs = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        if atomically:
            req = SetParametersAtomically.Request(parameters=msgs)
            return [self.call(SetParametersAtomically, '/estimator/set_parameters_atomically',
                              req).result]
        req = SetParameters.Request(parameters=msgs)
        return self.call(SetParameters, '/estimator/set_parameters', req).results


def poses_by_stamp(collector):
    return {stamp_ns(m): m for m in collector.messages}


def position_of(pose):
    p = pose.position
    return np.array([p.x, p.y, p.z])


def orientation_of(msg):
    o = msg.orientation
    return np.array([o.w, o.x, o.y, o.z])


# ----------------------------------------------------------------------------- tests
def test_stationary_tilt_pose_stays_at_zero_and_orientation_matches(rclpy_context):
    roll, pitch = math.radians(20.0), math.radians(-12.0)
    log, q_true = stationary_log(4.0, roll, pitch, noise=0.01)
    with Rig(rclpy_context) as rig:
        rig.feed(log, accel_var=0.01 ** 2)
        assert rig.node.counters['estimates'] > 0.8 * len(log)
        last_pose = rig.pose.messages[-1]
        assert np.linalg.norm(position_of(last_pose.pose)) < 0.01
        assert last_pose.header.frame_id == 'map'        # the corrected estimate (REP 105)
        assert stamp_ns(last_pose) == STAMP0_NS + int(round(log.t[-1] * 1e9))
        errors = [math.degrees(quat_angle(orientation_of(m), q_true))
                  for m in rig.imu_data.messages[len(rig.imu_data.messages) // 2:]]
        assert max(errors) < 1.0, f'tilt error up to {max(errors):.2f} deg'
        imu = rig.imu_data.messages[-1]
        assert imu.header.frame_id == 'imu_link'
        assert imu.orientation_covariance[0] > 0, 'orientation covariance must be given'
        assert imu.linear_acceleration.z == pytest.approx(log.accel[-1, 2])
        assert imu.linear_acceleration_covariance[0] == pytest.approx(0.01 ** 2)
        odom = rig.odom.messages[-1]
        assert odom.child_frame_id == 'imu_link' and odom.header.frame_id == 'odom'
        assert abs(odom.twist.twist.linear.x) < 0.01
        assert rig.stationary.wait_count(1) and rig.stationary.messages[-1].data is True


def test_known_linear_move_ends_near_truth_and_path_is_corrected(rclpy_context):
    log, distance = linear_move_log(noise=0.005)
    with Rig(rclpy_context, {'path_stride': 1, 'path_publish_period': 0.0,
                             'motion_profile': 'rail'}) as rig:
        rig.feed(log, accel_var=0.005 ** 2)
        end = position_of(rig.pose.messages[-1].pose)
        assert end[0] == pytest.approx(distance, rel=0.03), f'{end} vs {distance:.3f} m'
        assert abs(end[1]) < 0.005 and abs(end[2]) < 0.005
        # Velocity in the sensor frame (level, so = world) back to 0 after the move.
        assert abs(rig.odom.messages[-1].twist.twist.linear.x) < 0.01
        # The position variance grew during the move and is reported; velocity's is 0 at rest.
        assert rig.odom.messages[-1].pose.covariance[0] > 0.0
        assert rig.odom.messages[-1].twist.covariance[0] == 0.0
        # The move ended in a rest: one correction, and the path was republished at once
        # (path_publish_period 0 = only then) with the corrected positions.
        assert rig.node.counters['corrections_applied'] == 1
        assert rig.path.wait_count(1)
        path = rig.path.messages[0]
        assert path.header.frame_id == 'map' and len(path.poses) > 0.3 * len(log)
        t_hist, p_hist = rig.node._pipeline.corrected_history()
        for pose in path.poses:
            t = (stamp_ns(pose) - STAMP0_NS) * 1e-9
            i = int(np.argmin(np.abs(t_hist - t)))
            assert abs(t_hist[i] - t) < 1e-9
            np.testing.assert_allclose(position_of(pose.pose), p_hist[i], atol=1e-9)
        assert position_of(path.poses[-1].pose)[0] == pytest.approx(distance, rel=0.03)


def test_path_waits_for_a_subscriber_and_a_late_one_gets_the_corrected_path(rclpy_context):
    """Nobody subscribes to path while the move is corrected (serialising a long path costs
    milliseconds: it is not sent); a subscriber that comes later still gets the corrected
    path, latched, from the path timer, with path_publish_period 0 as well."""
    log, distance = linear_move_log(noise=0.005)
    with Rig(rclpy_context, {'path_stride': 1, 'path_publish_period': 0.0,
                             'motion_profile': 'rail'}) as rig:
        rig.peer.destroy_subscription(rig.path.sub)
        assert wait_for(lambda: rig.node._path_out.get_subscription_count() == 0, timeout=10)
        rig.feed(log, accel_var=0.005 ** 2)
        assert rig.node.counters['corrections_applied'] == 1
        late = Collector(rig.peer, Path, 'path', LATCHED_QOS)
        assert late.wait_count(1, timeout=10), 'the late subscriber got no path'
        path = late.messages[-1]
        assert len(path.poses) > 0.3 * len(log)
        assert position_of(path.poses[-1].pose)[0] == pytest.approx(distance, rel=0.03)
        stamps = [stamp_ns(p) for p in path.poses]
        assert stamps == sorted(set(stamps)), 'path entries must keep their own stamps'


def test_odom_is_continuous_and_pose_takes_the_correction(rclpy_context):
    """REP 105: a correction at the end of a move jumps pose (map) but never odom; pose − odom
    is the corrections' sum, constant between corrections."""
    log, distance = linear_move_log(noise=0.005, seed=2)
    with Rig(rclpy_context, {'motion_profile': 'rail'}) as rig:
        rig.feed(log)
        assert rig.node.counters['corrections_applied'] == 1
        poses, odoms = poses_by_stamp(rig.pose), poses_by_stamp(rig.odom)
        stamps = sorted(set(poses) & set(odoms))
        assert len(stamps) > 0.9 * len(log)
        pose = np.array([position_of(poses[s].pose) for s in stamps])
        odom = np.array([position_of(odoms[s].pose.pose) for s in stamps])
        # the largest step between samples: a 0.1 m/s move is 0.2 mm a sample at 512 Hz
        assert np.abs(np.diff(odom, axis=0)).max() < 1e-3
        offset = pose - odom
        steps = np.linalg.norm(np.diff(offset, axis=0), axis=1)
        assert np.count_nonzero(steps > 1e-12) == 1          # one correction, one jump
        assert steps.max() > 1e-4
        assert pose[-1, 0] == pytest.approx(distance, rel=0.03)
        # the orientation is the same estimate in both
        np.testing.assert_allclose(orientation_of(poses[stamps[-1]].pose),
                                   orientation_of(odoms[stamps[-1]].pose.pose))


def test_outputs_carry_each_field_of_the_estimate_and_the_input(rclpy_context):
    """imu/data, pose and odom (packed as CDR bytes, estimator/cdr.py) field by field: the
    frames, the input's rates, accelerations and covariances passed through, odom's
    covariance blocks and twist, all of one estimate, against the node's own estimate."""
    log, _ = linear_move_log(noise=0.005, seed=4, rest_after=0.3)
    with Rig(rclpy_context, {'motion_profile': 'rail', 'map_frame_id': 'map_x',
                             'world_frame_id': 'odom_y'}) as rig:
        rig.feed(log, accel_var=0.005 ** 2)
        last = rig.node._last_estimate
        imu, pose, odom = rig.imu_data.messages[-1], rig.pose.messages[-1], rig.odom.messages[-1]
        assert stamp_ns(imu) == stamp_ns(pose) == stamp_ns(odom) == \
            STAMP0_NS + int(round(log.t[-1] * 1e9))
        assert (imu.header.frame_id, pose.header.frame_id) == ('imu_link', 'map_x')
        assert (odom.header.frame_id, odom.child_frame_id) == ('odom_y', 'imu_link')
        q = last.orientation
        for m in (imu.orientation, pose.pose.orientation, odom.pose.pose.orientation):
            assert [m.w, m.x, m.y, m.z] == q.tolist()
        assert position_of(pose.pose).tolist() == last.position.tolist()
        assert position_of(odom.pose.pose).tolist() == last.odom_position.tolist()
        np.testing.assert_array_equal(imu.orientation_covariance,
                                      last.orientation_covariance.reshape(9))
        w, a = imu.angular_velocity, imu.linear_acceleration
        assert [w.x, w.y, w.z] == log.gyro[-1].tolist()
        assert [a.x, a.y, a.z] == log.accel[-1].tolist()
        assert imu.linear_acceleration_covariance[[0, 4, 8]].tolist() == [0.005 ** 2] * 3
        assert imu.angular_velocity_covariance[[0, 4, 8]].tolist() == [1e-6] * 3
        pose_cov = odom.pose.covariance.reshape(6, 6)
        np.testing.assert_array_equal(pose_cov[3:, 3:], last.orientation_covariance)
        assert np.all(np.diag(pose_cov)[:3] == rig.node._covariance.var_p)
        assert np.count_nonzero(pose_cov[:3, 3:]) == 0
        twist_cov = odom.twist.covariance.reshape(6, 6)
        assert np.diag(twist_cov)[3:].tolist() == [1e-6] * 3
        assert np.all(np.diag(twist_cov)[:3] == rig.node._covariance.var_v)
        tw = odom.twist.twist
        np.testing.assert_allclose([tw.linear.x, tw.linear.y, tw.linear.z],
                                   rotate_into_sensor(q, last.velocity), atol=1e-15)
        assert [tw.angular.x, tw.angular.y, tw.angular.z] == last.angular_velocity.tolist()


def test_motion_profile_sets_the_defaults_and_own_values_win(rclpy_context):
    with Rig(rclpy_context, {'motion_profile': 'rail', 'zupt_velocity_threshold': 0.04}) as rig:
        assert rig.node.get_parameter('motion_model').value == 'cruise'     # the preset
        assert rig.node.get_parameter('rail_constraint').value is True
        assert rig.node.get_parameter('zupt_velocity_threshold').value == 0.04  # own value
        assert rig.node._pipeline.params['motion_model'] == 'cruise'
        [change] = rig.set_parameters({'motion_profile': 'foot'})
        assert not change.successful and 'read-only' in change.reason
    with Rig(rclpy_context, {'motion_profile': 'foot'}) as rig:
        assert rig.node.get_parameter('level_stride_height').value == 0.08
        assert rig.node.get_parameter('motion_model').value == 'free'


def test_diagnostics_warn_while_the_gyro_bias_is_unlearnt(rclpy_context):
    """8 s of a hand turning the sensor slowly, never still: /diagnostics WARNs that the gyro
    bias is not learnt (after 4 x bias_rest_time) and says how long to hold it still."""
    from diagnostic_msgs.msg import DiagnosticStatus
    from imu_position.testing.slow_turns import slow_hand_turn
    log, _ = slow_hand_turn(1.0, 1.5, 0, seconds=8.0, rate=RATE)
    with Rig(rclpy_context) as rig:
        rig.feed(log)
        status = rig.node.diagnostics_status()
        assert status.level == DiagnosticStatus.WARN, status.message
        assert 'gyro bias is not learnt' in status.message
        assert 'still for 3 s' in status.message
        assert rig.node._said_once == {UNLEARNT_BIAS_PREFIX}   # and logged, once


def test_diagnostics_warn_that_a_magnetometer_in_use_is_not_calibrated(rclpy_context):
    """12 s of turns at 200 deg/s, a magnetometer with 20 uT of hard iron, use_magnetometer:
    /diagnostics WARNs that it is not calibrated, with the offset and since when it is taken off
    the readings, and the node logs it once; mag_hard_iron_correction set false through the
    parameter service (ros2 param set): the warning stays, the offset is no longer taken off."""
    from diagnostic_msgs.msg import DiagnosticStatus
    from imu_position.calibration.field_check import OFFSET_PREFIX
    from imu_position.testing.tumbling import tumbling_log
    log, _ = tumbling_log(seconds=12.0, rate=128.0, mag_every=1, deg_per_s=200.0,
                          mag_offset=(15e-6, -10e-6, 8e-6))
    with Rig(rclpy_context, {'use_magnetometer': True}) as rig:
        rig.feed(log)
        status = rig.node.diagnostics_status()
        assert status.level == DiagnosticStatus.WARN, status.message
        assert 'magnetometer is not calibrated' in status.message
        assert 'uT off zero' in status.message
        assert 'taken off the readings the heading uses since t=' in status.message
        assert OFFSET_PREFIX in rig.node._said_once
        values = {kv.key: kv.value for kv in status.values}
        assert abs(float(values['pipeline.hard_iron_taken_off_ut']) - 19.7) < 0.5
        assert int(values['pipeline.mag_sphere_fits']) >= 1
        [change] = rig.set_parameters({'mag_hard_iron_correction': False})
        assert change.successful, change.reason
        status = rig.node.diagnostics_status()
        assert 'magnetometer is not calibrated' in status.message
        assert 'taken off' not in status.message
        assert rig.node._pipeline._attitude.hard_iron == (0.0, 0.0, 0.0)


def test_diagnostics_warn_that_a_field_is_not_accepted_in_slow_motion(rclpy_context):
    """12 s of slow hand-held turns (1 deg/s) with a magnetometer, use_magnetometer: VQF takes no
    field below 20 deg/s; /diagnostics WARNs so, with the remedy, and not that it is disturbed."""
    from diagnostic_msgs.msg import DiagnosticStatus
    from imu_position.estimator.health import UNACCEPTED_FIELD_PREFIX
    from imu_position.testing.slow_turns import slow_hand_turn
    log, _ = slow_hand_turn(1.0, 0.5, 0, seconds=12.0, rate=128.0, mag_every=1)
    with Rig(rclpy_context, {'use_magnetometer': True}) as rig:
        rig.feed(log)
        status = rig.node.diagnostics_status()
        assert status.level == DiagnosticStatus.WARN, status.message
        assert "magnetometer's field is not accepted yet" in status.message
        assert 'turn the sensor' in status.message and 'disturbed' not in status.message
        assert rig.node._pipeline.stats['mag_readings_fed'] == len(log)
        assert UNACCEPTED_FIELD_PREFIX in rig.node._said_once        # and logged, once


def test_diagnostics_warn_without_rest_and_error_beyond_plausible(rclpy_context):
    """A motion that never rests: WARN once max_time_without_rest passed, with the hint; a
    position beyond max_plausible_distance: ERROR."""
    from diagnostic_msgs.msg import DiagnosticStatus
    rest, _ = stationary_log(1.0)
    n = int(4.0 * RATE)
    t = rest.t[-1] + (1 + np.arange(n)) / RATE
    spin = np.tile([0.0, 0.0, 1.0], (n, 1))                      # turning at 1 rad/s
    accel = np.tile([0.0, 0.0, G], (n, 1)) + [0.3, 0.0, 0.0]      # and accelerating
    moving = ImuLog(t, spin, accel, np.full((n, 3), np.nan), RATE)
    # (|a| stays within 0.1 g of g: without zupt_turning_mag_threshold 0 that reads as a
    # sensor turned in place, zero velocity)
    with Rig(rclpy_context, {'max_time_without_rest': 2.0, 'max_plausible_distance': 100.0,
                             'zupt_turning_mag_threshold': 0.0}) as rig:
        rig.feed(rest)
        status = rig.node.diagnostics_status()
        assert status.level == DiagnosticStatus.OK, status.message
        rig.feed(ImuLog(t[:int(2.5 * RATE)], spin[:int(2.5 * RATE)], accel[:int(2.5 * RATE)],
                        moving.mag[:int(2.5 * RATE)], RATE), stamp0_ns=STAMP0_NS)
        status = rig.node.diagnostics_status()
        assert status.level == DiagnosticStatus.WARN and 'no rest for' in status.message
        assert 'oscillating' in status.message                    # the hint for no profile
        values = {v.key: v.value for v in status.values}
        assert float(values['time_without_rest_s']) > 2.0
        assert float(values['position_std_m']) > 0.0
        rig.feed(ImuLog(t[int(2.5 * RATE):], spin[int(2.5 * RATE):], accel[int(2.5 * RATE):],
                        moving.mag[int(2.5 * RATE):], RATE), stamp0_ns=STAMP0_NS)
        distance = np.linalg.norm(rig.node._pipeline.position)
        assert 0.3 < distance < 100.0
        assert rig.node.diagnostics_status().level == DiagnosticStatus.WARN
        [ok] = rig.set_parameters({'max_plausible_distance': 0.3})
        assert ok.successful, ok.reason
        status = rig.node.diagnostics_status()
        assert status.level == DiagnosticStatus.ERROR
        assert 'max_plausible_distance' in status.message


def test_reset_service_zeroes_position(rclpy_context):
    log, distance = linear_move_log()
    rest, _ = stationary_log(2.0)
    with Rig(rclpy_context, {'motion_profile': 'rail'}) as rig:
        rig.feed(log)
        assert abs(position_of(rig.pose.messages[-1].pose)[0]) > 0.5 * distance
        paths_before = len(rig.path)
        response = rig.call(Trigger, '/estimator/reset', Trigger.Request())
        assert response.success and 'zeroed' in response.message
        # The reset republishes the path, emptied.
        assert rig.path.wait_count(paths_before + 1)
        assert any(len(m.poses) == 0 for m in rig.path.messages[paths_before:])
        before = len(rig.pose)
        rig.feed(rest, stamp0_ns=STAMP0_NS + int(round((log.t[-1] + 1 / RATE) * 1e9)))
        after = rig.pose.messages[before:]
        assert after, 'no pose after the reset'
        assert np.linalg.norm(position_of(after[-1].pose)) < 0.005
        assert rig.node.counters['resets_requested'] == 1


def test_parameter_changes_are_validated_and_applied_at_run_time(rclpy_context):
    log, _ = stationary_log(1.0)
    with Rig(rclpy_context) as rig:
        rig.feed(log)
        [bad] = rig.set_parameters({'alpha': 1.5})
        assert not bad.successful and 'alpha' in bad.reason
        assert rig.node.get_parameter('alpha').value == pytest.approx(0.98)
        # All or nothing: one bad value refuses the whole set.
        [both] = rig.set_parameters({'map_frame_id': 'earth', 'alpha': -1.0}, atomically=True)
        assert not both.successful
        assert rig.node.get_parameter('map_frame_id').value == 'map'
        # map and odom must stay two frames (the map -> odom transform)
        [same] = rig.set_parameters({'world_frame_id': 'map'})
        assert not same.successful and 'map_frame_id' in same.reason
        [ok_alpha, ok_frame] = rig.set_parameters({'alpha': 0.9, 'map_frame_id': 'earth'})
        assert ok_alpha.successful and ok_frame.successful
        assert rig.node.get_parameter('alpha').value == pytest.approx(0.9)
        before = len(rig.pose)
        rig.feed(stationary_log(0.5)[0], stamp0_ns=STAMP0_NS + 2 * 10 ** 9)
        assert rig.pose.messages[before].header.frame_id == 'earth'
        assert rig.odom.messages[-1].header.frame_id == 'odom'
        [read_only] = rig.set_parameters({'executor': 'single_threaded'})
        assert not read_only.successful
        [read_only] = rig.set_parameters({'input_queue_depth': 7})
        assert not read_only.successful
        # Sensor-data QoS, with the configured history depth.
        from rclpy.qos import ReliabilityPolicy
        [sub] = [s for s in rig.node.subscriptions if s.topic_name == '/imu/data_raw']
        assert sub.qos_profile.depth == 50
        assert sub.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT


def test_input_qos_is_overridden_per_topic_by_the_standard_parameters(rclpy_context):
    from rclpy.qos import ReliabilityPolicy
    from imu_position.nodes.common import RELIABLE_SENSOR_QOS
    node = EstimatorNode(context=rclpy_context, parameter_overrides=[
        Parameter('qos_overrides./imu/data_raw.subscription.reliability', value='reliable'),
        Parameter('qos_overrides./imu/data_raw.subscription.depth', value=500),
        Parameter('qos_overrides./imu/data.publisher.reliability', value='best_effort')])
    try:
        subs = {s.topic_name: s.qos_profile for s in node.subscriptions}
        pubs = {p.topic_name: p.qos_profile for p in node.publishers}
        assert subs['/imu/data_raw'].reliability == ReliabilityPolicy.RELIABLE
        assert subs['/imu/data_raw'].depth == 500
        # only the named topic changes: the others keep their defaults
        assert subs['/imu/mag'].reliability == ReliabilityPolicy.BEST_EFFORT
        assert subs['/imu/mag'].depth == 50
        assert pubs['/imu/data'].reliability == ReliabilityPolicy.BEST_EFFORT
        assert RELIABLE_SENSOR_QOS.reliability == ReliabilityPolicy.RELIABLE   # not mutated
        assert node.describe_parameter(
            'qos_overrides./imu/data_raw.subscription.reliability').read_only
    finally:
        node.destroy_node()


def test_nan_messages_are_counted_not_fatal(rclpy_context):
    log, _ = stationary_log(2.0, noise=0.005)
    with Rig(rclpy_context) as rig:
        half = len(log) // 2
        for i in range(len(log)):
            accel = log.accel[i].copy()
            if i in (half, half + 7):
                accel[1] = float('nan')
            if i == half + 20:
                accel[0] = float('inf')
            rig.publish(imu_message(STAMP0_NS + int(round(log.t[i] * 1e9)), log.gyro[i], accel))
        bad_mag = MagneticField()
        bad_mag.magnetic_field.x = float('nan')
        rig.mag_pub.publish(bad_mag)
        assert wait_for(lambda: rig.node.counters['mag_rejected_nonfinite'] == 1, timeout=10)
        rig.settle()
        stats = rig.node._pipeline.stats
        rejected = sum(v for k, v in stats.items() if 'nonfinite' in k or 'nan' in k)
        assert rejected == 3, stats
        assert rig.node.counters['estimates'] >= len(log) - 3 - 0.2 * len(log)
        last = rig.pose.messages[-1]
        assert stamp_ns(last) == STAMP0_NS + int(round(log.t[-1] * 1e9))
        assert np.all(np.isfinite(position_of(last.pose)))
        status = rig.node.diagnostics_status()
        values = {kv.key: kv.value for kv in status.values}
        assert values['mag_rejected_nonfinite'] == '1'
        assert any(k.startswith('pipeline.') and v == '3' for k, v in values.items()), values


def _compare_with_batch(rig, log, batch_t, batch_position, batch_orientation, stamp0_ns=STAMP0_NS):
    poses = poses_by_stamp(rig.pose)
    assert len(poses) == rig.node.counters['estimates'] > 0.8 * len(log)
    compared = 0
    for i in range(len(log)):
        key = stamp0_ns + int(round(batch_t[i] * 1e9))
        msg = poses.get(key)
        if msg is None:
            continue
        compared += 1
        np.testing.assert_allclose(position_of(msg.pose), batch_position[i], atol=1e-6)
        q = orientation_of(msg.pose)
        assert quat_angle(q, batch_orientation[i]) < 1e-6
    assert compared == len(poses)


@pytest.mark.parametrize('executor', ['single_threaded', 'events'])
def test_node_matches_run_batch_sample_for_sample(rclpy_context, executor):
    log, _ = linear_move_log(noise=0.01, seed=3)
    result = run_batch(log, mode='live')
    with Rig(rclpy_context, executor=executor) as rig:
        rig.feed(log)
        _compare_with_batch(rig, log, log.t, result.position, result.orientation)


def test_zero_stamps_use_constant_dt(rclpy_context):
    log, _ = linear_move_log(noise=0.01, seed=4, rest_after=1.5)
    result = run_batch(log, mode='live')
    with Rig(rclpy_context, {'constant_dt': 1.0 / RATE}) as rig:
        rig.feed(log, zero_stamps=True)
        assert rig.node.counters['stamp_fallbacks'] == len(log)
        end = position_of(rig.pose.messages[-1].pose)
        np.testing.assert_allclose(end, result.position[-1], atol=1e-6)


def test_mag_reading_is_attached_once(rclpy_context):
    log, _ = stationary_log(1.0)
    with Rig(rclpy_context) as rig:
        m = MagneticField()
        m.magnetic_field.x, m.magnetic_field.y, m.magnetic_field.z = 2e-5, 0.0, -4e-5
        rig.mag_pub.publish(m)
        assert wait_for(lambda: rig.node.counters['mag_messages'] == 1, timeout=10)
        rig.feed(log)
        assert rig.node.counters['mag_attached'] == 1


def test_publish_tf_without_tf2_warns_and_keeps_running(rclpy_context):
    log, _ = stationary_log(1.0)
    with Rig(rclpy_context, {'publish_tf': True, 'path_max_length': 10,
                             'path_stride': 1, 'path_publish_period': 0.05}) as rig:
        rig.feed(log)
        try:
            import tf2_ros  # noqa: F401
            assert rig.node._tf_broadcaster is not None
        except ImportError:
            assert rig.node._tf_broadcaster is None and rig.node._tf_warned
        # The path is bounded.
        n = len(rig.path)
        assert rig.path.wait_count(n + 1)
        assert 0 < len(rig.path.messages[-1].poses) <= 10


def test_diagnostics_are_published(rclpy_context):
    log, _ = stationary_log(1.0)
    with Rig(rclpy_context, {'diagnostics_period': 0.1}) as rig:
        rig.feed(log)
        n = len(rig.diagnostics)
        assert rig.diagnostics.wait_count(n + 1)
        status = rig.diagnostics.messages[-1].status[0]
        values = {kv.key: kv.value for kv in status.values}
        assert status.name.startswith('estimator')
        assert int(values['imu_messages']) == len(log)
        assert int(values['pipeline.accepted']) == len(log)
        assert 'input_rate_hz' in values and 'processing_us_mean' in values
        # A report covering the feed measured the processing time of its samples.
        assert any(int({kv.key: kv.value for kv in m.status[0].values}['processing_us_mean']) > 0
                   for m in rig.diagnostics.messages)


# ----------------------------------------------------------------------------- ROS-free parts
def test_sample_clock_uses_stamps_exactly_and_falls_back():
    clock = SampleClock()
    base = STAMP0_NS
    assert clock.time_of(base, 0.0) == 0.0
    assert clock.time_of(base + 3_906_250, 0.004) == pytest.approx(1 / 256, abs=1e-15)
    # An unset stamp advances by the period seen in the stamps.
    assert clock.time_of(0, 0.008) == pytest.approx(2 / 256, abs=1e-12)
    fixed = SampleClock(constant_dt=0.01)
    assert [fixed.time_of(0, 0.0), fixed.time_of(0, 5.0)] == [0.0, 0.01]
    arrival = SampleClock()
    times = [arrival.time_of(0, k * 0.002) for k in range(5)]
    assert times[-1] == pytest.approx(4 * 0.002)


def test_subscribed_outputs_asks_rclpy_once_a_period(rclpy_context):
    """SubscribedOutputs on real publishers: the answer is rclpy's matched count, taken again
    only when `period` has passed on its clock."""
    from imu_position.estimator.outputs import SubscribedOutputs
    node = rclpy.create_node('subscribed_outputs_test', context=rclpy_context)
    try:
        first = node.create_publisher(PoseStamped, 'subscribed_a', 10)
        second = node.create_publisher(PoseStamped, 'subscribed_b', 10)
        now = [100.0]
        subscribed = SubscribedOutputs(lambda: (first, second), period=0.05,
                                       clock=lambda: now[0])
        assert subscribed() == (False, False)
        node.create_subscription(PoseStamped, 'subscribed_b', lambda m: None, 10)
        assert wait_for(lambda: second.get_subscription_count() == 1, timeout=10)
        now[0] += 0.049
        assert subscribed() == (False, False)          # within the period: not asked again
        now[0] += 0.002
        assert subscribed() == (False, True)
    finally:
        node.destroy_node()


def test_rotate_into_sensor_inverts_the_orientation():
    q = quat_from_euler_zyx(0.3, -0.2, 1.1)
    v_world = np.array([0.0, 0.0, 1.0])
    v_sensor = np.array(rotate_into_sensor(q, v_world))
    # Rotating back into the world with q must give v_world.
    w, x, y, z = q
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    np.testing.assert_allclose(r @ v_sensor, v_world, atol=1e-12)


def _read_process_csv(path):
    with open(path) as f:
        assert f.readline().strip() == 't,x,y,z,qw,qx,qy,qz,vx,vy,vz,stationary'
        return np.loadtxt(f, delimiter=',', ndmin=2)


def test_node_matches_process_cli_on_the_real_log(rclpy_context, tmp_path, data_dir):
    """The real x-IMU log, magnetometer on (so the attachment of mag readings counts too):
    `imu-position process` on the whole file, the node on its first 6 s (live mode is
    causal, so those rows must agree), sample for sample."""
    use_magnetometer = True
    from imu_position.io.logs import load_log
    bin_path = os.path.join(data_dir, 'ximu', 'straightLine.BIN')
    params = tmp_path / 'estimator.yaml'
    params.write_text('estimator:\n  ros__parameters:\n'
                      f'    use_magnetometer: {str(use_magnetometer).lower()}\n'
                      '    world_frame_id: "odom"\n')   # a node-only key, ignored offline
    out = tmp_path / 'out.csv'
    cli = subprocess.run([sys.executable, '-c',
                          'import sys; from imu_position.cli import main; sys.exit(main())',
                          'process', bin_path,
                          '-o', str(out), '--params', str(params), '--no-progress'],
                         capture_output=True, text=True, timeout=300)
    assert cli.returncode == 0, cli.stderr
    rows = _read_process_csv(out)
    log = load_log(bin_path)
    assert len(rows) == len(log)
    n = int(6 * log.sample_rate)
    head = ImuLog(log.t[:n], log.gyro[:n], log.accel[:n], log.mag[:n], log.sample_rate)
    assert np.isfinite(head.mag[:, 0]).sum() > 100, 'the log should carry new mag readings'
    with Rig(rclpy_context, {'use_magnetometer': use_magnetometer}) as rig:
        rig.feed(head)
        assert rig.node.counters['mag_attached'] == np.isfinite(head.mag[:, 0]).sum()
        poses = poses_by_stamp(rig.pose)
        assert len(poses) >= n - 5
        for i in range(n):
            msg = poses.get(STAMP0_NS + int(round(log.t[i] * 1e9)))
            if msg is None:
                continue
            row = rows[i]
            assert row[0] == pytest.approx(log.t[i], abs=1e-6)
            # The CSV keeps 6 decimals for metres and 9 for the quaternion.
            np.testing.assert_allclose(position_of(msg.pose), row[1:4], atol=1.5e-6)
            np.testing.assert_allclose(orientation_of(msg.pose), row[4:8], atol=2e-9)


def test_mag_reading_that_overtakes_its_imu_sample_still_joins_it(rclpy_context):
    """A mag reading can arrive before the Imu message of its own sample (two topics): the
    node holds it until that sample, so the result equals run_batch on the log."""
    log, _ = linear_move_log(noise=0.01, seed=5, rest_after=1.5)
    field_world = np.array([0.0, 2.2e-5, -4.1e-5])     # T, ENU, level sensor: sensor = world
    has_mag = np.arange(len(log)) % 4 == 2
    log.mag[has_mag] = field_world
    result = run_batch(log, {'use_magnetometer': True})
    with Rig(rclpy_context, {'use_magnetometer': True}) as rig:
        ahead = 2
        for i in range(len(log)):
            j = i + ahead
            if j < len(log) and has_mag[j]:
                m = MagneticField()
                m.header.stamp.sec, m.header.stamp.nanosec = divmod(
                    STAMP0_NS + int(round(log.t[j] * 1e9)), 1_000_000_000)
                m.magnetic_field.x, m.magnetic_field.y, m.magnetic_field.z = (
                    float(v) for v in log.mag[j])
                expected = rig.node.counters['mag_messages'] + 1
                rig.mag_pub.publish(m)
                assert wait_for(lambda: rig.node.counters['mag_messages'] >= expected,
                                timeout=10, interval=0.0005)
            rig.publish(imu_message(STAMP0_NS + int(round(log.t[i] * 1e9)),
                                    log.gyro[i], log.accel[i]))
        rig.settle()
        assert rig.node.counters['mag_attached'] == has_mag.sum()
        _compare_with_batch(rig, log, log.t, result.position, result.orientation)


# ----------------------------------------------------------------------------- console script
def _estimator_command():
    script = os.path.join(os.path.dirname(sys.executable), 'estimator')
    if os.path.exists(script):
        return [script]
    return [sys.executable, '-c', 'import sys; from imu_position.nodes.estimator import main; '
            'sys.exit(main())']


REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.parametrize('executor', ['single_threaded', 'events'])
def test_console_script_runs_with_the_params_file_and_stops_on_sigint(rclpy_context, executor):
    import signal
    cmd = _estimator_command() + ['--ros-args', '--params-file',
                                  os.path.join(REPO, 'config', 'estimator.yaml'),
                                  '-p', f'executor:={executor}']
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        peer = rclpy.create_node('console_script_peer', context=rclpy_context)
        pub = peer.create_publisher(Imu, 'imu/data_raw', RELIABLE_SENSOR_QOS)
        poses = Collector(peer, PoseStamped, 'pose')
        with Spinner(rclpy_context, peer):
            assert wait_for_match(pub, 1, timeout=30), proc.stderr.read() if proc.poll() else ''
            assert wait_for_match(poses.sub, 1, timeout=30)
            # Discovery may still be settling on the node's side: keep publishing (paced)
            # until poses come back, instead of counting on the first messages.
            log, _ = stationary_log(30.0)
            deadline = time.monotonic() + 30
            i = 0
            while len(poses) < 50 and time.monotonic() < deadline and i < len(log):
                pub.publish(imu_message(STAMP0_NS + int(round(log.t[i] * 1e9)),
                                        log.gyro[i], log.accel[i]))
                i += 1
                time.sleep(1.0 / RATE)  # pacing only; the loop ends on a condition
            assert len(poses) >= 50, f'{len(poses)} poses after {i} Imu messages'
            assert poses.messages[-1].header.frame_id == 'map'
        peer.destroy_node()
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            out, err = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
    assert proc.returncode == 0, err
    assert 'Traceback' not in err


@pytest.mark.parametrize('override, needle', [
    ('alpha:=1.5', 'alpha'), ('alpha:=abc', 'alpha'), ('world_frame_id:=/odom', 'world_frame_id')])
def test_console_script_rejects_a_bad_parameter_in_one_line(override, needle):
    proc = subprocess.run(_estimator_command() + ['--ros-args', '-p', override],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and needle in lines[0] and lines[0].startswith('estimator: error:'), \
        proc.stderr


def _rotate(q, v):
    """v_world = q ⊗ v ⊗ q* for q = (w, x, y, z)."""
    w, x, y, z = q
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    return r @ np.asarray(v)


def test_world_frame_switch_to_ned_at_run_time(rclpy_context):
    """At rest the specific force points up: +z in ENU, -z in NED. Switching world_frame
    at run time changes the published orientation accordingly and restarts the path."""
    log, _ = stationary_log(1.5, math.radians(15), math.radians(25), noise=0.005)
    with Rig(rclpy_context, {'path_stride': 1}) as rig:
        rig.feed(log)
        enu = rig.imu_data.messages[-1]
        up = _rotate(orientation_of(enu), log.accel[-1])
        assert up[2] == pytest.approx(G, abs=0.05) and np.hypot(up[0], up[1]) < 0.2
        assert len(rig.node._path) > 10
        [ok] = rig.set_parameters({'world_frame': 'ned'})
        assert ok.successful, ok.reason
        assert len(rig.node._path) == 0
        before = len(rig.imu_data)
        rig.feed(stationary_log(1.0, math.radians(15), math.radians(25), noise=0.005)[0],
                 stamp0_ns=STAMP0_NS + 2 * 10 ** 9)
        ned = rig.imu_data.messages[-1]
        assert len(rig.imu_data) > before
        down = _rotate(orientation_of(ned), log.accel[-1])
        assert down[2] == pytest.approx(-G, abs=0.05) and np.hypot(down[0], down[1]) < 0.2
        assert np.linalg.norm(position_of(rig.pose.messages[-1].pose)) < 0.01
