"""`imu-position play BAG [--rate R] [--clock] [--loop] [--topics ...]`: publish a bag's topics
with their recorded timing, without rosbag2.

Each topic gets a real rclpy publisher of its recorded type (reliable, volatile, keep
last 100) and the stored CDR bytes are published as they are. Message i goes out at
start + (t_i - t_0) / rate on the monotonic clock, t_i being the recorded (bag) time.
--rate 0 plays as fast as possible with flow control: each publisher keeps the last
5 messages (half a default subscriber's depth of 10) and, whenever those 5 are out,
waits until every reliable subscriber has acknowledged them (waiting exactly when the
history is full makes Fast DDS ask for the acknowledgement at once). Measured on a
busy 2-core machine, 9963 Imu messages to a default (depth 10, SingleThreadedExecutor)
subscriber in another process at about 650 messages/s: 3 runs of 4 lost nothing, one
lost 40 (0.4 %); with 10 in flight 0.1-1.6 % were lost. Acknowledgements cannot tell
when a subscriber's callback falls behind (see BagPlayer): for a guarantee, use a
deeper subscriber queue or --rate > 0.
--clock also publishes /clock (rosgraph_msgs/Clock) with the bag time, for
use_sim_time nodes. rclpy is imported only when the command runs.
"""
from __future__ import annotations

import importlib
import threading
import time
from typing import Callable, Dict, Iterable, Optional

from imu_position.cli.options import bounded
from imu_position.errors import InputError

RATE = bounded(0.0, 1000.0, why='a speed factor; 0 plays as fast as possible')
CLOCK_RATE = bounded(0.0, 10_000.0, 'Hz', '/clock messages per second of bag time',
                     lo_open=True)
WAIT = bounded(0.0, 3600.0, 's', 'up to an hour')


def message_class(msgtype: str):
    """'sensor_msgs/msg/Imu' -> the rclpy message class (rosidl type lookup by import)."""
    parts = msgtype.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3:
        raise InputError(f'malformed message type {msgtype!r}')
    package, kind, name = parts
    try:
        return getattr(importlib.import_module(f'{package}.{kind}'), name)
    except (ImportError, AttributeError):
        raise InputError(f'message type {msgtype} is not installed here') from None


class BagPlayer:
    """Publish a bag through a node's publishers. Blocking: call play() from any thread;
    publishing needs no spinning.

    Flow control at rate 0: per publisher, wait_for_all_acked after every `flow_depth`
    messages (its history depth then). Acknowledged means the subscriber's DDS history
    holds the sample, not that its callback ran: a keep-last subscriber much slower
    than DDS can still overwrite its own queue, and best-effort subscribers send no
    acknowledgements at all. Callers that know their consumer (the demo, the end-to-end
    test) pass `flow(published_count)`, which blocks until the consumer has caught up.
    """

    def __init__(self, node, bag_path, rate: float = 1.0, topics: Optional[Iterable[str]] = None,
                 clock: bool = False, clock_rate: float = 100.0, loop: bool = False,
                 qos_depth: int = 100, flow_depth: int = 5, ack_timeout: float = 2.0,
                 flow: Optional[Callable[[int], None]] = None,
                 stop: Optional[threading.Event] = None):
        from imu_position.bag.reader import bag_topics
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        if not 0 <= rate < float('inf'):
            raise InputError('--rate must be >= 0 (0 = as fast as possible)')
        if clock and not 0 < clock_rate < float('inf'):
            raise InputError('--clock-rate must be positive')
        self.node = node
        self.bag_path = bag_path
        self.rate = float(rate)
        self.loop = loop
        self.flow_depth = max(1, int(flow_depth))
        self.ack_timeout = ack_timeout
        self.flow = flow
        self.clock_period_ns = int(1e9 / clock_rate)
        infos = bag_topics(bag_path)
        wanted = None if topics is None else {t if t.startswith('/') else '/' + t for t in topics}
        if wanted is not None:
            unknown = wanted - set(infos)
            if unknown:
                raise InputError(f'{bag_path}: no topic {", ".join(sorted(unknown))} '
                                 f'(topics: {", ".join(sorted(infos))})')
        self.topics = sorted(t for t in infos if wanted is None or t in wanted)
        if self.rate == 0 and flow is None:
            qos_depth = self.flow_depth
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=qos_depth,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
        self.publishers = {}
        for topic in self.topics:
            cls = message_class(infos[topic].msgtype)
            self.publishers[topic] = node.create_publisher(cls, topic, qos)
        self.clock_publisher = None
        if clock:
            from rosgraph_msgs.msg import Clock
            self.clock_publisher = node.create_publisher(Clock, '/clock', qos)
        self.counts: Dict[str, int] = {t: 0 for t in self.topics}
        self.published = 0
        self.ack_timeouts = 0
        self._unacked: Dict[str, int] = {t: 0 for t in self.topics}
        self._stop = stop if stop is not None else threading.Event()   # set: stop playing

    def stop(self) -> None:
        self._stop.set()

    def wait_for_subscribers(self, topics: Optional[Iterable[str]] = None, count: int = 1,
                             timeout: float = 10.0) -> bool:
        """Wait (polling discovery) until each given topic has `count` subscribers."""
        names = [t if t.startswith('/') else '/' + t for t in (topics or self.topics)]
        deadline = time.monotonic() + timeout
        while not self._stop.is_set():
            if all(self.publishers[t].get_subscription_count() >= count for t in names):
                return True
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)
        return False

    def _publish_clock(self, t_ns: int) -> None:
        from rosgraph_msgs.msg import Clock
        from builtin_interfaces.msg import Time
        msg = Clock()
        msg.clock = Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
        self.clock_publisher.publish(msg)

    def _ack(self, topics: Iterable[str]) -> None:
        from rclpy.duration import Duration
        for topic in topics:
            pub = self.publishers[topic]
            self._unacked[topic] = 0
            if pub.get_subscription_count() > 0 and not pub.wait_for_all_acked(
                    Duration(seconds=self.ack_timeout)):
                self.ack_timeouts += 1

    def play(self) -> Dict[str, int]:
        """Play once (or until stop() when looping); returns messages published per topic."""
        from imu_position.bag.reader import iter_serialized
        while True:
            self._play_once(iter_serialized(self.bag_path, self.topics))
            if not self.loop or self._stop.is_set():
                break
        if self.rate == 0 and self.flow is None:
            self._ack([t for t, n in self._unacked.items() if n])
        return dict(self.counts)

    def _wait_until(self, wall0: float, t_ns: int, t0: int) -> bool:
        """Sleep until bag time t_ns is due (rate > 0); False if stopped meanwhile."""
        if self.rate > 0:
            delay = wall0 + (t_ns - t0) * 1e-9 / self.rate - time.monotonic()
            if delay > 0 and self._stop.wait(delay):
                return False
        return not self._stop.is_set()

    def _play_once(self, messages) -> None:
        t0 = None
        wall0 = time.monotonic()
        next_clock = None
        for topic, t_ns, _msgtype, data in messages:
            if self._stop.is_set():
                break
            if t0 is None:
                t0 = next_clock = t_ns
            if self.clock_publisher is not None:
                # /clock ticks every clock period of bag time, also between messages
                while next_clock <= t_ns:
                    if not self._wait_until(wall0, next_clock, t0):
                        return
                    self._publish_clock(next_clock)
                    next_clock += self.clock_period_ns
            if not self._wait_until(wall0, t_ns, t0):
                return
            self.publishers[topic].publish(data)
            self.counts[topic] += 1
            self.published += 1
            if self.rate == 0:
                if self.flow is not None:
                    self.flow(self.published)
                else:
                    self._unacked[topic] += 1
                    if self._unacked[topic] >= self.flow_depth:
                        self._ack([topic])


def add_arguments(parser) -> None:
    parser.add_argument('bag', metavar='BAG', help='rosbag2 directory or .mcap file')
    parser.add_argument('--rate', type=RATE, default=1.0, metavar='R',
                        help='speed factor (default 1 = recorded timing; 0 = as fast as '
                             'possible with flow control)')
    parser.add_argument('--clock', action='store_true', help='also publish /clock (bag time)')
    parser.add_argument('--clock-rate', type=CLOCK_RATE, default=100.0, metavar='HZ',
                        help='/clock messages per second of bag time (default 100)')
    parser.add_argument('--loop', action='store_true', help='play again and again until Ctrl-C')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC', default=None,
                        help='play only these topics')
    parser.add_argument('--wait-for-subscribers', type=WAIT, default=0.0, metavar='S',
                        help='wait up to S seconds for a subscriber on every topic first')


def run(args) -> int:
    from imu_position.bag.reader import bag_topics
    bag_topics(args.bag)              # an unreadable bag is one line before rclpy starts
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from imu_position.nodes.common import StopRequest, tear_down

    # SIGINT or SIGTERM (Ctrl-C, `ros2 launch` stopping) ends the playing like the nodes:
    # what was played is said, exit 0 (rclpy's own handlers stay out: see StopRequest)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = StopRequest('imu-position play').install()
    nodes = [rclpy.create_node('bag_player')]
    try:
        node = nodes[0]
        player = BagPlayer(node, args.bag, rate=args.rate, topics=args.topics, clock=args.clock,
                           clock_rate=args.clock_rate, loop=args.loop, stop=stop.event)
        if args.wait_for_subscribers > 0 and not player.wait_for_subscribers(
                timeout=args.wait_for_subscribers) and not stop.requested:
            node.get_logger().warning('not every topic has a subscriber; playing anyway')
        counts = player.play()
        played = 'played ' + ', '.join(f'{t} {n}' for t, n in counts.items())
        # flushed: a pipe holds it back, and it must not be lost if the teardown below is stuck
        print(played if not stop.requested else f'{stop.signal_name}: stopped; {played}',
              flush=True)
    finally:
        # the nodes' bounded stop: a teardown stuck in the middleware dumps its stacks and
        # exits 1 after TEARDOWN_TIMEOUT instead of hanging (it did once in CI, unbounded)
        tear_down([], nodes, None)
        stop.restore()
    return 0
