"""`imu-position record -o BAG.mcap [--topics ...] [--duration S]`: write what the ROS graph
publishes into an MCAP bag, without rosbag2.

Generic over message types: topic types come from discovery, message classes from
the installed rosidl packages, and the stored bytes are the CDR the publisher sent
(raw subscriptions, nothing re-encoded). Schemas come from the Jazzy typestore; a
type it lacks is described from the rclpy class (fields only) and keeps the type
hash that discovery reports. The QoS follows the publishers: reliable when every
publisher is reliable, else best effort. Bag time = receive time on the node's clock.
rclpy is imported only when the command runs.
"""
from __future__ import annotations

import threading
import time
from typing import Dict, Iterable, Optional

from imu_position.cli.options import bounded
from imu_position.errors import InputError

# Not recorded unless asked for by name: graph housekeeping.
HOUSEKEEPING_TOPICS = {'/rosout', '/parameter_events'}

_PRIMITIVES = {'boolean': 'bool', 'octet': 'byte', 'float': 'float32', 'double': 'float64',
               'long double': 'float64', 'char': 'char', 'wchar': 'wchar'}


def _msg_field_type(rosidl: str) -> str:
    """rosidl field type ('sequence<double, 3>', 'std_msgs/Header', 'string<5>') -> .msg syntax."""
    if rosidl.startswith('sequence<'):
        inner = rosidl[len('sequence<'):-1]
        if ',' in inner:
            base, bound = (s.strip() for s in inner.rsplit(',', 1))
            return f'{_msg_field_type(base)}[<={bound}]'
        return f'{_msg_field_type(inner)}[]'
    if rosidl.endswith(']') and '[' in rosidl:
        base, size = rosidl[:-1].split('[', 1)
        return f'{_msg_field_type(base)}[{size}]'
    for s in ('string', 'wstring'):
        if rosidl.startswith(s + '<'):
            return f'{s}<={rosidl[len(s) + 1:-1]}'
    return _PRIMITIVES.get(rosidl, rosidl)


def msgdef_from_class(cls, msgtype: str) -> str:
    """ros2msg text (with dependencies) of an rclpy message class, fields only."""
    from imu_position.cli.play import message_class
    done, parts, queue = set(), [], [(msgtype, cls)]
    while queue:
        name, c = queue.pop(0)
        if name in done:
            continue
        done.add(name)
        lines = []
        for field, ftype in c.get_fields_and_field_types().items():
            mtype = _msg_field_type(ftype)
            lines.append(f'{mtype} {field}')
            base = mtype.split('[')[0]
            if '/' in base:
                full = base if base.count('/') == 2 else base.replace('/', '/msg/')
                queue.append((full, message_class(full)))
        body = '\n'.join(lines) + '\n'
        parts.append(body if name == msgtype else f'MSG: {name.replace("/msg/", "/")}\n{body}')
    return ('=' * 80 + '\n').join(parts)


class Recorder:
    """Subscribe to topics of a node's graph and write every message into a BagWriter.

    Call poll_topics() (the CLI does it twice a second) to subscribe to topics that
    appear later. Callbacks may run in any executor thread: writes are serialised.
    """

    def __init__(self, node, bag_writer, topics: Optional[Iterable[str]] = None,
                 qos_depth: int = 1000):
        self.node = node
        self.bag = bag_writer
        self.wanted = None if topics is None else {t if t.startswith('/') else '/' + t
                                                   for t in topics}
        self.qos_depth = qos_depth
        self.subscriptions: Dict[str, object] = {}
        self.counts: Dict[str, int] = {}
        self.total = 0
        self._lock = threading.Lock()
        self._warned = set()

    def poll_topics(self) -> None:
        from imu_position.cli.play import message_class
        for topic, types in self.node.get_topic_names_and_types():
            if topic in self.subscriptions:
                continue
            if self.wanted is not None and topic not in self.wanted:
                continue
            if self.wanted is None and topic in HOUSEKEEPING_TOPICS:
                continue
            infos = self.node.get_publishers_info_by_topic(topic)
            if not infos:
                continue  # only subscribers so far: wait for a publisher to learn the QoS
            msgtype = types[0]
            try:
                cls = message_class(msgtype)
            except InputError as exc:
                if topic not in self._warned:
                    self._warned.add(topic)
                    self.node.get_logger().warning(f'not recording {topic}: {exc}')
                continue
            self._subscribe(topic, msgtype, cls, infos)

    def _subscribe(self, topic, msgtype, cls, infos) -> None:
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        transient = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                        for i in infos)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.qos_depth,
                         reliability=ReliabilityPolicy.RELIABLE if reliable
                         else ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL if transient
                         else DurabilityPolicy.VOLATILE)
        with self._lock:
            if msgtype in self.bag.typestore.types:
                self.bag.add_topic(topic, msgtype)
            else:
                self.bag.add_topic(topic, msgtype, msgdef=msgdef_from_class(cls, msgtype))
            self.counts[topic] = 0
        self.subscriptions[topic] = self.node.create_subscription(
            cls, topic, lambda data, topic=topic: self._on_message(topic, data), qos, raw=True)

    def _on_message(self, topic: str, data: bytes) -> None:
        t_ns = self.node.get_clock().now().nanoseconds
        with self._lock:
            self.bag.write_serialized(topic, t_ns, data)
            self.counts[topic] += 1
            self.total += 1


DURATION = bounded(0.0, 7 * 86400.0, 's', 'at most a week; without --duration it records '
                   'until Ctrl-C', lo_open=True)
MESSAGES = bounded(1, 10 ** 12, integer=True, why='a count of messages')


def add_arguments(parser) -> None:
    parser.add_argument('-o', '--output', required=True, metavar='BAG.mcap',
                        help='output: a .mcap file, or a directory for a rosbag2 bag')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC', default=None,
                        help='topics to record (default: every topic, except /rosout and '
                             '/parameter_events)')
    parser.add_argument('--duration', type=DURATION, default=None, metavar='S',
                        help='stop after S seconds, at most a week (default: until Ctrl-C)')
    parser.add_argument('--max-messages', type=MESSAGES, default=None, metavar='N',
                        help='stop after N messages in all (default: no limit)')
    parser.add_argument('--force', action='store_true', help='overwrite an existing output')


def run(args) -> int:
    from imu_position.bag.writer import BagWriter

    from imu_position.io.outputs import check_bag_output
    check_bag_output(args.output, (), args.force)     # before rclpy starts, not at the end
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    bag = BagWriter(args.output, overwrite=args.force).open()
    rclpy.init()
    node = rclpy.create_node('bag_recorder')
    recorder = Recorder(node, bag, topics=args.topics)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    start = time.monotonic()
    next_poll = start
    try:
        while rclpy.ok():
            now = time.monotonic()
            if args.duration is not None and now - start >= args.duration:
                break
            if args.max_messages is not None and recorder.total >= args.max_messages:
                break
            if now >= next_poll:
                recorder.poll_topics()
                next_poll = now + 0.5
            executor.spin_once(timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # Ctrl-C is the normal way to stop recording: close the bag cleanly
    finally:
        executor.remove_node(node)
        node.destroy_node()
        rclpy.try_shutdown()
        bag.close()
    print(f'wrote {args.output}: ' + (', '.join(f'{t} {n}' for t, n in recorder.counts.items())
                                      or 'no messages'))
    return 0
