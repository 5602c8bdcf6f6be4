"""`imu-position demo`: the main job. Replays the shipped data through the real driver and
estimator nodes and shows what comes out.

1. The simulated paper bench (bags/paper_bench_source/paper_bench.BIN: 4 x 10 cm forward,
   40 cm back, twice, with exact truth): the driver node replays the .BIN, the estimator
   node estimates, a collector node records pose, path and stationary from the topics.
   Printed: per-step displacement errors, return-to-start, end error, drift, orientation
   errors against the truth.
2. The real x-IMU log (bags/ximu_straight_line, made from test/data/ximu/straightLine.BIN,
   a foot-mounted x-IMU on a walk in a straight line): distance walked, final pose.

A plot of both goes to <out-dir>/demo.png (default out/demo.png).

All nodes run in this process on one executor (DDS on loopback: scripts/demo.sh sources
scripts/ros-env.sh). "As fast as possible" is closed-loop: the driver publishes the next
sample as soon as the estimator has published all but `--window` of the earlier ones on
imu/data (the driver's pace_topic; default
half its input queue, input_queue_depth), so the estimator's best-effort sensor-data
subscription never overflows, however busy the machine is; the number of lost samples
is counted and printed (it must be 0).
rclpy is imported only when the command runs.
"""
from __future__ import annotations

import math
import os
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, List, Optional

import numpy as np

from imu_position.errors import InputError

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BENCH_BIN = os.path.join('bags', 'paper_bench_source', 'paper_bench.BIN')
BENCH_TRUTH = os.path.join('bags', 'paper_bench_source', 'paper_bench_truth.csv')
BENCH_BAG = os.path.join('bags', 'paper_bench')
REAL_BAG = os.path.join('bags', 'ximu_straight_line')
OUTPUT_TOPICS = ('/pose', '/odom', '/path', '/stationary', '/imu/data')

# Each part runs with the motion profile that fits it (config/profiles/): the simulated bench
# is a linear unit (rail); the real log is a foot-mounted walk (foot: a stance on every step,
# ZUPT per stance, level strides stay level).
BENCH_PROFILE = {'motion_profile': 'rail'}
WALKING_PROFILE = {'motion_profile': 'foot'}
DRIVER_YAML = os.path.join('config', 'driver.yaml')


def package_file(relative: str) -> str:
    """A shipped file: from the source tree (pip -e / checkout), else the ament share dir."""
    here = os.path.join(REPO_ROOT, relative)
    if os.path.exists(here):
        return here
    try:
        from ament_index_python.packages import get_package_share_directory
        shared = os.path.join(get_package_share_directory('imu_position'), relative)
        if os.path.exists(shared):
            return shared
    except Exception:  # noqa: BLE001 - not installed with colcon: the source tree is all we have
        pass
    raise InputError(f'shipped file {relative} not found (looked in {REPO_ROOT})')


# --------------------------------------------------------------------------- results
@dataclass
class NodeRun:
    """What the collector heard from the estimator during one replay."""

    source: str
    sent: int = 0                      # inertial samples the driver/player published
    received: int = 0                  # imu/data_raw messages the estimator took
    estimates: int = 0
    wall_s: float = 0.0
    sample_rate: float = 0.0
    first_stamp_ns: Optional[int] = None
    pose_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    pose_position: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    pose_orientation: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    path_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    path_position: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    path_orientation: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    stationary_changes: List[tuple] = field(default_factory=list)   # (t, bool)
    gate_timeouts: int = 0
    window: int = 0
    recorded: dict = field(default_factory=dict)   # topic -> messages, with record=

    @property
    def lost(self) -> int:
        return self.sent - self.received


def _estimator_overrides(params_file: Optional[str], extra: Optional[dict] = None):
    """The estimator's start-up values: `extra` (the profile), then the user's file over it (as
    --params-file after the profile would be)."""
    from rclpy.parameter import Parameter
    from imu_position.parameters import load_ros_parameters_yaml
    values = dict(extra or {})
    if params_file:
        values.update(load_ros_parameters_yaml(params_file, 'estimator'))
    return [Parameter(k, value=v) for k, v in values.items()]


class _Collector:
    """Subscribes to the estimator's outputs (and the raw input, for the first stamp)."""

    def __init__(self, node):
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Path
        from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)
        from sensor_msgs.msg import Imu
        from std_msgs.msg import Bool
        deep = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100000,
                          reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.poses: List[tuple] = []
        self.path = None
        self.path_count = 0
        self.stationary: List[tuple] = []
        self.first_raw_ns: Optional[int] = None
        self.raw_count = 0
        self.pose_sub = node.create_subscription(PoseStamped, 'pose', self._on_pose, deep)
        self.path_sub = node.create_subscription(Path, 'path', self._on_path, latched)
        self.stationary_sub = node.create_subscription(Bool, 'stationary', self._on_stationary,
                                                       latched)
        self.raw_sub = node.create_subscription(Imu, 'imu/data_raw', self._on_raw, deep)
        self.node = node

    @staticmethod
    def _ns(stamp) -> int:
        return stamp.sec * 1_000_000_000 + stamp.nanosec

    def _on_raw(self, msg) -> None:
        if self.first_raw_ns is None:
            self.first_raw_ns = self._ns(msg.header.stamp)
        self.raw_count += 1

    def _on_pose(self, msg) -> None:
        p, q = msg.pose.position, msg.pose.orientation
        self.poses.append((self._ns(msg.header.stamp), p.x, p.y, p.z, q.w, q.x, q.y, q.z))

    def _on_path(self, msg) -> None:
        self.path = [(self._ns(ps.header.stamp), ps.pose.position.x, ps.pose.position.y,
                      ps.pose.position.z, ps.pose.orientation.w, ps.pose.orientation.x,
                      ps.pose.orientation.y, ps.pose.orientation.z) for ps in msg.poses]
        self.path_count += 1

    def _on_stationary(self, msg) -> None:
        self.stationary.append((self.node.get_clock().now().nanoseconds, bool(msg.data)))


def _wait_gate(consumed: Callable[[], int], target: int, stop: threading.Event,
               timeout: float) -> bool:
    """Block until consumed() >= target; False on timeout (the caller counts it)."""
    deadline = time.monotonic() + timeout
    while consumed() < target:
        if stop.is_set() or time.monotonic() > deadline:
            return False
        time.sleep(0.0002)
    return True


def run_pipeline(source: str, kind: str = 'driver', params_file: Optional[str] = None,
                 estimator_params: Optional[dict] = None, window: Optional[int] = None,
                 rate_factor: float = 0.0, timeout: float = 300.0, context=None,
                 executor_kind: str = 'events', record: Optional[str] = None,
                 log: Callable[[str], None] = lambda s: None) -> NodeRun:
    """Replay `source` through real nodes in this process and collect the estimator's outputs.

    kind='driver': the driver node replays a log file (.BIN, x-io CSV, bag).
    kind='bag': imu-position play's BagPlayer publishes the bag's imu/data_raw and imu/mag.
    rate_factor 0 = as fast as the estimator takes them (closed loop, `window` in flight;
    default and upper bound: half the estimator's input queue, input_queue_depth);
    > 0 = that many times real time, open loop (samples may then be lost on a busy machine).
    record: also write the estimator's outputs into this MCAP bag (imu-position record's
    Recorder). rclpy must be initialised (the given context, or the default one).
    """
    import rclpy
    from imu_position.nodes.common import make_executor
    from imu_position.nodes.estimator import EstimatorNode

    run = NodeRun(source=source)
    t_created = time.monotonic()
    estimator = EstimatorNode(context=context, parameter_overrides=_estimator_overrides(
        params_file, estimator_params))
    collector_node = rclpy.create_node('demo_collector', context=context)
    collector = _Collector(collector_node)
    recorder = bag = None
    if record:
        from imu_position.bag.writer import BagWriter
        from imu_position.cli.record import Recorder
        bag = BagWriter(record, overwrite=True).open()
        recorder = Recorder(collector_node, bag, topics=OUTPUT_TOPICS, qos_depth=100000)
    queue = (estimator.get_parameter('input_queue_depth').value
             if estimator.has_parameter('input_queue_depth') else 5)  # 5: sensor-data QoS
    run.window = window = max(1, min(window or queue // 2, queue - 1))
    executor = make_executor(executor_kind, context)
    executor.add_node(estimator)
    executor.add_node(collector_node)
    consumed = lambda: estimator.counters['imu_messages']  # noqa: E731
    producer = None
    try:
        # Outputs first: the collector must hear the estimator before any data flows.
        _wait_for_outputs(executor, collector, recorder)
        producer = _Producer(kind, source, context, window, rate_factor, consumed)
        producer.start(executor)
        started = time.monotonic()
        log(f'nodes up in {started - t_created:.1f} s')
        producer.play()
        deadline = started + timeout
        while not producer.done():
            if time.monotonic() > deadline:
                raise InputError(f'{source}: replay did not finish within {timeout:g} s')
            executor.spin_once(timeout_sec=0.02)
        if producer.no_subscribers.is_set():
            raise InputError(f'{source}: the estimator never subscribed to /imu/data_raw')
        run.wall_s = time.monotonic() - started
        run.sent = producer.sent()
        _settle(executor, run, consumed, estimator, collector, recorder)
        run.received = consumed()
        run.estimates = estimator.counters['estimates']
        run.gate_timeouts = producer.gate_timeouts()
    finally:
        if producer is not None:
            producer.stop()
        for node in (producer and producer.node, collector_node, estimator):
            if node is None:
                continue
            try:
                executor.remove_node(node)
            except Exception:  # noqa: BLE001 - never added (e.g. the player node)
                pass
            node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        if bag is not None:
            bag.close()
            run.recorded = dict(recorder.counts)
    _collected_into(run, collector)
    if record:
        log(f'recorded {record}: ' + ', '.join(f'{t} {n}' for t, n in run.recorded.items()))
    log(f'{os.path.basename(source.rstrip("/"))}: {run.sent} samples sent, {run.received} taken '
        f'by the estimator, {run.lost} lost, {run.wall_s:.1f} s wall '
        f'({run.sent / max(run.wall_s, 1e-9):.0f} samples/s, {run.window} in flight)')
    return run


class _Producer:
    """What publishes the samples: the driver node replaying a log (kind 'driver'), or
    imu-position play's BagPlayer in a thread of its own (kind 'bag'); paced by the
    estimator's consumption when rate_factor is 0."""

    def __init__(self, kind: str, source: str, context, window: int, rate_factor: float,
                 consumed: Callable[[], int]):
        import rclpy
        self.kind = kind
        self.no_subscribers = threading.Event()
        self._stop = threading.Event()
        self._flow_timeouts = 0
        self.player = self._thread = None
        if kind == 'driver':
            self.node = _make_paced_driver(source, context, window, rate_factor)
            self.sent = lambda: self.node.status.counts.get('published_imu', 0)
            self.done = self.node.done.is_set
        elif kind == 'bag':
            from imu_position.cli.play import BagPlayer
            self.node = rclpy.create_node('demo_player', context=context)

            def flow(_published):
                n = self.player.counts['/imu/data_raw']
                if not _wait_gate(consumed, n - window, self._stop, 2.0):
                    self._flow_timeouts += 1
            try:
                self.player = BagPlayer(self.node, source, rate=rate_factor,
                                        topics=['/imu/data_raw', '/imu/mag'],
                                        flow=flow if rate_factor == 0 else None)
            except BaseException:
                self.node.destroy_node()
                raise
            self.sent = lambda: self.player.counts['/imu/data_raw']
            finished = threading.Event()

            def play():
                try:
                    if self.player.wait_for_subscribers(['/imu/data_raw'], count=2, timeout=10.0):
                        self.player.play()
                    else:
                        self.no_subscribers.set()
                finally:
                    finished.set()
            self._thread = threading.Thread(target=play, name='demo-player', daemon=True)
            self.done = finished.is_set
        else:
            raise ValueError(kind)

    def start(self, executor) -> None:
        if self.kind == 'driver':
            executor.add_node(self.node)

    def play(self) -> None:
        if self._thread is not None:
            # the player waits for both subscribers (estimator, collector) itself
            self._thread.start()

    def gate_timeouts(self) -> int:
        if self.kind == 'driver':
            return self._flow_timeouts + self.node.status.counts.get('pace_timeouts', 0)
        return self._flow_timeouts

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread.is_alive():
            self.player.stop()
            self._thread.join(timeout=5)


def _wait_for_outputs(executor, collector, recorder, seconds: float = 10.0) -> None:
    """Until the collector (and the recorder, if any) hear the estimator's outputs."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if recorder is not None:
            recorder.poll_topics()
        if collector.pose_sub.get_publisher_count() >= 1 and (
                recorder is None or len(recorder.subscriptions) == len(OUTPUT_TOPICS)):
            break
        executor.spin_once(timeout_sec=0.01)


def _settle(executor, run: NodeRun, consumed, estimator, collector, recorder,
            seconds: float = 15.0) -> None:
    """Let the last messages land: the estimator takes the rest, the collector gets every
    pose and a path republished after the last estimate (the estimator republishes it every
    path_publish_period). Ends as soon as everything is in."""
    settle = time.monotonic() + seconds
    paths_before = None
    while time.monotonic() < settle:
        executor.spin_once(timeout_sec=0.02)
        if paths_before is None:
            if (consumed() >= run.sent
                    and len(collector.poses) >= estimator.counters['estimates']):
                paths_before = collector.path_count
        elif collector.path_count > paths_before and (
                recorder is None or recorder.counts.get('/pose', 0) >= len(collector.poses)):
            break       # a path published after the last estimate: complete


def _collected_into(run: NodeRun, collector) -> None:
    """The collected poses, path and stationary changes into run, times from the first stamp."""
    first = collector.first_raw_ns
    if first is None and collector.poses:
        first = collector.poses[0][0]
    run.first_stamp_ns = first
    if collector.poses:
        arr = np.array(collector.poses, dtype=np.float64)
        stamps = np.array([p[0] for p in collector.poses], dtype=np.int64)
        run.pose_t = (stamps - first) * 1e-9
        run.pose_position = arr[:, 1:4]
        run.pose_orientation = arr[:, 4:8]
    if collector.path:
        arr = np.array(collector.path, dtype=np.float64)
        stamps = np.array([p[0] for p in collector.path], dtype=np.int64)
        run.path_t = (stamps - first) * 1e-9
        run.path_position = arr[:, 1:4]
        run.path_orientation = arr[:, 4:8]
    run.stationary_changes = [((t - collector.stationary[0][0]) * 1e-9, s)
                              for t, s in collector.stationary]
    if len(run.pose_t) > 1:
        dt = np.diff(run.pose_t)
        dt = dt[dt > 0]
        run.sample_rate = float(1.0 / np.median(dt)) if len(dt) else 0.0


def _make_paced_driver(log_file, context, window, rate_factor):
    """The real driver node, its replay paced on the estimator's imu/data (pace_topic)."""
    from rclpy.parameter import Parameter
    from imu_position.nodes.driver import DriverNode
    from imu_position.parameters import load_ros_parameters_yaml

    values = load_ros_parameters_yaml(package_file(DRIVER_YAML), 'driver')
    values.update({'source': 'file', 'log_file': log_file, 'rate_factor': float(rate_factor),
                   'wait_for_subscribers': 2, 'loop': False, 'flow_control': False,
                   'queue_depth': 100, 'pace_topic': 'imu/data', 'pace_window': int(window)})
    overrides = [Parameter(k, value=v) for k, v in values.items()]
    return DriverNode(context=context, parameter_overrides=overrides)


# --------------------------------------------------------------------------- reports
def path_length(position: np.ndarray) -> float:
    if len(position) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(position[:, :2], axis=0), axis=1).sum())


def yaw_deg(q) -> float:
    w, x, y, z = q
    return math.degrees(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def bench_report(run: NodeRun, truth_path: str) -> tuple:
    """(text, scores) for the bench run: live pose and corrected path against the truth."""
    from imu_position.evaluation import Estimate, score
    from imu_position.simulation.writers import read_truth_csv
    truth = read_truth_csv(truth_path)
    lines = []
    scores = {}
    for name, t, pos, ori in (('live pose (pose topic)', run.pose_t, run.pose_position,
                               run.pose_orientation),
                              ('corrected path (path topic)', run.path_t, run.path_position,
                               run.path_orientation)):
        if len(t) < 2:
            lines.append(f'{name}: no output')
            continue
        scores[name] = score(Estimate(t, pos, ori), truth, accel_noise_density=None)
    if not scores:
        return '\n'.join(lines), scores
    live = scores.get('live pose (pose topic)')
    corrected = scores.get('corrected path (path topic)')
    main = corrected or live
    lines.append('Per-step displacement along the true step direction (corrected path; '
                 'the bench: 4 x 0.10 m forward, 0.40 m back, twice):')
    lines.append('| step | true (m) | estimated (m) | along error (%) | vector error (%) |')
    lines.append('|---:|---:|---:|---:|---:|')
    for st in main.steps:
        est_len = st.length_m * (1 + st.along_error_pct / 100.0)
        lines.append(f'| {st.index + 1} | {st.length_m:.3f} | {est_len:.3f} | '
                     f'{st.along_error_pct:+.1f} | {st.vector_error_pct:.1f} |')
    lines.append('')
    lines.append('| metric | live pose | corrected path |')
    lines.append('|---|---:|---:|')

    def cell(sc, attr, fmt):
        return fmt.format(getattr(sc, attr)) if sc is not None else 'n/a'
    for label, attr, fmt in (('mean abs step error (%)', 'mean_abs_step_error_pct', '{:.1f}'),
                             ('worst step error (%)', 'worst_step_error_pct', '{:.1f}'),
                             ('return-to-start error (m)', 'return_to_start_m', '{:.4f}'),
                             ('end error (m)', 'end_error_m', '{:.4f}'),
                             ('lateral drift (m)', 'lateral_drift_m', '{:.4f}'),
                             ('vertical drift (m)', 'vertical_drift_m', '{:.4f}'),
                             ('tilt RMS (deg)', 'tilt_rms_deg', '{:.2f}'),
                             ('heading RMS (deg)', 'heading_rms_deg', '{:.2f}')):
        lines.append(f'| {label} | {cell(live, attr, fmt)} | {cell(corrected, attr, fmt)} |')
    final = run.path_position[-1] if len(run.path_position) else run.pose_position[-1]
    lines.append('')
    lines.append(f'final position (corrected): x {final[0]:+.4f} y {final[1]:+.4f} '
                 f'z {final[2]:+.4f} m; truth: back at the start (0, 0, 0)')
    lines.append(run_note(truth_path))
    return '\n'.join(lines), scores


def run_note(truth_path: str) -> str:
    """What this one run is, against the README's headline figure (a mean over seeds)."""
    import json
    meta_path = truth_path.replace('_truth.csv', '_meta.json')
    try:
        with open(meta_path, encoding='utf-8') as f:
            meta = json.load(f)
        which = f"seed {meta['seed']} at {meta['rate_hz']:g} Hz"
    except (OSError, ValueError, KeyError):
        which = 'the shipped log'
    return (f'This is one simulated run ({which}): one noise draw, so its errors differ from '
            "the README's headline, the mean over 5 seeds at 512 Hz "
            '(benchmarks/accuracy_report.py, docs/accuracy.md).')


def real_report(run: NodeRun) -> str:
    pos = run.path_position if len(run.path_position) else run.pose_position
    ori = run.path_orientation if len(run.path_orientation) else run.pose_orientation
    if len(pos) == 0:
        return 'no output from the estimator'
    duration = run.pose_t[-1] if len(run.pose_t) else 0.0
    final = pos[-1]
    stops = sum(1 for _, s in run.stationary_changes if s)
    net = float(np.linalg.norm(final[:2] - pos[0][:2]))
    walked = path_length(pos)
    lines = ['| quantity | value |', '|---|---:|',
             f'| duration (s) | {duration:.1f} |',
             f'| distance walked, horizontal path length (m) | {walked:.2f} |',
             f'| net horizontal displacement (m) | {net:.2f} |',
             f'| straightness (net / walked) | {net / walked if walked > 0 else float("nan"):.3f} |',
             f'| final position x, y, z (m) | {final[0]:+.2f}, {final[1]:+.2f}, {final[2]:+.2f} |',
             f'| final heading (yaw, deg) | {yaw_deg(ori[-1]):+.1f} |',
             f"| stationary periods detected (the start's rest and each stance) | {stops} |"]
    lines.append('Path length of the live estimate, stances counted by the live detector: '
                 "docs/accuracy.md's figures for this walk (height, stances, x-io's method) are "
                 'those of `imu-position process --profile foot` (benchmarks/motion_report.py).')
    return '\n'.join(lines)


def save_plot(path: str, bench: Optional[NodeRun], truth_path: Optional[str],
              real: Optional[NodeRun]) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    panels = (2 if bench is not None else 0) + (1 if real is not None else 0)
    fig, axes = plt.subplots(1, panels, figsize=(5.2 * panels, 4.2), squeeze=False)
    axes = list(axes[0])
    if bench is not None:
        from imu_position.simulation.writers import read_truth_csv
        truth = read_truth_csv(truth_path)
        ax = axes.pop(0)
        axis = int(np.argmax(np.ptp(truth.position, axis=0)))
        name = 'xyz'[axis]
        ax.plot(truth.t, truth.position[:, axis], 'k-', lw=2, label='truth')
        ax.plot(bench.pose_t, bench.pose_position[:, axis], '-', lw=1, label='live pose')
        if len(bench.path_t):
            ax.plot(bench.path_t, bench.path_position[:, axis], '--', lw=1.2,
                    label='corrected path')
        ax.set_xlabel('t (s)')
        ax.set_ylabel(f'{name} (m)')
        ax.set_title('paper bench: position along the rail')
        ax.legend(loc='best', fontsize=8)
        ax.grid(alpha=0.3)
        ax = axes.pop(0)
        for label, t, p in (('live pose', bench.pose_t, bench.pose_position),
                            ('corrected path', bench.path_t, bench.path_position)):
            if len(t) < 2:
                continue
            est = np.column_stack([np.interp(truth.t, t, p[:, i]) for i in range(3)])
            ax.plot(truth.t, np.linalg.norm(est - truth.position, axis=1) * 100, lw=1, label=label)
        ax.set_xlabel('t (s)')
        ax.set_ylabel('|position error| (cm)')
        ax.set_title('paper bench: error against truth')
        ax.legend(loc='best', fontsize=8)
        ax.grid(alpha=0.3)
    if real is not None:
        ax = axes.pop(0)
        ax.plot(real.pose_position[:, 0], real.pose_position[:, 1], '-', lw=1, label='live pose')
        if len(real.path_position):
            ax.plot(real.path_position[:, 0], real.path_position[:, 1], '--', lw=1.2,
                    label='corrected path')
        ax.plot([0], [0], 'ko', label='start')
        ax.set_xlabel('x east (m)')
        ax.set_ylabel('y north (m)')
        ax.set_title('real x-IMU log (walk): top view')
        ax.axis('equal')
        ax.legend(loc='best', fontsize=8)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------- CLI
def add_arguments(parser) -> None:
    parser.add_argument('--out-dir', default='out', metavar='DIR',
                        help='where demo.png goes (default out/)')
    parser.add_argument('--only', choices=('bench', 'real', 'both'), default='both',
                        help='run only the simulated bench or only the real log (default both)')
    parser.add_argument('--params', default=None, metavar='YAML',
                        help='estimator parameter file (default config/estimator.yaml)')
    parser.add_argument('--rate-factor', type=float, default=0.0, metavar='K',
                        help='0 (default): as fast as the estimator takes the samples, '
                             'nothing lost; K > 0: K times real time, open loop')
    parser.add_argument('--window', type=int, default=None, metavar='N',
                        help="samples in flight in the closed loop (default: half the "
                             "estimator's input_queue_depth; at most that depth - 1)")
    parser.add_argument('--no-plot', action='store_true', help='do not write demo.png')
    parser.add_argument('--record', action='store_true',
                        help="also record the estimator's outputs (pose, odom, path, stationary, "
                             'imu/data) into <out-dir>/demo_bench.mcap and demo_walk.mcap')
    parser.add_argument('--verbose', action='store_true',
                        help="show the nodes' INFO log lines (default: warnings and errors)")
    parser.add_argument('--timeout', type=float, default=300.0, metavar='S',
                        help='give up on a replay after S seconds (default 300)')


def run(args) -> int:
    if args.rate_factor < 0:
        raise InputError('--rate-factor must be >= 0')
    if args.window is not None and args.window < 1:
        raise InputError('--window must be at least 1')
    if args.params and not os.path.isfile(args.params):
        raise InputError(f'{args.params}: no such parameter file')
    bench_bin = package_file(BENCH_BIN)
    truth_csv = package_file(BENCH_TRUTH)
    real_bag = package_file(REAL_BAG)

    def recording(name):
        return os.path.join(args.out_dir, name) if args.record else None
    if args.record:
        os.makedirs(args.out_dir, exist_ok=True)

    import rclpy
    for var, want in (('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST'),):
        if os.environ.get(var) != want:
            print(f'note: {var} is not {want}; run ./scripts/demo.sh (it sources '
                  f'scripts/ros-env.sh) to keep DDS on loopback')
    rclpy.init(args=['imu-position-demo', '--ros-args', '--log-level',
                     'info' if args.verbose else 'warn'])
    started = time.monotonic()
    bench = real = None
    try:
        if args.only in ('bench', 'both'):
            print('== 1. Simulated paper bench (driver -> estimator, real nodes) ==')
            bench = run_pipeline(bench_bin, 'driver', args.params, BENCH_PROFILE,
                                 window=args.window,
                                 rate_factor=args.rate_factor, timeout=args.timeout,
                                 record=recording('demo_bench.mcap'), log=print)
            text, _ = bench_report(bench, truth_csv)
            print(text)
            print()
        if args.only in ('real', 'both'):
            print('== 2. Real x-IMU log, foot-mounted, walking in a straight line ==')
            print('estimator: motion_profile foot (config/profiles/foot.yaml)')
            real = run_pipeline(real_bag, 'driver', args.params, WALKING_PROFILE,
                                window=args.window,
                                rate_factor=args.rate_factor, timeout=args.timeout,
                                record=recording('demo_walk.mcap'), log=print)
            print(real_report(real))
            print()
    finally:
        rclpy.try_shutdown()
    if not args.no_plot:
        out = os.path.join(args.out_dir, 'demo.png')
        save_plot(out, bench, truth_csv, real)
        print(f'plot: {out}')
    lost = sum(r.lost for r in (bench, real) if r is not None)
    print(f'done in {time.monotonic() - started:.1f} s; samples lost between the nodes: {lost}')
    return 0 if lost == 0 else 1
