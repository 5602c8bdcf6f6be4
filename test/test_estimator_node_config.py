"""The estimator node's own parameters: specs, ranges, and config/estimator.yaml mirroring them."""
import os

import pytest

from imu_position.fusion.config import ESTIMATOR_PARAMETERS, cross_check
from imu_position.estimator.config import NODE_PARAMETERS
from imu_position.parameters import ParameterError, defaults, load_ros_parameters_yaml, validate

CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                      'config', 'estimator.yaml')
ALL = tuple(ESTIMATOR_PARAMETERS) + tuple(NODE_PARAMETERS)


def test_node_names_do_not_clash_with_core_names():
    core = {s.name for s in ESTIMATOR_PARAMETERS}
    assert not core & {s.name for s in NODE_PARAMETERS}


def test_every_node_parameter_is_described_and_defaults_validate():
    for spec in NODE_PARAMETERS:
        assert len(spec.description) > 20, spec.name
        if spec.kind in (int, float):
            assert spec.min is not None and spec.max is not None, spec.name
    assert validate(ALL, {}, cross_check=cross_check) == defaults(ALL)


def test_yaml_mirrors_every_node_default():
    values = load_ros_parameters_yaml(CONFIG, 'estimator')
    for spec in NODE_PARAMETERS:
        assert spec.name in values, f'{spec.name} missing from config/estimator.yaml'
        assert values[spec.name] == spec.default, spec.name
    # And the whole file is a valid parameter set for the node.
    validate(ALL, values, cross_check=cross_check)


@pytest.mark.parametrize('changes, needle', [
    ({'world_frame_id': ''}, 'empty'),
    ({'world_frame_id': '/odom'}, 'start with'),
    ({'child_frame_id': 'imu link'}, 'whitespace'),
    ({'path_max_length': 0}, 'below the minimum'),
    ({'constant_dt': -0.01}, 'below the minimum'),
    ({'executor': 'multi'}, 'not one of'),
])
def test_bad_node_values_are_rejected_with_a_reason(changes, needle):
    with pytest.raises(ParameterError, match=needle):
        validate(ALL, changes)
