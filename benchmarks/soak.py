"""Soak: hours of bench-simulator data through driver -> calibrator -> estimator.

Generates `--minutes` of 512 Hz data by repeating the paper's bench moves on one long
trajectory (imu_position.simulation, one simulated sensor throughout), writes it as an x-IMU .BIN, and replays it
through the three real nodes, each its own process (console scripts), the estimator
remapped onto the calibrator's output:

    driver (source file, rate_factor R) -> calibrator -> estimator -> imu/data

It reports, per process, RSS near the start and at the end (flat memory), CPU time per
message, and the messages lost along the chain (driver published vs estimator received,
and the estimator's own count of samples missing from the stamp sequence).

    python benchmarks/soak.py --minutes 60            # the full hour (long)
    python benchmarks/soak.py --minutes 2 --json out.json

DDS stays on loopback (scripts/ros-env.sh variables are set here if missing).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
BIN_DIR = os.path.dirname(sys.executable)
RATE = 512


def ros_environment(domain: int) -> dict:
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['RMW_IMPLEMENTATION'] = 'rmw_fastrtps_cpp'
    env.setdefault('ROS_DOMAIN_ID', str(domain))
    if not env.get('ROS_LOG_DIR'):
        env['ROS_LOG_DIR'] = tempfile.mkdtemp(prefix='soak_roslog_')
    env.pop('ROS_LOCALHOST_ONLY', None)
    return env


def generate(path: str, minutes: float, seed: int = 0) -> int:
    """The paper's bench run (4 x 10 cm forward, 40 cm back) repeated up to `minutes`, one
    simulated sensor throughout; written as a .BIN; returns the number of samples.

    One simulate() call on one long trajectory: concatenating separate simulations would
    swap the sensor (its biases) every 25 s, which a real device never does."""
    from imu_position.simulation import simulate
    from imu_position.simulation.scenarios import linear_bench
    from imu_position.simulation.writers import write_bin
    target = int(round(minutes * 60 * RATE))
    one = len(linear_bench(RATE, cycles=1).t) / RATE          # seconds of one cycle
    cycles = max(1, int(np.ceil(minutes * 60 / max(one - 3.0, 1.0))) + 1)
    while True:
        trajectory = linear_bench(RATE, cycles=cycles, name='soak_bench')
        if len(trajectory.t) >= target:
            break
        cycles = int(cycles * 1.1) + 1
    log = simulate(trajectory, seed=seed).log
    from imu_position.data import ImuLog
    log = ImuLog(t=log.t[:target], gyro=log.gyro[:target], accel=log.accel[:target],
                 mag=log.mag[:target], sample_rate=RATE)
    write_bin(path, log)
    return len(log)


def proc_sample(pid: int) -> tuple:
    """(RSS in MiB, CPU seconds user+system) of a process, from /proc."""
    with open(f'/proc/{pid}/status') as f:
        rss_kib = next(int(line.split()[1]) for line in f if line.startswith('VmRSS:'))
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    ticks = os.sysconf('SC_CLK_TCK')
    return rss_kib / 1024.0, (int(fields[11]) + int(fields[12])) / ticks


class Watcher:
    """A node in this process: keeps the latest diagnostics of the estimator and the driver.
    With count_outputs it also subscribes to imu/data and counts every estimate (an end-to-end
    check; it costs this process about a quarter of a core at 512 Hz, so the long soak
    leaves it off and reads the estimator's own `estimates` counter)."""

    def __init__(self, tag: str, count_outputs: bool = True):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import Imu
        rclpy.init()
        self.rclpy = rclpy
        self.node = rclpy.create_node('soak_watcher')
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                         reliability=ReliabilityPolicy.RELIABLE)
        self.outputs = 0
        self.first_stamp_ns = self.last_stamp_ns = None
        self.estimator_status: dict = {}
        self.calibrator_status: dict = {}
        self.driver_status: dict = {}
        self.tag = tag
        self.sub = (self.node.create_subscription(Imu, f'/{tag}/imu/data', self._on_output, qos)
                    if count_outputs else None)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _on_output(self, msg):
        ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if self.outputs == 0:
            self.first_stamp_ns = ns
        self.last_stamp_ns = ns
        self.outputs += 1

    def _on_diag(self, msg):
        for s in msg.status:
            values = {kv.key: kv.value for kv in s.values}
            if not s.name.startswith(self.tag):
                continue                        # other nodes on this domain (tests)
            if 'position pipeline' in s.name:
                self.estimator_status = values
            elif 'x-IMU' in s.name:
                self.driver_status = values
            elif 'calibration' in s.name:
                self.calibrator_status = values

    def _spin(self):
        ex = self.rclpy.executors.SingleThreadedExecutor()
        ex.add_node(self.node)
        while not self._stop:
            ex.spin_once(timeout_sec=0.05)

    def close(self):
        self._stop = True
        self._thread.join(timeout=5)
        self.node.destroy_node()
        self.rclpy.try_shutdown()


def wait(predicate, timeout, interval=0.05) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval)
    return predicate()


def run(minutes: float, rate_factor: float = 0.0, domain: int = 28, workdir: str = None,
        verbose: bool = True, estimator_depth: int = 50, count_outputs: bool = True,
        pace_window: int = 25, reliable_inputs: bool = False) -> dict:
    """pace_window > 0: the driver runs at most that many samples ahead of the estimator's
    imu/data (its pace_topic), the lossless "as fast as possible" across processes.
    reliable_inputs: the calibrator's and the estimator's inputs are made reliable through
    the standard qos_overrides parameters (the default is best effort, sensor-data QoS)."""
    env = ros_environment(domain)
    os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'RMW_IMPLEMENTATION',
                                           'ROS_DOMAIN_ID', 'ROS_LOG_DIR')})
    own_dir = workdir is None
    workdir = workdir or tempfile.mkdtemp(prefix='soak_')
    log_path = os.path.join(workdir, 'soak.BIN')
    t0 = time.monotonic()
    n = generate(log_path, minutes)
    gen_s = time.monotonic() - t0
    if verbose:
        print(f'generated {n} samples ({n / RATE / 60:.1f} min at {RATE} Hz, '
              f'{os.path.getsize(log_path) / 1e6:.1f} MB) in {gen_s:.1f} s', flush=True)
    # A namespace and node names of this run's own: tests may run nodes on the same domain.
    tag = f'soak{os.getpid()}'
    watcher = Watcher(tag, count_outputs)
    procs = {}
    logs = {}
    try:
        def start(name, args):
            logs[name] = open(os.path.join(workdir, f'{name}.log'), 'w')
            own = ['-r', f'__ns:=/{tag}', '-r', f'__node:={tag}_{name}']
            procs[name] = subprocess.Popen([os.path.join(BIN_DIR, name), '--ros-args'] + own + args,
                                           env=env, stdout=logs[name], stderr=subprocess.STDOUT)
        reliable = []
        if reliable_inputs:
            for topic in ('imu/data_raw', 'imu/mag', 'imu/calibrated/data_raw', 'imu/calibrated/mag'):
                reliable += ['-p', f'qos_overrides./{tag}/{topic}.subscription.reliability:=reliable']
            # a sample lost in transport is re-sent after the writer's next heartbeat (up to
            # 3 s in Fast DDS): the calibrator's keep-last output history must still hold it
            for topic in ('imu/calibrated/data_raw', 'imu/calibrated/mag'):
                reliable += ['-p', f'qos_overrides./{tag}/{topic}.publisher.depth:=4096']
        start('calibrator', ['-p', 'calibration_file:=""'] + reliable)
        start('estimator', reliable + ['-r', 'imu/data_raw:=imu/calibrated/data_raw',
                            '-r', 'imu/mag:=imu/calibrated/mag', '-p', 'path_publish_period:=0.0',
                            '-p', f'input_queue_depth:={int(estimator_depth)}'])
        graph = watcher.node
        if not wait(lambda: graph.count_publishers(f'/{tag}/imu/data') >= 1
                    and graph.count_publishers(f'/{tag}/imu/calibrated/data_raw') >= 1
                    and graph.count_subscribers(f'/{tag}/imu/calibrated/data_raw') >= 1, 30):
            raise RuntimeError('the calibrator and the estimator did not come up')
        # The graph knowing both ends is not the calibrator's writer matching the estimator's
        # reader: until it does, the first samples are lost (the pace gate then times out
        # and lets the next window through). Wait until the calibrator reports the match.
        if not wait(lambda: int(watcher.calibrator_status.get('output_subscribers', 0)) >= 1
                    and int(watcher.estimator_status.get('input_publishers', 0)) >= 1, 30):
            raise RuntimeError('the calibrator -> estimator link did not connect')
        start('driver', ['-p', 'source:=file', '-p', f'log_file:={log_path}',
                         '-p', f'rate_factor:={float(rate_factor)}',
                         '-p', 'wait_for_subscribers:=1', '-p', 'shutdown_when_done:=true']
              + (['-p', 'pace_topic:=imu/data', '-p', f'pace_window:={int(pace_window)}']
                 if pace_window > 0 else []))
        pids = {k: p.pid for k, p in procs.items()}

        def estimates():
            if count_outputs:
                return watcher.outputs
            return int(watcher.estimator_status.get('estimates', 0))
        start_time = time.monotonic()
        # "start": once a few thousand messages went through (imports and discovery done)
        wait(lambda: estimates() >= min(5000, n // 10), 120, 0.01)
        first = {k: proc_sample(pid) for k, pid in pids.items()}
        first_outputs = estimates()
        last = dict(first)
        peak = {k: v[0] for k, v in first.items()}
        next_report = time.monotonic() + 60
        while procs['driver'].poll() is None:
            time.sleep(0.5)
            for k, pid in pids.items():
                if procs[k].poll() is None:
                    try:
                        last[k] = proc_sample(pid)
                    except (OSError, StopIteration):     # exited between poll and read
                        continue
                    peak[k] = max(peak[k], last[k][0])
            if verbose and time.monotonic() >= next_report:
                next_report += 60
                print(f'  {time.monotonic() - start_time:.0f} s: {estimates()} estimates; '
                      + ', '.join(f'{k} {v[0]:.1f} MiB' for k, v in last.items()), flush=True)
        # the chain drains: estimator outputs stop growing
        previous = -1
        while estimates() != previous:
            previous = estimates()
            time.sleep(1.5)                    # > the estimator's diagnostics period
        last.update({k: proc_sample(pids[k]) for k in ('calibrator', 'estimator')})
        wall = time.monotonic() - start_time
        time.sleep(1.5)                        # one more estimator diagnostics report
        est = dict(watcher.estimator_status)
    finally:
        for name in ('driver', 'estimator', 'calibrator'):
            p = procs.get(name)
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
        for f in logs.values():
            f.close()
        watcher.close()
    driver_log = open(os.path.join(workdir, 'driver.log')).read()
    published = None
    for line in driver_log.splitlines():
        if 'replay finished:' in line:
            published = int(line.split('replay finished:')[1].split()[0])
    received = int(est.get('imu_messages', -1))
    result = {
        'minutes': minutes, 'samples': n, 'rate_factor': rate_factor,
        'estimator_input_queue_depth': estimator_depth,
        'driver_pace_window': pace_window,
        'reliable_inputs': reliable_inputs,
        'driver_published': published, 'estimator_received': received,
        'estimator_estimates': int(est.get('estimates', -1)),
        'estimator_counted_missing': int(est.get('input_samples_missed', -1)),
        'outputs_received_here': watcher.outputs,
        # samples between the first and the last estimate: the rest was lost at the ends
        'output_span_samples': (int(round((watcher.last_stamp_ns - watcher.first_stamp_ns)
                                          * 1e-9 * RATE)) + 1 if watcher.outputs else None),
        'load_average_end': os.getloadavg(),
        'lost_messages': (published - received) if published is not None else None,
        'wall_s': wall, 'messages_per_s': n / wall if wall > 0 else None,
        'processes': {},
    }
    # messages each process handled after the "start" sample (the calibrator passes on all
    # it gets; what the estimator received is its count, the driver published every one)
    handled = {'driver': n - first_outputs,
               'calibrator': received + result['estimator_counted_missing'] - first_outputs,
               'estimator': received - first_outputs}
    for name in ('driver', 'calibrator', 'estimator'):
        (rss0, cpu0), (rss1, cpu1) = first[name], last[name]
        result['processes'][name] = {
            'rss_start_mib': round(rss0, 1), 'rss_end_mib': round(rss1, 1),
            'rss_peak_mib': round(max(peak.get(name, rss1), rss1), 1),
            'rss_growth_mib': round(rss1 - rss0, 1),
            'cpu_us_per_message': round((cpu1 - cpu0) / max(1, handled[name]) * 1e6, 1)}
    if own_dir:
        shutil.rmtree(workdir, ignore_errors=True)
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--minutes', type=float, default=60.0, help='data to generate (default 60)')
    ap.add_argument('--rate-factor', type=float, default=0.0,
                    help='driver replay speed (0 = as fast as possible, the default)')
    ap.add_argument('--estimator-depth', type=int, default=50,
                    help="the estimator's input_queue_depth (default 50, the node's default)")
    ap.add_argument('--count-outputs', action='store_true',
                    help='also subscribe to imu/data and count every estimate here (costs CPU)')
    ap.add_argument('--pace-window', type=int, default=25,
                    help="driver paced on the estimator's imu/data, this many samples ahead "
                         '(0 = open loop, as fast as the driver can publish)')
    ap.add_argument('--reliable-inputs', action='store_true',
                    help="make the calibrator's and estimator's inputs reliable (qos_overrides)")
    ap.add_argument('--domain', type=int, default=28, help='ROS_DOMAIN_ID if not set')
    ap.add_argument('--json', help='also write the result as JSON here')
    args = ap.parse_args(argv)
    result = run(args.minutes, args.rate_factor, args.domain,
                 estimator_depth=args.estimator_depth, count_outputs=args.count_outputs,
                 pace_window=args.pace_window, reliable_inputs=args.reliable_inputs)
    print(json.dumps(result, indent=2))
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(result, f, indent=2)
    return 0


if __name__ == '__main__':
    sys.exit(main())
