"""Stopping the console scripts with a signal, as Ctrl-C on a tty, `timeout -s INT`, a CI job or
a non-tty `ros2 launch` do: each node exits 0 with no traceback (no RCLError "context is not
valid", no numba traceback while the estimator is still starting, no "Fatal Python error" of
the EventsExecutor when the whole process group gets SIGINT, twice)."""
import os
import signal
import subprocess
import sys
import threading
import time

import pytest
from ros_helpers import (START_TIMEOUT, STOP_TIMEOUT, OutputProcess,
                         stuck_in_middleware_teardown)

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN_LOG = os.path.join(REPO, 'bags', 'paper_bench_source', 'paper_bench.BIN')
BAD_SIGNS = ('Traceback', 'RCLError', 'Fatal Python error', 'context is not valid',
             'Failed to publish')


def _script(name):
    """The installed console script next to this interpreter (pip -e or the venv)."""
    path = os.path.join(os.path.dirname(sys.executable), name)
    if not os.path.exists(path):
        pytest.skip(f'console script {name} not installed next to {sys.executable}')
    return path


class Proc(OutputProcess):
    """A console script of this package in a subprocess, its merged output read by a thread."""

    def __init__(self, name, *ros_args, env=None, **popen):
        argv = [_script(name)] + (['--ros-args', *ros_args] if ros_args else [])
        super().__init__(argv, name, env=env, **popen)


def _assert_clean(proc, rc):
    text = proc.text
    if stuck_in_middleware_teardown(proc.name, rc, text):
        return
    assert rc == 0, f'{proc.name} exited {rc}:\n{text}'
    for sign in BAD_SIGNS:
        assert sign not in text, f'{proc.name}: {sign!r} in its output:\n{text}'


@pytest.mark.parametrize('attempt', range(3))
def test_sigint_stops_a_fast_replaying_driver_cleanly(attempt):
    # rate_factor 0: a sample per executor cycle, so a signal lands mid-publish most times
    proc = Proc('driver', '-p', 'source:=file', '-p', f'log_file:={BIN_LOG}',
                '-p', 'rate_factor:=0.0', '-p', 'loop:=true')
    try:
        proc.wait_line('replaying')
        time.sleep(0.3 * (attempt + 1))      # somewhere in the replay, not a timing check
        _assert_clean(proc, proc.stop())
        assert 'SIGINT: stopping' in proc.text
    finally:
        proc.kill()


@pytest.mark.parametrize('executor', ['events', 'single_threaded'])
def test_sigint_stops_the_calibrator_and_sigterm_the_driver_cleanly(executor):
    calibrator = Proc('calibrator', '-p', 'calibration_file:=""', '-p', f'executor:={executor}')
    driver = Proc('driver', '-p', 'source:=file', '-p', f'log_file:={BIN_LOG}', '-p', 'loop:=true',
                  '-p', f'executor:={executor}')
    try:
        calibrator.wait_line('no calibration_file')
        driver.wait_line('replaying')
        _assert_clean(calibrator, calibrator.stop())
        _assert_clean(driver, driver.stop(signal.SIGTERM))
        assert 'SIGTERM: stopping' in driver.text
    finally:
        calibrator.kill()
        driver.kill()


def test_the_pipeline_runs_a_live_device_and_refuses_the_events_executor_for_it(tmp_path):
    """source serial: the driver's reader thread wakes the executor by a guard condition, which
    rclpy 7.1.6's EventsExecutor refuses (it raised in spin_once): executor auto spins the one
    process single-threaded, and events is refused with one line, exit 2."""
    port = str(tmp_path / 'no_such_port')
    proc = Proc('pipeline', '-p', 'source:=serial', '-p', f'port:={port}')
    try:
        proc.wait_line('spun by the single_threaded executor')
        time.sleep(2.0)              # the reader thread retries the port; the executor spins
        assert proc.p.poll() is None, proc.text
        _assert_clean(proc, proc.stop())
    finally:
        proc.kill()
    refused = subprocess.run([_script('pipeline'), '--ros-args', '-p', 'source:=serial',
                              '-p', f'port:={port}', '-p', 'executor:=events'],
                             capture_output=True, text=True, timeout=STOP_TIMEOUT + START_TIMEOUT)
    assert refused.returncode == 2, refused.stdout + refused.stderr
    assert 'cannot serve a live device' in refused.stderr
    assert 'Traceback' not in refused.stdout + refused.stderr


@pytest.mark.parametrize('executor', ['events', 'single_threaded'])
def test_sigint_stops_a_running_estimator_cleanly(executor):
    proc = Proc('estimator', '-p', f'executor:={executor}')
    try:
        proc.wait_line('estimating in world frame')
        _assert_clean(proc, proc.stop())
    finally:
        proc.kill()


def test_sigint_while_the_estimator_compiles_its_kernel(tmp_path):
    """An empty numba cache: the estimator must compile (minutes); Ctrl-C then stops it."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / 'numba'))
    proc = Proc('estimator', env=env)
    try:
        proc.wait_line("compiling the estimator's kernel")
        _assert_clean(proc, proc.stop())
        assert 'estimator: interrupted while starting' in proc.text
        assert 'estimating in world frame' not in proc.text
    finally:
        proc.kill()


def test_sigint_while_the_estimator_imports():
    """Before the node's module is imported (numba, rclpy): still one line, exit 0."""
    proc = Proc('estimator')
    try:
        time.sleep(0.5)         # inside the imports on most machines; either way it must be clean
        rc = proc.stop()
        _assert_clean(proc, rc)
    finally:
        proc.kill()


SWALLOWED_SIGNAL = r'''
import os, signal, sys
from rclpy.node import Node
from imu_position.nodes.common import run_node


class SignalInACallback:
    def __del__(self):           # what a __del__ raises Python ignores ("Exception ignored in")
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(100000):  # the handler runs here
            pass


def make_node():
    SignalInACallback()          # collected at once
    return Node('swallowed_signal')


sys.exit(run_node('swallowed', make_node, args=[], finished=lambda node: True))
'''


def test_a_sigint_whose_keyboardinterrupt_python_ignores_still_stops_the_start():
    """Seen once in CI: the SIGINT of test_sigint_while_the_estimator_imports came while an
    import lock's weakref callback ran, Python ignored the KeyboardInterrupt raised there, and
    the estimator started and ran on. The start notes the signal too: interrupted, exit 0."""
    proc = OutputProcess([sys.executable, '-c', SWALLOWED_SIGNAL], 'swallowed')
    rc = proc.finish(timeout=STOP_TIMEOUT)
    assert 'Exception ignored in' in proc.text, proc.text      # it was swallowed there
    assert rc == 0 and 'swallowed: interrupted while starting' in proc.text, proc.text


def test_sigint_to_the_whole_process_group_twice():
    """What a non-tty launch does: the group gets SIGINT (terminal, `timeout -s INT`, CI) and
    launch sends each child another one."""
    first = Proc('estimator', process_group=0)         # leads a new group
    procs = [first]
    try:
        group = os.getpgid(first.p.pid)
        procs.append(Proc('calibrator', '-p', 'calibration_file:=""', process_group=group))
        procs.append(Proc('driver', '-p', 'source:=file', '-p', f'log_file:={BIN_LOG}',
                          '-p', 'loop:=true', process_group=group))
        first.wait_line('estimating in world frame')
        procs[1].wait_line('no calibration_file')
        procs[2].wait_line('replaying')
        os.killpg(group, signal.SIGINT)
        for proc in procs:
            proc.p.send_signal(signal.SIGINT)
        for proc in procs:
            _assert_clean(proc, proc.finish())
    finally:
        for proc in procs:
            proc.kill()


def test_sigint_stops_the_one_process_pipeline_cleanly():
    proc = Proc('pipeline', '-p', 'source:=file', '-p', f'log_file:={BIN_LOG}',
                '-p', 'loop:=true', '-p', 'calibration_file:=""')
    try:
        proc.wait_line('in one process')
        proc.wait_line('replaying')
        time.sleep(0.5)                       # mid-replay; not a timing check
        _assert_clean(proc, proc.stop())
        assert 'SIGINT: stopping' in proc.text
    finally:
        proc.kill()


def test_an_rclpy_without_the_events_executor_is_said_not_hidden(monkeypatch, capfd):
    """make_executor('events') on an rclpy without rclpy.experimental spins single-threaded
    and says so (here the module is made unimportable: this rclpy has it)."""
    rclpy = pytest.importorskip('rclpy')
    from rclpy.executors import SingleThreadedExecutor
    from imu_position.nodes.common import make_executor
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    try:
        executor = make_executor('events', context)
        assert type(executor).__name__ == 'EventsExecutor'
        executor.shutdown()
        monkeypatch.setitem(sys.modules, 'rclpy.experimental', None)
        executor = make_executor('events', context)
        assert type(executor) is SingleThreadedExecutor
        executor.shutdown()
    finally:
        context.try_shutdown()
    assert 'no rclpy.experimental.EventsExecutor' in capfd.readouterr().err


STUCK_TEARDOWN = r'''
import sys, time
import rclpy
from rclpy.node import Node
from imu_position.nodes.common import tear_down


class StuckNode(Node):
    def destroy_node(self):
        print('destroying', flush=True)
        time.sleep(600)           # a destroy that never returns (a middleware deadlock)


rclpy.init()
context = rclpy.get_default_context()
print('[INFO] [stuck_teardown]: SIGINT: stopping', flush=True)
tear_down([], [StuckNode('stuck_teardown')], context, timeout=float(sys.argv[1]))
print('returned', flush=True)
'''


def test_a_stuck_teardown_exits_with_every_threads_stack_instead_of_hanging():
    """A stop stuck in the middleware (seen once in CI: a driver that logged 'SIGINT: stopping'
    and never exited) ends after the teardown's bound, exit 1, with the stack of the call that
    is stuck, so that `ros2 launch` need not escalate to SIGKILL and the log says where."""
    proc = OutputProcess([sys.executable, '-c', STUCK_TEARDOWN, '10.0'], 'stuck')
    started = time.monotonic()
    rc = proc.finish(timeout=STOP_TIMEOUT)
    elapsed = time.monotonic() - started
    assert rc == 1, proc.text
    assert 'destroying' in proc.text and 'returned' not in proc.text
    assert 'Timeout (0:00:10)' in proc.text and 'in destroy_node' in proc.text, proc.text
    assert elapsed < STOP_TIMEOUT
    # what the node tests accept as that outcome, and only that
    with pytest.warns(UserWarning, match='teardown stuck in the middleware'):
        assert stuck_in_middleware_teardown('stuck', rc, proc.text)
    assert not stuck_in_middleware_teardown('stuck', 0, proc.text)
    assert not stuck_in_middleware_teardown('stuck', 1, 'Traceback (most recent call last):\n'
                                            + proc.text)


STUCK_PLAY = r'''
import sys, time
from rclpy.node import Node
from imu_position.cli import main


def stuck(self):
    print('destroying', flush=True)
    time.sleep(600)               # a destroy that never returns (a middleware deadlock)


Node.destroy_node = stuck
sys.exit(main(['play', sys.argv[1], '--rate', '100']))
'''


def test_a_stuck_teardown_of_play_is_bounded_too_and_its_line_is_not_lost(tmp_path):
    """`imu-position play` stops as the nodes do (it once hung unbounded in CI after SIGINT,
    with nothing in its output: the line was still in the pipe's buffer): what it played is
    printed first, and a stuck destroy ends after the bound, exit 1, with the stack."""
    bag = os.path.join(REPO, 'bags', 'paper_bench')
    proc = OutputProcess([sys.executable, '-c', STUCK_PLAY, bag], 'play')
    rc = proc.finish(timeout=STOP_TIMEOUT)
    assert rc == 1, proc.text
    assert '/imu/data_raw 6592' in proc.text.split('destroying')[0], proc.text
    assert 'Timeout (0:00:10)' in proc.text and 'in stuck' in proc.text, proc.text


PARTICIPANT_TEARDOWN = r'''
import time
import rclpy
from imu_position.nodes.common import tear_down


def mapped():
    """Fast DDS's shared-memory segments this process maps: its participant's."""
    with open('/proc/self/maps') as maps:
        return len({line.split()[-1] for line in maps if '/dev/shm/fastrtps' in line})


rclpy.init()
context = rclpy.get_default_context()
nodes = [rclpy.create_node('torn_down')]
nodes[0].create_publisher(__import__('std_msgs.msg').msg.String, 'torn_down_topic', 10)
time.sleep(0.5)
print('before', mapped(), flush=True)
tear_down([], nodes, context)
print('after', mapped(), flush=True)
'''


@pytest.mark.skipif(not os.path.exists('/proc/self/maps'), reason='needs /proc (Linux)')
def test_a_teardown_deletes_the_participant_before_the_interpreter_exits():
    """tear_down shuts the context down and destroys it: the DDS participant (its shared-memory
    segments) is gone as the function returns, while the process still runs."""
    proc = OutputProcess([sys.executable, '-c', PARTICIPANT_TEARDOWN], 'torn_down')
    assert proc.finish(timeout=STOP_TIMEOUT) == 0, proc.text
    lines = {line.split()[0]: line.split() for line in proc.lines if line.split()}
    assert int(lines['before'][1]) > 0, proc.text
    assert lines['after'][1:] == ['0'], proc.text
