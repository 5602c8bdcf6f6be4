"""The one-process pipeline's ROS-free part (the executable: imu_position.nodes.pipeline).

PIPELINE_PARAMETERS are the parameters of its `pipeline` node (the driver, calibrator and
estimator nodes in the same process keep their own); config/pipeline.yaml mirrors them.
InProcessLink hands a message to the next stage's callbacks directly, publishing it on DDS
too only when asked (intermediate topics) and someone subscribes. EveryNth decides, once per
estimate, whether its outputs are published (output_every).
"""
from __future__ import annotations

from typing import Callable, Iterable, Optional

from imu_position.parameters import ParameterSpec

PIPELINE_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        'output_every', 1,
        "Publish every N-th estimate on imu/data, pose, odom and TF (as robot_localization's "
        'frequency): 10 turns a 512 Hz sensor into 51.2 Hz outputs. Every estimate is still '
        'computed, and path and stationary are unchanged.',
        min=1, max=1_000_000),
    ParameterSpec(
        'intermediate_topics', False,
        'Also publish the intermediate topics on DDS (imu/data_raw, imu/mag, imu/device_orientation '
        'of the driver, imu/calibrated/* of the calibrator), each only while something '
        'subscribes. Off: samples pass from stage to stage in process only. Start-up only.',
        read_only=True),
)


class InProcessLink:
    """Stands in for a stage's publisher: publish(msg) calls the next stages' callbacks with
    the message object itself (no serialisation, no DDS), then publishes it on `dds` when that
    is given and has subscribers. Counts the in-process consumers as subscribers, so a replay
    that waits for subscribers sees them."""

    def __init__(self, callbacks: Iterable[Callable], dds=None):
        self.callbacks = tuple(callbacks)
        self.dds = dds
        self.messages = 0

    def publish(self, msg) -> None:
        self.messages += 1
        for callback in self.callbacks:
            callback(msg)
        dds = self.dds
        if dds is not None and dds.get_subscription_count():
            dds.publish(msg)

    def get_subscription_count(self) -> int:
        return len(self.callbacks) + (self.dds.get_subscription_count() if self.dds else 0)

    def wait_for_all_acked(self, timeout=None) -> bool:
        return self.dds.wait_for_all_acked(timeout) if self.dds is not None else True

    def __getattr__(self, name):          # topic_name, qos_profile, handle, ...
        if self.dds is None:
            raise AttributeError(name)
        return getattr(self.dds, name)


class EveryNth:
    """Whether the outputs of an estimate are published: the first, then every n-th. Asked by
    every output of the same estimate (the same stamp), it answers the same, so pose, odom and
    imu/data always carry the same estimates."""

    def __init__(self, n: int = 1):
        self.n = n
        self._count = -1
        self._stamp: Optional[tuple] = None
        self._keep = True
        self.skipped = 0

    def keep(self, stamp_key) -> bool:
        if stamp_key != self._stamp:
            self._stamp = stamp_key
            self._count += 1
            self._keep = self.n <= 1 or self._count % self.n == 0
            if not self._keep:
                self.skipped += 1
        return self._keep


class EveryNthPublisher:
    """A publisher (or TF broadcaster: method `sendTransform`) that passes on only the messages
    `decide` keeps, keyed by header stamp."""

    def __init__(self, inner, decide: EveryNth, method: str = 'publish'):
        self.inner = inner
        self.decide = decide
        self._send = getattr(inner, method)
        setattr(self, method, self._filtered)

    def _filtered(self, msg) -> None:
        stamp = msg.header.stamp
        if self.decide.keep((stamp.sec, stamp.nanosec)):
            self._send(msg)

    def __getattr__(self, name):
        return getattr(self.inner, name)
