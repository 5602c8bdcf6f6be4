"""imu-position play and record with real rclpy publishers and subscriptions."""
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from imu_position.bag import bag_topics, iter_messages, read_imu_bag
from imu_position.bag.conversions import write_log_bag
from imu_position.bag.writer import BagWriter
from imu_position.cli import main as cli_main
from imu_position.data import ImuLog

from ros_helpers import Collector, Spinner, wait_for

VENV_BIN = os.path.dirname(sys.executable)


def small_log(n=400, rate=256.0, seed=7):
    rng = np.random.default_rng(seed)
    mag = np.full((n, 3), np.nan)
    mag[::4] = rng.normal(0, 3e-5, (len(mag[::4]), 3))
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return ImuLog(t=np.arange(n) / rate, gyro=rng.normal(0, 0.5, (n, 3)),
                  accel=rng.normal(0, 1.0, (n, 3)), mag=mag, sample_rate=rate, orientation=q)


@pytest.fixture
def source_bag(tmp_path):
    path = str(tmp_path / 'source.mcap')
    write_log_bag(small_log(), path)
    return path


def fields(path, topic):
    out = []
    for _, _, msgtype, m in iter_messages(path, [topic]):
        stamp = (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id)
        if msgtype.endswith('/Imu'):
            out.append(stamp + (m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z,
                                m.linear_acceleration.x, m.linear_acceleration.y,
                                m.linear_acceleration.z, *m.orientation_covariance))
        elif msgtype.endswith('/MagneticField'):
            f = m.magnetic_field
            out.append(stamp + (f.x, f.y, f.z))
        else:
            q = m.quaternion
            out.append(stamp + (q.w, q.x, q.y, q.z))
    return out


def test_play_then_record_in_process(rclpy_context, source_bag, tmp_path):
    """Everything played is recorded, decoded fields equal, schemas and hashes as rclpy's."""
    import rclpy
    from imu_position.cli.play import BagPlayer
    from imu_position.cli.record import Recorder
    player_node = rclpy.create_node('player', context=rclpy_context)
    recorder_node = rclpy.create_node('recorder', context=rclpy_context)
    out = str(tmp_path / 'recorded.mcap')
    bag = BagWriter(out).open()
    topics = ['/imu/data_raw', '/imu/mag', '/imu/device_orientation']
    recorder = Recorder(recorder_node, bag, topics=topics, qos_depth=5000)
    player = BagPlayer(player_node, source_bag, rate=0.0)
    with Spinner(rclpy_context, recorder_node):
        assert wait_for(lambda: (recorder.poll_topics(), len(recorder.subscriptions))[1] == 3)
        assert player.wait_for_subscribers(count=1)
        counts = player.play()
        assert counts == {'/imu/data_raw': 400, '/imu/mag': 100, '/imu/device_orientation': 400}
        assert wait_for(lambda: recorder.total == 900, timeout=20)
        hashes = {t: player_node.get_publishers_info_by_topic(t)[0].topic_type_hash
                  for t in topics}
    bag.close()
    for topic in topics:
        assert fields(out, topic) == fields(source_bag, topic)
    recorded = bag_topics(out)
    assert 'MSG: std_msgs/Header' in recorded['/imu/data_raw'].msgdef
    # the type hashes our bags carry (metadata.yaml) are the ones rclpy announces
    from imu_position.bag.writer import jazzy_typestore
    for topic in topics:
        assert jazzy_typestore().hash_rihs01(recorded[topic].msgtype) == str(hashes[topic])
    player_node.destroy_node()
    recorder_node.destroy_node()


def test_play_timing_and_clock(rclpy_context, source_bag):
    """At rate R the bag takes at least duration / R; /clock carries the bag time."""
    import rclpy
    import rclpy.qos
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu
    from imu_position.cli.play import BagPlayer
    node = rclpy.create_node('listener', context=rclpy_context)
    player_node = rclpy.create_node('player', context=rclpy_context)
    deep = rclpy.qos.QoSProfile(depth=1000)     # reliable; deep enough to never overwrite
    clock = Collector(node, Clock, '/clock', qos=deep)
    imu = Collector(node, Imu, '/imu/data_raw', qos=deep)
    player = BagPlayer(player_node, source_bag, rate=4.0, topics=['imu/data_raw'], clock=True,
                       clock_rate=50.0)
    duration = 399 / 256.0
    with Spinner(rclpy_context, node):
        assert player.wait_for_subscribers(count=1)
        assert wait_for(lambda: player.clock_publisher.get_subscription_count() >= 1)
        start = time.monotonic()
        counts = player.play()
        elapsed = time.monotonic() - start
        ticks = int(duration / 0.02) + 1              # every 20 ms of bag time (50 Hz)
        assert wait_for(lambda: len(imu) == 400 and len(clock) >= ticks, timeout=10)
    assert counts == {'/imu/data_raw': 400}
    assert elapsed >= duration / 4.0 * 0.99            # never faster than the recorded timing
    ns = [c.clock.sec * 1_000_000_000 + c.clock.nanosec for c in clock.messages]
    assert ns == sorted(ns)
    first = imu.messages[0].header.stamp
    assert ns[0] == first.sec * 1_000_000_000 + first.nanosec
    # a tick every 20 ms of bag time, between messages too
    assert len(ns) == ticks
    assert set(np.diff(ns)) == {20_000_000}
    node.destroy_node()
    player_node.destroy_node()


def test_record_cli_subprocess_against_player(rclpy_context, source_bag, tmp_path):
    """`imu-position record` in its own process records what the player publishes."""
    import rclpy
    from imu_position.cli.play import BagPlayer
    out = str(tmp_path / 'cli.mcap')
    proc = subprocess.Popen([os.path.join(VENV_BIN, 'imu-position'), 'record', '-o', out,
                             '--topics', '/imu/data_raw', '/imu/mag', '--max-messages', '500'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    node = rclpy.create_node('player', context=rclpy_context)
    try:
        player = BagPlayer(node, source_bag, rate=0.0, topics=['/imu/data_raw', '/imu/mag'])
        assert player.wait_for_subscribers(count=1, timeout=30)
        player.play()
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        node.destroy_node()
    assert proc.returncode == 0, stderr
    assert 'wrote' in stdout
    back = read_imu_bag(out)
    source = read_imu_bag(source_bag)
    np.testing.assert_array_equal(back.gyro, source.gyro)
    np.testing.assert_array_equal(np.isnan(back.mag), np.isnan(source.mag))
    assert fields(out, '/imu/mag') == fields(source_bag, '/imu/mag')


def test_cli_errors_are_one_line(tmp_path, capsys, source_bag):
    assert cli_main(['play', str(tmp_path / 'missing')]) == 2
    assert cli_main(['play', source_bag, '--topics', '/nope']) == 2
    assert cli_main(['play', source_bag, '--rate', '-1']) == 2
    assert cli_main(['record', '-o', source_bag]) == 2            # exists
    assert cli_main(['record', '-o', str(tmp_path / 'x.mcap'), '--duration', '0']) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if 'error' in line]
    assert len(err) == 5
    assert all(line.startswith(('imu-position play: error:', 'imu-position record: error:'))
               for line in err)
    assert not os.path.exists(tmp_path / 'x.mcap')


def test_record_describes_types_outside_the_typestore():
    """A type Jazzy's typestore lacks is described from the rclpy class."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rosbags.typesys import get_types_from_msg
    from imu_position.cli.record import msgdef_from_class
    text = msgdef_from_class(DiagnosticArray, 'diagnostic_msgs/msg/DiagnosticArray')
    main = text.split('=' * 80)[0]
    assert 'diagnostic_msgs/DiagnosticStatus[] status' in main
    assert 'MSG: diagnostic_msgs/KeyValue' in text
    assert 'byte level' in text
    types = get_types_from_msg(main, 'diagnostic_msgs/msg/DiagnosticArray')
    assert 'diagnostic_msgs/msg/DiagnosticArray' in types


def test_play_cli_subprocess(rclpy_context, source_bag):
    """`imu-position play` in its own process: every message arrives, fields as in the bag."""
    import rclpy
    import rclpy.qos
    from sensor_msgs.msg import Imu
    node = rclpy.create_node('listener', context=rclpy_context)
    imu = Collector(node, Imu, '/imu/data_raw', qos=rclpy.qos.QoSProfile(depth=1000))
    with Spinner(rclpy_context, node):
        proc = subprocess.run([os.path.join(VENV_BIN, 'imu-position'), 'play', source_bag,
                               '--rate', '0', '--topics', '/imu/data_raw',
                               '--wait-for-subscribers', '30'],
                              capture_output=True, text=True, timeout=90)
        assert proc.returncode == 0, proc.stderr
        assert wait_for(lambda: len(imu) == 400, timeout=10)
    assert 'played /imu/data_raw 400' in proc.stdout
    got = [(m.header.stamp.sec, m.header.stamp.nanosec, m.angular_velocity.x,
            m.linear_acceleration.z) for m in imu.messages]
    want = [(f[0], f[1], f[3], f[8]) for f in fields(source_bag, '/imu/data_raw')]
    assert got == want
    node.destroy_node()


def test_record_estimator_outputs(rclpy_context, tmp_path):
    """The estimator's outputs (nav_msgs, geometry_msgs, diagnostics, latched topics) are
    recorded with correct schemas: every message decodes, poses equal what a subscriber saw."""
    import rclpy
    import rclpy.qos
    from geometry_msgs.msg import PoseStamped
    from imu_position.cli.play import BagPlayer
    from imu_position.cli.record import Recorder
    from imu_position.nodes.estimator import EstimatorNode
    n = 512                                        # 2 s at rest, tilted, at 256 Hz
    g = np.array([0.0, 0.5, 9.79])
    log = ImuLog(t=np.arange(n) / 256.0, gyro=np.zeros((n, 3)), accel=np.tile(g, (n, 1)),
                 mag=np.full((n, 3), np.nan), sample_rate=256.0)
    source = str(tmp_path / 'rest.mcap')
    write_log_bag(log, source)
    estimator = EstimatorNode(context=rclpy_context)
    listener = rclpy.create_node('listener', context=rclpy_context)
    poses = Collector(listener, PoseStamped, 'pose', qos=rclpy.qos.QoSProfile(depth=1000))
    recorder_node = rclpy.create_node('recorder', context=rclpy_context)
    player_node = rclpy.create_node('player', context=rclpy_context)
    out = str(tmp_path / 'outputs.mcap')
    bag = BagWriter(out).open()
    recorder = Recorder(recorder_node, bag, topics=None, qos_depth=5000)
    wanted = {'/pose', '/odom', '/imu/data', '/path', '/stationary', '/diagnostics'}

    def flow(_):
        wait_for(lambda: estimator.counters['imu_messages'] >= player.counts['/imu/data_raw'] - 2,
                 timeout=5, interval=0.0005)
    player = BagPlayer(player_node, source, rate=0.0, topics=['/imu/data_raw'], flow=flow)
    with Spinner(rclpy_context, estimator, listener, recorder_node):
        assert wait_for(lambda: (recorder.poll_topics(),
                                 wanted <= set(recorder.subscriptions))[1], timeout=20)
        assert player.wait_for_subscribers(count=2)          # estimator + recorder
        assert wait_for(lambda: poses.sub.get_publisher_count() >= 1)
        player.play()
        assert wait_for(lambda: estimator.counters['imu_messages'] == n, timeout=20)
        estimates = estimator.counters['estimates']
        assert wait_for(lambda: len(poses) == estimates
                        and recorder.counts['/pose'] == estimates, timeout=20)
    bag.close()
    topics = bag_topics(out)
    assert wanted <= set(topics)
    assert topics['/odom'].msgtype == 'nav_msgs/msg/Odometry'
    assert 'MSG: geometry_msgs/TwistWithCovariance' in topics['/odom'].msgdef
    assert topics['/diagnostics'].msgtype == 'diagnostic_msgs/msg/DiagnosticArray'
    decoded = {}
    for topic, _, _, msg in iter_messages(out):            # every message decodes
        decoded.setdefault(topic, []).append(msg)
    recorded = [(m.header.stamp.sec, m.header.stamp.nanosec, m.pose.position.x,
                 m.pose.position.y, m.pose.orientation.w, m.pose.orientation.x)
                for m in decoded['/pose']]
    heard = [(m.header.stamp.sec, m.header.stamp.nanosec, m.pose.position.x, m.pose.position.y,
              m.pose.orientation.w, m.pose.orientation.x) for m in poses.messages]
    assert recorded == heard and len(recorded) == estimates > 0
    # at rest: the recorded pose stays at the origin; stationary was latched True
    assert max(abs(r[2]) + abs(r[3]) for r in recorded) < 0.01
    assert decoded['/stationary'][-1].data is True
    for node in (estimator, listener, recorder_node, player_node):
        node.destroy_node()


def test_play_loop_until_stopped(rclpy_context, source_bag):
    import threading
    import rclpy
    import rclpy.qos
    from sensor_msgs.msg import Imu
    from imu_position.cli.play import BagPlayer
    node = rclpy.create_node('listener', context=rclpy_context)
    player_node = rclpy.create_node('player', context=rclpy_context)
    imu = Collector(node, Imu, '/imu/data_raw', qos=rclpy.qos.QoSProfile(depth=5000))
    player = BagPlayer(player_node, source_bag, rate=4.0, topics=['/imu/data_raw'], loop=True)
    with Spinner(rclpy_context, node):
        assert player.wait_for_subscribers(count=1)
        thread = threading.Thread(target=player.play, daemon=True)
        thread.start()
        assert wait_for(lambda: player.counts['/imu/data_raw'] >= 1000, timeout=30)  # > 2 passes
        player.stop()
        thread.join(timeout=10)
        assert not thread.is_alive()
        wait_for(lambda: len(imu) >= player.counts['/imu/data_raw'], timeout=10)
    stamps = [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
              for m in imu.messages]
    # each pass replays the recorded stamps (as ros2 bag play --loop does); the check
    # tolerates a message lost on a very busy machine, but not a missing pass
    recorded = [f[0] * 1_000_000_000 + f[1] for f in fields(source_bag, '/imu/data_raw')]
    assert set(stamps) <= set(recorded)
    wraps = [i for i in range(1, len(stamps)) if stamps[i] < stamps[i - 1]]
    assert len(wraps) >= 2, (len(stamps), player.counts, stamps[:3], stamps[-3:])
    second_pass = stamps[wraps[0]:wraps[1]]
    assert second_pass == sorted(second_pass) and len(second_pass) >= 390
    node.destroy_node()
    player_node.destroy_node()


def test_channel_type_hashes_are_rclpys(rclpy_context, tmp_path):
    """The topic_type_hash of every channel of a written bag and of the shipped bags is the
    hash rclpy announces for a publisher of the same type (RIHS01, Jazzy)."""
    import importlib
    from mcap.reader import make_reader
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    written = tmp_path / 'bag.mcap'
    write_log_bag(small_log(n=20), str(written))
    files = [str(written)] + [os.path.join(repo, 'bags', n, f'{n}.mcap')
                              for n in ('paper_bench', 'ximu_straight_line')]
    import rclpy
    node = rclpy.create_node("type_hash_probe", context=rclpy_context)
    try:
        rclpy_hash = {}

        def hash_of(type_name):                      # pkg/msg/Name
            if type_name not in rclpy_hash:
                package, _, name = type_name.split('/')
                cls = getattr(importlib.import_module(f'{package}.msg'), name)
                topic = f'hash_probe/{package}_{name}'
                node.create_publisher(cls, topic, 1)
                [info] = node.get_publishers_info_by_topic(topic)
                rclpy_hash[type_name] = str(info.topic_type_hash)
            return rclpy_hash[type_name]

        for path in files:
            with open(path, 'rb') as f:
                summary = make_reader(f).get_summary()
            for channel in summary.channels.values():
                type_name = summary.schemas[channel.schema_id].name
                assert channel.metadata['topic_type_hash'] == hash_of(type_name), type_name
        assert {'sensor_msgs/msg/Imu', 'sensor_msgs/msg/MagneticField'} <= set(rclpy_hash)
    finally:
        node.destroy_node()
