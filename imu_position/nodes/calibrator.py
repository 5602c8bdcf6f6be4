"""The `calibrator` node: applies a sensor calibration to the raw streams, and collects and
fits a new one on request.

Subscribes (sensor-data QoS, so reliable and best-effort publishers both connect):
  imu/data_raw               sensor_msgs/Imu            raw gyro (rad/s) + accel (m/s^2)
  imu/mag                    sensor_msgs/MagneticField  raw field (T)
Publishes (reliable, keep last 100; best-effort subscribers match too):
  imu/calibrated/data_raw    sensor_msgs/Imu            w - b_gyro, M (a - b_acc); header,
                                                        orientation and its covariance passed on,
                                                        accel covariance rotated as M C M^T
  imu/calibrated/mag         sensor_msgs/MagneticField  A (m - b_mag); covariance A C A^T
  ~/coverage                 std_msgs/Float32           while collecting, every coverage_period s:
                                                        share of field directions seen so far (0..1)
  /diagnostics               diagnostic_msgs/DiagnosticArray  every diagnostics_period s: which parts
                                                        are calibrated, message counts, non-finite
                                                        readings, collection state, the last fit
Services (std_srvs/Trigger):
  ~/start_collection   forget earlier readings and start collecting raw readings
  ~/stop_collection    stop collecting (the readings are kept for ~/fit_and_save)
  ~/fit_and_save       fit the magnetometer (required), the gyro bias (when the collection holds
                       a stationary period) and the accelerometer (when it holds rests on all six
                       faces; other parts are kept), write calibration_file, apply at once
Parameters: imu_position/calibration/config.py (config/calibrator.yaml). The calibration
values are parameters too: `ros2 param set` applies a change at once, and a calibration file
can be given with --params-file. At start-up a calibration_file that exists overrides them;
a missing one leaves them (identity by default) with a warning; a malformed one is an error.
"""
from __future__ import annotations

import math
import sys
from math import isfinite
import threading
import time
import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile
from sensor_msgs.msg import Imu, MagneticField
from std_msgs.msg import Float32
from std_srvs.srv import Trigger

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

from imu_position.calibration.apply import fit_calibration
from imu_position.calibration.calibration_file import (calibration_from_parameters, calibration_summary,
                                                       calibration_to_parameters, load_calibration,
                                                       save_calibration)
from imu_position.calibration.config import CALIBRATION_PARAMETERS, CALIBRATOR_PARAMETERS
from imu_position.calibration.magnetometer import Coverage, collection_coverage
from imu_position.calibration.model import Calibration, CalibrationError, ScalarCorrection
from imu_position.errors import InputError
from imu_position.nodes.common import (RELIABLE_SENSOR_QOS, SENSOR_QOS, diagnostic_status,
                                       make_executor, own_qos, publish_diagnostics, qos_overrides,
                                       run_node)
from imu_position.nodes.ros_parameters import declare_parameters
from imu_position.parameters import ParameterError, executor_for
from imu_position.timing import stamp_ns

NODE_NAME = 'calibrator'
_CALIBRATION_KEYS = {s.name for s in CALIBRATION_PARAMETERS}
# Sensor-data QoS (best effort, volatile) with a deeper history: depth 5 is 10 ms at 512 Hz,
# and one scheduling hiccup of this process dropped samples at the nominal rate (soak on a
# loaded 2-core machine); 200 rides out 0.4 s and then catches up.
_INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200,
                        reliability=SENSOR_QOS.reliability, durability=SENSOR_QOS.durability)
# Live coverage and the fit use the same at most this many magnetometer readings (evenly spread
# in time), and the same function (calibration.magnetometer.collection_coverage, which the fit
# gates on): the fit runs in the service callback, which holds up the streams while it runs
# (measured here: ~0.4 s for 20 000 readings, ~5 s for 200 000), and more readings than this no
# longer change the result measurably (its scatter falls as 1/sqrt(N)). The live figure is
# computed in a thread of its own, so the streams keep flowing while it runs.
_FIT_SAMPLE = 20000


def _fit_sample(mag: np.ndarray) -> np.ndarray:
    if len(mag) > _FIT_SAMPLE:
        return mag[np.linspace(0, len(mag) - 1, _FIT_SAMPLE).astype(int)]
    return mag


def _transform_covariance(cov, matrix: np.ndarray):
    """M C M^T for a 3x3 covariance, leaving 'unknown' (all zeros) and 'absent' (-1) alone."""
    c = np.asarray(cov, dtype=float).reshape(3, 3)
    if c[0, 0] < 0 or not c.any():
        return cov
    return (matrix @ c @ matrix.T).ravel()


class _Rows:
    """A growable float array of fixed width (amortised O(1) append, 8 bytes per value)."""

    def __init__(self, width: int):
        self._data = np.empty((1024, width))
        self._count = 0

    def append(self, row) -> None:
        if self._count == len(self._data):
            self._data = np.concatenate([self._data, np.empty_like(self._data)])
        self._data[self._count] = row
        self._count += 1

    def __len__(self) -> int:
        return self._count

    def array(self) -> np.ndarray:
        return self._data[:self._count].copy()


class _Collection:
    """Raw readings gathered between start and fit, bounded by max_points per stream."""

    def __init__(self, max_points: int):
        self.max_points = max_points
        self.mag = _Rows(3)
        self.inertial = _Rows(7)      # t, gx, gy, gz, ax, ay, az
        self.full_warned = False
        # readings that arrived while collecting but were not kept (NaN/inf): a fit with
        # nothing usable must say why, not "call ~/start_collection"
        self.mag_nonfinite = 0
        self.inertial_nonfinite = 0

    def full(self) -> bool:
        return len(self.mag) >= self.max_points or len(self.inertial) >= self.max_points


class CalibratorNode(Node):
    def __init__(self, node_name: str = NODE_NAME, **kwargs):
        super().__init__(node_name, **kwargs)
        self._lock = threading.RLock()
        self._params = declare_parameters(self, CALIBRATOR_PARAMETERS, on_change=self._on_parameters)
        self._calibration = calibration_from_parameters(self._params, where='parameters')
        self._collecting = False
        self._collection_started = False
        self._collection = _Collection(self._params['max_points'])
        self.received_imu = 0
        self.received_mag = 0
        self.nonfinite_imu = 0       # passed on unchanged (NaN stays NaN), and counted
        self.nonfinite_mag = 0
        self.invalid_stamps = 0      # not collected (passed on as is: the estimator drops them)
        self._nonfinite_reported = 0
        self._last_fit = ('none', 'no fit in this run')
        self._coverage_worker = None
        self._destroying = False
        self._fast = None
        self._imu_out_msg = Imu()
        self._mag_out_msg = MagneticField()
        self._load_at_startup()

        self._imu_pub = self.create_publisher(Imu, 'imu/calibrated/data_raw',
                                              own_qos(RELIABLE_SENSOR_QOS),
                                              qos_overriding_options=qos_overrides())
        self._mag_pub = self.create_publisher(MagneticField, 'imu/calibrated/mag',
                                              own_qos(RELIABLE_SENSOR_QOS),
                                              qos_overriding_options=qos_overrides())
        self._coverage_pub = self.create_publisher(Float32, '~/coverage', 10)
        self._imu_sub = None
        self._input_wait_timer = None
        if self._params['wait_for_subscribers'] > 0:
            # a link of a lossless replay chain: take samples only once they can go on
            self._input_wait_deadline = (time.monotonic()
                                         + self._params['wait_for_subscribers_timeout'])
            self._input_wait_timer = self.create_timer(0.02, self._subscribe_when_matched)
        else:
            self._subscribe_inputs()
        self.create_service(Trigger, '~/start_collection', self._start_collection)
        self.create_service(Trigger, '~/stop_collection', self._stop_collection)
        self.create_service(Trigger, '~/fit_and_save', self._fit_and_save)
        self._coverage_timer = self.create_timer(self._params['coverage_period'], self._report_coverage)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._diagnostics_timer = self.create_timer(self._params['diagnostics_period'],
                                                    self._publish_diagnostics)

    def _subscribe_inputs(self) -> None:
        self._imu_sub = self.create_subscription(Imu, 'imu/data_raw', self._on_imu,
                                                 own_qos(_INPUT_QOS),
                                                 qos_overriding_options=qos_overrides())
        self.create_subscription(MagneticField, 'imu/mag', self._on_mag, own_qos(_INPUT_QOS),
                                 qos_overriding_options=qos_overrides())

    def outputs_matched(self) -> int:
        """Subscriptions both outputs have matched (DDS matching of this node's own
        publishers, not the ROS graph: a subscription can show in the graph before it
        matches, and samples sent before then are lost)."""
        return min(self._imu_pub.get_subscription_count(),
                   self._mag_pub.get_subscription_count())

    def _subscribe_when_matched(self) -> None:
        wanted = self._params['wait_for_subscribers']
        matched = self.outputs_matched()
        if matched < wanted and time.monotonic() < self._input_wait_deadline:
            return
        self._input_wait_timer.cancel()
        self.destroy_timer(self._input_wait_timer)
        self._input_wait_timer = None
        if matched < wanted:
            self.get_logger().warning(
                f'only {matched} of {wanted} subscriptions matched imu/calibrated/* after '
                f"{self._params['wait_for_subscribers_timeout']:g} s; subscribing anyway")
        else:
            self.get_logger().info(f'imu/calibrated/* matched {matched} subscription(s): '
                                   'subscribing to imu/data_raw and imu/mag')
        self._subscribe_inputs()

    # ------------------------------------------------------------------ calibration state
    @property
    def calibration(self) -> Calibration:
        with self._lock:
            return self._calibration

    @property
    def collecting(self) -> bool:
        return self._collecting

    def _load_at_startup(self) -> None:
        path = self._params['calibration_file']
        if not path:
            self.get_logger().info('no calibration_file: using the calibration parameters'
                                   + (' (identity)' if self._calibration.is_identity() else ''))
            return
        try:
            cal = load_calibration(path)
        except FileNotFoundError:
            self.get_logger().warning(
                f'calibration file {path} not found: using '
                + ('the identity calibration' if self._calibration.is_identity()
                   else 'the calibration parameters')
                + '; call ~/start_collection, rotate the sensor, then ~/fit_and_save')
            return
        except OSError as exc:
            raise CalibrationError(f'cannot read calibration file {path}: {exc.strerror}') from None
        self._apply(cal, source=path)

    def _apply(self, cal: Calibration, source: str) -> None:
        """Make `cal` current, and mirror it in the parameters so that it can be inspected."""
        values = calibration_to_parameters(cal)
        result = self.set_parameters_atomically(
            [Parameter(name, value=value) for name, value in values.items()])
        if not result.successful:
            # Cannot happen for a fitted/loaded calibration (validated already); keep going.
            self.get_logger().warning(f'calibration parameters not updated: {result.reason}')
        with self._lock:
            self._calibration = cal
        self.get_logger().info(f'calibration from {source}:\n' + calibration_summary(cal))

    def _on_parameters(self, new: dict, changed: dict) -> None:
        if 'coverage_period' in changed and hasattr(self, '_coverage_timer'):
            self._coverage_timer.cancel()
            self.destroy_timer(self._coverage_timer)
            self._coverage_timer = self.create_timer(new['coverage_period'], self._report_coverage)
        if 'diagnostics_period' in changed and hasattr(self, '_diagnostics_timer'):
            self._diagnostics_timer.cancel()
            self.destroy_timer(self._diagnostics_timer)
            self._diagnostics_timer = self.create_timer(new['diagnostics_period'],
                                                        self._publish_diagnostics)
        if 'max_points' in changed:
            self._collection.max_points = new['max_points']
        if _CALIBRATION_KEYS & set(changed):
            try:
                cal = calibration_from_parameters(new, where='parameters')
            except InputError as exc:
                raise ParameterError(str(exc)) from None
            with self._lock:
                self._calibration = cal
        self._params = new

    # ------------------------------------------------------------------ streams
    def _scalar(self) -> ScalarCorrection:
        """The current calibration on plain floats (rebuilt when the calibration changes)."""
        cal = self._calibration
        fast = self._fast
        if fast is None or fast.source is not cal:
            fast = self._fast = ScalarCorrection(cal)
        return fast

    def _on_imu(self, msg: Imu) -> None:
        self.received_imu += 1
        w_in, a_in = msg.angular_velocity, msg.linear_acceleration
        gx, gy, gz = w_in.x, w_in.y, w_in.z
        ax, ay, az = a_in.x, a_in.y, a_in.z
        finite = (isfinite(gx) and isfinite(gy) and isfinite(gz) and isfinite(ax)
                  and isfinite(ay) and isfinite(az))
        if not finite:
            self.nonfinite_imu += 1
        with self._lock:
            fast = self._scalar()
            if self._collecting and not finite:
                self._collection.inertial_nonfinite += 1
            elif self._collecting:
                t = self._stamp_or_now(msg.header.stamp)
                if t is not None:
                    self._collect(self._collection.inertial, (t, gx, gy, gz, ax, ay, az))
        # one output message, refilled: publish() serialises at once, and in one process
        # (the pipeline) the next stage uses it before the next sample arrives
        out = self._imu_out_msg
        out.header = msg.header
        out.orientation = msg.orientation
        out.orientation_covariance = msg.orientation_covariance
        w, a = out.angular_velocity, out.linear_acceleration
        w.x, w.y, w.z = fast.gyro(gx, gy, gz)
        out.angular_velocity_covariance = msg.angular_velocity_covariance
        a.x, a.y, a.z = fast.accel(ax, ay, az)
        out.linear_acceleration_covariance = (
            msg.linear_acceleration_covariance if fast.accel_identity else
            _transform_covariance(msg.linear_acceleration_covariance, fast.source.accel_matrix))
        self._imu_pub.publish(out)

    def _on_mag(self, msg: MagneticField) -> None:
        self.received_mag += 1
        f = msg.magnetic_field
        mx, my, mz = f.x, f.y, f.z
        finite = isfinite(mx) and isfinite(my) and isfinite(mz)
        if not finite:
            self.nonfinite_mag += 1
        with self._lock:
            fast = self._scalar()
            if self._collecting and not finite:
                self._collection.mag_nonfinite += 1
            elif self._collecting:
                self._collect(self._collection.mag, (mx, my, mz))
        out = self._mag_out_msg
        out.header = msg.header
        c = out.magnetic_field
        c.x, c.y, c.z = fast.mag(mx, my, mz)
        out.magnetic_field_covariance = (
            msg.magnetic_field_covariance if fast.mag_identity else
            _transform_covariance(msg.magnetic_field_covariance, fast.source.mag_soft_iron))
        self._mag_pub.publish(out)

    def _stamp_or_now(self, stamp):
        """The stamp in s (an unset one: the arrival time); None for an invalid stamp
        (nanosec >= 1e9): counted, and that reading is not collected."""
        ns = stamp_ns(stamp.sec, stamp.nanosec)
        if ns is None:
            self.invalid_stamps += 1
            return None
        return ns * 1e-9 if ns > 0 else time.monotonic()

    def _collect(self, buffer: list, item) -> None:
        if self._collection.full():
            if not self._collection.full_warned:
                self._collection.full_warned = True
                self.get_logger().warning(f'collection holds max_points={self._collection.max_points} '
                                          'readings: further readings are ignored; call ~/fit_and_save')
            return
        buffer.append(item)

    # ------------------------------------------------------------------ coverage
    def coverage_so_far(self) -> float:
        """The coverage of the readings collected so far, as ~/fit_and_save would count it."""
        return self._coverage_now().coverage

    def _coverage_now(self) -> Coverage:
        with self._lock:
            mag = self._collection.mag.array()
        params = self._params
        return collection_coverage(_fit_sample(mag),
                                   field_magnitude=params['field_magnitude'] or None,
                                   min_points=params['min_points'])

    def _report_coverage(self) -> None:
        if not self._collecting:
            return
        worker = self._coverage_worker
        if worker is not None and worker.is_alive():
            return          # the previous figure is still being computed
        self._coverage_worker = threading.Thread(target=self._compute_and_report_coverage,
                                                 name='calibrator-coverage', daemon=True)
        self._coverage_worker.start()

    def _compute_and_report_coverage(self) -> None:
        count = len(self._collection.mag)
        result = self._coverage_now()
        with self._lock:         # destroy_node waits for this thread: never after it
            if not self._collecting or self._destroying:
                return
            self._coverage_pub.publish(Float32(data=float(result.coverage)))
            need = self._params['min_coverage']
            enough = result.coverage >= need and result.shape_known
            self.get_logger().info(
                f'collecting: {count} magnetometer readings, coverage {result.coverage:.0%} '
                f'(need {need:.0%})'
                + ('' if result.shape_known else f', rough: {result.problem}')
                + ('' if enough else ': keep rotating'))

    def destroy_node(self):
        with self._lock:
            self._destroying = True
        worker = self._coverage_worker
        if worker is not None and worker is not threading.current_thread():
            worker.join(timeout=10.0)
        return super().destroy_node()

    # ------------------------------------------------------------------ diagnostics
    def diagnostics_status(self) -> DiagnosticStatus:
        """WARN while nothing is calibrated, after a failed fit, or when non-finite readings
        arrived since the last report; OK otherwise."""
        cal = self.calibration
        parts = [name for name, done in (('magnetometer', cal.mag_calibrated),
                                         ('gyro', cal.gyro_calibrated),
                                         ('accelerometer', cal.accel_calibrated)) if done]
        nonfinite = self.nonfinite_imu + self.nonfinite_mag
        new_nonfinite = nonfinite - self._nonfinite_reported
        self._nonfinite_reported = nonfinite
        problems = []
        if cal.is_identity():
            problems.append('identity calibration (nothing fitted or loaded)')
        if self._last_fit[0] == 'failed':
            problems.append('last fit failed')
        if new_nonfinite:
            problems.append(f'{new_nonfinite} non-finite readings passed on')
        state = 'collecting' if self._collecting else 'applying'
        message = f'{state}; calibrated: {", ".join(parts) or "none"}' + (
            '; ' + '; '.join(problems) if problems else '')
        values = [
            ('state', state),
            ('calibration_date', cal.date or ''),
            ('mag_calibrated', str(cal.mag_calibrated).lower()),
            ('gyro_calibrated', str(cal.gyro_calibrated).lower()),
            ('accel_calibrated', str(cal.accel_calibrated).lower()),
            ('imu_messages', str(self.received_imu)),
            ('mag_messages', str(self.received_mag)),
            ('imu_nonfinite', str(self.nonfinite_imu)),
            ('mag_nonfinite', str(self.nonfinite_mag)),
            ('invalid_stamps', str(self.invalid_stamps)),
            # matched DDS peers: a chain whose links are not connected loses its first samples
            ('input_publishers', str(self._imu_sub.get_publisher_count()
                                      if self._imu_sub is not None else 0)),
            ('output_subscribers', str(self._imu_pub.get_subscription_count())),
            ('collected_mag', str(len(self._collection.mag))),
            ('collected_inertial', str(len(self._collection.inertial))),
            # readings not collected because they were NaN or infinite
            ('collection_mag_nonfinite', str(self._collection.mag_nonfinite)),
            ('collection_inertial_nonfinite', str(self._collection.inertial_nonfinite)),
            ('last_fit', self._last_fit[0]),
            ('last_fit_message', self._last_fit[1]),
        ]
        return diagnostic_status(f'{self.get_name()}: calibration',
                                 DiagnosticStatus.WARN if problems else DiagnosticStatus.OK,
                                 message, values)

    def _publish_diagnostics(self) -> None:
        publish_diagnostics(self, self._diagnostics_pub, self.diagnostics_status())

    # ------------------------------------------------------------------ services
    def _start_collection(self, request, response):
        with self._lock:
            restarted = self._collecting
            self._collection = _Collection(self._params['max_points'])
            self._collecting = True
            self._collection_started = True
        response.success = True
        response.message = (('restarted' if restarted else 'started') + ' collecting: rotate the sensor '
                            'slowly through all orientations; for the gyro bias keep it still a few '
                            'seconds, for the accelerometer rest it on each of its six faces')
        self.get_logger().info(response.message)
        return response

    def _stop_collection(self, request, response):
        with self._lock:
            was = self._collecting
            self._collecting = False
            counts = (len(self._collection.mag), len(self._collection.inertial))
        response.success = was
        response.message = (f'stopped: {counts[0]} magnetometer and {counts[1]} inertial readings, '
                            f'coverage {self.coverage_so_far():.0%}' if was else 'not collecting')
        self.get_logger().info(response.message)
        return response

    def _make_default_folder(self, path: str) -> None:
        """The default calibration_file lives in a folder of this package under ~/.ros: that
        one folder is created when missing. Any other path's folder must exist (a typo must
        not grow a directory tree)."""
        import os
        from imu_position.calibration.config import DEFAULT_CALIBRATION_FILE
        if path != DEFAULT_CALIBRATION_FILE:
            return
        folder = os.path.dirname(os.path.expanduser(path))
        if not os.path.isdir(folder):
            os.makedirs(folder, exist_ok=True)
            self.get_logger().info(f'created {folder} for the default calibration_file')

    def _fit_and_save(self, request, response):
        response = self._fit_and_save_now(response)
        self._last_fit = ('ok' if response.success else 'failed', response.message)
        return response

    def _fit_and_save_now(self, response):
        with self._lock:
            self._collecting = False
            mag = self._collection.mag.array()
            inertial = self._collection.inertial.array()
            mag_nonfinite = self._collection.mag_nonfinite
            previous = self._calibration
            started = self._collection_started
        params = self._params
        response.success = False
        if len(mag) == 0:
            if not started:
                response.message = ('no magnetometer readings collected: call '
                                    '~/start_collection first')
            elif mag_nonfinite:
                response.message = (f'no usable magnetometer readings: all {mag_nonfinite} '
                                    'readings received since ~/start_collection were NaN or '
                                    'infinite (check the sensor and the driver); calibration '
                                    'unchanged')
            else:
                response.message = ('no magnetometer readings arrived since ~/start_collection '
                                    '(is anything publishing imu/mag?); calibration unchanged')
            self.get_logger().error(response.message)
            return response
        mag = _fit_sample(mag)
        rate = _sample_rate(inertial[:, 0]) if len(inertial) > 1 else 0.0
        try:
            result = fit_calibration(mag, inertial[:, 1:4], inertial[:, 4:7], rate,
                                     field_magnitude=params['field_magnitude'] or None,
                                     min_coverage=params['min_coverage'], min_points=params['min_points'],
                                     max_condition=params['max_condition_number'],
                                     previous=previous)
        except CalibrationError as exc:
            response.message = f'fit failed, calibration unchanged: {exc}'
            self.get_logger().error(response.message)
            return response
        path = params['calibration_file']
        if not path:
            response.message = ('calibration_file is empty: start the node with calibration_file '
                                'set to where the calibration should be saved')
            self.get_logger().error(response.message)
            return response
        try:
            self._make_default_folder(path)
            full = save_calibration(path, result.calibration,
                                    comment=f'written by the calibrator node from {len(mag)} magnetometer '
                                            f'and {len(inertial)} inertial readings')
        except (OSError, CalibrationError) as exc:
            reason = getattr(exc, 'strerror', None) or str(exc)
            response.message = f'cannot write {path}: {reason}; calibration unchanged'
            self.get_logger().error(response.message)
            return response
        self._apply(result.calibration, source=full)
        response.success = True
        response.message = (f'saved {full} and applied. ' + calibration_summary(result.calibration).replace('\n', '; ')
                            + ''.join(f'; note: {n}' for n in result.notes))
        return response


def _sample_rate(stamps: np.ndarray) -> float:
    """Rate from the median positive stamp step; 0 when stamps say nothing."""
    steps = np.diff(stamps)
    steps = steps[steps > 0]
    if len(steps) == 0:
        return 0.0
    step = float(np.median(steps))
    return 1.0 / step if step > 0 and math.isfinite(step) else 0.0


def main(args=None) -> int:
    # ParameterError or CalibrationError at start-up: one clear line, exit 2
    return run_node(NODE_NAME, CalibratorNode, args=args, start_errors=(InputError,),
                    parameters={NODE_NAME: [s.name for s in CALIBRATOR_PARAMETERS]},
                    make_executor=lambda node: make_executor(
                        executor_for(node.get_parameter('executor').value, live_device=False)))


if __name__ == '__main__':
    sys.exit(main())
