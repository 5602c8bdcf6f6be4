"""The one-process pipeline's ROS-free part (the executable: imu_position.nodes.pipeline).

PIPELINE_PARAMETERS are the parameters of its `pipeline` node (the driver, calibrator and
estimator nodes in the same process keep their own); config/pipeline.yaml mirrors them.
InProcessLink hands a message to the next stage's callbacks directly, publishing it on DDS
too only when asked (intermediate topics) and someone subscribes. EveryNth decides, once per
estimate, whether its outputs are published (output_every; the estimator node asks it before
it fills them).
"""
from __future__ import annotations

import time
from collections import deque
from typing import Callable, Iterable, Optional

import numpy as np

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
    ParameterSpec(
        'shutdown_when_done', True,
        'A replay (source file, not looping): end the process once the log has been replayed '
        'and the last estimates are acknowledged (exit 0). False keeps it running until a '
        "signal, as the driver's own shutdown_when_done (default false) does.",
        read_only=True),
    ParameterSpec(
        'diagnostics_period', 1.0,
        'Seconds between /diagnostics messages of the pipeline node (samples handed over, '
        'estimates published and skipped, Imu-in to pose-out latency in process).',
        min=0.05, max=3600.0),
)


# Samples due per replay tick at output_every 1: a 512 Hz replay wakes the process 64 times
# a second and hands its poses out in bursts of 8 (15.6 ms); every 4 cost about 1.2 points
# of a core more (benchmarks/bench_one_process.py); samples_per_tick:=8 ticks every 4.
MIN_SAMPLES_PER_SEND_TICK = 8


def replay_samples_per_tick(output_every: int) -> int:
    """What the driver's samples_per_tick 0 (automatic, its default) means in the one-process
    pipeline. The replay timer ticks every samples_per_tick / 2 samples (room to catch up),
    so this makes one tick per published estimate, and the kept sample the last one the tick
    sends (EveryNth keeps sample 0, N, 2N...): the consumer waits for no batch, and a 512 Hz
    replay at output_every 10 wakes the process 51 times a second, not 512 (the wake-ups, not
    the samples, are most of the CPU: benchmarks/bench_one_process.py)."""
    return min(1000, 2 * max(MIN_SAMPLES_PER_SEND_TICK, output_every))


class InProcessLink:
    """Stands in for a stage's publisher: publish(msg) calls the next stages' callbacks with
    the message object itself (no serialisation, no DDS), then publishes it on `dds` when that
    is given and has subscribers. Counts the in-process consumers as subscribers, so a replay
    that waits for subscribers sees them."""

    def __init__(self, callbacks: Iterable[Callable], dds=None):
        self.callbacks = tuple(callbacks)
        self.dds = dds
        self.messages = 0
        self.last_in = 0.0          # time.perf_counter() of the last message handed over

    def publish(self, msg) -> None:
        self.messages += 1
        self.last_in = time.perf_counter()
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
    """Whether the outputs of an estimate are published: the first, then every n-th. Keyed by
    the estimate's stamp: asked again for the same estimate it answers the same, so pose, odom,
    imu/data and TF always carry the same estimates."""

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


class NotifyingPublisher:
    """A publisher that calls on_send() after each publish (the pipeline's latency figure)."""

    def __init__(self, inner, on_send: Callable[[], None]):
        self.inner = inner
        self._publish = inner.publish
        self.on_send = on_send

    def publish(self, msg) -> None:
        self._publish(msg)
        self.on_send()

    def get_subscription_count(self) -> int:      # asked per estimate: no __getattr__ detour
        return self.inner.get_subscription_count()

    def __getattr__(self, name):
        return getattr(self.inner, name)


class Latency:
    """Seconds from a message entering the pipeline to an output leaving it, the last `keep`."""

    def __init__(self, keep: int = 20000):
        self.samples: deque = deque(maxlen=keep)

    def since(self, t_in: float) -> None:
        self.samples.append(time.perf_counter() - t_in)

    def summary_us(self) -> dict:
        if not self.samples:
            return {}
        a = np.fromiter(self.samples, float) * 1e6
        return {'latency_us_p50': float(np.percentile(a, 50)),
                'latency_us_p99': float(np.percentile(a, 99)),
                'latency_us_max': float(a.max()), 'latency_count': len(a)}
