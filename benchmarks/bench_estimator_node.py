#!/usr/bin/env python3
"""Speed of the `estimator` node: sustained input rate and Imu-in -> pose-out latency.

    cd <repo> && export ROS_DOMAIN_ID=<yours> && source scripts/ros-env.sh
    .venv/bin/python benchmarks/bench_estimator_node.py [--duration 5] [--repeat 3]
        [--rates 512,1024,2048,4096,max] [--executors single_threaded,events]

Three processes per measurement, all on loopback DDS:
  source  publishes sensor_msgs/Imu on imu/data_raw (reliable, like the driver) at a paced
          rate, or as fast as it can ("max"); header.stamp = wall-clock send time.
  target  the node under test: the real EstimatorNode, or the baseline, an echo node that
          turns each Imu into a PoseStamped with the same stamp and does nothing else.
  sink    subscribes to pose (reliable, depth 10), latency = receive wall time - stamp.
Both nodes subscribe with the estimator's input QoS (sensor-data: best effort, depth
input_queue_depth), so an overloaded target drops input instead of queueing it without
bound: "delivered" is poses received / Imu sent, and the output rate at "max" is the
most the target sustains while flooded. "cpu us/msg" is the target's CPU time per
delivered message, the figure least disturbed by other load. Ratios estimator / echo come
from the same run, which cancels most of the noise of a shared 2-core machine.
The source replays a synthetic bench-like profile (rests and 10 cm moves) so the pipeline
does its real work, including stationary detection and segment corrections.
Wall-clock stamps make the estimator's dt the real send spacing, which is what a live
driver gives it.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)


def _ros_environment() -> None:
    # Same rules as the tests: loopback only, own domain, temp log dir.
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ['RMW_IMPLEMENTATION'] = 'rmw_fastrtps_cpp'
    os.environ.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 200))
    os.environ.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='bench_estimator_roslog_'))
    os.environ.pop('ROS_LOCALHOST_ONLY', None)


G = 9.80665


def bench_profile(rate_hz: float, seconds: float = 8.0):
    """Specific force (level sensor) of rests and 10 cm moves along x, forward then back,
    each a linear-unit move: a 0.4 s half-sine ramp to 0.1 m/s, a 0.6 s cruise, a mirrored
    stop. The source cycles through this table."""
    import numpy as np
    n = int(rate_hz * seconds)
    t = np.arange(n) / rate_hz
    ax = np.zeros(n)
    speed, ramp, cruise = 0.1, 0.4, 0.6
    peak = speed * math.pi / (2 * ramp)
    for k, sign in enumerate((1.0, -1.0)):
        start = k * seconds / 2.0 + 1.5
        for t0, direction in ((start, 1.0), (start + ramp + cruise, -1.0)):
            inside = (t >= t0) & (t < t0 + ramp)
            ax[inside] = sign * direction * peak * np.sin(math.pi * (t[inside] - t0) / ramp)
    rng = np.random.default_rng(1)
    accel = np.column_stack([ax, np.zeros(n), np.full(n, G)]) + rng.normal(0, 0.015, (n, 3))
    gyro = rng.normal(0, 0.0015, (n, 3))
    return gyro, accel


# ---------------------------------------------------------------- roles (child processes)
def _output_qos():
    # The estimator's pose QoS (reliable, keep last 10), so echo and estimator match alike.
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE)


def role_target(args) -> int:
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.node import Node
    from sensor_msgs.msg import Imu
    rclpy.init()
    if args.kind == 'estimator':
        from imu_position.nodes.estimator import EstimatorNode
        node = EstimatorNode()
    else:
        node = Node('echo')
        pub = node.create_publisher(PoseStamped, 'pose', _output_qos())
        out = PoseStamped()
        out.header.frame_id = 'odom'

        def echo(msg: Imu) -> None:
            out.header.stamp = msg.header.stamp
            out.pose.orientation = msg.orientation
            pub.publish(out)
        from imu_position.estimator.config import NODE_PARAMETERS
        from imu_position.nodes.estimator import input_qos
        depth = {p.name: p.default for p in NODE_PARAMETERS}['input_queue_depth']
        node.create_subscription(Imu, 'imu/data_raw', echo, input_qos(depth))
    if args.executor == 'events':
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor()
    else:
        executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    print('READY', flush=True)
    from rclpy._rclpy_pybind11 import RCLError
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    except RCLError:
        if rclpy.ok():   # else: SIGTERM shut the context down between two spins
            raise
    finally:
        rclpy.try_shutdown()
    return 0


def role_sink(args) -> int:
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.experimental import EventsExecutor

    rclpy.init()
    node = rclpy.create_node('bench_sink')
    latencies = []
    first_last = [None, None]

    def on_pose(msg) -> None:
        now = time.time_ns()
        latencies.append(now - (msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec))
        if first_last[0] is None:
            first_last[0] = now
        first_last[1] = now
    sub = node.create_subscription(PoseStamped, 'pose', on_pose, _output_qos())
    executor = EventsExecutor()  # cheapest receiver, so the sink is not the bottleneck
    executor.add_node(node)
    deadline = time.monotonic() + 30
    while sub.get_publisher_count() < 1 and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    print('READY', flush=True)
    quiet_since = time.monotonic()
    count = 0
    hard_stop = time.monotonic() + args.timeout
    while time.monotonic() < hard_stop:
        executor.spin_once(timeout_sec=0.05)
        if len(latencies) != count:
            count = len(latencies)
            quiet_since = time.monotonic()
        elif count and time.monotonic() - quiet_since > 1.5:
            break
    span = (first_last[1] - first_last[0]) * 1e-9 if count > 1 else float('nan')
    print(json.dumps({'received': count, 'span_s': span, 'latency_ns': latencies}), flush=True)
    rclpy.try_shutdown()
    return 0


def role_source(args) -> int:
    import rclpy
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import Imu
    from imu_position.nodes.common import RELIABLE_SENSOR_QOS

    rclpy.init()
    node = rclpy.create_node('bench_source')
    pub = node.create_publisher(Imu, 'imu/data_raw', RELIABLE_SENSOR_QOS)
    executor = EventsExecutor()
    executor.add_node(node)
    deadline = time.monotonic() + 30
    while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    time.sleep(0.5)  # let the target's side of the match settle too (not a measurement)
    paced = args.rate > 0
    gyro, accel = bench_profile(args.rate if paced else 512.0)
    msg = Imu()
    msg.header.frame_id = 'imu_link'
    msg.orientation_covariance[0] = -1.0
    for i in (0, 4, 8):
        msg.angular_velocity_covariance[i] = 0.0015 ** 2
        msg.linear_acceleration_covariance[i] = 0.015 ** 2
    n_total = int((args.rate if paced else 1e9) * args.duration)
    start = time.monotonic()
    sent = 0
    period = 1.0 / args.rate if paced else 0.0
    rows = len(gyro)
    while sent < n_total:
        now = time.monotonic()
        if now - start > args.duration:
            break
        if paced:
            due = start + sent * period
            if due > now:
                time.sleep(due - now)
        i = sent % rows
        g, a = gyro[i], accel[i]
        ns = time.time_ns()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        w = msg.angular_velocity
        w.x, w.y, w.z = float(g[0]), float(g[1]), float(g[2])
        la = msg.linear_acceleration
        la.x, la.y, la.z = float(a[0]), float(a[1]), float(a[2])
        pub.publish(msg)
        sent += 1
    elapsed = time.monotonic() - start
    print(json.dumps({'sent': sent, 'elapsed_s': elapsed}), flush=True)
    time.sleep(0.5)  # let reliable traffic drain before the participant goes away
    rclpy.try_shutdown()
    return 0


# ---------------------------------------------------------------- orchestration
def _cpu_seconds(pid: int) -> float:
    try:
        with open(f'/proc/{pid}/stat') as f:
            fields = f.read().rsplit(')', 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')
    except (OSError, IndexError, ValueError):
        return float('nan')


def _child(role: str, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, os.path.abspath(__file__), '--role', role, *extra],
                            stdout=subprocess.PIPE, text=True, cwd=REPO)


def _wait_ready(proc: subprocess.Popen, what: str) -> None:
    line = proc.stdout.readline()
    if line.strip() != 'READY':
        raise RuntimeError(f'{what} did not start (said {line!r})')


def _percentile(values, q):
    import numpy as np
    return float(np.percentile(values, q)) if len(values) else float('nan')


def measure(kind: str, executor: str, rate: float, duration: float) -> dict:
    target = _child('target', '--kind', kind, '--executor', executor)
    try:
        _wait_ready(target, 'target')
        sink = _child('sink', '--timeout', str(duration + 40))
        _wait_ready(sink, 'sink')
        cpu0, t0 = _cpu_seconds(target.pid), time.monotonic()
        source = _child('source', '--rate', str(rate), '--duration', str(duration))
        src = json.loads(source.stdout.readline())
        source.wait(timeout=30)
        cpu1, t1 = _cpu_seconds(target.pid), time.monotonic()
        out = json.loads(sink.stdout.readline())
        sink.wait(timeout=30)
    finally:
        target.terminate()
        try:
            target.wait(timeout=10)
        except subprocess.TimeoutExpired:
            target.kill()
    lat = [v * 1e-3 for v in out['latency_ns']]  # µs
    sent_rate = src['sent'] / src['elapsed_s']
    received = out['received']
    return {
        'target': kind, 'executor': executor, 'rate': 'max' if rate <= 0 else rate,
        'sent': src['sent'], 'sent_rate_hz': sent_rate, 'received': received,
        'delivered': received / src['sent'] if src['sent'] else float('nan'),
        'output_rate_hz': received / out['span_s'] if received > 1 else float('nan'),
        'latency_p50_us': _percentile(lat, 50), 'latency_p99_us': _percentile(lat, 99),
        'target_cpu_percent': 100.0 * (cpu1 - cpu0) / (t1 - t0),
        # CPU per delivered message: far less sensitive to other load than rates are.
        'cpu_us_per_message': 1e6 * (cpu1 - cpu0) / received if received else float('nan'),
    }


def _median_run(runs: list) -> dict:
    """Each numeric field's median over repeated runs (a shared machine has outliers)."""
    import numpy as np
    out = dict(runs[0])
    for key, value in runs[0].items():
        if isinstance(value, float) and key != 'rate':
            out[key] = float(np.nanmedian([r[key] for r in runs]))
    out['repeats'] = len(runs)
    return out


def in_process_costs(samples: int = 4096) -> dict:
    """CPU time per sample without DDS delivery: PositionPipeline.update alone, and the node's
    whole Imu callback (conversion, update, three publishes with no subscriber). Run in a
    child process so this process never starts rclpy."""
    code = f'''
import json, time, sys
sys.path.insert(0, {HERE!r})
import rclpy
from rclpy.context import Context
from sensor_msgs.msg import Imu
from bench_estimator_node import bench_profile
from imu_position.data import ImuSample
from imu_position.fusion.pipeline import PositionPipeline
from imu_position.nodes.estimator import EstimatorNode
gyro, accel = bench_profile(512.0)
n = min({samples}, len(gyro))
pipe = PositionPipeline()
items = [ImuSample(i / 512.0, gyro[i], accel[i]) for i in range(n)]
t0 = time.process_time()   # CPU time: what other load on the machine cannot inflate
for s in items:
    pipe.update(s)
pipeline_us = (time.process_time() - t0) / n * 1e6
ctx = Context(); rclpy.init(context=ctx)
node = EstimatorNode(context=ctx)
msgs = []
for i in range(n):
    m = Imu(); ns = 1_700_000_000_000_000_000 + int(i * 1e9 / 512)
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 1_000_000_000)
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = map(float, gyro[i])
    m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = map(float, accel[i])
    msgs.append(m)
t0 = time.process_time()
for m in msgs:
    node._on_imu(m)
node_us = (time.process_time() - t0) / n * 1e6
print(json.dumps({{'pipeline_us': pipeline_us, 'node_callback_us': node_us}}))
ctx.try_shutdown()
'''
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         cwd=REPO, timeout=300)
    lines = [line for line in out.stdout.splitlines() if line.startswith('{')]
    if not lines:
        raise RuntimeError('in-process measurement failed: ' + out.stderr[-500:])
    return json.loads(lines[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--role', choices=('target', 'sink', 'source'), help=argparse.SUPPRESS)
    parser.add_argument('--kind', default='estimator', help=argparse.SUPPRESS)
    parser.add_argument('--executor', default='single_threaded', help=argparse.SUPPRESS)
    parser.add_argument('--rate', type=float, default=512.0, help=argparse.SUPPRESS)
    parser.add_argument('--timeout', type=float, default=60.0, help=argparse.SUPPRESS)
    parser.add_argument('--duration', type=float, default=5.0, help='seconds per measurement')
    parser.add_argument('--rates', default='512,2048,max',
                        help='comma-separated input rates in Hz, "max" = as fast as possible')
    parser.add_argument('--executors', default='single_threaded,events')
    parser.add_argument('--targets', default='echo,estimator',
                        help='nodes to measure: echo (baseline) and/or estimator')
    parser.add_argument('--repeat', type=int, default=1,
                        help='runs per measurement; the table shows their medians')
    parser.add_argument('--json', help='also write the results to this file')
    args = parser.parse_args(argv)
    _ros_environment()
    if args.role == 'target':
        return role_target(args)
    if args.role == 'sink':
        return role_sink(args)
    if args.role == 'source':
        return role_source(args)

    rates = [0.0 if r.strip() == 'max' else float(r) for r in args.rates.split(',')]
    results = []
    print(f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, {args.duration:g} s per run, '
          f'median of {args.repeat}, '
          f'{os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}', flush=True)
    costs = in_process_costs()
    print(f'in-process, no DDS: PositionPipeline.update {costs["pipeline_us"]:.0f} us/sample; '
          f'the node\'s whole Imu callback {costs["node_callback_us"]:.0f} us/sample')
    header = (f'{"target":9} {"executor":15} {"rate":>6} {"sent Hz":>8} {"deliv":>6} '
              f'{"out Hz":>8} {"p50 us":>8} {"p99 us":>8} {"cpu %":>6} {"cpu us/msg":>10}')
    print(header)
    for executor in args.executors.split(','):
        for rate in rates:
            for kind in args.targets.split(','):
                runs = [measure(kind, executor, rate, args.duration) for _ in range(args.repeat)]
                r = _median_run(runs)
                results.append(r)
                print(f'{kind:9} {executor:15} {str(r["rate"]):>6} {r["sent_rate_hz"]:8.0f} '
                      f'{r["delivered"]:6.3f} {r["output_rate_hz"]:8.0f} '
                      f'{r["latency_p50_us"]:8.0f} {r["latency_p99_us"]:8.0f} '
                      f'{r["target_cpu_percent"]:6.1f} {r["cpu_us_per_message"]:10.0f}', flush=True)
    print('\nratios estimator / echo (same run):')
    for executor in args.executors.split(','):
        for rate in rates:
            key = 'max' if rate <= 0 else rate
            pair = {r['target']: r for r in results if r['executor'] == executor and r['rate'] == key}
            if len(pair) < 2:
                continue
            e, b = pair['estimator'], pair['echo']
            print(f'  {executor:15} rate {str(key):>6}: output rate x{e["output_rate_hz"] / b["output_rate_hz"]:.2f}, '
                  f'delivered {e["delivered"]:.3f} vs {b["delivered"]:.3f}, '
                  f'p50 latency x{e["latency_p50_us"] / b["latency_p50_us"]:.2f}, '
                  f'p99 latency x{e["latency_p99_us"] / b["latency_p99_us"]:.2f}, '
                  f'cpu per message x{e["cpu_us_per_message"] / b["cpu_us_per_message"]:.2f}')
    print('\nsustained input rate (highest paced rate with >= 99% of poses delivered):')
    for executor in args.executors.split(','):
        for kind in args.targets.split(','):
            ok = [r['rate'] for r in results if r['executor'] == executor and r['target'] == kind
                  and r['rate'] != 'max' and r['delivered'] >= 0.99]
            flood = [r for r in results if r['executor'] == executor and r['target'] == kind
                     and r['rate'] == 'max']
            best = f'{max(ok):.0f} Hz' if ok else 'none of the rates tried'
            extra = (f'; flooded at {flood[0]["sent_rate_hz"]:.0f} Hz it still outputs '
                     f'{flood[0]["output_rate_hz"]:.0f} Hz') if flood else ''
            cpu = [r['cpu_us_per_message'] for r in results if r['executor'] == executor
                   and r['target'] == kind and r['rate'] != 'max']
            capacity = (f'; CPU-bound capacity on one free core ~{1e6 / min(cpu):.0f} Hz '
                        f'({min(cpu):.0f} us/msg)') if cpu else ''
            print(f'  {kind:9} {executor:15} {best}{extra}{capacity}')
    if args.json:
        with open(args.json, 'w') as f:
            json.dump({'in_process': costs, 'runs': results}, f, indent=1)
    return 0


if __name__ == '__main__':
    sys.exit(main())
