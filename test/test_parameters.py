"""ParameterSpec validation: types, ranges, choices, all-or-nothing sets, YAML loading."""
import pytest

from imu_position.parameters import (ParameterError, ParameterSpec, load_ros_parameters_yaml,
                                     validate)

SPECS = (
    ParameterSpec('alpha', 0.98, 'filter weight', min=0.0, max=1.0),
    ParameterSpec('order', 2, 'filter order', min=1, max=8),
    ParameterSpec('frame', 'enu', 'world frame', choices=('enu', 'ned')),
    ParameterSpec('tf', False, 'publish TF'),
)


def test_defaults_and_int_for_double():
    v = validate(SPECS, {'alpha': 1})
    assert v == {'alpha': 1.0, 'order': 2, 'frame': 'enu', 'tf': False}
    assert isinstance(v['alpha'], float)


@pytest.mark.parametrize('changes, needle', [
    ({'alpha': 1.5}, 'above the maximum'),
    ({'alpha': -0.1}, 'below the minimum'),
    ({'alpha': float('nan')}, 'finite'),
    ({'order': 2.5}, 'integer'),
    ({'frame': 'nwu'}, 'not one of'),
    ({'tf': 1}, 'true/false'),
    ({'nope': 1}, 'unknown parameter'),
])
def test_rejections_name_the_parameter(changes, needle):
    with pytest.raises(ParameterError, match=needle):
        validate(SPECS, changes)


def test_all_or_nothing():
    base = validate(SPECS, {})
    with pytest.raises(ParameterError):
        validate(SPECS, {'alpha': 0.5, 'order': 99}, base=base)
    assert base['alpha'] == 0.98


def test_yaml_sections(tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text('/**:\n  ros__parameters:\n    alpha: 0.5\n    order: 3\n'
                 'estimator:\n  ros__parameters:\n    alpha: 0.7\n')
    assert load_ros_parameters_yaml(str(f), 'estimator') == {'alpha': 0.7, 'order': 3}
    assert load_ros_parameters_yaml(str(f), 'driver') == {'alpha': 0.5, 'order': 3}
    bad = tmp_path / 'bad.yaml'
    bad.write_text('estimator: [1, 2]\n')
    with pytest.raises(ParameterError, match='ros__parameters'):
        load_ros_parameters_yaml(str(bad), 'estimator')
