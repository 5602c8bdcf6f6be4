"""The `driver` node: an x-IMU on a serial port, an x-IMU3 (serial, TCP, UDP: the loop is
imu_position.driver.session), or a recorded log, as REP 145 topics.

Publishes (reliable, keep last `queue_depth`; best-effort subscribers match too):
  imu/data_raw            sensor_msgs/Imu                 gyro (rad/s), accel (m/s^2);
                                                          orientation_covariance[0] = -1
  imu/mag                 sensor_msgs/MagneticField       field (T), only NEW readings;
                                                          saturated readings are counted, not sent
  imu/device_orientation  geometry_msgs/QuaternionStamped the device's on-board AHRS (sensor ->
                                                          ENU), when the stream carries it
  /diagnostics            diagnostic_msgs/DiagnosticArray packet rates and counts, rejected frames
                                                          by reason, gaps, reconnects, saturations
Stamps come from the sample clock, never from arrival time:
  * file: ROS time at the start + n / sample_rate for the n-th sample sent (across loops);
  * serial: the device clock mapped onto the ROS clock by imu_position.driver.clock
    (rate estimated, offset steered by a bounded slew, monotonic; see that module).
Serial: imu_position.driver.serial_loop (the port is reopened with exponential backoff
whenever it fails or vanishes; the node never restarts, and logs once per change of state). Replay: rate_factor, loop,
start/stop offsets; rate_factor 0 sends one sample per executor cycle (at most
max_fast_rate per second), so a default-depth subscriber on the same executor loses
nothing, and one in another process gets evenly spaced messages (docs/driver.md).
Parameters: imu_position/driver/config.py (config/driver.yaml).
"""
from __future__ import annotations

import collections
import os
import sys
import threading
import time

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)
from sensor_msgs.msg import Imu, MagneticField

from imu_position.driver import status as st
from imu_position.driver.config import DRIVER_PARAMETERS, cross_check, executor_kind
from imu_position.driver.replay import (ConsumerGate, ReplayClock, ReplayStamps, iterate,
                                        orientation_changes, samples_per_tick, schedule_lead,
                                        select_rows, tick_period)
from imu_position.driver.status import DriverStatus
from imu_position.driver.serial_loop import SerialReader
from imu_position.driver.stream import InertialSample
from imu_position.errors import InputError
from imu_position.nodes.common import (diagnostic_status, make_executor, own_qos,
                                       publish_diagnostics, qos_overrides, run_node)
from imu_position.nodes.ros_parameters import declare_parameters

NODE_NAME = 'driver'
_SERIAL_KEYS = ('port', 'baudrate', 'rtscts', 'xonxoff', 'host', 'tcp_port', 'udp_port',
                'udp_bind_address', 'udp_device_port', 'ximu3_rtscts')
_MAX_BACKLOG = 100_000      # samples waiting for the executor (~6 min at 256 Hz)


def _stamp(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _diagonal(stddev: float) -> list:
    """Covariance diagonal from a standard deviation; 0 means unknown: all zeros (REP 145)."""
    v = float(stddev) ** 2
    return [v, 0.0, 0.0, 0.0, v, 0.0, 0.0, 0.0, v]


def _message_class(type_name: str):
    """The rclpy class of 'pkg/msg/Name'."""
    import importlib
    package, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


class DriverNode(Node):
    def __init__(self, node_name: str = NODE_NAME, **kwargs):
        super().__init__(node_name, **kwargs)
        self._values = declare_parameters(self, DRIVER_PARAMETERS, on_change=self._on_change,
                                          cross_check=cross_check)
        v = self._values
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=v['queue_depth'],
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
        self.imu_pub = self.create_publisher(Imu, 'imu/data_raw', own_qos(qos),
                                             qos_overriding_options=qos_overrides())
        self.mag_pub = self.create_publisher(MagneticField, 'imu/mag', own_qos(qos),
                                             qos_overriding_options=qos_overrides())
        self.orientation_pub = self.create_publisher(QuaternionStamped, 'imu/device_orientation',
                                                     qos)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._imu_msg = Imu()
        self._imu_msg.orientation_covariance[0] = -1.0     # no orientation in data_raw (REP 145)
        self._mag_msg = MagneticField()
        self._orientation_msg = QuaternionStamped()
        self._stamp_msg = Time()
        self._covariances()
        self.done = threading.Event()           # replay finished (not looping)
        self._stop = threading.Event()
        self._reconnect = threading.Event()
        self._rate_changed = threading.Event()
        self._unacked = {}                      # publisher -> messages since the last ack wait
        self._log = None
        if v['source'] == 'file':
            self._log = self._load_log()
            hardware_id = os.path.basename(v['log_file'])
            self.status = DriverStatus(hardware_id, self._log.sample_rate, v['data_timeout'])
            decoder = self._log.meta.get('decoder') or {}
            self.status.set_packets(decoder.get('accepted', {'samples': len(self._log)}),
                                    decoder.get('rejected', {}), decoder.get('bytes_in', 0))
            self.status.set_counts({key: int(self._log.meta.get(key, 0))
                                    for key in ('mag_repeated', 'mag_saturated')})
            from imu_position.driver.ximu3_live import replay_diagnostics
            replay_diagnostics(self._log.meta, self.status)
        else:
            self.status = DriverStatus(v['port'], v['sample_rate'], v['data_timeout'])
        self._diagnostics_timer = self.create_timer(v['diagnostics_period'],
                                                    self._publish_diagnostics)
        self._worker = None
        self._replay_timer = None
        self.automatic_samples_per_tick = 0     # samples_per_tick 0: the pipeline's, if set
        if self._log is not None:
            self._start_replay()
        else:
            self._queue = collections.deque()
            self._wake = self.create_guard_condition(self._publish_queued)
            self._serial = SerialReader(lambda: self._values, self.status, self.get_logger(),
                                        lambda: self.get_clock().now().nanoseconds,
                                        self._enqueue, self._wake.trigger, self._stop,
                                        self._reconnect)
            x_imu = v['source'] == 'serial' and v['device'] == 'ximu'
            self._worker = threading.Thread(target=self._guarded, args=(
                self._serial.run if x_imu else self._run_live,), name='driver-live', daemon=True)
            self._worker.start()

    # ------------------------------------------------------------------ parameters
    def _load_log(self):
        import logging
        from imu_position.estimator.stream import CoreLogBridge
        from imu_position.io.logs import load_log
        v = self._values
        # what the loader notes (a clock that jumps back, a cut file) goes to this node's log
        bridge = CoreLogBridge(self.get_logger())
        loader_log = logging.getLogger('imu_position.io')
        loader_log.addHandler(bridge)
        try:
            log = load_log(v['log_file'], sample_rate=v['sample_rate'],
                           mag_scale=v['ximu3_mag_scale'],
                           axes_convention=v['ximu3_axes_convention'])
        finally:
            loader_log.removeHandler(bridge)
        if len(select_rows(log, v['start_offset'], v['stop_offset'])) == 0:
            raise InputError(f"{v['log_file']}: no samples between start_offset "
                             f"{v['start_offset']:g} s and stop_offset {v['stop_offset']:g} s "
                             f'(the log lasts {len(log) / log.sample_rate:.3f} s)')
        self.get_logger().info(
            f"replaying {v['log_file']}: {len(log)} samples at {log.sample_rate:g} Hz "
            f"({log.meta.get('sample_rate_source', 'rate given')}), rate_factor "
            f"{v['rate_factor']:g}{', looping' if v['loop'] else ''}")
        return log

    def _on_change(self, new: dict, changes: dict) -> None:
        old = self._values
        self._values = new
        self._covariances()
        if 'rate_factor' in changes and changes['rate_factor'] != old['rate_factor']:
            self._rate_changed.set()
        if self._replay_timer is not None and any(
                k in changes and new[k] != old[k]
                for k in ('rate_factor', 'max_fast_rate', 'samples_per_tick')):
            self._retime_replay()
        if any(k in changes and new[k] != old[k] for k in _SERIAL_KEYS):
            self._reconnect.set()
        if 'diagnostics_period' in changes and new['diagnostics_period'] != old['diagnostics_period']:
            self._diagnostics_timer.cancel()
            self.destroy_timer(self._diagnostics_timer)
            self._diagnostics_timer = self.create_timer(new['diagnostics_period'],
                                                        self._publish_diagnostics)
        if 'data_timeout' in changes:
            self.status.data_timeout = new['data_timeout']

    def _covariances(self) -> None:
        v = self._values
        self._gyro_cov = _diagonal(v['gyro_stddev'])
        self._accel_cov = _diagonal(v['accel_stddev'])
        self._mag_cov = _diagonal(v['mag_stddev'])
        # set once on the reused messages (a run-time change applies from the next sample)
        self._imu_msg.angular_velocity_covariance = self._gyro_cov
        self._imu_msg.linear_acceleration_covariance = self._accel_cov
        self._mag_msg.magnetic_field_covariance = self._mag_cov

    # ------------------------------------------------------------------ publishing
    def _publish_sample(self, sample, stamp_ns: int) -> None:
        # One message object per topic, refilled for every sample: publish() serializes at
        # once, and not allocating ~10 objects per sample keeps the garbage collector (and
        # its pauses, which starve in-process subscribers) out of the fast replay.
        v = self._values
        stamp = self._stamp_of(stamp_ns)
        msg = self._imu_msg
        msg.header.stamp = stamp
        msg.header.frame_id = v['frame_id']
        g, a = sample.gyro, sample.accel
        w, acc = msg.angular_velocity, msg.linear_acceleration
        w.x, w.y, w.z = g[0], g[1], g[2]
        acc.x, acc.y, acc.z = a[0], a[1], a[2]
        self.imu_pub.publish(msg)
        self.status.count('published_imu')
        self._flow(self.imu_pub)
        m = sample.mag
        if m is not None:
            mag = self._mag_msg
            mag.header.stamp = stamp
            mag.header.frame_id = v['frame_id']
            f = mag.magnetic_field
            f.x, f.y, f.z = m[0], m[1], m[2]
            self.mag_pub.publish(mag)
            self.status.count('published_mag')

    def _stamp_of(self, ns: int) -> Time:
        stamp = self._stamp_msg
        stamp.sec, stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
        return stamp

    def _publish_orientation(self, q, stamp_ns: int) -> None:
        # nobody takes it (as in the one-process pipeline, unless asked): nothing to fill
        if not self._values['publish_device_orientation'] or \
                not self.orientation_pub.get_subscription_count():
            return
        if self._values['world_frame'] != 'enu':
            from imu_position.driver.ximu3_live import to_world_frame
            q = to_world_frame(q, self._values['world_frame'])
        msg = self._orientation_msg
        msg.header.stamp = self._stamp_of(stamp_ns)
        msg.header.frame_id = self._values['orientation_frame_id']
        o = msg.quaternion
        o.w, o.x, o.y, o.z = float(q[0]), float(q[1]), float(q[2]), float(q[3])
        self.orientation_pub.publish(msg)
        self.status.count('published_orientation')

    def _flow(self, publisher) -> None:
        """Flow control: every queue_depth messages, wait until reliable subscribers have them.

        Waiting exactly when the keep-last history is full matters: Fast DDS then asks the
        readers for an acknowledgement at once (measured: ~5 ms), while a wait on a partly
        filled history can sit until the periodic heartbeat (seconds)."""
        v = self._values
        if not v['flow_control']:
            return
        n = self._unacked.get(publisher, 0) + 1
        if n < v['queue_depth']:
            self._unacked[publisher] = n
            return
        self._unacked[publisher] = 0
        if not publisher.wait_for_all_acked(Duration(seconds=v['ack_timeout'])):
            self.status.count('ack_timeouts')

    def _publish_diagnostics(self) -> None:
        report = self.status.report(time.monotonic())
        publish_diagnostics(self, self.diagnostics_pub, diagnostic_status(
            f'{self.get_name()}: x-IMU {self._values["source"]}', bytes([report.level]),
            report.message, report.values, hardware_id=self.status.hardware_id))

    # ------------------------------------------------------------------ workers
    def _guarded(self, target) -> None:
        try:
            target()
        except Exception as exc:        # a bug must not leave a silent, half-dead node
            if self._stop.is_set() or not self.context.ok():
                return
            self.status.set_state(st.FAILED, f'{type(exc).__name__}: {exc}')
            self.get_logger().error(f'driver worker stopped: {type(exc).__name__}: {exc}')
            raise

    # Replay runs in the executor, one sample per timer tick, not in a thread of its own.
    # A subscriber in the same process on the same executor is then served between two
    # samples, so it never falls behind however loaded the host is; subscribers elsewhere
    # get evenly spaced messages at max_fast_rate (see imu_position.driver.replay).
    def _start_replay(self) -> None:
        log, v = self._log, self._values
        self._rows = select_rows(log, v['start_offset'], v['stop_offset'])
        self._items = iterate(self._rows, v['loop'], lambda: self._values['loop'])
        self._new_orientation = orientation_changes(log.orientation)
        self._have_orientation = bool(self._new_orientation.any())
        self._has_mag = bool(np.isfinite(log.mag[self._rows.start:self._rows.stop]).any())
        self._period_ns = 1e9 / log.sample_rate
        self._stamps = ReplayStamps(log, self._rows)      # x-IMU3 logs: their own times
        self._pending_item = None
        self._previous_ns = None
        self._replay_clock = None
        self._start_ns = None
        self._wait_deadline = time.monotonic() + v['wait_for_subscribers_timeout']
        self._gate = None
        if v['pace_topic']:
            self._gate = ConsumerGate(v['pace_window'], v['pace_timeout'])
            self._pace_sub = self.create_subscription(
                _message_class(v['pace_topic_type']), v['pace_topic'], self._on_consumer_output,
                qos_profile_sensor_data)
            # wakes a replay that the gate parked, and enforces pace_timeout
            self._pace_timer = self.create_timer(0.05, self._wake_paced_replay)
            self._parked = False
        if v['wait_for_subscribers'] > 0 or v['wait_for_topic']:
            self.status.set_state(st.WAITING)
        self._replay_timer = self.create_timer(self._tick_period(), self._replay_tick)

    def samples_per_tick(self) -> int:
        """Samples a replay tick may send (driver.replay.samples_per_tick)."""
        v = self._values
        return samples_per_tick(v['samples_per_tick'], self.automatic_samples_per_tick,
                                v['rate_factor'])

    def _schedule_lead(self) -> float:
        return schedule_lead(self._log.sample_rate, self._values['rate_factor'])

    def set_automatic_samples_per_tick(self, n: int) -> None:
        """What samples_per_tick 0 means (the one-process pipeline's choice; 0: the driver's)."""
        if n != self.automatic_samples_per_tick:
            self.automatic_samples_per_tick = n
            if self._replay_timer is not None and not self._values['samples_per_tick']:
                self._retime_replay()

    def _tick_period(self) -> float:
        v = self._values
        return tick_period(self.samples_per_tick(), self._log.sample_rate, v['rate_factor'],
                           v['max_fast_rate'])

    def _retime_replay(self) -> None:
        self._replay_timer.cancel()
        self.destroy_timer(self._replay_timer)
        self._replay_timer = self.create_timer(self._tick_period(), self._replay_tick)

    def _replay_tick(self) -> None:
        try:
            for _ in range(self.samples_per_tick()):
                if not self._replay_step():
                    break
        except Exception as exc:        # a bug must not take the executor (and its nodes) down
            self._replay_timer.cancel()
            self.status.set_state(st.FAILED, f'{type(exc).__name__}: {exc}')
            self.get_logger().error(f'replay stopped: {type(exc).__name__}: {exc}')

    def _replay_step(self) -> bool:
        """Send the next sample if it is due; True when one was sent."""
        v = self._values
        if self._start_ns is None:
            wanted = v['wait_for_subscribers']
            topic = v['wait_for_topic']
            matched = self.matched_subscribers()
            missing = wanted > 0 and matched < wanted
            absent = bool(topic) and not self.topic_has_subscriber(topic)
            if missing or absent:
                if time.monotonic() < self._wait_deadline:
                    return
                self.get_logger().warning(
                    (f'only {matched} of {wanted} subscribers matched'
                     if missing else f'no subscription on {topic}')
                    + f" after {v['wait_for_subscribers_timeout']:g} s; starting anyway")
            # the schedule (and the stamps) start a little before this tick (schedule_lead)
            lead = self._schedule_lead()
            self._start_ns = self.get_clock().now().nanoseconds - round(lead * 1e9)
            self._replay_clock = ReplayClock(self._log.sample_rate, v['rate_factor'],
                                             time.monotonic() - lead)
            self.status.set_state(st.REPLAYING)
        clock = self._replay_clock
        item = self._pending_item
        if item is None:
            item = next(self._items, None)
            if item is None:
                self._finish_replay()
                return
        now = time.monotonic()
        if self._rate_changed.is_set():
            self._rate_changed.clear()
            clock.set_rate_factor(v['rate_factor'], item.count, now - self._schedule_lead())
        due = clock.due(item.count)
        if due is not None:
            if now < due:
                self._pending_item = item
                return
            clock.rebase_if_late(item.count, now)
        gate = self._gate
        if gate is not None:
            gate.window = v['pace_window']
            if not gate.may_send(item.count, now):
                # park the replay timer (it may tick every cycle) until the consumer moves
                self._pending_item = item
                self._replay_timer.cancel()
                self._parked = True
                return
            if gate.timeouts != self.status.counts.get('pace_timeouts', 0):
                self.status.set_counts({'pace_timeouts': gate.timeouts})
        self._pending_item = None
        self._send_row(item)
        return True

    def matched_subscribers(self) -> int:
        """Subscriptions that both imu/data_raw and (when the log has readings) imu/mag have
        matched: DDS matching of the publishers whose samples must arrive, not the graph."""
        count = self.imu_pub.get_subscription_count()
        if self._has_mag:
            count = min(count, self.mag_pub.get_subscription_count())
        return count

    def topic_has_subscriber(self, topic: str) -> bool:
        """wait_for_topic's test: the ROS graph shows a subscription on `topic`. (The
        one-process pipeline replaces it by its own publisher's matched count.)"""
        return self.count_subscribers(topic) > 0

    def _on_consumer_output(self, msg) -> None:
        if self._start_ns is None:
            return
        stamp = msg.header.stamp
        self._gate.progress(self._start_ns, self._period_ns,
                            stamp.sec * 1_000_000_000 + stamp.nanosec, time.monotonic())
        self._wake_paced_replay()

    def _wake_paced_replay(self) -> None:
        if not self._parked or self.done.is_set():
            return
        item = self._pending_item
        if item is None or self._gate.ready(item.count, time.monotonic()):
            self._parked = False
            self._replay_timer.reset()

    def _send_row(self, item) -> None:
        log, r = self._log, item.row
        stamp_ns = self._start_ns + self._stamps.offset_ns(item)
        g, a, m = log.gyro[r], log.accel[r], log.mag[r]
        mag = None if (m[0] != m[0] or m[1] != m[1] or m[2] != m[2]) else \
            (float(m[0]), float(m[1]), float(m[2]))
        sample = InertialSample(item.count, (float(g[0]), float(g[1]), float(g[2])),
                                (float(a[0]), float(a[1]), float(a[2])), mag)
        if self._have_orientation and self._new_orientation[r]:
            # the quaternion packet follows the inertial packet of the previous tick
            self._publish_orientation(log.orientation[r], self._previous_ns
                                      if self._previous_ns is not None else stamp_ns)
        self._publish_sample(sample, stamp_ns)
        self._previous_ns = stamp_ns
        self.status.data_seen(time.monotonic())

    def _finish_replay(self) -> None:
        self._replay_timer.cancel()
        self._drain()
        self.status.set_state(st.FINISHED)
        self.get_logger().info(f"replay finished: {self.status.counts['published_imu']} "
                               f"inertial samples published")
        self.done.set()

    def _drain(self) -> None:
        """Wait until the last messages are acknowledged (bounded), then reset the counters."""
        if not self._values['flow_control']:
            return
        for pub in (self.imu_pub, self.mag_pub, self.orientation_pub):
            if self._unacked.get(pub):
                pub.wait_for_all_acked(Duration(seconds=self._values['ack_timeout']))
                self._unacked[pub] = 0

    # The serial thread only reads, decodes and stamps; the executor publishes, one sample
    # per cycle (like the replay), so a burst read after a host stall reaches subscribers
    # on the same executor one by one instead of overflowing their depth-10 queues.
    def _enqueue(self, item) -> None:
        queue = self._queue
        if len(queue) >= _MAX_BACKLOG:
            queue.popleft()
            self.status.count('dropped_backlog')
        queue.append(item)

    def _publish_queued(self) -> None:
        queue = self._queue
        try:
            item, stamp_ns = queue.popleft()
        except IndexError:
            return
        if type(item) is InertialSample:
            self._publish_sample(item, stamp_ns)
        elif hasattr(item, 'field'):            # an x-IMU3 magnetometer reading
            self._publish_mag(item.field, stamp_ns)
        else:
            self._publish_orientation(item, stamp_ns)
        if queue:
            self._wake.trigger()          # the rest after the executor's next cycle

    # x-IMU3 (serial, tcp, udp) and device auto-detection: imu_position.driver.session
    def _run_live(self) -> None:
        from imu_position.driver.session import run_session, source_from_parameters, source_name
        from imu_position.driver.ximu3_live import Ximu3Device

        def sink(items):
            for item in items:
                self._enqueue(item)
            self._wake.trigger()

        base_ns = self.get_clock().now().nanoseconds
        values = lambda: self._values  # noqa: E731
        make_device = lambda: Ximu3Device(values, self.status, self.get_logger(),  # noqa: E731
                                          base_ns)
        auto = self._values['device'] == 'auto' and self._values['source'] == 'serial'
        found = run_session(lambda: source_from_parameters(self._values),
                            None if auto else make_device(), sink, self.status, values,
                            self._stop, self._reconnect, self.get_logger(),
                            lambda: self.get_clock().now().nanoseconds,
                            lambda: source_name(self._values), make_device=make_device)
        if found == 'ximu' and not self._stop.is_set():
            self._serial.run()          # auto-detection found an x-IMU

    def _publish_mag(self, field, stamp_ns: int) -> None:
        mag = self._mag_msg
        mag.header.stamp = self._stamp_of(stamp_ns)
        mag.header.frame_id = self._values['frame_id']
        f = mag.magnetic_field
        f.x, f.y, f.z = field[0], field[1], field[2]
        self.mag_pub.publish(mag)
        self.status.count('published_mag')

    # ------------------------------------------------------------------ shutdown
    def destroy_node(self):
        self._stop.set()
        self._reconnect.set()
        if self._replay_timer is not None:
            self._replay_timer.cancel()
        if self._worker is not None and self._worker.is_alive() and \
                threading.current_thread() is not self._worker:
            self._worker.join(timeout=5.0)
        return super().destroy_node()


def main(args=None) -> int:
    # ParameterError, unreadable log: one clear line, exit 2
    return run_node(NODE_NAME, DriverNode, args=args, start_errors=(InputError,),
                    parameters={NODE_NAME: [s.name for s in DRIVER_PARAMETERS]},
                    make_executor=lambda node: make_executor(executor_kind(node._values)),
                    finished=lambda node: node.done.is_set()
                    and node._values['shutdown_when_done'])


if __name__ == '__main__':
    sys.exit(main())
