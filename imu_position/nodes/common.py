"""Small helpers shared by the nodes: QoS profiles, stamps, the console scripts' main loop
(run_node: start, spin, and stop cleanly on SIGINT/SIGTERM)."""
from __future__ import annotations

import math
import os
import signal
import sys
import threading
import time
from typing import Callable, Optional

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.qos import (HistoryPolicy, QoSProfile, ReliabilityPolicy, DurabilityPolicy,
                       qos_profile_sensor_data)
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy_impl
from rclpy.signals import SignalHandlerOptions

RCLError = _rclpy_impl.RCLError

# REP 145 / sensor drivers: best effort, keep last. Subscribers use this so that both
# reliable and best-effort publishers (bags, other drivers) connect.
SENSOR_QOS = qos_profile_sensor_data

# Publishers of sensor streams are reliable so that a reliable subscriber (e.g. a
# recorder) loses nothing, and best-effort subscribers still match.
RELIABLE_SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                                 reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.VOLATILE)

# The ROS 2 standard way to change a topic's QoS at start-up without code: parameters
# qos_overrides./<topic>.<publisher|subscription>.<reliability|depth|history|durability>
# (read only, e.g. a reliable input for a lossless replay into a slow process).
# rclpy writes the overridden policies into the profile object it is given, so every
# entity with overrides gets a copy of its own (else one override leaks into the next).
def qos_overrides():
    return QoSOverridingOptions.with_default_policies()


def own_qos(profile: QoSProfile) -> QoSProfile:
    return QoSProfile(history=profile.history, depth=profile.depth,
                      reliability=profile.reliability, durability=profile.durability,
                      deadline=profile.deadline, lifespan=profile.lifespan,
                      liveliness=profile.liveliness,
                      liveliness_lease_duration=profile.liveliness_lease_duration)


LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


def seconds_to_stamp(t: float) -> Time:
    sec = math.floor(t)
    nsec = int(round((t - sec) * 1e9))
    if nsec >= 1_000_000_000:
        sec += 1
        nsec -= 1_000_000_000
    return Time(sec=int(sec), nanosec=nsec)


def diagnostic_status(name: str, level: bytes, message: str, values, hardware_id: str = ''
                      ) -> DiagnosticStatus:
    """One DiagnosticStatus; values are (key, text) pairs."""
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=k, value=v) for k, v in values])


def publish_diagnostics(node, publisher, *statuses: DiagnosticStatus) -> None:
    """Publish the statuses as one DiagnosticArray stamped with the node's clock."""
    array = DiagnosticArray(status=list(statuses))
    array.header.stamp = node.get_clock().now().to_msg()
    publisher.publish(array)


class StopRequest:
    """SIGINT and SIGTERM as a request to stop, taken by the main loop between two spins.

    rclpy's own handlers shut the context down inside the signal, while a callback may be
    publishing or the executor building its wait set: that is the RCLError "context is not
    valid" of an unlucky Ctrl-C, and an EventsExecutor aborting. Here the context stays valid
    until the node is destroyed, in order. A second signal within repeat_window seconds is the
    same request (a process group signalled by the terminal and by `ros2 launch` at once); a
    later one exits at once (os._exit) for a stop that hangs."""

    def __init__(self, name: str, repeat_window: float = 1.0):
        self.name = name
        self.repeat_window = repeat_window
        self.event = threading.Event()
        self.signal_name: Optional[str] = None
        self._first: Optional[float] = None
        self._previous = {}

    def install(self) -> 'StopRequest':
        for signum in (signal.SIGINT, signal.SIGTERM):
            self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def restore(self) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous.clear()

    @property
    def requested(self) -> bool:
        return self.event.is_set()

    def _handle(self, signum, frame) -> None:
        now = time.monotonic()
        if self._first is None:
            self._first = now
            self.signal_name = signal.Signals(signum).name
            self.event.set()
            return
        if now - self._first > self.repeat_window:
            os.write(2, f'{self.name}: {signal.Signals(signum).name} again while stopping: '
                        f'exiting now\n'.encode())
            os._exit(128 + signum)


def make_executor(kind: str, context=None):
    """The executor of an `executor` parameter (imu_position.parameters.EXECUTOR_PARAMETER):
    'events', rclpy.experimental.EventsExecutor (far less overhead per message; only ever
    driven by spin_once(timeout) here, which avoids its known traps), else single-threaded."""
    if kind == 'events':
        try:
            from rclpy.experimental import EventsExecutor
            return EventsExecutor(context=context)
        except ImportError:       # an rclpy without it: say so, do not fall back silently
            rclpy.logging.get_logger('imu_position').warning(
                'this rclpy has no rclpy.experimental.EventsExecutor: spinning single-threaded '
                '(more CPU per message)')
    return rclpy.executors.SingleThreadedExecutor(context=context)


def run_node(name: str, make_node: Callable, args=None, start_errors: tuple = (),
             make_executor: Optional[Callable] = None,
             finished: Optional[Callable[[object], bool]] = None,
             parameters: Optional[dict] = None) -> int:
    """The main() of a console script: check the ROS arguments, init rclpy, build the node
    (make_node may also return a list of nodes, all spun by one executor; the first one
    logs), spin until SIGINT/SIGTERM (or until finished(node)), then destroy the nodes and
    shut down, in that order. Exit 0 on a signal, also one that arrives while the node is
    still starting (e.g. the estimator loading or compiling its kernel: a KeyboardInterrupt
    there, one line, no traceback); exit 2 with one line for a start-up error of
    start_errors, a params file rcl would choke on, or an argument rcl refuses.
    parameters: node name -> the parameter names it declares (imu_position.ros_arguments:
    the params files are checked before rcl reads them, unknown names warned about)."""
    made = None
    nodes: list = []
    executors: list = []    # the one executor, held only here: tear_down drops it
    context = None
    stop = StopRequest(name)
    # Until the node exists a signal is a KeyboardInterrupt, which stops a long start wherever
    # it is; also when SIGINT came ignored (a background job of a script: rclpy's own handlers
    # override that as well), and for SIGTERM. It is noted too: raised inside a callback whose
    # exceptions Python ignores (an import lock's weakref callback), it would be lost.
    interrupted: list = []

    def interrupt_start(signum, frame):
        interrupted.append(signum)
        raise KeyboardInterrupt

    starting = {signum: signal.signal(signum, interrupt_start)
                for signum in (signal.SIGINT, signal.SIGTERM)}
    try:
        from imu_position.ros_arguments import (RosArgumentError, check_ros_arguments,
                                                package_parameter_names)
        try:
            warnings = (check_ros_arguments(sys.argv if args is None else args, parameters,
                                            package_parameter_names()) if parameters else [])
        except RosArgumentError as exc:
            print(f'{name}: error: {" ".join(str(exc).split())}', file=sys.stderr)
            return 2
        try:
            with _stderr_kept_back() as kept:
                # rclpy's signal handlers stay out (see StopRequest)
                rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        except RCLError as exc:          # an argument rcl refuses: its reason, one line
            reason = str(exc).split(', at /')[0].splitlines()[0]
            print(f'{name}: error: {reason}', file=sys.stderr)
            return 2
        sys.stderr.write(kept.text)      # whatever rcl said while it started fine
        context = rclpy.get_default_context()
        try:
            made = make_node()
        except start_errors as exc:
            print(f'{name}: error: {" ".join(str(exc).split())}', file=sys.stderr)
            return 2
        except MemoryError:         # e.g. a log_file too large for the memory left
            print(f'{name}: error: out of memory while starting (a log_file too large for '
                  'the memory this process may use?)', file=sys.stderr)
            return 2
        nodes = list(made) if isinstance(made, (list, tuple)) else [made]
        for line in warnings:
            nodes[0].get_logger().warning(line)
        stop.install()
        if interrupted:                 # a signal whose KeyboardInterrupt was swallowed
            raise KeyboardInterrupt
        executors.append(make_executor(made) if make_executor is not None
                         else rclpy.executors.SingleThreadedExecutor())
        for node in nodes:
            executors[0].add_node(node)
        try:
            while not stop.requested and rclpy.ok():
                executors[0].spin_once(timeout_sec=0.1)
                if finished is not None and finished(made):
                    break
        except rclpy.executors.ExternalShutdownException:
            pass
        if stop.requested:
            nodes[0].get_logger().info(f'{stop.signal_name}: stopping')
    except KeyboardInterrupt:
        print(f'{name}: interrupted while starting', file=sys.stderr)
    finally:
        made = None
        tear_down(executors, nodes, context)
        context = None
        stop.restore()
        for signum, handler in starting.items():
            signal.signal(signum, handler)
    return 0


TEARDOWN_TIMEOUT = 10.0     # s: a stop that takes longer is stuck (it takes well under 1 s)


def tear_down(executors: list, nodes: list, context, timeout: float = TEARDOWN_TIMEOUT) -> None:
    """Stop a console script's ROS side in order, each step done before the next: the executor
    (its callbacks and timer threads gone), the nodes, then the context, whose DDS participant
    is deleted here, in that order, not whenever the garbage collector frees the last handle
    (possibly during the interpreter's finalisation). Bounded: a step stuck in the middleware
    for `timeout` seconds dumps every thread's stack to stderr and exits 1 (faulthandler's own
    thread, which needs no GIL: a call stuck in C may hold it). Empties `executors` and
    `nodes`, the only references the caller keeps."""
    import faulthandler
    import gc
    faulthandler.dump_traceback_later(timeout, exit=True, file=2)      # fd 2: also under capture
    try:
        while executors:
            executor = executors.pop()
            for node in nodes:
                executor.remove_node(node)
            executor.shutdown(timeout_sec=1.0)
            del executor        # its destructor (timer threads) runs now, the context still up
        while nodes:
            node = nodes.pop()
            try:
                node.destroy_node()
            except KeyboardInterrupt:
                pass
            del node
        gc.collect()            # a node's own reference cycles still hold its handles
        rclpy.try_shutdown()
        if context is not None:
            context.try_shutdown()
            context.destroy()
    finally:
        faulthandler.cancel_dump_traceback_later()


class _stderr_kept_back:
    """What is written to file descriptor 2 inside the block (rcl's own "[ERROR] Failed to
    parse global arguments", before the RCLError that says why) is kept in .text instead."""

    def __enter__(self):
        import tempfile
        sys.stderr.flush()
        self._file = tempfile.TemporaryFile()
        self._saved = os.dup(2)
        os.dup2(self._file.fileno(), 2)
        self.text = ''
        return self

    def __exit__(self, *exc):
        os.dup2(self._saved, 2)
        os.close(self._saved)
        self._file.seek(0)
        self.text = self._file.read().decode('utf-8', 'replace')
        self._file.close()
        return False
