"""The calibrator node with real rclpy: collect through the services on published synthetic
data, fit and save, and check the file and the corrected output against the known truth."""
import math

import numpy as np
import pytest
from rclpy.parameter import Parameter

from imu_position.calibration import CalibrationError, load_calibration, save_calibration
from imu_position.calibration import synthetic as sim
from imu_position.calibration.model import Calibration

pytest.importorskip('rclpy')
from sensor_msgs.msg import Imu, MagneticField  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from std_msgs.msg import Float32  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from imu_position.nodes.calibrator import CalibratorNode  # noqa: E402
from imu_position.nodes.common import seconds_to_stamp  # noqa: E402
from ros_helpers import Collector, Spinner, wait_for, wait_for_match  # noqa: E402

F = sim.FIELD_MAGNITUDE
RATE = 50.0


class Bench:
    """A test node that plays raw imu/data_raw + imu/mag and listens to the calibrator."""

    def __init__(self, context, calibrator):
        from rclpy.node import Node
        self.node = Node('calibrator_test_bench', context=context)
        self.calibrator = calibrator
        self.imu_pub = self.node.create_publisher(Imu, 'imu/data_raw', 100)
        self.mag_pub = self.node.create_publisher(MagneticField, 'imu/mag', 100)
        self.imu_out = Collector(self.node, Imu, 'imu/calibrated/data_raw')
        self.mag_out = Collector(self.node, MagneticField, 'imu/calibrated/mag')
        self.coverage = Collector(self.node, Float32, '/calibrator/coverage')
        self.diagnostics = Collector(self.node, DiagnosticArray, '/diagnostics')
        self.clients = {name: self.node.create_client(Trigger, f'/calibrator/{name}')
                        for name in ('start_collection', 'stop_collection', 'fit_and_save')}

    def ready(self):
        assert wait_for_match(self.imu_pub) and wait_for_match(self.mag_pub)
        assert wait_for_match(self.mag_out.sub) and wait_for_match(self.imu_out.sub)
        assert all(c.wait_for_service(timeout_sec=10.0) for c in self.clients.values())

    def call(self, name):
        future = self.clients[name].call_async(Trigger.Request())
        assert wait_for(future.done, timeout=20.0), name
        return future.result()

    def play(self, log, batch=4):
        """Publish a log sample by sample, letting the calibrator keep up batch by batch.
        Its input is made reliable (qos_overrides, as make_calibrator sets), so a drop is
        only counted when the node fell more than 10 s behind."""
        sent_imu = self.calibrator.received_imu
        sent_mag = self.calibrator.received_mag
        dropped = 0
        for i in range(len(log)):
            stamp = seconds_to_stamp(1000.0 + log.t[i])
            imu = Imu()
            imu.header.stamp = stamp
            imu.header.frame_id = 'imu_link'
            imu.orientation_covariance[0] = -1.0
            imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = map(float, log.gyro[i])
            (imu.linear_acceleration.x, imu.linear_acceleration.y,
             imu.linear_acceleration.z) = map(float, log.accel[i])
            self.imu_pub.publish(imu)
            sent_imu += 1
            if np.isfinite(log.mag[i]).all():
                mag = MagneticField()
                mag.header = imu.header
                mag.magnetic_field.x, mag.magnetic_field.y, mag.magnetic_field.z = map(float, log.mag[i])
                self.mag_pub.publish(mag)
                sent_mag += 1
            if i % batch == batch - 1:
                if not wait_for(lambda: self.calibrator.received_imu >= sent_imu
                                and self.calibrator.received_mag >= sent_mag, timeout=10.0):
                    dropped += sent_mag - self.calibrator.received_mag
                    sent_imu, sent_mag = self.calibrator.received_imu, self.calibrator.received_mag
        wait_for(lambda: self.calibrator.received_mag >= sent_mag, timeout=10.0)
        return dropped


@pytest.fixture
def make_calibrator(rclpy_context, tmp_path):
    nodes = []

    def make(**overrides):
        # reliable input: these tests check the fit, not best-effort delivery on a busy machine
        params = {'calibration_file': str(tmp_path / 'calibration.yaml'), 'coverage_period': 0.3,
                  'qos_overrides./imu/data_raw.subscription.reliability': 'reliable',
                  'qos_overrides./imu/mag.subscription.reliability': 'reliable',
                  **overrides}
        node = CalibratorNode(context=rclpy_context,
                              parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        nodes.append(node)
        return node

    yield make
    for n in nodes:
        n.destroy_node()


def test_collect_fit_save_and_apply(rclpy_context, make_calibrator, tmp_path):
    calibrator = make_calibrator(field_magnitude=F)
    assert calibrator.calibration.is_identity()        # missing file at start-up: identity
    bench = Bench(rclpy_context, calibrator)
    rng = np.random.default_rng(5)
    log, truth = sim.calibration_session(rng, rate=RATE, mag_every=1, tumble=16.0, rest=3.0,
                                         six_faces=False)
    with Spinner(rclpy_context, calibrator, bench.node):
        bench.ready()
        reply = bench.call('fit_and_save')
        assert not reply.success and 'start_collection' in reply.message
        assert bench.call('start_collection').success
        assert calibrator.collecting
        dropped = bench.play(log)
        assert dropped == 0, f'dropped {dropped} of {len(log)} magnetometer messages'
        # Coverage is reported while collecting and reaches the fit's threshold.
        assert wait_for(lambda: len(bench.coverage) and bench.coverage.messages[-1].data > 0.4, timeout=20)
        reply = bench.call('stop_collection')
        assert reply.success and 'coverage' in reply.message
        assert not calibrator.collecting
        # /diagnostics before the fit: WARN, nothing calibrated yet
        assert wait_for(lambda: len(bench.diagnostics) > 0, timeout=10)
        before = bench.diagnostics.messages[-1].status[0]
        assert before.name == 'calibrator: calibration' and before.level == before.WARN
        assert 'identity calibration' in before.message
        reply = bench.call('fit_and_save')
        assert reply.success, reply.message
        assert 'accelerometer' in reply.message and 'six orientations' in reply.message
        # ... and after it: OK, naming what was fitted (the first report that knows the fit)
        def after_fit():
            for m in reversed(bench.diagnostics.messages):
                if any(kv.key == 'last_fit' and kv.value == 'ok' for kv in m.status[0].values):
                    return m.status[0]
            return None
        assert wait_for(lambda: after_fit() is not None, timeout=10)
        after = after_fit()
        values = {kv.key: kv.value for kv in after.values}
        assert after.level == after.OK, after.message
        assert 'calibrated: magnetometer, gyro' in after.message
        assert values['last_fit'] == 'ok' and values['mag_calibrated'] == 'true'

        saved = load_calibration(str(tmp_path / 'calibration.yaml'))
        assert saved.mag_calibrated and saved.gyro_calibrated and not saved.accel_calibrated
        assert np.linalg.norm(saved.mag_offset - truth.mag.offset) < 0.01 * F
        assert (np.linalg.norm(saved.mag_soft_iron - truth.mag.true_soft_iron)
                / np.linalg.norm(truth.mag.true_soft_iron)) < 0.01
        assert np.abs(saved.gyro_bias - truth.gyro_bias).max() < 0.002
        assert saved.mag_field_magnitude == pytest.approx(F)
        # Applied at once, and visible as parameters.
        assert np.allclose(calibrator.calibration.mag_offset, saved.mag_offset)
        assert calibrator.get_parameter('mag_offset').value == pytest.approx(list(saved.mag_offset))

        # Corrected output after the fit: |m| is the field magnitude, the gyro bias is gone.
        bench.mag_out.messages.clear()
        bench.imu_out.messages.clear()
        check, _ = sim.calibration_session(np.random.default_rng(6), distortion=truth.mag, rate=RATE,
                                           mag_every=1, tumble=3.0, rest=1.0, six_faces=False)
        bench.play(check)
        assert wait_for(lambda: len(bench.mag_out) > 100 and len(bench.imu_out) > 40, timeout=10)
        lengths = [math.hypot(m.magnetic_field.x, m.magnetic_field.y, m.magnetic_field.z)
                   for m in bench.mag_out.messages]
        deviation = np.array(lengths) / F - 1        # noise: 0.8 % of F per axis
        assert np.sqrt(np.mean(deviation ** 2)) < 0.012 and np.abs(deviation).max() < 0.05
        still = [m for m in bench.imu_out.messages if m.header.stamp.sec == 1000][:40]
        mean_rate = np.mean([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
                             for m in still], axis=0)
        assert np.abs(mean_rate).max() < 0.002
        assert still[0].header.frame_id == 'imu_link' and still[0].orientation_covariance[0] == -1.0


def test_degenerate_collection_fails_and_keeps_the_calibration(rclpy_context, make_calibrator, tmp_path):
    calibrator = make_calibrator(min_points=50)
    bench = Bench(rclpy_context, calibrator)
    rng = np.random.default_rng(2)
    truth = sim.random_distortion(rng)
    # Turning a level sensor about the vertical only: the readings lie on a circle.
    from scipy.spatial.transform import Rotation
    rotations = Rotation.from_euler('z', np.linspace(0, 4 * np.pi, 400)[:, None]).as_matrix()
    gyro, accel = sim.inertial_readings(rotations, np.zeros((400, 3)), rng)
    from imu_position.data import ImuLog
    log = ImuLog(t=np.arange(400) / RATE, gyro=gyro, accel=accel,
                 mag=sim.mag_readings(rotations, truth, rng), sample_rate=RATE)
    with Spinner(rclpy_context, calibrator, bench.node):
        bench.ready()
        assert bench.call('start_collection').success
        bench.play(log)
        reply = bench.call('fit_and_save')
    assert not reply.success
    assert 'plane' in reply.message and 'unchanged' in reply.message
    status = calibrator.diagnostics_status()
    assert status.level == status.WARN and 'last fit failed' in status.message
    assert {kv.key: kv.value for kv in status.values}['last_fit_message'] == reply.message
    assert not (tmp_path / 'calibration.yaml').exists()
    assert calibrator.calibration.is_identity()


def test_startup_file_parameters_and_runtime_changes(rclpy_context, make_calibrator, tmp_path):
    cal = Calibration(mag_offset=[1e-5, -2e-5, 3e-5], mag_soft_iron=np.diag([1.1, 0.9, 1.0]),
                      gyro_bias=[0.01, 0.02, -0.01], date='2026-01-01T00:00:00Z', mag_calibrated=True)
    save_calibration(str(tmp_path / 'calibration.yaml'), cal)
    calibrator = make_calibrator()
    assert np.allclose(calibrator.calibration.mag_offset, cal.mag_offset)
    assert calibrator.get_parameter('calibration_date').value == '2026-01-01T00:00:00Z'
    # Declared with descriptions and ranges.
    descriptor = calibrator.describe_parameter('field_magnitude')
    assert 'field magnitude' in descriptor.description
    assert descriptor.floating_point_range[0].to_value == pytest.approx(1e-3)
    # A run-time change is validated, then applied at once.
    bad = calibrator.set_parameters([Parameter('mag_soft_iron', value=[1.0, 0.0, 0.0])])[0]
    assert not bad.successful and 'mag_soft_iron' in bad.reason
    ok = calibrator.set_parameters([Parameter('gyro_bias', value=[0.0, 0.0, 0.5])])[0]
    assert ok.successful
    assert np.allclose(calibrator.calibration.gyro_bias, [0.0, 0.0, 0.5])

    bench = Bench(rclpy_context, calibrator)
    with Spinner(rclpy_context, calibrator, bench.node):
        bench.ready()
        msg = MagneticField()
        msg.magnetic_field.x, msg.magnetic_field.y, msg.magnetic_field.z = 3e-5, 1e-5, 4e-5
        msg.magnetic_field_covariance = [1e-12, 0, 0, 0, 1e-12, 0, 0, 0, 1e-12]
        assert wait_for(lambda: bench.mag_pub.publish(msg) or len(bench.mag_out) > 0, timeout=10)
        out = bench.mag_out.messages[0]
    expected = cal.correct_mag([3e-5, 1e-5, 4e-5])
    assert [out.magnetic_field.x, out.magnetic_field.y, out.magnetic_field.z] == pytest.approx(expected)
    assert out.magnetic_field_covariance[0] == pytest.approx(1.21e-12)


def test_malformed_file_at_startup_is_a_clear_error(make_calibrator, tmp_path):
    (tmp_path / 'calibration.yaml').write_text(
        'calibrator:\n  ros__parameters:\n    mag_offset: [0.0, 0.0]\n')
    with pytest.raises(CalibrationError, match='mag_offset'):
        make_calibrator()


def test_console_script_exits_with_one_line_on_a_malformed_file(tmp_path):
    import os
    import subprocess
    import sys
    bad = tmp_path / 'calibration.yaml'
    bad.write_text('calibrator:\n  ros__parameters:\n    mag_offset: [0.0, 0.0, 0.0]\n'
                   '    mag_soft_iron: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]\n')
    proc = subprocess.run([sys.executable, '-m', 'imu_position.nodes.calibrator', '--ros-args',
                           '-p', f'calibration_file:={bad}'], capture_output=True, text=True,
                          timeout=60, env=dict(os.environ))
    assert proc.returncode == 2
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and 'Traceback' not in proc.stderr, proc.stderr
    assert 'mag_soft_iron' in err[0] and 'determinant' in err[0]


def test_collection_is_bounded_by_max_points(make_calibrator):
    calibrator = make_calibrator(max_points=100)
    assert calibrator._start_collection(Trigger.Request(), Trigger.Response()).success
    msg = MagneticField()
    for i in range(150):
        msg.magnetic_field.x = 1e-6 * i
        calibrator._on_mag(msg)
    nan = MagneticField()
    nan.magnetic_field.x = float('nan')
    calibrator._on_mag(nan)
    assert calibrator.received_mag == 151
    assert len(calibrator._collection.mag) == 100     # bounded; NaN readings never collected
    reply = calibrator._stop_collection(Trigger.Request(), Trigger.Response())
    assert reply.success and '100 magnetometer' in reply.message


def test_live_coverage_is_the_fits_figure_on_data_that_never_rotated(rclpy_context,
                                                                      make_calibrator):
    """The simulated paper bench: a linear unit that never turns the sensor. The live figure
    (~/coverage and the log) must be the one ~/fit_and_save refuses with, not 100 %."""
    import os
    import re
    from imu_position.calibration.magnetometer import collection_coverage
    from imu_position.io.logs import load_log
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    log = load_log(os.path.join(repo, 'bags', 'paper_bench_source', 'paper_bench.BIN'))
    calibrator = make_calibrator(calibration_file='', coverage_period=0.2)
    bench = Bench(rclpy_context, calibrator)
    with Spinner(rclpy_context, calibrator, bench.node):
        bench.ready()
        assert bench.call('start_collection').success
        assert bench.play(log) == 0
        collected = calibrator._collection.mag.array()
        assert len(collected) == np.isfinite(log.mag).all(axis=1).sum()
        expected = collection_coverage(collected).coverage
        assert expected <= 0.05
        # a report on everything collected (the worker may still hold an earlier snapshot)
        assert wait_for(lambda: len(bench.coverage)
                        and bench.coverage.messages[-1].data == pytest.approx(expected),
                        timeout=20), [m.data for m in bench.coverage.messages[-5:]]
        assert max(m.data for m in bench.coverage.messages) <= 0.05
        reply = bench.call('stop_collection')
        assert reply.success and f'coverage {expected:.0%}' in reply.message
        reply = bench.call('fit_and_save')
        assert not reply.success
        refused = re.search(r'readings span (\d+)% of directions', reply.message)
        assert refused, reply.message
        assert int(refused[1]) == round(expected * 100)
