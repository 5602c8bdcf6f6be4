"""The one-process pipeline (`ros2 run imu_position pipeline`): the real executable replays a
shipped log through driver -> calibrator -> estimator in one process, and a test node gets its
poses over DDS: every one of them, equal to run_batch on the same log; output_every publishes
every N-th; the intermediate topics stay off DDS unless asked."""
import math
import os
import subprocess
import sys

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip('rclpy')

from geometry_msgs.msg import PoseStamped  # noqa: E402
from nav_msgs.msg import Odometry, Path  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import Imu  # noqa: E402

from ros_helpers import Spinner, wait_for  # noqa: E402

from imu_position.fusion.batch import run_batch  # noqa: E402
from imu_position.estimator.pipeline import (PIPELINE_PARAMETERS, EveryNth,  # noqa: E402
                                             InProcessLink)
from imu_position.io.logs import load_log  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN_LOG = os.path.join(REPO, 'bags', 'paper_bench_source', 'paper_bench.BIN')
DEEP = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE,
                  history=HistoryPolicy.KEEP_LAST)


def test_config_mirrors_the_pipeline_parameters():
    with open(os.path.join(REPO, 'config', 'pipeline.yaml'), encoding='utf-8') as f:
        doc = yaml.safe_load(f)
    assert doc['pipeline']['ros__parameters'] == {s.name: s.default for s in PIPELINE_PARAMETERS}


def test_every_nth_keeps_all_outputs_of_one_estimate_together():
    keep = EveryNth(3)
    decisions = [[keep.keep(stamp) for _ in range(3)] for stamp in range(7)]   # 3 outputs each
    assert [d[0] for d in decisions] == [True, False, False, True, False, False, True]
    assert all(len(set(d)) == 1 for d in decisions) and keep.skipped == 4
    keep.n = 1
    assert all(keep.keep(stamp) for stamp in range(10, 15))


def test_in_process_link_calls_the_next_stage_with_the_message_itself():
    got = []

    class Dds:
        subscribers = 0
        published = []

        def get_subscription_count(self):
            return self.subscribers

        def publish(self, msg):
            self.published.append(msg)

    dds = Dds()
    link = InProcessLink([got.append], dds)
    msg = object()
    link.publish(msg)
    assert got == [msg] and dds.published == []         # nobody on DDS: not published there
    dds.subscribers = 1
    link.publish(msg)
    assert dds.published == [msg] and link.get_subscription_count() == 2
    assert InProcessLink([got.append]).get_subscription_count() == 1


def _default(name):
    from imu_position.estimator.config import NODE_PARAMETERS
    return {s.name: s.default for s in NODE_PARAMETERS}[name]


def _reference(log):
    """run_batch as the chain sees the log: the driver publishes a sample's Imu message, then
    its magnetometer reading, so the estimator pairs each reading with the next sample (as in
    the three-process chain; estimator/stream.MagnetometerPairing)."""
    import dataclasses
    mag = np.full_like(log.mag, np.nan)
    mag[1:] = log.mag[:-1]
    return run_batch(dataclasses.replace(log, mag=mag))


def _script():
    path = os.path.join(os.path.dirname(sys.executable), 'pipeline')
    if not os.path.exists(path):
        pytest.skip('the pipeline console script is not installed next to the interpreter')
    return path


def _run_pipeline(context, *params, topics=(('pose', PoseStamped),), expected=None):
    """Start the executable (replaying BIN_LOG once, waiting for our pose subscription), collect
    `topics` until it exits; return ({topic: messages}, its output)."""
    # a namespace of its own: another run on the same ROS domain must not mix in
    namespace = f'/test_pipeline_{os.getpid()}_{len(params)}'
    listener = Node('pipeline_listener', context=context)
    got = {topic: [] for topic, _ in topics}
    for topic, kind in topics:
        listener.create_subscription(kind, f'{namespace}/{topic}', got[topic].append, DEEP)
    argv = [_script(), '--ros-args', '-r', f'__ns:={namespace}',
            '-p', 'source:=file', '-p', f'log_file:={BIN_LOG}',
            '-p', 'rate_factor:=0.0', '-p', 'max_fast_rate:=1500.0',
            '-p', 'wait_for_topic:=pose', '-p', 'wait_for_subscribers_timeout:=120.0',
            '-p', 'shutdown_when_done:=true', '-p', 'calibration_file:=""', *params]
    with Spinner(context, listener):
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            out, _ = proc.communicate(timeout=300)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
            raise AssertionError(out)
        if expected is not None:
            wait_for(lambda: len(got['pose']) >= expected, timeout=10)
    listener.destroy_node()
    assert proc.returncode == 0, out
    assert 'Traceback' not in out, out
    return got, out


def test_pipeline_publishes_every_pose_of_a_shipped_log_as_run_batch(rclpy_context):
    log = load_log(BIN_LOG)
    batch = _reference(log)
    got, out = _run_pipeline(rclpy_context, topics=(('pose', PoseStamped),
                                                    ('imu/data_raw', Imu),
                                                    ('imu/calibrated/data_raw', Imu),
                                                    ('path', Path)),
                             expected=len(log))
    assert 'replay finished: 6592 inertial samples published' in out
    poses = got['pose']
    assert len(poses) == len(log)
    stamps = np.array([p.header.stamp.sec * 10**9 + p.header.stamp.nanosec for p in poses])
    assert np.all(np.diff(stamps) > 0)
    assert {p.header.frame_id for p in poses} == {_default('map_frame_id')}
    position = np.array([(p.pose.position.x, p.pose.position.y, p.pose.position.z)
                         for p in poses])
    np.testing.assert_allclose(position, batch.position, atol=1e-9)
    quat = np.array([(p.pose.orientation.w, p.pose.orientation.x, p.pose.orientation.y,
                      p.pose.orientation.z) for p in poses])
    np.testing.assert_allclose(np.abs(np.sum(quat * batch.orientation, axis=1)), 1.0, atol=1e-9)
    # the path keeps every path_stride-th pose with its own stamp (the driver refills one
    # stamp per sample in process: the estimator copies the ones it keeps)
    assert got['path'], 'no path published'
    kept = [p.header.stamp.sec * 10**9 + p.header.stamp.nanosec for p in got['path'][-1].poses]
    assert len(kept) > 10 and np.all(np.diff(kept) > 0) and set(kept) <= set(stamps.tolist())
    # samples passed in process: nothing on the intermediate topics
    assert got['imu/data_raw'] == [] and got['imu/calibrated/data_raw'] == []


def test_output_every_and_intermediate_topics(rclpy_context):
    log = load_log(BIN_LOG)
    batch = _reference(log)
    n = 8
    # 1500 calibrated samples a second on top of the outputs can stall this process's
    # listener for longer than the outputs' keep-last depth (10) at the fast replay rate:
    # replay slower (the later -p wins)
    got, _ = _run_pipeline(rclpy_context, '-p', f'output_every:={n}',
                           '-p', 'intermediate_topics:=true', '-p', 'max_fast_rate:=500.0',
                           topics=(('pose', PoseStamped), ('imu/calibrated/data_raw', Imu),
                                   ('odom', Odometry), ('imu/data', Imu)),
                           expected=math.ceil(len(log) / n))
    poses = got['pose']
    assert len(poses) == math.ceil(len(log) / n)
    # odom and imu/data carry the same estimates as pose, and only those
    wait_for(lambda: len(got['odom']) >= len(poses) and len(got['imu/data']) >= len(poses),
             timeout=10)
    stamps = [(p.header.stamp.sec, p.header.stamp.nanosec) for p in poses]
    for topic in ('odom', 'imu/data'):
        assert [(m.header.stamp.sec, m.header.stamp.nanosec) for m in got[topic]] == stamps
    position = np.array([(p.pose.position.x, p.pose.position.y, p.pose.position.z)
                         for p in poses])
    np.testing.assert_allclose(position, batch.position[::n], atol=1e-9)
    # asked for, the calibrator's output is on DDS too (the subscriber matched before the
    # replay began, since the replay waited for the pose subscription of the same node)
    assert len(got['imu/calibrated/data_raw']) > 0


def test_replay_ticks_follow_output_every_unless_samples_per_tick_is_set(rclpy_context):
    """One replay tick per published estimate: the driver's samples_per_tick 0 (automatic, as
    config/driver.yaml, which the launch file passes) means 2 * output_every here (the driver
    ticks every samples_per_tick / 2 samples), at least 16, also after a change of output_every
    at run time; a samples_per_tick set by the user stays."""
    from rclpy.parameter import Parameter
    from imu_position.nodes.pipeline import make_nodes
    from imu_position.parameters import load_ros_parameters_yaml

    driver_yaml = load_ros_parameters_yaml(os.path.join(REPO, 'config', 'driver.yaml'), 'driver')

    def started(**given):
        values = dict(driver_yaml, source='file', log_file=BIN_LOG, calibration_file='')
        values.update(given)
        return make_nodes(context=rclpy_context,
                          parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])

    def ticks(driver):
        return driver.samples_per_tick(), driver._replay_timer.timer_period_ns

    nodes = started(output_every=10)
    try:
        pipeline, driver = nodes[0], nodes[3]
        rate = driver._log.sample_rate
        assert driver.get_parameter('samples_per_tick').value == 0
        assert ticks(driver) == (20, round(10 / rate * 1e9))
        assert pipeline.set_parameters([Parameter('output_every', value=50)])[0].successful
        assert ticks(driver) == (100, round(50 / rate * 1e9))
        assert pipeline.set_parameters([Parameter('output_every', value=1)])[0].successful
        assert ticks(driver) == (16, round(8 / rate * 1e9))
        # set at run time, it wins; back to 0, automatic again
        assert driver.set_parameters([Parameter('samples_per_tick', value=3)])[0].successful
        assert ticks(driver) == (3, round(1.5 / rate * 1e9))
        assert pipeline.set_parameters([Parameter('output_every', value=40)])[0].successful
        assert ticks(driver)[0] == 3
        assert driver.set_parameters([Parameter('samples_per_tick', value=0)])[0].successful
        assert ticks(driver) == (80, round(40 / rate * 1e9))
    finally:
        for node in nodes:
            node.destroy_node()
    nodes = started(output_every=10, samples_per_tick=3)
    try:
        pipeline, driver = nodes[0], nodes[3]
        assert ticks(driver)[0] == 3
        assert pipeline.set_parameters([Parameter('output_every', value=40)])[0].successful
        assert ticks(driver)[0] == 3
    finally:
        for node in nodes:
            node.destroy_node()
