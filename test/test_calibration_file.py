"""The calibration file: save/load round trip, a valid ros__parameters file, malformed files name
the bad key; config/calibrator.yaml mirrors the calibrator's parameter specs."""
import os

import numpy as np
import pytest
import yaml

from imu_position.calibration import Calibration, CalibrationError, load_calibration, save_calibration
from imu_position.calibration.calibration_file import calibration_to_parameters
from imu_position.calibration.config import CALIBRATOR_PARAMETERS
from imu_position.parameters import defaults, load_ros_parameters_yaml, validate

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _calibration(rng):
    a = np.eye(3) + rng.uniform(-0.1, 0.1, (3, 3))
    return Calibration(mag_offset=rng.uniform(-3e-5, 3e-5, 3), mag_soft_iron=(a + a.T) / 2,
                       gyro_bias=rng.uniform(-0.02, 0.02, 3), accel_bias=rng.uniform(-0.1, 0.1, 3),
                       accel_matrix=np.eye(3) + rng.uniform(-0.01, 0.01, (3, 3)),
                       date='2026-12-13T12:00:00Z', mag_calibrated=True, gyro_calibrated=True,
                       accel_calibrated=False, mag_field_magnitude=4.9e-5, mag_residual_rms=0.004,
                       mag_coverage=0.87, mag_condition_number=2.5, gyro_noise_rms=0.0017)


@pytest.mark.parametrize('seed', range(3))
def test_round_trip(tmp_path, seed):
    cal = _calibration(np.random.default_rng(seed))
    path = save_calibration(str(tmp_path / 'cal.yaml'), cal)
    back = load_calibration(path)
    for name in ('mag_offset', 'mag_soft_iron', 'gyro_bias', 'accel_bias', 'accel_matrix'):
        assert np.allclose(getattr(back, name), getattr(cal, name), rtol=1e-9, atol=1e-15), name
    assert back.date == cal.date
    assert (back.mag_calibrated, back.gyro_calibrated, back.accel_calibrated) == (True, True, False)
    assert back.mag_coverage == pytest.approx(0.87)
    assert back.mag_field_magnitude == pytest.approx(4.9e-5)


def test_file_is_a_valid_calibrator_parameters_file(tmp_path):
    cal = _calibration(np.random.default_rng(9))
    path = save_calibration(str(tmp_path / 'cal.yaml'), cal)
    values = load_ros_parameters_yaml(path, 'calibrator')
    checked = validate(CALIBRATOR_PARAMETERS, values)     # every key is a declared parameter
    assert checked['mag_offset'] == pytest.approx(list(cal.mag_offset))
    # Every number is a YAML float (ROS rejects an integer for a double parameter).
    for name, value in values.items():
        for v in (value if isinstance(value, list) else [value]):
            if not isinstance(v, (bool, str)):
                assert isinstance(v, float), name
    text = open(path).read()
    assert 'uT' in text and 'deg/s' in text            # readable by a person


GOOD = calibration_to_parameters(Calibration())


def _write(tmp_path, params, node='calibrator'):
    path = tmp_path / 'cal.yaml'
    path.write_text(yaml.safe_dump({node: {'ros__parameters': params}}))
    return str(path)


@pytest.mark.parametrize('change, needle', [
    ({'mag_soft_iron': [1.0, 0.0, 0.0, 0.0, 1.0]}, 'mag_soft_iron'),
    ({'mag_soft_iron': [1.0, 0, 0, 0, 1.0, 0, 0, 0, 0.0]}, "mag_soft_iron: .*determinant"),
    ({'accel_matrix': [-1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0]}, 'accel_matrix: .*reflection'),
    ({'mag_offset': 'zero'}, 'mag_offset: expected a list'),
    ({'mag_offset': [0.0, 0.0]}, 'mag_offset: expected 3'),
    ({'mag_offset': [20.0, 0.0, 0.0]}, 'mag_offset: .*wrong unit'),
    ({'gyro_bias': [0.0, 'x', 0.0]}, 'gyro_bias'),
    ({'mag_coverage': 1.5}, 'mag_coverage'),
    ({'mag_calibrated': 'yes'}, 'mag_calibrated'),
    ({'mag_ofset': [0.0, 0.0, 0.0]}, "unknown key 'mag_ofset'"),
])
def test_malformed_values_name_the_key(tmp_path, change, needle):
    with pytest.raises(CalibrationError, match=needle):
        load_calibration(_write(tmp_path, {**GOOD, **change}))


def test_missing_key_and_bad_structure(tmp_path):
    params = dict(GOOD)
    del params['gyro_bias']
    with pytest.raises(CalibrationError, match="missing key 'gyro_bias'"):
        load_calibration(_write(tmp_path, params))
    with pytest.raises(CalibrationError, match='no "calibrator: ros__parameters:" section'):
        load_calibration(_write(tmp_path, GOOD, node='estimator'))
    bad = tmp_path / 'bad.yaml'
    bad.write_text('calibrator:\n  ros__parameters: [1, 2\n')
    with pytest.raises(CalibrationError, match='not valid YAML'):
        load_calibration(str(bad))
    bad.write_text('calibrator: 3\n')
    with pytest.raises(CalibrationError, match='ros__parameters mapping'):
        load_calibration(str(bad))
    with pytest.raises(FileNotFoundError):
        load_calibration(str(tmp_path / 'nope.yaml'))


def test_wildcard_section_and_node_parameters_are_accepted(tmp_path):
    path = tmp_path / 'cal.yaml'
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': {**GOOD, 'field_magnitude': 5e-5}}}))
    assert load_calibration(str(path)).is_identity()


def test_config_yaml_mirrors_the_specs():
    values = load_ros_parameters_yaml(os.path.join(ROOT, 'config', 'calibrator.yaml'), 'calibrator')
    assert values == defaults(CALIBRATOR_PARAMETERS)
    validate(CALIBRATOR_PARAMETERS, values)
