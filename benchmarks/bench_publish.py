"""What a published PoseStamped costs the publisher: a message object against the same message
as CDR bytes packed by imu_position.estimator.cdr (what the estimator publishes).

    python benchmarks/bench_publish.py [--rate 512] [--seconds 5] [--rounds 3]

This process publishes on a reliable topic (the estimator's pose QoS) at a paced rate; a
subscriber in another process takes every message. The modes alternate round by round in the
same run: `message` (fill a PoseStamped, publish it: rclpy converts it and rmw serialises it)
and `bytes` (pack the same fields, publish the bytes), and both once more with nobody
subscribed (half as long). The figure is the publisher's CPU per message, µs (user + system, this process,
the pacing sleeps included, which the no-subscriber rows show).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')

TOPIC = 'bench_publish/pose'

SUBSCRIBER = f'''
import sys, time, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from geometry_msgs.msg import PoseStamped
from imu_position.nodes.common import make_executor
rclpy.init()
node = rclpy.create_node('bench_publish_subscriber')
node.create_subscription(PoseStamped, '{TOPIC}', lambda m: None,
                         QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                                    reliability=ReliabilityPolicy.RELIABLE))
executor = make_executor('events')
executor.add_node(node)
end = time.monotonic() + float(sys.argv[1])
try:
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.1)
except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
    pass
'''


def _cpu() -> float:
    t = os.times()
    return t.user + t.system


def _round(publisher, mode: str, rate: float, seconds: float) -> float:
    from geometry_msgs.msg import PoseStamped
    from imu_position.estimator.cdr import POSE_STAMPED_DOUBLES, StampedDoubles
    msg, packer = PoseStamped(), StampedDoubles(POSE_STAMPED_DOUBLES)
    n = int(rate * seconds)
    c0, t0 = _cpu(), time.monotonic()
    for i in range(n):
        sec, nanosec = 1_700_000_000 + i // 512, (i % 512) * 1_953_125
        x, y, z = 0.001 * i, 0.002, 0.003
        if mode == 'message':
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
            msg.header.frame_id = 'map'
            p, o = msg.pose.position, msg.pose.orientation
            p.x, p.y, p.z = x, y, z
            o.x, o.y, o.z, o.w = 0.0, 0.0, 0.0, 1.0
            publisher.publish(msg)
        else:
            publisher.publish(packer.pack(sec, nanosec, ('map',), (x, y, z, 0.0, 0.0, 0.0, 1.0)))
        wait = t0 + (i + 1) / rate - time.monotonic()
        if wait > 0:
            time.sleep(wait)
    return 1e6 * (_cpu() - c0) / n


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--rate', type=float, default=512.0)
    ap.add_argument('--seconds', type=float, default=5.0, help='per round and mode')
    ap.add_argument('--rounds', type=int, default=3)
    args = ap.parse_args(argv)

    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    rclpy.init()
    node = rclpy.create_node('bench_publish')
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                     reliability=ReliabilityPolicy.RELIABLE)
    publisher = node.create_publisher(PoseStamped, TOPIC, qos)
    results = {}
    try:
        for _ in range(args.rounds):
            for mode in ('message', 'bytes'):
                results.setdefault((mode, 'nobody subscribed'), []).append(
                    _round(publisher, mode, args.rate, args.seconds / 2))
        total = 2 * args.rounds * args.seconds + 30
        sub = subprocess.Popen([sys.executable, '-c', SUBSCRIBER, str(total)])
        try:
            deadline = time.monotonic() + 20
            while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
                time.sleep(0.05)
            if publisher.get_subscription_count() == 0:
                print('the subscriber never matched', file=sys.stderr)
                return 1
            time.sleep(1.0)
            for _ in range(args.rounds):
                for mode in ('message', 'bytes'):
                    results.setdefault((mode, 'one reliable subscriber'), []).append(
                        _round(publisher, mode, args.rate, args.seconds))
        finally:
            sub.terminate()
            sub.wait(timeout=10)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    print(f'PoseStamped at {args.rate:g} Hz, publisher CPU per message (us), '
          f'{args.seconds:g} s rounds')
    for (mode, case), values in results.items():
        print(f'{case:<24} {mode:<8} ' + ' '.join(f'{v:7.1f}' for v in values))
    for case in ('nobody subscribed', 'one reliable subscriber'):
        m, b = results[('message', case)], results[('bytes', case)]
        print(f'{case}: bytes save {sum(m) / len(m) - sum(b) / len(b):.1f} us a message')
    return 0


if __name__ == '__main__':
    sys.exit(main())
