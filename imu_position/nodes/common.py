"""Small helpers shared by the nodes: QoS profiles, stamps, a SIGINT-safe spin loop."""
from __future__ import annotations

import math

import rclpy
from builtin_interfaces.msg import Time
from rclpy.qos import (HistoryPolicy, QoSProfile, ReliabilityPolicy, DurabilityPolicy,
                       qos_profile_sensor_data)

# REP 145 / sensor drivers: best effort, keep last. Subscribers use this so that both
# reliable and best-effort publishers (bags, other drivers) connect.
SENSOR_QOS = qos_profile_sensor_data

# Publishers of sensor streams are reliable so that a reliable subscriber (e.g. a
# recorder) loses nothing, and best-effort subscribers still match.
RELIABLE_SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                                 reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.VOLATILE)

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


def stamp_to_seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def spin_node(node, executor=None) -> None:
    """Spin until Ctrl-C or shutdown, then clean up. Works with any executor."""
    executor = executor or rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        executor.remove_node(node)
        node.destroy_node()
        if rclpy.ok():
            rclpy.try_shutdown()
