"""Driver node replaying the real x-IMU log, with real rclpy nodes and a reliable
default-depth (10) subscriber: nothing is lost, SI units, sample-clock stamps."""
import os
import time

import numpy as np
import pytest
from geometry_msgs.msg import QuaternionStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu, MagneticField

from ros_helpers import Spinner, wait_for

from imu_position.driver.replay import orientation_changes
from imu_position.io.logs import load_log
from imu_position.nodes.driver import DriverNode

HERE = os.path.dirname(os.path.abspath(__file__))
BIN = os.path.join(HERE, 'data', 'ximu', 'straightLine.BIN')
CSV = os.path.join(HERE, 'data', 'ximu', 'straightLine_CalInertialAndMag.csv')
N_SAMPLES = 9963


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _driver(ctx, **params):
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return DriverNode(context=ctx, parameter_overrides=overrides)


class Lean:
    """A default-depth (10) reliable subscriber that keeps only plain tuples: Collector keeps
    whole messages, and ten thousand of them make the garbage collector pause the process
    for tens of ms, longer than a depth-10 queue lasts at 1 kHz."""

    FIELDS = {
        Imu: lambda m: (_ns(m.header.stamp), m.header.frame_id,
                        m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z,
                        m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z,
                        m.orientation_covariance[0], m.angular_velocity_covariance[0],
                        m.linear_acceleration_covariance[4]),
        MagneticField: lambda m: (_ns(m.header.stamp), m.magnetic_field.x, m.magnetic_field.y,
                                  m.magnetic_field.z, m.magnetic_field_covariance[8]),
        QuaternionStamped: lambda m: (_ns(m.header.stamp), m.header.frame_id, m.quaternion.w,
                                      m.quaternion.x, m.quaternion.y, m.quaternion.z),
    }

    def __init__(self, node, msg_type, topic):
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        self.rows = []
        convert = self.FIELDS[msg_type]
        self.sub = node.create_subscription(
            msg_type, topic, lambda m: self.rows.append(convert(m)),
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       history=HistoryPolicy.KEEP_LAST))

    def __len__(self):
        return len(self.rows)


def _replay(ctx, topics=('imu',), **params):
    """Start collectors, then a driver that waits for them; return (listener, driver, collectors)."""
    listener = Node('listener', context=ctx, start_parameter_services=False, enable_rosout=False)
    collectors = {}
    if 'imu' in topics:
        collectors['imu'] = Lean(listener, Imu, 'imu/data_raw')
    if 'mag' in topics:
        collectors['mag'] = Lean(listener, MagneticField, 'imu/mag')
    if 'orientation' in topics:
        collectors['orientation'] = Lean(listener, QuaternionStamped, 'imu/device_orientation')
    params.setdefault('source', 'file')
    params.setdefault('log_file', BIN)
    params.setdefault('rate_factor', 0.0)
    params.setdefault('wait_for_subscribers', 1)
    driver = _driver(ctx, **params)
    return listener, driver, collectors


def test_fast_replay_loses_nothing_units_stamps_and_new_mag_only(rclpy_context):
    """rate_factor 0: reliable depth-10 subscribers of all three data topics get everything:
    9963 samples 1/256 s apart in SI units, exactly the new magnetometer readings (tesla) at
    the stamps of their inertial samples, and every new device quaternion."""
    listener, driver, c = _replay(rclpy_context, topics=('imu', 'mag', 'orientation'))
    log = load_log(BIN)
    new_rows = np.flatnonzero(~np.isnan(log.mag).any(axis=1))
    n_orientation = int(orientation_changes(log.orientation).sum())
    with Spinner(rclpy_context, listener, driver, executor='single'):
        assert wait_for(driver.done.is_set, timeout=180)
        wait_for(lambda: len(c['imu']) >= N_SAMPLES and len(c['mag']) >= len(new_rows)
                 and len(c['orientation']) >= n_orientation, timeout=5)
    imu = np.array([r[:1] + r[2:] for r in c['imu'].rows])
    assert len(imu) == N_SAMPLES                 # a reliable depth-10 subscriber lost nothing
    ns = np.array([r[0] for r in c['imu'].rows], dtype=np.int64)
    assert np.all(np.abs(np.diff(ns) - 1e9 / 256) <= 1)   # 1/256 s from the sample clock, in order
    assert {r[1] for r in c['imu'].rows} == {'imu_link'}
    gyro, accel = imu[:, 1:4], imu[:, 4:7]
    first_second = np.linalg.norm(accel[:256], axis=1)
    assert abs(np.median(first_second) - 9.81) < 0.35      # at rest: |a| = g in m/s^2
    np.testing.assert_allclose(accel, log.accel, atol=1e-12)   # every sample, in order
    np.testing.assert_allclose(gyro, log.gyro, atol=1e-12)
    assert np.all(imu[:, 7] == -1.0)                          # orientation_covariance[0]
    assert np.allclose(imu[:, 8], 0.0035 ** 2) and np.allclose(imu[:, 9], 0.115 ** 2)
    # magnetometer: only the new readings (the x-IMU repeats them), at their sample's stamp
    mag = c['mag'].rows
    assert 0 < len(new_rows) < N_SAMPLES and len(mag) == len(new_rows)
    row_of_stamp = {int(t): i for i, t in enumerate(ns)}
    assert [row_of_stamp[r[0]] for r in mag] == list(new_rows)
    fields = np.array([r[1:4] for r in mag])
    np.testing.assert_allclose(fields, log.mag[new_rows], atol=1e-15)
    assert 1e-5 < np.median(np.linalg.norm(fields, axis=1)) < 1e-4    # tesla, Earth's field
    assert mag[0][4] == pytest.approx(4e-7 ** 2)
    # device orientation (128 Hz in this log): unit quaternions on the sample clock
    q = c['orientation'].rows
    assert len(q) == n_orientation and abs(n_orientation - N_SAMPLES / 2) < 30
    norms = np.linalg.norm(np.array([r[2:6] for r in q]), axis=1)
    assert np.max(np.abs(norms - 1)) < 1e-6
    assert all(r[0] in row_of_stamp for r in q) and {r[1] for r in q} == {'odom'}
    counts = driver.status.counts
    assert counts['published_imu'] == N_SAMPLES and counts['published_mag'] == len(new_rows)
    listener.destroy_node()
    driver.destroy_node()


def test_real_time_replay_mag_and_orientation(rclpy_context):
    """First 4 s in real time: the same content rules at rate_factor 1."""
    listener, driver, c = _replay(rclpy_context, topics=('imu', 'mag', 'orientation'),
                                  stop_offset=4.0, rate_factor=1.0)
    log = load_log(BIN)
    n = 4 * 256
    with Spinner(rclpy_context, listener, driver, executor='single'):
        assert wait_for(driver.done.is_set, timeout=60)
        wait_for(lambda: len(c['imu']) >= n, timeout=5)
    imu, mag, q = c['imu'].rows, c['mag'].rows, c['orientation'].rows
    assert len(imu) == n
    ns = np.array([r[0] for r in imu], dtype=np.int64)
    row_of_stamp = {int(t): i for i, t in enumerate(ns)}
    new_rows = np.flatnonzero(~np.isnan(log.mag[:n]).any(axis=1))
    assert [row_of_stamp[r[0]] for r in mag] == list(new_rows)
    assert len(q) == int(orientation_changes(log.orientation[:n]).sum())
    listener.destroy_node()
    driver.destroy_node()


def test_real_time_replay_ticks_once_per_sample_period_and_sends_nothing_before_its_stamp(
        rclpy_context):
    """samples_per_tick 0 (automatic) is 2 in real time: the timer ticks once per sample
    period, with room for one more to catch up. The schedule and the stamps start half a
    period before the first tick (the timer's phase is its own), so every sample still goes
    out at or after its stamp; as fast as possible it is 1 sample per tick."""
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    listener, driver, _ = _replay(rclpy_context, topics=(), stop_offset=2.0, rate_factor=1.0)
    rate = driver._log.sample_rate
    assert driver.get_parameter('samples_per_tick').value == 0
    assert driver.samples_per_tick() == 2
    assert driver._replay_timer.timer_period_ns == round(1e9 / rate)
    late_ns = []
    listener.create_subscription(
        Imu, 'imu/data_raw',
        lambda m: late_ns.append(listener.get_clock().now().nanoseconds - _ns(m.header.stamp)),
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                   history=HistoryPolicy.KEEP_LAST))
    with Spinner(rclpy_context, listener, driver, executor='single'):
        assert wait_for(lambda: late_ns, timeout=30)
        # the stamps' zero and the schedule's zero are the same moment on their two clocks
        clock = driver._replay_clock
        before = time.monotonic()
        ros_elapsed = (driver.get_clock().now().nanoseconds - driver._start_ns) * 1e-9
        after = time.monotonic()
        assert before - clock.due(0) - 1e-4 <= ros_elapsed <= after - clock.due(0) + 1e-4
        assert wait_for(driver.done.is_set, timeout=60)
        wait_for(lambda: len(late_ns) >= 2 * rate, timeout=5)
        assert len(late_ns) == 2 * rate
        assert min(late_ns) >= 0, min(late_ns)
        assert driver.set_parameters([Parameter('rate_factor', value=0.0)])[0].successful
        assert driver.samples_per_tick() == 1
    listener.destroy_node()
    driver.destroy_node()


def test_offsets_loop_and_csv(rclpy_context):
    # 1.0 s .. 1.5 s of the CSV export, twice: 128 samples per pass, stamps keep going
    listener, driver, c = _replay(rclpy_context, log_file=CSV, start_offset=1.0,
                                  stop_offset=1.5, loop=True)
    log = load_log(CSV)
    with Spinner(rclpy_context, listener, driver, executor='single'):
        assert wait_for(lambda: len(c['imu']) >= 300, timeout=60)
        driver.set_parameters([Parameter('loop', value=False)])
        assert wait_for(driver.done.is_set, timeout=60)
    imu = c['imu'].rows
    assert len(imu) % 128 == 0 and len(imu) >= 384
    accel = np.array([r[7] for r in imu])
    np.testing.assert_allclose(accel[:128], log.accel[256:384, 2], atol=1e-12)
    np.testing.assert_allclose(accel[128:256], log.accel[256:384, 2], atol=1e-12)
    ns = np.array([r[0] for r in imu], dtype=np.int64)
    assert np.all(np.abs(np.diff(ns) - 1e9 / 256) <= 1)     # monotonic across the wrap
    listener.destroy_node()
    driver.destroy_node()


def test_rate_factor_paces_sending_not_stamps(rclpy_context):
    # 0.5 s of log at rate_factor 2: sending takes about 0.25 s of wall time (checked only
    # as a lower bound), stamps stay 1/256 s apart
    listener, driver, c = _replay(rclpy_context, stop_offset=0.5, rate_factor=2.0)
    with Spinner(rclpy_context, listener, driver, executor='single'):
        assert wait_for(lambda: driver.status.state != 'waiting for subscribers', timeout=20)
        start = time.monotonic()
        assert wait_for(driver.done.is_set, timeout=30)
        elapsed = time.monotonic() - start
        wait_for(lambda: len(c['imu']) >= 128, timeout=5)
    ns = np.array([r[0] for r in c['imu'].rows], dtype=np.int64)
    assert len(ns) == 128
    assert np.all(np.abs(np.diff(ns) - 1e9 / 256) <= 1)
    assert elapsed >= 127 / 256 / 2 * 0.9
    listener.destroy_node()
    driver.destroy_node()


def test_rate_factor_change_at_run_time(rclpy_context):
    # 2 s of log at a tenth of real time would take 20 s; switching to 0 finishes at once,
    # and the stamps run on without a jump
    listener, driver, c = _replay(rclpy_context, stop_offset=2.0, rate_factor=0.1)
    with Spinner(rclpy_context, listener, driver, executor='single'):
        assert wait_for(lambda: len(c['imu']) >= 3, timeout=20)
        assert not driver.done.is_set()
        assert driver.set_parameters([Parameter('rate_factor', value=0.0)])[0].successful
        assert wait_for(driver.done.is_set, timeout=20)
        wait_for(lambda: len(c['imu']) >= 512, timeout=5)
    ns = np.array([r[0] for r in c['imu'].rows], dtype=np.int64)
    assert len(ns) == 512
    assert np.all(np.abs(np.diff(ns) - 1e9 / 256) <= 1)
    listener.destroy_node()
    driver.destroy_node()


def test_runtime_parameter_validation(rclpy_context):
    driver = _driver(rclpy_context, source='file', log_file=BIN, rate_factor=1.0,
                     stop_offset=0.2)
    bad = [
        (Parameter('rate_factor', value=-1.0), 'rate_factor'),
        (Parameter('gyro_stddev', value=float('nan')), 'gyro_stddev'),
        (Parameter('gyro_stddev', value='high'), 'gyro_stddev'),
        (Parameter('frame_id', value=''), 'frame_id'),
        (Parameter('baudrate', value=12345), 'not one of'),
        (Parameter('source', value='serial'), 'read-only'),
        (Parameter('reconnect_backoff_min', value=100.0), 'reconnect_backoff_max'),
    ]
    for param, needle in bad:
        result = driver.set_parameters([param])[0]
        assert not result.successful and needle in result.reason, (param.name, result.reason)
    # all-or-nothing: one bad value in a set refuses the good one too
    results = driver.set_parameters_atomically([Parameter('accel_stddev', value=0.5),
                                                Parameter('mag_stddev', value=-1.0)])
    assert not results.successful
    assert driver.get_parameter('accel_stddev').value == pytest.approx(0.115)
    ok = driver.set_parameters([Parameter('gyro_stddev', value=0.01)])[0]
    assert ok.successful and driver._gyro_cov[0] == pytest.approx(1e-4)
    driver.destroy_node()


@pytest.mark.parametrize('params, needle', [
    ({'source': 'file', 'log_file': '/nonexistent/x.BIN'}, 'no such file'),
    ({'source': 'file', 'log_file': ''}, 'log_file is empty'),
    ({'source': 'file', 'log_file': BIN, 'start_offset': 100.0}, 'no samples'),
    ({'source': 'usb'}, 'not one of'),
    ({'gyro_sensitivity': [1.0, 2.0]}, 'expected 3 values'),
])
def test_bad_startup_parameters_are_one_clear_error(rclpy_context, params, needle):
    from imu_position.errors import InputError
    with pytest.raises(InputError, match=needle):
        _driver(rclpy_context, **params)


def _driver_script():
    import shutil
    import sys
    script = os.path.join(os.path.dirname(sys.executable), 'driver')
    return script if os.path.exists(script) else shutil.which('driver')


def test_console_script_params_file_and_one_line_errors():
    """`ros2 run imu_position driver` path: the installed script with config/driver.yaml."""
    import subprocess
    script = _driver_script()
    if script is None:
        pytest.skip('the driver console script is not installed (pip install -e .)')
    yaml_file = os.path.join(HERE, '..', 'config', 'driver.yaml')
    ok = subprocess.run([script, '--ros-args', '--params-file', yaml_file, '-p', 'source:=file',
                         '-p', f'log_file:={CSV}', '-p', 'rate_factor:=0', '-p', 'stop_offset:=1',
                         '-p', 'shutdown_when_done:=true'],
                        capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr
    assert 'replay finished: 256 inertial samples published' in ok.stderr
    bad = subprocess.run([script, '--ros-args', '-p', 'source:=file', '-p',
                          'log_file:=/nonexistent/x.BIN'], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines() == ['driver: error: /nonexistent/x.BIN: no such file '
                                               'or directory']
    assert 'Traceback' not in bad.stderr


def test_replay_waits_for_a_subscription_on_wait_for_topic(rclpy_context):
    """pipeline.launch.py source:=file: the driver waits until the estimator (at the end of the
    chain, subscribed to imu/calibrated/data_raw only once its kernel is loaded) is there, so
    the first sample published is the log's first sample, and nothing is lost before it."""
    listener, driver, c = _replay(rclpy_context, wait_for_topic='imu/calibrated/data_raw',
                                  wait_for_subscribers_timeout=120.0,
                                  log_file=os.path.join(os.path.dirname(HERE), 'bags',
                                                        'paper_bench_source', 'paper_bench.BIN'))
    log = load_log(driver._values['log_file'])
    late = Node('late_estimator', context=rclpy_context, start_parameter_services=False,
                enable_rosout=False)
    with Spinner(rclpy_context, listener, driver, late, executor='single'):
        assert wait_for(lambda: driver.imu_pub.get_subscription_count() >= 1, timeout=20)
        # the listener is matched, but the replay holds: a subscription of the topic is missing
        spins = driver.status.counts.get('published_imu', 0)
        assert not wait_for(lambda: driver.status.counts.get('published_imu', 0) > 0,
                            timeout=1.0)
        assert spins == 0 and len(c['imu']) == 0
        late.create_subscription(Imu, 'imu/calibrated/data_raw', lambda m: None, 10)
        assert wait_for(driver.done.is_set, timeout=180)
        assert wait_for(lambda: len(c['imu']) >= len(log), timeout=10)
    rows = c['imu'].rows
    assert len(rows) == len(log)
    np.testing.assert_allclose([r[2:5] for r in rows[:5]], log.gyro[:5], atol=1e-12)
    late.destroy_node()
    driver.destroy_node()
    listener.destroy_node()


def test_the_driver_replays_a_joined_bin_at_its_own_rate_and_logs_the_jump(tmp_path):
    """Issue 22 item 2: `cat a.BIN a.BIN` replayed at 512 Hz, silently. Now at 256 Hz, and the
    loader's note reaches the node's log."""
    import subprocess
    script = _driver_script()
    if script is None:
        pytest.skip('the driver console script is not installed (pip install -e .)')
    with open(BIN, 'rb') as f:
        one = f.read()
    path = tmp_path / 'twice.BIN'
    path.write_bytes(one + one)
    proc = subprocess.run([script, '--ros-args', '-p', 'source:=file', '-p', f'log_file:={path}',
                           '-p', 'rate_factor:=0', '-p', 'stop_offset:=0.5',
                           '-p', 'shutdown_when_done:=true'],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert 'goes back 39 s' in proc.stderr
    assert '19926 samples at 256 Hz' in proc.stderr
    assert 'replay finished: 128 inertial samples published' in proc.stderr
