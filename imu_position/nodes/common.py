"""Small helpers shared by the nodes: QoS profiles, stamps, a SIGINT-safe spin loop."""
from __future__ import annotations

import math

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.qos import (HistoryPolicy, QoSProfile, ReliabilityPolicy, DurabilityPolicy,
                       qos_profile_sensor_data)
from rclpy.qos_overriding_options import QoSOverridingOptions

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


def stamp_to_seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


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
