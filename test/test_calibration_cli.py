"""`imu-position calibrate` on simulated x-io CSV and .BIN logs with known truth, on the real
log (which cannot calibrate: a walk covers too few orientations) and its error cases."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imu_position.calibration import load_calibration
from imu_position.calibration import synthetic as sim
from imu_position.cli import main
from imu_position.data import ImuLog

writers = pytest.importorskip('imu_position.simulation.writers')
F = sim.FIELD_MAGNITUDE


@pytest.fixture(scope='module')
def session(tmp_path_factory):
    out = tmp_path_factory.mktemp('cli')
    log, truth = sim.calibration_session(np.random.default_rng(8), rate=256.0, mag_every=2, tumble=20.0)
    writers.write_xio_csv(out / 'cal', log)
    writers.write_bin(out / 'cal.BIN', log)
    return out, truth


def _one_line_error(capsys, *needles):
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and 'Traceback' not in err, err
    for needle in needles:
        assert needle in err, err
    return err


@pytest.mark.parametrize('name', ['cal_CalInertialAndMag.csv', 'cal.BIN'])
def test_calibrate_simulated_log(session, capsys, name):
    out, truth = session
    yaml_path = out / f'{name}.yaml'
    rc = main(['calibrate', str(out / name), '-o', str(yaml_path), '--field-magnitude', '4.9e-5',
               '--plot', str(out / f'{name}.png')])
    printed = capsys.readouterr().out
    assert rc == 0
    assert 'magnetometer: offset' in printed and 'accelerometer: bias' in printed
    cal = load_calibration(str(yaml_path))
    assert cal.mag_calibrated and cal.gyro_calibrated and cal.accel_calibrated
    assert np.linalg.norm(cal.mag_offset - truth.mag.offset) < 0.01 * F
    assert (np.linalg.norm(cal.mag_soft_iron - truth.mag.true_soft_iron)
            / np.linalg.norm(truth.mag.true_soft_iron)) < 0.01
    assert np.abs(cal.gyro_bias - truth.gyro_bias).max() < 0.002       # 0.1 deg/s
    assert np.abs(cal.accel_matrix - np.linalg.inv(truth.accel_distortion)).max() < 3e-3
    assert np.abs(cal.accel_bias - truth.accel_bias).max() < 0.02
    png = (out / f'{name}.png').read_bytes()
    assert png.startswith(b'\x89PNG') and len(png) > 20000


def test_calibrate_from_a_rosbag2_bag(tmp_path, capsys):
    bag = pytest.importorskip('imu_position.bag.conversions')
    log, truth = sim.calibration_session(np.random.default_rng(10), rate=100.0, mag_every=1,
                                         tumble=20.0, six_faces=False)
    bag.write_log_bag(log, tmp_path / 'session_bag')
    assert main(['calibrate', str(tmp_path / 'session_bag'), '-o', str(tmp_path / 'c.yaml'),
                 '--field-magnitude', '4.9e-5']) == 0
    cal = load_calibration(str(tmp_path / 'c.yaml'))
    assert np.linalg.norm(cal.mag_offset - truth.mag.offset) < 0.01 * F
    assert np.abs(cal.gyro_bias - truth.gyro_bias).max() < 0.002
    assert 'six orientations' in capsys.readouterr().out    # the note on the accelerometer


def test_without_field_magnitude_uses_mean_radius(session, capsys):
    out, truth = session
    assert main(['calibrate', str(out / 'cal.BIN'), '-o', str(out / 'r.yaml')]) == 0
    cal = load_calibration(str(out / 'r.yaml'))
    assert cal.mag_field_magnitude == pytest.approx(F, rel=0.15)    # the raw ellipsoid's size
    assert np.linalg.norm(cal.mag_offset - truth.mag.offset) < 0.01 * F


def test_real_walking_log_is_rejected(data_dir, tmp_path, capsys):
    rc = main(['calibrate', f'{data_dir}/ximu/straightLine.BIN', '-o', str(tmp_path / 'c.yaml')])
    assert rc == 2
    _one_line_error(capsys, 'orientations')
    assert not (tmp_path / 'c.yaml').exists()


def test_degenerate_log_is_rejected(tmp_path, capsys):
    rng = np.random.default_rng(3)
    n = 3000
    rot = Rotation.from_euler('z', np.linspace(0, 6 * np.pi, n)[:, None]).as_matrix()
    gyro, accel = sim.inertial_readings(rot, sim.body_rates(rot, 256.0), rng)
    mag = sim.mag_readings(rot, sim.random_distortion(rng), rng)
    writers.write_xio_csv(tmp_path / 'flat', ImuLog(np.arange(n) / 256.0, gyro, accel, mag, 256.0))
    rc = main(['calibrate', str(tmp_path / 'flat_CalInertialAndMag.csv'), '-o', str(tmp_path / 'c.yaml')])
    assert rc == 2
    _one_line_error(capsys, 'plane')


@pytest.mark.parametrize('extra, needle', [
    (['--field-magnitude', '49'], 'not a field in tesla'),
    (['--plot', 'fit.xyz'], 'unsupported image type'),
])
def test_bad_options(session, tmp_path, capsys, extra, needle):
    out, _ = session
    rc = main(['calibrate', str(out / 'cal.BIN'), '-o', str(tmp_path / 'c.yaml'), *extra])
    assert rc == 2
    _one_line_error(capsys, needle)


def test_missing_and_garbage_files(tmp_path, capsys):
    assert main(['calibrate', str(tmp_path / 'nope.BIN'), '-o', str(tmp_path / 'c.yaml')]) == 2
    _one_line_error(capsys, 'nope.BIN')
    garbage = tmp_path / 'junk_CalInertialAndMag.csv'
    garbage.write_text('Packet number,Gyroscope X (deg/s)\n1,abc\n')
    assert main(['calibrate', str(garbage), '-o', str(tmp_path / 'c.yaml')]) == 2
    _one_line_error(capsys)


def test_no_mag_fits_gyro_and_accelerometer_only(tmp_path, capsys):
    log, truth = sim.calibration_session(np.random.default_rng(9), rate=128.0, tumble=2.0)
    log.mag[:] = np.nan                       # e.g. a bag recorded without imu/mag
    writers.write_bin(tmp_path / 'nomag.BIN', log)
    args = ['calibrate', str(tmp_path / 'nomag.BIN'), '-o', str(tmp_path / 'c.yaml')]
    assert main(args) == 2
    _one_line_error(capsys, 'magnetometer readings', '--no-mag')
    assert main(args + ['--no-mag']) == 0
    assert 'magnetometer: not fitted' in capsys.readouterr().out
    cal = load_calibration(str(tmp_path / 'c.yaml'))
    assert not cal.mag_calibrated and cal.gyro_calibrated and cal.accel_calibrated
    assert np.array_equal(cal.mag_soft_iron, np.eye(3))
    assert np.abs(cal.gyro_bias - truth.gyro_bias).max() < 0.002


def test_no_mag_with_nothing_to_fit_is_an_error(tmp_path, capsys):
    n = 2000
    rot = Rotation.from_euler('z', np.linspace(0, 20 * np.pi, n)[:, None]).as_matrix()
    rng = np.random.default_rng(1)
    gyro, accel = sim.inertial_readings(rot, sim.body_rates(rot, 256.0), rng)
    writers.write_bin(tmp_path / 'spin.BIN', ImuLog(np.arange(n) / 256.0, gyro, accel,
                                                    np.full((n, 3), np.nan), 256.0))
    assert main(['calibrate', str(tmp_path / 'spin.BIN'), '-o', str(tmp_path / 'c.yaml'), '--no-mag']) == 2
    _one_line_error(capsys, 'nothing to calibrate', 'stationary')
