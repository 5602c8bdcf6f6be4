"""Calibration fits against synthetic truth: magnetometer ellipsoid, gyro bias, six-orientation
accelerometer, and the rejections of degenerate data."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.spatial.transform import Rotation

from imu_position.calibration import CalibrationError, apply_to_log, fit_calibration
from imu_position.calibration import synthetic as sim
from imu_position.calibration.accelerometer import calibrate_accelerometer, fit_six_orientations
from imu_position.calibration.gyroscope import estimate_gyro_bias, gyro_bias_from_window
from imu_position.calibration.magnetometer import (direction_coverage, fibonacci_directions,
                                                   fit_ellipsoid, sphere_baseline)
from imu_position.calibration.stationary import find_stationary_windows
from imu_position.units import DEG_TO_RAD, STANDARD_GRAVITY

F = sim.FIELD_MAGNITUDE


def rel_frobenius(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


@pytest.mark.parametrize('seed', range(6))
def test_ellipsoid_fit_recovers_known_hard_and_soft_iron(seed):
    rng = np.random.default_rng(seed)
    truth = sim.random_distortion(rng)
    _, rotations = sim.tumbling_rotations(rng, duration=40.0, rate=100.0)
    fit = fit_ellipsoid(sim.mag_readings(rotations, truth, rng), field_magnitude=F)
    assert np.linalg.norm(fit.offset - truth.offset) < 0.005 * F
    assert rel_frobenius(fit.soft_iron, truth.true_soft_iron) < 0.005
    assert np.allclose(fit.soft_iron, fit.soft_iron.T)
    assert fit.radius == F
    # Noise 0.4 uT on 49 uT: the radial residual is about 0.8 %.
    assert 0.004 < fit.residual_rms < 0.012
    assert fit.coverage > 0.6 and fit.condition_number < 20


@settings(max_examples=25, deadline=None)
@given(offset=st.lists(st.floats(-80e-6, 80e-6), min_size=3, max_size=3),
       scales=st.lists(st.floats(0.7, 1.4), min_size=3, max_size=3),
       angles=st.lists(st.floats(-np.pi, np.pi), min_size=3, max_size=3),
       seed=st.integers(0, 2 ** 16))
def test_exact_readings_give_the_exact_calibration(offset, scales, angles, seed):
    """Any hard iron and any symmetric positive-definite soft iron (axis ratio up to 2), readings
    without noise: the fit is exact."""
    basis = Rotation.from_euler('xyz', angles).as_matrix()
    truth = sim.MagDistortion(np.array(offset), basis @ np.diag(scales) @ basis.T, F)
    rng = np.random.default_rng(seed)
    raw = sim.mag_readings(sim.uniform_rotations(rng, 300), truth, rng, noise=0.0, lsb=1e-15,
                           full_scale=1.0)
    fit = fit_ellipsoid(raw, field_magnitude=F)
    assert np.linalg.norm(fit.offset - truth.offset) < 1e-6 * F
    assert rel_frobenius(fit.soft_iron, truth.true_soft_iron) < 1e-6
    assert fit.residual_rms < 1e-8


@pytest.mark.parametrize('seed', range(3))
def test_without_field_magnitude_radius_is_mean_radius_and_shape_is_right(seed):
    rng = np.random.default_rng(100 + seed)
    truth = sim.random_distortion(rng)
    m = sim.mag_readings(sim.uniform_rotations(rng, 3000), truth, rng)
    fit = fit_ellipsoid(m)
    semi_axes = F / np.linalg.eigvalsh(truth.true_soft_iron)   # of the raw ellipsoid
    assert fit.radius == pytest.approx(np.exp(np.mean(np.log(semi_axes))), rel=2e-3)
    lengths = np.linalg.norm(fit.correct(m[np.isfinite(m).all(axis=1)]), axis=1)
    assert np.mean(lengths) == pytest.approx(fit.radius, rel=2e-3)
    # Up to the unknown scale the matrix is the true one.
    assert rel_frobenius(fit.soft_iron * F / fit.radius, truth.true_soft_iron) < 0.005


def test_sphere_baseline_is_worse_with_soft_iron_and_fine_without():
    rng = np.random.default_rng(7)
    truth = sim.random_distortion(rng)
    rot = sim.uniform_rotations(rng, 3000)
    base = sphere_baseline(sim.mag_readings(rot, truth, rng), F)
    assert rel_frobenius(base.soft_iron, truth.true_soft_iron) > 0.03
    hard_only = sim.MagDistortion(truth.offset, np.eye(3), F)
    base = sphere_baseline(sim.mag_readings(rot, hard_only, rng), F)
    assert np.linalg.norm(base.offset - truth.offset) < 0.002 * F


def test_nan_rows_are_ignored():
    rng = np.random.default_rng(3)
    truth = sim.random_distortion(rng)
    m = sim.mag_readings(sim.uniform_rotations(rng, 2000), truth, rng)
    m[::3] = np.nan
    fit = fit_ellipsoid(m, field_magnitude=F)
    assert fit.points == np.isfinite(m).all(axis=1).sum()
    assert np.linalg.norm(fit.offset - truth.offset) < 0.005 * F


def test_coverage_measures_share_of_directions():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(20000, 3))
    assert direction_coverage(v) == 1.0
    # Cells straddling the equator count too: a hemisphere covers a bit over half.
    assert 0.5 <= direction_coverage(v[v[:, 2] > 0]) <= 0.65
    assert direction_coverage(np.array([[0.0, 0.0, 1.0]] * 50)) == pytest.approx(0.01)
    cells = fibonacci_directions()
    assert np.allclose(np.linalg.norm(cells, axis=1), 1.0)


def _level_yaw_turns(rng, truth, count=2000):
    yaw = rng.uniform(0, 2 * np.pi, count)
    return sim.mag_readings(Rotation.from_euler('z', yaw[:, None]).as_matrix(), truth, rng)


def _cone(rng, truth, half_angle_deg, count=3000):
    tilt = Rotation.from_rotvec(rng.normal(0, half_angle_deg / 2 * DEG_TO_RAD, (count, 3)))
    return sim.mag_readings(tilt.as_matrix(), truth, rng)


@pytest.mark.parametrize('make, needle', [
    (lambda rng, t: sim.mag_readings(sim.uniform_rotations(rng, 20), t, rng), 'too few'),
    (lambda rng, t: _level_yaw_turns(rng, t), 'plane'),
    (lambda rng, t: np.tile(t.offset + [1e-5, 2e-5, 3e-5], (200, 1)), 'line or a point'),
    (lambda rng, t: _cone(rng, t, 20.0), 'poor coverage'),
    (lambda rng, t: np.full((300, 3), np.nan), 'too few'),
])
def test_degenerate_inputs_are_rejected_with_a_reason(make, needle):
    rng = np.random.default_rng(11)
    truth = sim.random_distortion(rng)
    with pytest.raises(CalibrationError, match=needle):
        fit_ellipsoid(make(rng, truth), field_magnitude=F)


def test_conditioning_decides_not_coverage_alone():
    rng = np.random.default_rng(12)
    truth = sim.random_distortion(rng)
    # Three full turns about x, y and z: only ~43 % of directions, but well determined.
    turn = np.linspace(0, 2 * np.pi, 400)[:, None]
    circles = np.concatenate([Rotation.from_euler(axis, turn).as_matrix() for axis in 'xyz'])
    fit = fit_ellipsoid(sim.mag_readings(circles, truth, rng), field_magnitude=F)
    assert fit.coverage < 0.5 and fit.condition_number < 20
    assert np.linalg.norm(fit.offset - truth.offset) < 0.005 * F
    # Tilts up to 60 deg only: half the directions, but the fit is poorly determined (offset
    # errors of 2-4 % when forced through), refused by the condition number.
    with pytest.raises(CalibrationError, match='determine the ellipsoid poorly'):
        fit_ellipsoid(sim.mag_readings(sim.limited_tilt_rotations(rng, 1000, 60.0), truth, rng),
                      field_magnitude=F)


def test_readings_off_any_ellipsoid_are_rejected():
    rng = np.random.default_rng(5)
    v = rng.normal(size=(3000, 3))
    # Directions everywhere, lengths all over the place: nothing like an ellipsoid.
    points = v / np.linalg.norm(v, axis=1)[:, None] * rng.uniform(20e-6, 60e-6, (3000, 1))
    with pytest.raises(CalibrationError, match='ellipsoid'):
        fit_ellipsoid(points)


def test_bad_shapes_and_field_magnitude_are_rejected():
    with pytest.raises(CalibrationError, match='shape'):
        fit_ellipsoid(np.zeros((100, 2)))
    rng = np.random.default_rng(1)
    m = sim.mag_readings(sim.uniform_rotations(rng, 500), sim.random_distortion(rng), rng)
    with pytest.raises(CalibrationError, match='positive'):
        fit_ellipsoid(m, field_magnitude=-1.0)


# ---------------------------------------------------------------- gyroscope

def _still(rng, n, bias, up=(0.0, 0.0, 1.0)):
    rot = np.repeat(Rotation.align_vectors([[0, 0, 1]], [up])[0].as_matrix()[None], n, axis=0)
    return sim.inertial_readings(rot, np.zeros((n, 3)), rng, gyro_bias=np.asarray(bias))


@pytest.mark.parametrize('seed', range(3))
def test_gyro_bias_from_stationary_window(seed):
    rng = np.random.default_rng(seed)
    bias = rng.uniform(-0.03, 0.03, 3)
    gyro, accel = _still(rng, 1024, bias)
    result = gyro_bias_from_window(gyro, accel)
    assert np.abs(result.bias - bias).max() < 0.0003     # 0.017 deg/s
    assert result.noise_rms == pytest.approx(sim.GYRO_NOISE, rel=0.2)


def test_gyro_window_that_moved_is_rejected():
    rng = np.random.default_rng(1)
    gyro, accel = _still(rng, 512, [0.01, 0, 0])
    wobble = gyro.copy()
    wobble[:, 0] += 0.2 * np.sin(np.linspace(0, 6 * np.pi, 512))
    with pytest.raises(CalibrationError, match='not stationary'):
        gyro_bias_from_window(wobble, accel)
    shaken = accel + rng.normal(0, 1.0, accel.shape)
    with pytest.raises(CalibrationError, match='accelerometer varies'):
        gyro_bias_from_window(gyro, shaken)
    turning = gyro + [0.0, 0.0, 0.5]     # a steady 29 deg/s turn is no bias
    with pytest.raises(CalibrationError, match='too large for a bias'):
        gyro_bias_from_window(turning, accel)
    with pytest.raises(CalibrationError, match='too few'):
        gyro_bias_from_window(gyro[:5])


def test_gyro_bias_found_automatically_in_a_session():
    rng = np.random.default_rng(4)
    log, truth = sim.calibration_session(rng, tumble=10.0, six_faces=False, rest=4.0)
    result = estimate_gyro_bias(log.gyro, log.accel, log.sample_rate)
    assert np.abs(result.bias - truth.gyro_bias).max() < 0.0005
    start, stop = result.window
    assert stop <= 4.0 * log.sample_rate   # the only rest is at the start
    moving = np.tile(np.sin(np.arange(3000)[:, None] / 30.0), (1, 3))
    with pytest.raises(CalibrationError, match='no stationary period'):
        estimate_gyro_bias(moving, moving * 9.8, 256.0)


def test_stationary_windows_split_at_motion_and_ignore_nan():
    rng = np.random.default_rng(2)
    g1, a1 = _still(rng, 600, [0, 0, 0])
    g2, a2 = _still(rng, 1200, [0, 0, 0], up=(1.0, 0.0, 0.0))
    gyro = np.vstack([g1, np.full((100, 3), 1.0), g2])
    accel = np.vstack([a1, np.full((100, 3), 5.0), a2])
    windows = find_stationary_windows(gyro, accel, 256.0)
    assert len(windows) == 2
    assert windows[0][1] <= 600 and windows[1][0] >= 700
    gyro[1300] = np.nan
    split = find_stationary_windows(gyro, accel, 256.0)
    assert len(split) == 3
    assert all(not (s <= 1300 < e) for s, e in split)


# ---------------------------------------------------------------- accelerometer

@pytest.mark.parametrize('seed', range(3))
def test_six_orientation_accelerometer_calibration(seed):
    rng = np.random.default_rng(seed)
    k = np.eye(3) + rng.uniform(-0.02, 0.02, (3, 3))
    bias = rng.uniform(-0.2, 0.2, 3)
    log, truth = sim.calibration_session(rng, tumble=5.0, accel_distortion=k, accel_bias=bias)
    acc = calibrate_accelerometer(log.gyro, log.accel, log.sample_rate)
    assert sorted(acc.windows) == sorted(['+x', '-x', '+y', '-y', '+z', '-z'])
    assert np.abs(acc.matrix - np.linalg.inv(k)).max() < 2e-3
    assert np.abs(acc.bias - bias).max() < 0.01
    assert acc.residual_rms < 0.01
    # Corrected rest readings have magnitude g.
    start, stop = acc.windows['-y'][0]
    corrected = acc.correct(log.accel[start:stop]).mean(axis=0)
    assert np.linalg.norm(corrected) == pytest.approx(STANDARD_GRAVITY, abs=0.01)
    assert corrected[1] == pytest.approx(-STANDARD_GRAVITY, abs=0.02)


def test_accelerometer_needs_all_six_orientations():
    g = STANDARD_GRAVITY
    means = {'+x': [g, 0, 0], '-x': [-g, 0, 0], '+y': [0, g, 0], '+z': [0, 0, g]}
    with pytest.raises(CalibrationError, match=r'missing -y up, -z up'):
        fit_six_orientations({k: np.array(v, float) for k, v in means.items()})
    rng = np.random.default_rng(0)
    log, _ = sim.calibration_session(rng, tumble=5.0, six_faces=False)
    with pytest.raises(CalibrationError, match='six orientations'):
        calibrate_accelerometer(log.gyro, log.accel, log.sample_rate)


# ---------------------------------------------------------------- whole recording

def test_fit_calibration_on_a_session_and_apply_to_log():
    rng = np.random.default_rng(21)
    log, truth = sim.calibration_session(rng)
    result = fit_calibration(log.mag, log.gyro, log.accel, log.sample_rate, field_magnitude=F)
    cal = result.calibration
    assert result.notes == []
    assert cal.mag_calibrated and cal.gyro_calibrated and cal.accel_calibrated and cal.date
    assert np.linalg.norm(cal.mag_offset - truth.mag.offset) < 0.01 * F
    assert np.abs(cal.gyro_bias - truth.gyro_bias).max() < 0.001
    corrected = apply_to_log(cal, log)
    has_mag = np.isfinite(log.mag).all(axis=1)
    assert np.array_equal(np.isfinite(corrected.mag).all(axis=1), has_mag)
    lengths = np.linalg.norm(corrected.mag[has_mag], axis=1) / F - 1
    # Noise 0.4 uT = 0.8 % of F per axis: the lengths scatter by that much, and no more.
    assert np.sqrt(np.mean(lengths ** 2)) < 0.012 and np.abs(lengths).max() < 0.05
    first_rest = slice(0, int(2.5 * log.sample_rate))
    assert np.abs(corrected.gyro[first_rest].mean(axis=0)).max() < 0.001
    assert np.linalg.norm(corrected.accel[first_rest].mean(axis=0)) == pytest.approx(STANDARD_GRAVITY,
                                                                                      abs=0.02)


def test_fit_calibration_keeps_previous_parts_it_cannot_fit():
    rng = np.random.default_rng(22)
    log, _ = sim.calibration_session(rng, tumble=30.0, six_faces=False)
    previous = fit_calibration(log.mag).calibration
    previous.accel_bias = np.array([0.1, 0.2, 0.3])
    result = fit_calibration(log.mag, log.gyro, log.accel, log.sample_rate, previous=previous)
    assert result.calibration.gyro_calibrated
    assert not result.calibration.accel_calibrated
    assert np.array_equal(result.calibration.accel_bias, [0.1, 0.2, 0.3])
    assert any('accelerometer' in n and 'six orientations' in n for n in result.notes)
