"""The one-process pipeline against the three-process chain, in the same run.

    python benchmarks/bench_one_process.py --seconds 20 --rate 512
    python benchmarks/bench_one_process.py --configurations pipeline,pipeline_every2,pipeline_unsubscribed

Both replay the same simulated paper bench (a 512 Hz x-IMU .BIN written by `imu-position
simulate`) in real time (rate_factor 1, looping), from the installed console scripts, with
the same parameters: `pipeline` (driver -> calibrator -> estimator in one process, at
output_every 1 and 10) and `driver` + `calibrator` + `estimator` as three processes. A
listener in this process subscribes to pose (the only output anyone takes).
Configurations (--configurations): pipeline, pipeline_everyN (output_every N), three_processes,
and pipeline_unsubscribed: the pipeline at output_every 1 in a namespace of its own, so that
nobody takes its poses (what their delivery to one subscriber costs is the difference to
pipeline).

Measured over the same window after a warm-up:
  cpu_%_of_core   user + system CPU of the process(es), /proc/<pid>/stat, summed
  poses_per_s     poses received by the listener
  stamp_to_pose   pose arrival (listener's ROS clock) minus the pose's stamp (the sample's
                  time: the driver stamps sample n at start + n/rate and sends it then, one
                  timer tick of jitter), p50/p99 in ms: Imu sample to pose at a consumer in
                  another process, every hop included
  in_process      the pipeline node's own figure (its /diagnostics): the driver's hand-over of
                  a sample to its pose leaving the process, p50/p99 in ms
Absolute numbers depend on the machine (2 shared cores here); compare the ratios.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')

BIN_DIR = os.path.dirname(sys.executable)
TICK = os.sysconf('SC_CLK_TCK')


def _cpu_seconds(pid: int) -> float:
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK     # utime, stime


def _simulate(rate: float, directory: str) -> str:
    subprocess.run([os.path.join(BIN_DIR, 'imu-position'), 'simulate', 'paper_bench', '-o',
                    os.path.join(directory, 'sim'), '--rate', f'{rate:g}'], check=True, capture_output=True)
    out = os.path.join(directory, 'sim')
    return next(os.path.join(out, f) for f in sorted(os.listdir(out)) if f.endswith('.BIN'))


def _replay_args(log_file: str) -> list:
    return ['-p', 'source:=file', '-p', f'log_file:={log_file}', '-p', 'rate_factor:=1.0',
            '-p', 'loop:=true', '-p', 'calibration_file:=""',
            '-p', 'wait_for_subscribers_timeout:=120.0']


def _start(configuration: str, log_file: str) -> list:
    common = _replay_args(log_file)
    quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    if configuration == 'pipeline_unsubscribed':
        return [subprocess.Popen([os.path.join(BIN_DIR, 'pipeline'), '--ros-args', *common,
                                  '-r', '__ns:=/unsubscribed', '-p', 'wait_for_topic:=""'],
                                 **quiet)]
    if configuration.startswith('pipeline'):
        every = configuration.split('every')[-1] if 'every' in configuration else '1'
        return [subprocess.Popen([os.path.join(BIN_DIR, 'pipeline'), '--ros-args', *common,
                                  '-p', 'wait_for_topic:=pose', '-p', f'output_every:={every}'],
                                 **quiet)]
    estimator = subprocess.Popen([os.path.join(BIN_DIR, 'estimator'), '--ros-args',
                                  '-r', 'imu/data_raw:=imu/calibrated/data_raw',
                                  '-r', 'imu/mag:=imu/calibrated/mag'], **quiet)
    calibrator = subprocess.Popen([os.path.join(BIN_DIR, 'calibrator'), '--ros-args',
                                   '-p', 'calibration_file:=""'], **quiet)
    driver = subprocess.Popen([os.path.join(BIN_DIR, 'driver'), '--ros-args', *common,
                               '-p', 'wait_for_subscribers:=1',
                               '-p', 'wait_for_topic:=imu/calibrated/data_raw'], **quiet)
    return [driver, calibrator, estimator]


def _stop(procs) -> None:
    for p in procs:
        p.send_signal(2)
    for p in procs:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


class Listener:
    def __init__(self, context):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        from rclpy.node import Node
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        self.node = Node('bench_one_process_listener', context=context)
        self.lock = threading.Lock()
        self.recording = False
        self.latency = []
        self.poses = 0
        self.any_pose = threading.Event()
        self.pipeline_status = None
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)
        self.node.create_subscription(PoseStamped, 'pose', self._pose, qos)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._diagnostics, 10)

    def _pose(self, msg):
        now = self.node.get_clock().now().nanoseconds
        self.any_pose.set()
        if self.recording:
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            with self.lock:
                self.poses += 1
                self.latency.append((now - stamp) * 1e-6)

    def _diagnostics(self, msg):
        for status in msg.status:
            if status.name.startswith('pipeline'):
                self.pipeline_status = {kv.key: kv.value for kv in status.values}

    def reset(self, recording: bool):
        with self.lock:
            self.recording = recording
            self.latency = []
            self.poses = 0
            self.pipeline_status = None


def measure(listener, configuration: str, log_file: str, seconds: float, warmup: float) -> dict:
    procs = _start(configuration, log_file)
    try:
        listener.any_pose.clear()
        listener.reset(False)
        if configuration == 'pipeline_unsubscribed':     # started: its /diagnostics come
            deadline = time.monotonic() + 180
            while listener.pipeline_status is None:
                if time.monotonic() > deadline:
                    raise RuntimeError(f'{configuration}: no /diagnostics within 180 s')
                time.sleep(0.1)
        elif not listener.any_pose.wait(timeout=180):
            raise RuntimeError(f'{configuration}: no pose within 180 s')
        time.sleep(warmup)
        cpu0 = sum(_cpu_seconds(p.pid) for p in procs)
        t0 = time.monotonic()
        listener.reset(True)
        time.sleep(seconds)
        cpu = sum(_cpu_seconds(p.pid) for p in procs) - cpu0
        with listener.lock:
            elapsed = time.monotonic() - t0
            latency = np.array(listener.latency)
            poses = listener.poses
            listener.recording = False
        time.sleep(1.2)     # one more pipeline diagnostics message: its latency figures
        status = listener.pipeline_status or {}
    finally:
        _stop(procs)
    row = {'configuration': configuration, 'processes': len(procs),
           'cpu_percent_of_core': 100.0 * cpu / elapsed, 'poses_per_s': poses / elapsed,
           'stamp_to_pose_ms_p50': float(np.percentile(latency, 50)) if len(latency) else None,
           'stamp_to_pose_ms_p99': float(np.percentile(latency, 99)) if len(latency) else None}
    for key in ('latency_us_p50', 'latency_us_p99', 'latency_us_max'):
        if key in status:
            row['in_process_ms_' + key.split('_')[-1]] = float(status[key]) * 1e-3
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=20.0, help='measured window per run')
    parser.add_argument('--warmup', type=float, default=3.0)
    parser.add_argument('--rate', type=float, default=512.0, help='sample rate of the log (Hz)')
    parser.add_argument('--repeat', type=int, default=1)
    parser.add_argument('--json', help='write the rows here')
    parser.add_argument('--configurations', default='pipeline,pipeline_every10,three_processes',
                        help='comma-separated, in the order run (module docstring)')
    args = parser.parse_args(argv)
    configurations = [c.strip() for c in args.configurations.split(',') if c.strip()]
    for c in configurations:
        if c not in ('pipeline', 'pipeline_unsubscribed', 'three_processes') and \
                not (c.startswith('pipeline_every') and c[len('pipeline_every'):].isdigit()):
            parser.error(f'unknown configuration {c!r}')
    os.environ.setdefault('ROS_DOMAIN_ID', str(141 + os.getpid() % 9))
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    context = Context()
    rclpy.init(context=context)
    listener = Listener(context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(listener.node)
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: [executor.spin_once(timeout_sec=0.05)
                                               for _ in iter(stop.is_set, True)], daemon=True)
    spinner.start()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        log_file = _simulate(args.rate, tmp)
        for _ in range(args.repeat):
            for configuration in configurations:
                row = measure(listener, configuration, log_file, args.seconds, args.warmup)
                rows.append(row)
                print(json.dumps(row), flush=True)
    stop.set()
    spinner.join(timeout=5)
    listener.node.destroy_node()
    context.try_shutdown()
    print(f'\n{args.rate:g} Hz log in real time, {args.seconds:g} s windows')
    print(f"{'configuration':<22} {'CPU % of a core':>15} {'poses/s':>8} "
          f"{'stamp->pose p50/p99 ms':>23} {'in process p50/p99 ms':>22}")
    for r in rows:
        inproc = (f"{r['in_process_ms_p50']:.3f} / {r['in_process_ms_p99']:.3f}"
                  if 'in_process_ms_p50' in r else '-')
        consumer = (f"{r['stamp_to_pose_ms_p50']:>10.3f} / {r['stamp_to_pose_ms_p99']:<10.3f}"
                    if r['stamp_to_pose_ms_p50'] is not None else f"{'-':>23}")
        print(f"{r['configuration']:<22} {r['cpu_percent_of_core']:>15.1f} "
              f"{r['poses_per_s']:>8.1f} {consumer} {inproc:>22}")
    three = [r for r in rows if r['configuration'] == 'three_processes']
    one = [r for r in rows if r['configuration'] == 'pipeline']
    if three and one:
        ratio = np.mean([r['cpu_percent_of_core'] for r in one]) / \
            np.mean([r['cpu_percent_of_core'] for r in three])
        p99 = np.mean([r['stamp_to_pose_ms_p99'] for r in one]) / \
            np.mean([r['stamp_to_pose_ms_p99'] for r in three])
        print(f'one process / three processes: CPU {ratio:.2f}x, stamp->pose p99 {p99:.2f}x')
    alone = [r for r in rows if r['configuration'] == 'pipeline_unsubscribed']
    if alone and one:
        delivery = np.mean([r['cpu_percent_of_core'] for r in one]) - \
            np.mean([r['cpu_percent_of_core'] for r in alone])
        print(f'512 poses a second to one subscriber: {delivery:+.1f} points of a core')
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == '__main__':
    sys.exit(main())
