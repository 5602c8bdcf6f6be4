"""The `estimator` node: live orientation and position from imu/data_raw (+ imu/mag).

Thin by design: every number comes from the ROS-free PositionPipeline
(imu_position.fusion.pipeline) and imu_position.estimator; this module declares the
parameters, converts messages, keeps the bounded path, and publishes.

Subscribes (sensor-data QoS, best effort, with history depth input_queue_depth, so
reliable and best-effort publishers both connect):
  imu/data_raw   sensor_msgs/Imu            gyro + accelerometer, sensor frame
  imu/mag        sensor_msgs/MagneticField  tesla; the latest NEW reading is attached,
                                            once, to the next Imu sample whose stamp is not
                                            older than the reading's (a reading can arrive
                                            before the Imu message of its own sample)
Publishes:
  imu/data       sensor_msgs/Imu     orientation (sensor -> world) + its covariance;
                                     angular_velocity and linear_acceleration are the
                                     input's, passed through with their covariances
  pose           geometry_msgs/PoseStamped   the corrected estimate, frame = map_frame_id
                                     (jumps when a motion is corrected at a rest)
  odom           nav_msgs/Odometry   pose in world_frame_id, continuous (REP 105: the
                                     corrections' jumps are taken out); twist in
                                     child_frame_id (nav_msgs convention): linear velocity
                                     rotated into the sensor frame, bias-corrected angular
                                     velocity
  path           nav_msgs/Path       corrected history in map_frame_id (bounded, every
                                     path_stride-th estimate), latched; republished at once
                                     when a motion segment is corrected, and every
                                     path_publish_period seconds, while subscribed
  stationary     std_msgs/Bool       latched, published when the state changes
  /diagnostics   diagnostic_msgs/DiagnosticArray
  /tf            only if publish_tf and tf2_ros is importable: world_frame_id -> child
                 (the odom pose) and map_frame_id -> world_frame_id (the corrections' sum)
Service:
  ~/reset        std_srvs/Trigger    zero position and velocity, re-align

Time, stale stamps and the magnetometer pairing: imu_position/estimator/stream.py (a stamp
that repeats or goes back by less than realign_gap is dropped and counted,
stale_stamps_dropped; steps of more than 1.5 periods count input_samples_missed; a step of
more than max_stamp_jump either way is a time jump, time_jumps, not a loss). An incoming
header.frame_id that is not a valid frame id is not used as the TF child
(input_frame_ids_refused). Position and velocity covariances: a grown white-noise model
(imu_position/estimator/outputs.py); orientation covariance from the pipeline.
"""
from __future__ import annotations

import logging
import math
import sys
import threading
import time
from collections import deque
from typing import Optional

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped, TransformStamped
from nav_msgs.msg import Odometry, Path
from rclpy.exceptions import NameValidationException, ParameterException
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, MagneticField
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from imu_position.fusion.config import ESTIMATOR_PARAMETERS, cross_check
from imu_position.fusion.pipeline import PositionPipeline
from imu_position.frames import FrameIdCheck
from imu_position.fusion.profiles import profile_values
from imu_position.estimator.cdr import (IMU_DOUBLES, ODOMETRY_DOUBLES, POSE_STAMPED_DOUBLES,
                                        StampedDoubles)
from imu_position.estimator.config import NODE_PARAMETERS, node_cross_check
from imu_position.calibration.field_check import OFFSET_PREFIX
from imu_position.estimator.health import (ERROR, OK, UNACCEPTED_FIELD_PREFIX,
                                           UNLEARNT_BIAS_PREFIX, WARN, assess, rejected_samples)
from imu_position.estimator.outputs import (PositionCovariance, SubscribedOutputs,
                                            apply_correction, rotate_into_sensor)
from imu_position.estimator.stream import (CoreLogBridge, MagnetometerPairing, SampleClock,
                                           StampGate)
from imu_position.nodes.common import (LATCHED_QOS, RELIABLE_SENSOR_QOS, SENSOR_QOS,
                                       diagnostic_status, make_executor, own_qos,
                                       publish_diagnostics, qos_overrides, run_node)
from imu_position.nodes.ros_parameters import declare_parameters
from imu_position.parameters import ParameterError, executor_for
from imu_position.timing import stamp_ns as _stamp_ns

NODE_NAME = 'estimator'
CORE_LOGGER = 'imu_position.fusion'
DEFAULT_CHILD_FRAME = 'imu_link'
CORE_PARAMETER_NAMES = frozenset(s.name for s in ESTIMATOR_PARAMETERS)
# Indices into a row-major 6x6 covariance (x, y, z, rot x, rot y, rot z).
_POSITION_DIAGONAL = np.array([0, 7, 14])
_ROTATION_BLOCK = np.array([21, 22, 23, 27, 28, 29, 33, 34, 35])
# The core's counters of samples it did not use: diagnostics WARN when one grows (as for every
# rejected_* counter).
_CORE_REJECTIONS = ('accel_rejected', 'mag_rejected', 'corrections_skipped',
                    'alignments_unverified', 'levelling_rejected')
_DIAGNOSTIC_LEVELS = {OK: DiagnosticStatus.OK, WARN: DiagnosticStatus.WARN,
                      ERROR: DiagnosticStatus.ERROR}
# Node counters of refused or missing input: diagnostics WARN when one grows.
_NODE_REJECTIONS = ('mag_rejected_nonfinite', 'stale_stamps_dropped', 'input_samples_missed',
                    'time_jumps', 'input_frame_ids_refused', 'invalid_stamps',
                    'mag_invalid_stamps')
PATH_WATCH_PERIOD = 1.0    # s: path_publish_period 0 still serves a late path subscriber
OUTPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                        reliability=ReliabilityPolicy.RELIABLE)


def input_qos(depth: int) -> QoSProfile:
    """Sensor-data QoS (nodes/common.SENSOR_QOS: best effort, volatile, keep last) with a
    deeper history, so that both reliable and best-effort publishers connect and a short
    stall of this process does not drop samples."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=SENSOR_QOS.reliability, durability=SENSOR_QOS.durability)


class EstimatorNode(Node):
    def __init__(self, node_name: str = NODE_NAME, **kwargs):
        super().__init__(node_name, **kwargs)
        self._lock = threading.RLock()
        specs = tuple(ESTIMATOR_PARAMETERS) + tuple(NODE_PARAMETERS)
        values = declare_parameters(self, specs, on_change=self._on_parameters_changed,
                                    cross_check=lambda v: cross_check(v) or node_cross_check(v),
                                    preset=('motion_profile', profile_values))
        self._values = dict(values)
        self._log_bridge = CoreLogBridge(self.get_logger())
        core_logger = logging.getLogger(CORE_LOGGER)
        core_logger.addHandler(self._log_bridge)
        if not core_logger.isEnabledFor(logging.INFO):    # the engine and its warm-up say so
            core_logger.setLevel(logging.INFO)
        self._pipeline = PositionPipeline(self._core_values(values))
        self._sample_clock = SampleClock(values['constant_dt'])

        # Counters of this node (the pipeline keeps its own in .stats).
        self.counters = {
            'imu_messages': 0, 'mag_messages': 0, 'estimates': 0, 'not_estimated': 0,
            'mag_rejected_nonfinite': 0, 'mag_attached': 0, 'stamp_fallbacks': 0,
            'corrections_applied': 0, 'resets_requested': 0,
            'stale_stamps_dropped': 0, 'input_samples_missed': 0,
            'time_jumps': 0, 'input_frame_ids_refused': 0,
            'invalid_stamps': 0, 'mag_invalid_stamps': 0, 'input_rate_changes': 0,
        }
        self._frame_check = FrameIdCheck()
        self._stamps = StampGate()
        self._mag = MagnetometerPairing()
        self._path: deque = deque(maxlen=values['path_max_length'])
        self._since_path_sample = 0
        self._stationary: Optional[bool] = None
        self._last_estimate = None
        self._path_unsent = False
        self._last_input_arrival: Optional[float] = None
        self._rate_window_start = time.monotonic()
        self._rate_window_count = 0
        self._input_rate = 0.0
        self._busy_sum = 0.0       # s spent in _on_imu for estimates, this diagnostics period
        self._busy_count = 0
        self._busy_max = 0.0
        self._last_stats_snapshot: dict = {}
        self._said_once: set = set()        # warnings logged once: /diagnostics repeats them
        self._child_from_message = DEFAULT_CHILD_FRAME
        self._covariance = PositionCovariance()

        self._imu_out = self.create_publisher(Imu, 'imu/data', own_qos(RELIABLE_SENSOR_QOS),
                                              qos_overriding_options=qos_overrides())
        self._pose_out = self.create_publisher(PoseStamped, 'pose', OUTPUT_QOS)
        self._odom_out = self.create_publisher(Odometry, 'odom', OUTPUT_QOS)
        self._path_out = self.create_publisher(Path, 'path', LATCHED_QOS)
        self._stationary_out = self.create_publisher(Bool, 'stationary', LATCHED_QOS)
        self._diag_out = self.create_publisher(DiagnosticArray, '/diagnostics', OUTPUT_QOS)
        self._subscribed = SubscribedOutputs(
            lambda: (self._imu_out, self._pose_out, self._odom_out))
        self._tf_broadcaster = None
        self._tf_warned = False
        self._configure_tf()
        # whether an estimate's imu/data, pose, odom and TF are published, given its stamp
        # (sec, nanosec): the one-process pipeline's output_every; None: every estimate
        self.output_filter = None

        # imu/data, pose and odom are packed as CDR bytes; the TF messages are reused
        # (sendTransform serialises at once, so refilling one object is safe)
        self._imu_cdr = StampedDoubles(IMU_DOUBLES)
        self._pose_cdr = StampedDoubles(POSE_STAMPED_DOUBLES)
        self._odom_cdr = StampedDoubles(ODOMETRY_DOUBLES, extra_strings=1)
        self._odom_pose_cov = np.zeros(36)
        self._odom_twist_cov = np.zeros(36)
        self._tf_msg = TransformStamped()
        self._map_tf_msg = TransformStamped()
        self._map_tf_msg.transform.rotation.w = 1.0

        qos_in = input_qos(values['input_queue_depth'])
        self._imu_sub = self.create_subscription(Imu, 'imu/data_raw', self._on_imu,
                                                 own_qos(qos_in),
                                                 qos_overriding_options=qos_overrides())
        self.create_subscription(MagneticField, 'imu/mag', self._on_mag, own_qos(qos_in),
                                 qos_overriding_options=qos_overrides())
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._diag_timer = None
        self._path_timer = None
        self._make_timers()
        self.get_logger().info(
            f"estimating in world frame '{values['world_frame_id']}' "
            f"(corrected in '{values['map_frame_id']}', motion_profile "
            f"'{values['motion_profile'] or 'none'}') "
            f"(publish_tf={values['publish_tf']}, executor={values['executor']}, "
            f"engine={self._pipeline.engine})")

    def destroy_node(self):
        logging.getLogger(CORE_LOGGER).removeHandler(self._log_bridge)
        return super().destroy_node()

    # ------------------------------------------------------------------ parameters
    @staticmethod
    def _core_values(values: dict) -> dict:
        return {k: v for k, v in values.items() if k in CORE_PARAMETER_NAMES}

    @property
    def executor_kind(self) -> str:
        """events or single_threaded (the executor parameter; this node drives no device)."""
        return executor_for(self._values['executor'], live_device=False)

    def _on_parameters_changed(self, new: dict, changed: dict) -> None:
        core_changes = {k: v for k, v in changed.items() if k in CORE_PARAMETER_NAMES}
        with self._lock:
            if core_changes:
                try:
                    self._pipeline.set_parameters(core_changes)
                except ParameterError:
                    raise
                except Exception as exc:  # a core bug must refuse the change, not kill the node
                    raise ParameterError(f'pipeline refused the change: {exc}') from exc
            old = self._values
            self._values = dict(new)
            if new.get('world_frame') != old.get('world_frame'):
                # Kept poses are in the old axes: start the path afresh.
                self._path.clear()
                self._since_path_sample = 0
            if 'constant_dt' in changed:
                self._sample_clock.constant_dt = new['constant_dt']
            if new['path_max_length'] != old['path_max_length']:
                self._path = deque(self._path, maxlen=new['path_max_length'])
            if 'publish_tf' in changed:
                self._configure_tf()
            if ('diagnostics_period' in changed or 'path_publish_period' in changed):
                self._make_timers()

    def _configure_tf(self) -> None:
        if not self._values['publish_tf']:
            self._tf_broadcaster = None
            return
        if self._tf_broadcaster is not None:
            return
        try:
            from tf2_ros import TransformBroadcaster
        except ImportError:
            if not self._tf_warned:
                self.get_logger().warning('publish_tf is true but tf2_ros is not importable: '
                                          'publishing no TF (pose and odom still carry the pose)')
                self._tf_warned = True
            return
        self._tf_broadcaster = TransformBroadcaster(self)

    def _make_timers(self) -> None:
        for timer in (self._diag_timer, self._path_timer):
            if timer is not None:
                self.destroy_timer(timer)
        self._diag_timer = self.create_timer(self._values['diagnostics_period'],
                                             self._publish_diagnostics)
        # routine republication; with period 0 the timer only catches a first subscriber up
        period = self._values['path_publish_period']
        self._path_timer = self.create_timer(period if period > 0 else PATH_WATCH_PERIOD,
                                             self._on_path_timer)

    # ------------------------------------------------------------------ inputs
    def _on_mag(self, msg: MagneticField) -> None:
        f = msg.magnetic_field
        field = np.array((f.x, f.y, f.z), dtype=float)
        with self._lock:
            self.counters['mag_messages'] += 1
            if not np.isfinite(field).all():
                self.counters['mag_rejected_nonfinite'] += 1
                self.get_logger().warning('rejected a non-finite imu/mag message',
                                          throttle_duration_sec=5.0)
                return
            ns = _stamp_ns(msg.header.stamp.sec, msg.header.stamp.nanosec)
            if ns is None:
                self._invalid_stamp('imu/mag', msg.header.stamp, 'mag_invalid_stamps')
                return
            self._mag.offer(field, ns)

    def _on_imu(self, msg: Imu) -> None:
        arrival = time.monotonic()
        stamp = msg.header.stamp
        stamp_ns = _stamp_ns(stamp.sec, stamp.nanosec)
        w = msg.angular_velocity
        a = msg.linear_acceleration
        with self._lock:
            self.counters['imu_messages'] += 1
            self._rate_window_count += 1
            self._last_input_arrival = arrival
            if stamp_ns is None:
                self._invalid_stamp('imu/data_raw', stamp, 'invalid_stamps')
                return
            if msg.header.frame_id:
                self._take_message_frame(msg.header.frame_id)
            if stamp_ns > 0 and self._stale_or_missed(stamp_ns):
                return
            t = self._sample_clock.time_of(stamp_ns, arrival)
            if stamp_ns <= 0:
                self.counters['stamp_fallbacks'] += 1
                out_stamp = self.get_clock().now().to_msg()
            else:
                out_stamp = stamp
            mag = self._mag.take(stamp_ns)
            self.counters['mag_attached'] = self._mag.attached
            estimate = self._pipeline.update_floats(t, w.x, w.y, w.z, a.x, a.y, a.z, mag)
            if estimate is None:
                self.counters['not_estimated'] += 1
                return
            self.counters['estimates'] += 1
            self._last_estimate = estimate
            self._publish_estimate(msg, estimate, out_stamp)
            busy = time.monotonic() - arrival
            self._busy_sum += busy
            self._busy_count += 1
            if busy > self._busy_max:
                self._busy_max = busy

    def _stale_or_missed(self, stamp_ns: int) -> bool:
        """A repeated or late stamp is dropped (estimator/stream.StampGate), missed ones counted;
        a stamp jump beyond max_stamp_jump is a time jump, counted once (the pipeline
        re-aligns on it)."""
        gate = self._stamps
        stale = gate.stale(stamp_ns, self._values['realign_gap'], self._values['max_stamp_jump'])
        self.counters['stale_stamps_dropped'] = gate.dropped
        self.counters['input_samples_missed'] = gate.missed
        self.counters['time_jumps'] = gate.jumps
        if gate.rate_changes != self.counters['input_rate_changes']:
            self.counters['input_rate_changes'] = gate.rate_changes
            period = gate.period_ns
            self.get_logger().info(f'imu/data_raw stamps now step by {period * 1e-6:.3f} ms '
                                   f'({1e9 / period:.4g} Hz): the stream\'s rate, not losses')
        if stale:
            self.get_logger().warning(
                'dropped an imu/data_raw message stamped at or before the previous one '
                f'({gate.dropped} so far)', throttle_duration_sec=5.0)
        elif gate.jumped:
            self.get_logger().warning('imu/data_raw stamps jumped by more than max_stamp_jump '
                                      f"({self._values['max_stamp_jump']:g} s): re-aligning",
                                      throttle_duration_sec=5.0)
        return stale

    def _invalid_stamp(self, topic: str, stamp, counter: str) -> None:
        """A stamp that is no time (nanosec >= 1e9, or before 1970): the message is dropped."""
        self.counters[counter] += 1
        self.get_logger().warning(
            f'dropped a {topic} message with an invalid stamp (sec {stamp.sec}, nanosec '
            f'{stamp.nanosec}: nanosec is below 1e9, sec not negative) '
            f'({self.counters[counter]} so far)',
            throttle_duration_sec=5.0)

    def _take_message_frame(self, frame_id: str) -> None:
        problem = self._frame_check.problem(frame_id)
        if problem is None:
            self._child_from_message = frame_id
            return
        self.counters['input_frame_ids_refused'] += 1
        self.get_logger().warning(f'not using the imu/data_raw frame_id as the child frame: '
                                  f'{problem}', throttle_duration_sec=5.0)

    # ------------------------------------------------------------------ outputs
    def _child_frame(self) -> str:
        return self._values['child_frame_id'] or self._child_from_message

    def _publish_estimate(self, msg: Imu, e, stamp) -> None:
        world = self._values['world_frame_id']
        child = self._child_frame()
        qw, qx, qy, qz = e.orientation.tolist()
        px, py, pz = e.position.tolist()                     # corrected (map)
        # imu/data, pose, odom and TF of this estimate: unless the one-process pipeline
        # publishes only every n-th (output_every), and then nothing is filled for the others
        gate = self.output_filter
        sent = gate is None or gate((stamp.sec, stamp.nanosec))
        sec, nanosec = stamp.sec, stamp.nanosec
        imu_wanted, pose_wanted, odom_wanted = self._subscribed() if sent else (False,) * 3

        # A topic nobody subscribes to costs nothing. The outputs go as CDR bytes packed
        # here (estimator/cdr.py): rclpy's conversion and serialisation of a message object
        # were the largest part of the node's time per sample.
        if imu_wanted:
            w = msg.angular_velocity
            a = msg.linear_acceleration
            self._imu_out.publish(self._imu_cdr.pack(
                sec, nanosec, (msg.header.frame_id or child,),
                (qx, qy, qz, qw, *e.orientation_covariance.reshape(9).tolist(),
                 w.x, w.y, w.z, *msg.angular_velocity_covariance.tolist(),
                 a.x, a.y, a.z, *msg.linear_acceleration_covariance.tolist())))
        if pose_wanted:
            self._pose_out.publish(self._pose_cdr.pack(
                sec, nanosec, (self._values['map_frame_id'],), (px, py, pz, qx, qy, qz, qw)))

        self._covariance.grow(e.t, e.stationary, msg.linear_acceleration_covariance)
        if odom_wanted:
            self._publish_odom(msg, e, sec, nanosec, world, child, (qx, qy, qz, qw))
        if sent and self._tf_broadcaster is not None:
            self._publish_tf(e, stamp, world, child, px, py, pz, qx, qy, qz, qw)
        self._publish_path_and_state(e, stamp, px, py, pz, qw, qx, qy, qz)

    def _publish_odom(self, msg: Imu, e, sec, nanosec, world, child, xyzw) -> None:
        pose_cov = self._odom_pose_cov
        pose_cov[_POSITION_DIAGONAL] = self._covariance.var_p
        pose_cov[_ROTATION_BLOCK] = e.orientation_covariance.reshape(9)
        twist_cov = self._odom_twist_cov
        twist_cov[_POSITION_DIAGONAL] = self._covariance.var_v
        twist_cov[_ROTATION_BLOCK] = msg.angular_velocity_covariance
        self._odom_out.publish(self._odom_cdr.pack(
            sec, nanosec, (world, child),
            (*e.odom_position.tolist(), *xyzw, *pose_cov.tolist(),
             *rotate_into_sensor(e.orientation, e.velocity), *e.angular_velocity.tolist(),
             *twist_cov.tolist())))

    def _publish_tf(self, e, stamp, world, child, px, py, pz, qx, qy, qz, qw) -> None:
        # REP 105: odom -> sensor continuous, map -> odom the corrections' jumps
        jx, jy, jz = (0.0, 0.0, 0.0) if e.jumps is None else (float(v) for v in e.jumps)
        tf = self._tf_msg
        tf.header.stamp = stamp
        tf.header.frame_id = world
        tf.child_frame_id = child
        tr = tf.transform.translation
        tr.x, tr.y, tr.z = px - jx, py - jy, pz - jz
        r = tf.transform.rotation
        r.x, r.y, r.z, r.w = qx, qy, qz, qw
        map_tf = self._map_tf_msg
        map_tf.header.stamp = stamp
        map_tf.header.frame_id = self._values['map_frame_id']
        map_tf.child_frame_id = world
        mt = map_tf.transform.translation
        mt.x, mt.y, mt.z = jx, jy, jz
        self._tf_broadcaster.sendTransform([map_tf, tf])

    def _publish_path_and_state(self, e, stamp, px, py, pz, qw, qx, qy, qz) -> None:
        stationary = bool(e.stationary)
        if stationary != self._stationary:
            self._stationary = stationary
            self._stationary_out.publish(Bool(data=stationary))

        self._since_path_sample += 1
        if self._since_path_sample >= self._values['path_stride'] or not self._path:
            self._since_path_sample = 0
            entry = PoseStamped()
            # a copy: the stamp given may be a message its sender refills (one process)
            entry.header.stamp = Time(sec=stamp.sec, nanosec=stamp.nanosec)
            entry.header.frame_id = self._values['map_frame_id']
            ep = entry.pose.position
            ep.x, ep.y, ep.z = px, py, pz
            eo = entry.pose.orientation
            eo.w, eo.x, eo.y, eo.z = qw, qx, qy, qz
            self._path.append((e.t, entry))
        if e.correction is not None:
            self._apply_correction(e.correction)
            self._publish_path()

    def _apply_correction(self, correction) -> None:
        """Move the kept path poses that the correction covers to their corrected positions."""
        if apply_correction(self._path, correction, _set_pose_position):
            self.counters['corrections_applied'] += 1

    def _on_path_timer(self) -> None:
        if self._values['path_publish_period'] > 0 or self._path_unsent:
            self._publish_path()

    def _publish_path(self) -> None:
        """Publish the kept path, latched, if anyone subscribes. A long path costs milliseconds
        to serialise: with nobody subscribed it is marked unsent instead, and the path timer
        sends it once a subscriber appears."""
        if not self._path_out.get_subscription_count():
            self._path_unsent = True
            return
        self._path_unsent = False
        with self._lock:
            path = Path()
            path.header.frame_id = self._values['map_frame_id']
            if self._path:
                path.header.stamp = self._path[-1][1].header.stamp
            else:
                path.header.stamp = self.get_clock().now().to_msg()
            path.poses = [entry for _, entry in self._path]
        self._path_out.publish(path)

    # ------------------------------------------------------------------ reset service
    def _on_reset(self, request, response):
        with self._lock:
            self.counters['resets_requested'] += 1
            self._pipeline.reset()
            self._path.clear()
            self._since_path_sample = 0
            self._stationary = None
            self._last_estimate = None
            self._mag.clear()
            self._stamps.reset()
            self._covariance.reset()
        self._publish_path()
        self.get_logger().info('reset: position and velocity zeroed, re-aligning')
        response.success = True
        response.message = 'position and velocity zeroed; orientation re-aligns on the next samples'
        return response

    # ------------------------------------------------------------------ diagnostics
    def diagnostics_status(self) -> DiagnosticStatus:
        now = time.monotonic()
        with self._lock:
            window = now - self._rate_window_start
            if window > 0:
                self._input_rate = self._rate_window_count / window
            self._rate_window_start = now
            self._rate_window_count = 0
            busy_mean = self._busy_sum / self._busy_count if self._busy_count else 0.0
            busy_max = self._busy_max
            self._busy_sum, self._busy_count, self._busy_max = 0.0, 0, 0.0
            stats = dict(getattr(self._pipeline, 'stats', {}) or {})
            counters = dict(self.counters)
            path_length = len(self._path)
            health_level, health_reasons = assess(self._pipeline)
            time_without_rest = self._pipeline.time_without_rest
            position_std = math.sqrt(self._covariance.var_p)
            last = self._last_input_arrival
            previous = self._last_stats_snapshot
            self._last_stats_snapshot = dict(
                stats, **{f'node.{k}': counters[k] for k in _NODE_REJECTIONS})

        problems = []
        if last is None:
            problems.append('no imu/data_raw received yet')
        elif self._values['input_timeout'] > 0 and now - last > self._values['input_timeout']:
            problems.append(f'no imu/data_raw for {now - last:.1f} s')
        grown = [k for k, v in stats.items()
                 if (k.startswith('rejected') or k in _CORE_REJECTIONS)
                 and isinstance(v, (int, float)) and v > previous.get(k, 0)]
        grown += [k for k in _NODE_REJECTIONS if counters[k] > previous.get(f'node.{k}', 0)]
        if grown:
            problems.append('rejected input since the last report: ' + ', '.join(grown))
        new_gaps = stats.get('gaps', 0) - previous.get('gaps', 0)
        if new_gaps > 0:
            problems.append(f'{new_gaps} gaps in the input since the last report')
        problems += health_reasons
        for prefix in (UNLEARNT_BIAS_PREFIX, OFFSET_PREFIX, UNACCEPTED_FIELD_PREFIX):
            said = [r for r in health_reasons if r.startswith(prefix)]
            if said and prefix not in self._said_once:
                self._said_once.add(prefix)
                self.get_logger().warning(said[0])
        values = [('input_rate_hz', f'{self._input_rate:.1f}'),
                  ('motion_profile', self._values['motion_profile'] or '(none)'),
                  ('time_without_rest_s', f'{time_without_rest:.1f}'),
                  ('position_std_m', f'{position_std:.3f}'),
                  ('input_publishers', str(self._imu_sub.get_publisher_count())),
                  ('path_length', str(path_length)),
                  ('stationary', str(self._stationary)),
                  ('stamp_fallbacks', str(self._sample_clock.fallbacks)),
                  ('processing_us_mean', f'{busy_mean * 1e6:.0f}'),
                  ('processing_us_max', f'{busy_max * 1e6:.0f}'),
                  ('samples_rejected', str(sum(rejected_samples(stats).values()))),
                  ('core_log_lines_suppressed', str(self._log_bridge.suppressed))]
        values += [(k, str(v)) for k, v in counters.items() if k != 'stamp_fallbacks']
        values += [(f'pipeline.{k}', str(v)) for k, v in stats.items()]
        level = max(health_level, WARN if problems else OK)
        return diagnostic_status(f'{self.get_name()}: position pipeline',
                                 _DIAGNOSTIC_LEVELS[level],
                                 '; '.join(problems) if problems else 'estimating', values,
                                 hardware_id=self._child_frame())

    def _publish_diagnostics(self) -> None:
        with self._lock:
            self._log_bridge.flush()        # the count of throttled core lines, e.g. gaps
        publish_diagnostics(self, self._diag_out, self.diagnostics_status())


def _set_pose_position(entry: PoseStamped, x: float, y: float, z: float) -> None:
    p = entry.pose.position
    p.x, p.y, p.z = x, y, z


# what the console script's ROS arguments may set (imu_position.ros_arguments checks them)
PARAMETER_NAMES = {NODE_NAME: [s.name for s in tuple(ESTIMATOR_PARAMETERS) + tuple(NODE_PARAMETERS)]}


def main(args=None) -> int:
    # rclpy's own range/type checks raise ParameterException, NameValidationException: one
    # clear line, exit 2. run_node loops on spin_once(timeout), which also keeps the
    # EventsExecutor responsive to a stop (its spin() ignores signals in rclpy 7.1.6).
    return run_node(NODE_NAME, EstimatorNode, args=args, parameters=PARAMETER_NAMES,
                    start_errors=(ParameterError, ParameterException, NameValidationException),
                    make_executor=lambda node: make_executor(node.executor_kind))


if __name__ == '__main__':
    sys.exit(main())
