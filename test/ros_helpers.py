"""Helpers for tests with real rclpy nodes: spin in a background thread, wait for
conditions (never a fixed sleep), and collect messages."""
from __future__ import annotations

import threading
import time

from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor


class Spinner:
    """Spin nodes of one context in a background thread.

    executor: 'single' (SingleThreadedExecutor, the default; the console scripts use the
    EventsExecutor unless their `executor` parameter says single_threaded), 'multi' (MultiThreadedExecutor, 2 threads), or an executor instance.
    rclpy 7.1.6's MultiThreadedExecutor is not the default: feeding a node in bursts of
    40 it took 5 to 180 s for 1536 messages with stalls of seconds, against about 1 s
    single-threaded (measured here; it made node tests fail on a slow CI machine).
    """

    def __init__(self, context, *nodes, executor='single'):
        if executor == 'multi':
            executor = MultiThreadedExecutor(num_threads=2, context=context)
        elif executor == 'single':
            executor = SingleThreadedExecutor(context=context)
        self.executor = executor
        for n in nodes:
            self.executor.add_node(n)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def add(self, node):
        self.executor.add_node(node)

    def _run(self):
        while not self._stop.is_set() and self.executor.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(timeout=5)
        self.executor.shutdown(timeout_sec=1)


def wait_for(predicate, timeout=10.0, interval=0.01) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval)
    return predicate()


class Collector:
    """Subscribe to a topic and keep every message."""

    def __init__(self, node, msg_type, topic, qos=None):
        from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
        qos = qos or QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                                history=HistoryPolicy.KEEP_LAST)
        self.messages = []
        self._lock = threading.Lock()
        self.sub = node.create_subscription(msg_type, topic, self._cb, qos)

    def _cb(self, msg):
        with self._lock:
            self.messages.append(msg)

    def __len__(self):
        with self._lock:
            return len(self.messages)


def wait_for_match(publisher_or_subscription, count=1, timeout=10.0) -> bool:
    """Wait until DDS discovery matched `count` peers (publisher or subscription)."""
    if hasattr(publisher_or_subscription, 'get_subscription_count'):
        return wait_for(lambda: publisher_or_subscription.get_subscription_count() >= count, timeout)
    return wait_for(lambda: publisher_or_subscription.get_publisher_count() >= count, timeout)


START_TIMEOUT = 240.0       # generous: a loaded CI machine; never a timing assertion
STOP_TIMEOUT = 60.0


class OutputProcess:
    """A command in a subprocess, its merged output read by a thread (wait_line waits for a
    line, bounded, never a fixed sleep)."""

    def __init__(self, argv, name=None, env=None, **popen):
        import subprocess
        self.name = name or argv[0]
        self.lines = []
        self._cond = threading.Condition()
        self.p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  text=True, env=env, **popen)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.p.stdout:
            with self._cond:
                self.lines.append(line)
                self._cond.notify_all()

    def wait_line(self, needle, timeout=START_TIMEOUT):
        deadline = time.monotonic() + timeout
        with self._cond:
            while not any(needle in line for line in self.lines):
                left = deadline - time.monotonic()
                if left <= 0 or self.p.poll() is not None and not self._reader.is_alive():
                    raise AssertionError(f'{self.name}: no line with {needle!r}:\n{self.text}')
                self._cond.wait(min(left, 0.2))

    @property
    def text(self):
        with self._cond:
            return ''.join(self.lines)

    def stop(self, signum=None):
        import signal
        self.p.send_signal(signal.SIGINT if signum is None else signum)
        return self.finish()

    def finish(self, timeout=STOP_TIMEOUT):
        import subprocess
        try:
            rc = self.p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.p.kill()
            self.p.wait()
            raise AssertionError(f'{self.name} did not stop:\n{self.text}')
        self._reader.join(timeout=10)
        return rc

    def kill(self):
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait()


TEARDOWN_TIMEOUT_BANNER = 'Timeout (0:00:10)!'     # faulthandler's, imu_position.nodes.common


def stuck_in_middleware_teardown(name: str, rc: int, text: str) -> bool:
    """True for the one outcome of a stop that is not exit 0 and not a bug of ours: every step
    of the package's own stop done ('stopping' logged), then the middleware's teardown stuck
    (seen once in CI; not reproduced here in about 300 launches of the three processes),
    ended by the bound of imu_position.nodes.common.tear_down (or the entry point's exit
    bound): exit 1 and faulthandler's dump of every thread. Warned about with the dump, so it shows in the test
    summary; anything else (a traceback, another code, no bound) is a failure."""
    if rc != 1 or TEARDOWN_TIMEOUT_BANNER not in text:
        return False
    before = text.split(TEARDOWN_TIMEOUT_BANNER)[0]
    if 'Traceback' in before or 'stopping' not in before and 'stopped' not in before:
        return False
    import warnings
    warnings.warn(f'{name}: teardown stuck in the middleware, bounded (exit 1):\n{text}')
    return True
