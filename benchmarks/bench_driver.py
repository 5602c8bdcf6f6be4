#!/usr/bin/env python3
"""Driver publish rate when replaying test/data/ximu/straightLine.BIN as fast as possible,
and what a reliable default-depth (10) subscriber receives of it.

Runs, all in this one invocation (so the ratios compare like with like):
  * baseline: a bare rclpy loop publishing the same number of sensor_msgs/Imu;
  * driver, rate_factor 0, default max_fast_rate 0 (no limit: one sample per executor
    cycle) and max_fast_rate 1024/s;
each with the subscriber (a) in another process on a SingleThreadedExecutor and (b) in the
same process on the driver's executor (the composed-nodes case). Prints a table: messages
sent, seconds, rate, received, lost, and the rate as a ratio of the baseline's.

    .venv/bin/python benchmarks/bench_driver.py [--repeat N] [--json out.json]

DDS stays on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST); set ROS_DOMAIN_ID to a
domain of your own.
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

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 200))
os.environ['RMW_IMPLEMENTATION'] = 'rmw_fastrtps_cpp'
os.environ.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='imu_position_roslog_'))
os.environ.pop('ROS_LOCALHOST_ONLY', None)

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(REPO, 'test', 'data', 'ximu', 'straightLine.BIN')
N_SAMPLES = 9963


def _qos():
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                      history=HistoryPolicy.KEEP_LAST)


# ------------------------------------------------------------------ subscriber process
def run_subscriber(expected: int, timeout: float) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import Imu
    rclpy.init()
    node = Node('bench_listener')
    count = [0]
    last = [0.0]

    def callback(_msg):
        count[0] += 1
        last[0] = time.monotonic()

    node.create_subscription(Imu, 'imu/data_raw', callback, _qos())
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    print('ready', flush=True)
    start = time.monotonic()
    while time.monotonic() - start < timeout and count[0] < expected:
        executor.spin_once(timeout_sec=0.05)
        if count[0] and time.monotonic() - last[0] > 3.0:
            break                      # the publisher finished and nothing more is coming
    print(json.dumps({'received': count[0]}), flush=True)
    node.destroy_node()
    rclpy.shutdown()


def _start_subscriber(expected: int):
    proc = subprocess.Popen([sys.executable, os.path.abspath(__file__), '--role', 'subscriber',
                             '--expected', str(expected)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == 'ready'
    return proc


def _finish_subscriber(proc) -> int:
    out, _ = proc.communicate(timeout=300)
    return json.loads(out.strip().splitlines()[-1])['received']


def _wait_for(predicate, timeout=20.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not predicate():
        time.sleep(0.005)
    return predicate()


# ------------------------------------------------------------------ cases
def baseline(ctx_holder) -> dict:
    """A bare loop: publish N Imu messages as fast as rclpy allows (no pacing)."""
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import Imu
    proc = _start_subscriber(N_SAMPLES)
    node = Node('bench_baseline', context=ctx_holder)
    pub = node.create_publisher(Imu, 'imu/data_raw', _qos())
    _wait_for(lambda: pub.get_subscription_count() >= 1)
    time.sleep(0.5)                      # let the subscriber side match the writer too
    msg = Imu()
    start = time.perf_counter()
    for i in range(N_SAMPLES):
        msg.header.stamp.nanosec = i
        msg.angular_velocity.x = float(i)
        pub.publish(msg)
    elapsed = time.perf_counter() - start
    received = _finish_subscriber(proc)
    node.destroy_node()
    del rclpy
    return {'case': 'baseline: bare publish loop', 'subscriber': 'other process',
            'sent': N_SAMPLES, 'seconds': elapsed, 'received': received}


def driver_case(ctx, max_fast_rate: float, same_process: bool) -> dict:
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import Imu

    from imu_position.nodes.driver import DriverNode
    received = [0]
    listener = proc = None
    if same_process:
        listener = Node('bench_listener_local', context=ctx, start_parameter_services=False,
                        enable_rosout=False)
        listener.create_subscription(Imu, 'imu/data_raw',
                                     lambda _m: received.__setitem__(0, received[0] + 1), _qos())
    else:
        proc = _start_subscriber(N_SAMPLES)
    driver = DriverNode(context=ctx, parameter_overrides=[
        Parameter('source', value='file'), Parameter('log_file', value=BIN),
        Parameter('rate_factor', value=0.0), Parameter('max_fast_rate', value=max_fast_rate),
        Parameter('wait_for_subscribers', value=1), Parameter('publish_device_orientation', value=True)])
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(driver)
    if listener is not None:
        executor.add_node(listener)
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    _wait_for(lambda: driver.status.state == 'replaying', timeout=30)
    start = time.perf_counter()
    _wait_for(driver.done.is_set, timeout=600)
    elapsed = time.perf_counter() - start
    if proc is not None:
        got = _finish_subscriber(proc)
    else:
        _wait_for(lambda: received[0] >= N_SAMPLES, timeout=5)
        got = received[0]
    stop.set()
    thread.join(timeout=5)
    executor.shutdown(timeout_sec=1)
    sent = driver.status.counts['published_imu']
    driver.destroy_node()
    if listener is not None:
        listener.destroy_node()
    limit = f'max_fast_rate {max_fast_rate:g}' if max_fast_rate else 'max_fast_rate 0 (no limit)'
    return {'case': f'driver, rate_factor 0, {limit}',
            'subscriber': 'same executor' if same_process else 'other process',
            'sent': sent, 'seconds': elapsed, 'received': got}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--role', default='bench', choices=('bench', 'subscriber'))
    parser.add_argument('--expected', type=int, default=N_SAMPLES)
    parser.add_argument('--repeat', type=int, default=1, help='runs of every case')
    parser.add_argument('--json', help='also write the rows here')
    args = parser.parse_args(argv)
    if args.role == 'subscriber':
        run_subscriber(args.expected, timeout=300.0)
        return 0
    import rclpy
    from rclpy.context import Context
    rows = []
    for _ in range(args.repeat):
        ctx = Context()
        rclpy.init(context=ctx)
        rows.append(baseline(ctx))
        for rate in (0.0, 1024.0):
            for same in (False, True):
                rows.append(driver_case(ctx, rate, same))
        ctx.try_shutdown()
    base = [r for r in rows if r['case'].startswith('baseline')]
    base_rate = sum(r['sent'] / r['seconds'] for r in base) / len(base)
    load = os.getloadavg()
    print(f'# straightLine.BIN, {N_SAMPLES} inertial samples; host load average '
          f'{load[0]:.1f} (2 cores shared); baseline {base_rate:.0f} msg/s')
    print(f'| {"case":42s} | {"subscriber":14s} | sent | s | msg/s | received | lost | vs baseline |')
    print('|---|---|---:|---:|---:|---:|---:|---:|')
    for r in rows:
        rate = r['sent'] / r['seconds']
        r['rate'] = rate
        r['lost'] = r['sent'] - r['received']
        print(f"| {r['case']:42s} | {r['subscriber']:14s} | {r['sent']} | {r['seconds']:.2f} | "
              f"{rate:.0f} | {r['received']} | {r['lost']} | {rate / base_rate:.3f} |")
    if args.json:
        with open(args.json, 'w') as f:
            json.dump({'load_average': load, 'rows': rows}, f, indent=2)
    return 0


if __name__ == '__main__':
    sys.exit(main())
