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


def test_arrays_of_any_sequence_type():
    import array
    import numpy as np
    spec = ParameterSpec('offset', [0.0, 0.0, 0.0], 'an offset')
    for value in (array.array('d', [1.0, 2.0, 3.0]), (1.0, 2.0, 3.0), np.array([1.0, 2.0, 3.0]),
                  array.array('q', [1, 2, 3]), [1, 2, 3]):
        out = spec.coerce(value)
        assert out == [1.0, 2.0, 3.0] and type(out) is list
        assert all(type(v) is float for v in out)
    for bad in ('1,2,3', {'a': 1}, 3.0, b'abc'):
        with pytest.raises(ParameterError, match='expected a list'):
            spec.coerce(bad)


def test_as_declared_type_converts_only_what_means_the_same():
    import array
    from imu_position.parameters import as_declared_type
    double = ParameterSpec('alpha', 0.98, 'weight')
    vector = ParameterSpec('offset', [0.0, 0.0, 0.0], 'an offset')
    integer = ParameterSpec('order', 2, 'order')
    assert as_declared_type(double, 1) == 1.0 and type(as_declared_type(double, 1)) is float
    assert as_declared_type(double, 0.5) is None        # already a double
    assert as_declared_type(double, True) is None       # a bool is not a number here
    assert as_declared_type(double, 'x') is None        # coerce() explains the refusal
    assert as_declared_type(integer, 1) is None
    assert as_declared_type(vector, [0, 1, 2]) == [0.0, 1.0, 2.0]
    assert as_declared_type(vector, array.array('q', [0, 1, 2])) == [0.0, 1.0, 2.0]
    assert as_declared_type(vector, array.array('d', [0.0, 1.0, 2.0])) is None
    assert as_declared_type(vector, ['a', 1]) is None
