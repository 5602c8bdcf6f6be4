"""The core's parameter specs: config/estimator.yaml mirrors them; validation and cross-checks."""
import os

import pytest

from imu_position.fusion.config import ESTIMATOR_PARAMETERS, cross_check
from imu_position.fusion.pipeline import PositionPipeline
from imu_position.parameters import ParameterError, load_ros_parameters_yaml, validate

HERE = os.path.dirname(os.path.abspath(__file__))
YAML = os.path.join(HERE, '..', 'config', 'estimator.yaml')


def test_yaml_mirrors_every_core_default():
    values = load_ros_parameters_yaml(YAML, 'estimator')
    for spec in ESTIMATOR_PARAMETERS:
        assert spec.name in values, f'{spec.name} missing from config/estimator.yaml'
        assert values[spec.name] == spec.default, spec.name
        assert type(values[spec.name]) is type(spec.default), spec.name


def test_every_spec_has_description_and_default_passes():
    for spec in ESTIMATOR_PARAMETERS:
        assert len(spec.description) > 10, spec.name
        spec.coerce(spec.default)
    assert cross_check(validate(ESTIMATOR_PARAMETERS, {})) is None


def test_paper_values_are_the_defaults():
    v = validate(ESTIMATOR_PARAMETERS, {})
    assert v['alpha'] == 0.98 and v['deadband'] == 0.1 and v['lowpass_hz'] == 1.0
    assert v['g'] == 9.80665 and v['world_frame'] == 'enu'


@pytest.mark.parametrize('changes, needle', [
    ({'alpha': 1.5}, 'alpha'),
    ({'deadband': -0.1}, 'deadband'),
    ({'filter_type': 'kalman'}, 'filter_type'),
    ({'zupt': False}, 'drift_correction needs zupt'),
    ({'zupt': False, 'drift_correction': False, 'motion_model': 'cruise'}, 'cruise needs zupt'),
    ({'stationary_timeout': 0.05, 'stationary_min_duration': 0.2}, 'stationary_timeout'),
])
def test_bad_sets_are_rejected_with_reason(changes, needle):
    with pytest.raises(ParameterError, match=needle):
        validate(ESTIMATOR_PARAMETERS, changes, cross_check=cross_check)


def test_set_parameters_is_all_or_nothing():
    pipe = PositionPipeline({'filter_type': 'complementary'})
    with pytest.raises(ParameterError):
        pipe.set_parameters({'alpha': 0.5, 'lowpass_order': 99})
    assert pipe.params['alpha'] == 0.98
    pipe.set_parameters({'alpha': 0.5, 'lowpass_order': 3, 'filter_type': 'mahony'})
    assert pipe.params['alpha'] == 0.5 and pipe.filter.name == 'mahony'
    assert pipe.lowpass.order == 3


def test_filter_type_vqf_is_chosen_at_start():
    """The attitude engine cannot be swapped in or out of a running pipeline (its state would
    start from nothing); the other filters can."""
    pipe = PositionPipeline()
    assert pipe.params['filter_type'] == 'vqf'
    with pytest.raises(ParameterError, match='chosen when the pipeline starts'):
        pipe.set_parameters({'filter_type': 'mahony'})
    other = PositionPipeline({'filter_type': 'mahony'})
    with pytest.raises(ParameterError, match='chosen when the pipeline starts'):
        other.set_parameters({'filter_type': 'vqf'})
    pipe.set_parameters({'vqf_tau_acc': 5.0, 'bias_rest_time': 2.0})
    assert pipe.params['vqf_tau_acc'] == 5.0
