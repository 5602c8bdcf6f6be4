"""The launch files' processes, started as `ros2 launch` starts them (test/launch_stand_in.py
turns the real launch description into the command lines launch_ros would run): a replay
through driver -> calibrator -> estimator loses no sample at its start, a replay that ends
ends the launch, the player and the nodes exit 0 on SIGINT, and rviz:=true without rviz2 is a
warning."""
import logging
import os
import signal
import sys

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

import launch_stand_in
from ros_helpers import (STOP_TIMEOUT, OutputProcess, Spinner, stuck_in_middleware_teardown,
                         wait_for)

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN_DIR = os.path.dirname(sys.executable)
PIPELINE = os.path.join(REPO, 'launch', 'pipeline.launch.py')
REPLAY = os.path.join(REPO, 'launch', 'replay.launch.py')
BAD_SIGNS = ('Traceback', 'RCLError', 'Fatal Python error', 'process has died')
LAUNCHES = 20


@pytest.fixture(scope='module')
def short_log(tmp_path_factory):
    """The first 1.5 s of the shipped bench log as an x-IMU .BIN: (path, inertial samples,
    magnetometer readings), the counts the driver publishes."""
    from imu_position.data import ImuLog
    from imu_position.io.logs import load_log
    from imu_position.simulation.writers import write_bin
    log = load_log(os.path.join(REPO, 'bags', 'paper_bench_source', 'paper_bench.BIN'))
    n = int(1.5 * log.sample_rate)
    path = str(tmp_path_factory.mktemp('log') / 'short.BIN')
    write_bin(path, ImuLog(log.t[:n], log.gyro[:n], log.accel[:n], log.mag[:n], log.sample_rate))
    short = load_log(path)
    return path, len(short), int(np.isfinite(short.mag[:, 0]).sum())


def describe(path, **arguments):
    return launch_stand_in.describe(path, arguments, share=REPO, bin_dir=BIN_DIR)


class Launch:
    """The processes of a launch description, running; stop() does what launch's shutdown does
    (SIGINT to every process still running) and returns their exit codes."""

    def __init__(self, description, only=None):
        self.processes = {p.name: OutputProcess(p.argv, p.name)
                          for p in description.processes if only is None or p.name in only}

    def stop(self):
        for proc in self.processes.values():
            if proc.p.poll() is None:
                proc.p.send_signal(signal.SIGINT)
        return {name: proc.finish() for name, proc in self.processes.items()}

    def kill(self):
        for proc in self.processes.values():
            proc.kill()

    def assert_clean(self, codes):
        for name, proc in self.processes.items():
            if stuck_in_middleware_teardown(name, codes[name], proc.text):
                continue
            assert codes[name] == 0, f'{name} exited {codes[name]}:\n{proc.text}'
            for sign in BAD_SIGNS:
                assert sign not in proc.text, f'{name}: {sign!r}:\n{proc.text}'


class EstimatorInput:
    """What the estimator says it received (its /diagnostics: imu_messages, mag_messages)."""

    def __init__(self, node):
        from diagnostic_msgs.msg import DiagnosticArray
        self.imu = self.mag = -1
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics,
                                 QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))

    def _on_diagnostics(self, msg):
        for status in msg.status:
            if status.name.startswith('estimator:'):
                values = {kv.key: kv.value for kv in status.values}
                self.imu, self.mag = int(values['imu_messages']), int(values['mag_messages'])


def test_the_chain_starts_only_once_each_publisher_has_matched_its_subscriber(
        rclpy_context, short_log):
    """Issue 21 item 7, the cause: a subscription can be in the ROS graph long before the
    publisher has matched it (here forever: a transient-local subscription never matches the
    calibrator's volatile publisher). The driver used to start on the graph and lose what was
    sent meanwhile; now the calibrator takes samples only once its outputs have matched a
    subscription, and the driver starts only once its publishers have matched the calibrator,
    so the estimator's place, taken late, still gets every sample."""
    import rclpy
    from sensor_msgs.msg import Imu, MagneticField
    path, n_imu, _ = short_log
    launch = Launch(describe(PIPELINE, source='file', log_file=path, shutdown_when_done='false'),
                    only={'driver', 'calibrator'})
    node = rclpy.create_node('late_estimator', context=rclpy_context)
    try:
        with Spinner(rclpy_context, node):
            # in the graph, never matched
            unmatched = node.create_subscription(
                Imu, 'imu/calibrated/data_raw', lambda msg: None,
                QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL))
            launch.processes['calibrator'].wait_line('calibration')
            launch.processes['driver'].wait_line('replaying')
            # a second of the log's 1.5: what a start on the graph sends to nobody
            assert not wait_for(lambda: 'replay finished' in launch.processes['driver'].text,
                                timeout=1.0)
            received = []
            late = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                              reliability=ReliabilityPolicy.BEST_EFFORT)
            node.create_subscription(Imu, 'imu/calibrated/data_raw', received.append, late)
            node.create_subscription(MagneticField, 'imu/calibrated/mag', lambda msg: None, late)
            launch.processes['driver'].wait_line('replay finished')
            assert wait_for(lambda: len(received) >= n_imu, timeout=30.0), \
                f'{len(received)} of {n_imu} samples arrived'
            assert len(received) == n_imu
            node.destroy_subscription(unmatched)
            codes = launch.stop()
        launch.assert_clean(codes)
        assert 'matched 1 subscription(s): subscribing' in launch.processes['calibrator'].text
    finally:
        launch.kill()
        node.destroy_node()


def test_twenty_launches_of_the_three_processes_deliver_every_sample_to_the_estimator(
        rclpy_context, short_log):
    """Issue 21 item 7: `pipeline.launch.py source:=file log_file:=LOG`, 20 times; each time
    the estimator receives every inertial sample and every magnetometer reading of the log
    (before: 10 of 11 lossless, one lost its first 534 samples)."""
    import rclpy
    path, n_imu, n_mag = short_log
    description = describe(PIPELINE, source='file', log_file=path, shutdown_when_done='false')
    node = rclpy.create_node('estimator_input', context=rclpy_context)
    received = []
    try:
        counts = EstimatorInput(node)
        with Spinner(rclpy_context, node):
            for _ in range(LAUNCHES):
                counts.imu = counts.mag = -1
                launch = Launch(description)
                try:
                    launch.processes['driver'].wait_line('replay finished')
                    wait_for(lambda: (counts.imu, counts.mag) == (n_imu, n_mag), timeout=20.0)
                    received.append((counts.imu, counts.mag))
                    launch.assert_clean(launch.stop())
                finally:
                    launch.kill()
    finally:
        node.destroy_node()
    print(f'{LAUNCHES} launches: (inertial, magnetometer) at the estimator {received}, of '
          f'{(n_imu, n_mag)}')
    assert received == [(n_imu, n_mag)] * LAUNCHES


@pytest.mark.parametrize('single_process', ['false', 'true'])
def test_a_replay_that_ends_ends_the_launch(short_log, single_process):
    """Issue 21 item 4: with a log that does not loop, the replaying process (driver, or the
    one-process pipeline) exits 0 by itself after its last sample, and the launch description
    shuts the launch down on that exit (the pipeline used to log "replay finished" and run on
    until Ctrl-C)."""
    path, _, _ = short_log
    description = describe(PIPELINE, source='file', log_file=path, single_process=single_process)
    replaying = 'pipeline' if single_process == 'true' else 'driver'
    ends = [p for p in description.processes if p.shuts_down_on_exit]
    assert [p.name for p in ends] == [replaying]
    launch = Launch(description)
    try:
        rc = launch.processes[replaying].finish(timeout=STOP_TIMEOUT + 120)
        assert rc == 0, launch.processes[replaying].text
        assert 'replay finished' in launch.processes[replaying].text
        launch.assert_clean(launch.stop())          # what the launch's Shutdown does next
    finally:
        launch.kill()
    # a live device never ends: no shutdown on the driver's exit there
    live = describe(PIPELINE, source='serial')
    assert not any(p.shuts_down_on_exit for p in live.processes)
    kept = describe(PIPELINE, source='file', log_file=path, shutdown_when_done='false')
    assert not any(p.shuts_down_on_exit for p in kept.processes)


def test_sigint_to_the_replay_launch_mid_bag_stops_the_player_and_estimator_with_exit_0(
        rclpy_context):
    """Issue 21 item 8: `replay.launch.py` (imu-position play, as it starts without ros2 bag)
    stopped by SIGINT while the bag plays: every process exits 0 with no traceback (the player
    used to exit 130, which launch reports as "process has died")."""
    import rclpy
    description = describe(REPLAY, use_ros2_bag='false')
    assert {p.name for p in description.processes} == {'estimator', 'imu-position'}
    assert [p.name for p in description.processes if p.shuts_down_on_exit] == ['imu-position']
    node = rclpy.create_node('estimator_input', context=rclpy_context)
    launch = Launch(description)
    try:
        counts = EstimatorInput(node)
        with Spinner(rclpy_context, node):
            # the 26 s bag is playing: the estimator has received some of it
            assert wait_for(lambda: counts.imu > 0, timeout=120.0), \
                launch.processes['estimator'].text
            assert launch.processes['imu-position'].p.poll() is None
            codes = launch.stop()
        launch.assert_clean(codes)
        assert 'SIGINT: stopped; played /imu/data_raw' in launch.processes['imu-position'].text
    finally:
        launch.kill()
        node.destroy_node()


@pytest.mark.parametrize('path', [PIPELINE, REPLAY])
def test_rviz_without_rviz2_is_one_warning(path, caplog):
    """Issue 21 item 9: rviz:=true where rviz2 is not installed starts no rviz2 and logs one
    line at WARNING level (it was an INFO line that began with 'warning:')."""
    with caplog.at_level(logging.INFO, logger='launch'):
        description = describe(path, rviz='true')
    assert 'rviz2' not in {p.name for p in description.processes}
    lines = [r for r in caplog.records if 'rviz2' in r.getMessage()]
    assert len(lines) == 1 and lines[0].levelno == logging.WARNING, lines
    assert 'not installed' in lines[0].getMessage()
