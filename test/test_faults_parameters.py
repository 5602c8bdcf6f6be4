"""Parameter faults, for every parameter of every node: each invalid value is refused with
a reason naming the parameter, at start-up (one ParameterError, which the console scripts
print as one line) and at run time (a failed SetParametersResult), and a change of several
parameters with one bad value applies none of them."""
import pytest
from rclpy.parameter import Parameter

from imu_position.calibration.config import CALIBRATOR_PARAMETERS
from imu_position.driver.config import DRIVER_PARAMETERS
from imu_position.estimation.config import ESTIMATOR_PARAMETERS
from imu_position.estimator.config import NODE_PARAMETERS
from imu_position.nodes.calibrator import CalibratorNode
from imu_position.nodes.driver import DriverNode
from imu_position.nodes.estimator import EstimatorNode
from imu_position.parameters import ParameterError
from imu_position.testing.faults import invalid_values

# node class, its specs, start-up values that keep it self-contained, one valid run-time change
NODES = {
    'driver': (DriverNode, DRIVER_PARAMETERS, {'port': 'loop://', 'query_device': False},
               ('gyro_stddev', 0.01)),
    'calibrator': (CalibratorNode, CALIBRATOR_PARAMETERS, {'calibration_file': ''},
                   ('min_coverage', 0.5)),
    'estimator': (EstimatorNode, tuple(ESTIMATOR_PARAMETERS) + tuple(NODE_PARAMETERS), {},
                  ('alpha', 0.9)),
}


def _make(ctx, name, extra=()):
    cls, _, base, _ = NODES[name]
    overrides = [Parameter(k, value=v) for k, v in base.items()] + list(extra)
    return cls(context=ctx, parameter_overrides=overrides)


def _cases(name):
    _, specs, _, _ = NODES[name]
    return [(s, v) for s in specs for v in invalid_values(s)]


@pytest.mark.parametrize('name', NODES)
def test_every_invalid_start_up_value_is_one_parameter_error(rclpy_context, name):
    cases = _cases(name)
    assert len(cases) >= 2 * len(NODES[name][1])        # every parameter is exercised
    accepted = []
    for spec, bad in cases:
        try:
            node = _make(rclpy_context, name, [Parameter(spec.name, value=bad)])
        except ParameterError as exc:
            message = str(exc)
            assert spec.name in message and '\n' not in message, message
            continue
        accepted.append((spec.name, bad))
        node.destroy_node()
    assert accepted == []


@pytest.mark.parametrize('name', NODES)
def test_every_invalid_run_time_value_is_refused_and_nothing_is_half_applied(
        rclpy_context, name):
    _, specs, _, (good_name, good_value) = NODES[name]
    node = _make(rclpy_context, name)
    try:
        before = {s.name: node.get_parameter(s.name).value for s in specs}
        assert before[good_name] != good_value
        applied = []
        for spec, bad in _cases(name):
            if spec.name == good_name:
                continue
            result = node.set_parameters_atomically(
                [Parameter(good_name, value=good_value), Parameter(spec.name, value=bad)])
            if result.successful:
                applied.append((spec.name, bad))
                node.set_parameters([Parameter(good_name, value=before[good_name])])
                continue
            assert result.reason, (spec.name, bad)
            after = {s.name: node.get_parameter(s.name).value for s in specs}
            assert after == before, f'{spec.name}={bad!r} half-applied'
        assert applied == []
        # the valid change alone is accepted (so the refusals above were about the bad value)
        assert node.set_parameters_atomically([Parameter(good_name, value=good_value)]).successful
        assert node.get_parameter(good_name).value == good_value
    finally:
        node.destroy_node()


@pytest.mark.parametrize('name', NODES)
def test_read_only_parameters_refuse_run_time_changes(rclpy_context, name):
    _, specs, _, _ = NODES[name]
    read_only = [s for s in specs if s.read_only]
    node = _make(rclpy_context, name)
    try:
        for spec in read_only:
            before = node.get_parameter(spec.name).value
            result = node.set_parameters([Parameter(spec.name, value=spec.default)])[0]
            assert not result.successful and result.reason, spec.name
            assert node.get_parameter(spec.name).value == before
    finally:
        node.destroy_node()


def test_inconsistent_sets_are_refused_as_a_whole(rclpy_context):
    driver = _make(rclpy_context, 'driver')
    estimator = _make(rclpy_context, 'estimator')
    try:
        # each value is in range; together they contradict the cross checks
        result = driver.set_parameters_atomically(
            [Parameter('reconnect_backoff_min', value=20.0), Parameter('gyro_stddev', value=0.01)])
        assert not result.successful and 'reconnect_backoff' in result.reason
        assert driver.get_parameter('reconnect_backoff_min').value == 0.5
        assert driver.get_parameter('gyro_stddev').value == 0.0035
        result = estimator.set_parameters_atomically(
            [Parameter('zupt', value=False), Parameter('alpha', value=0.9)])
        assert not result.successful and 'zupt' in result.reason
        assert estimator.get_parameter('zupt').value is True
        assert estimator.get_parameter('alpha').value != 0.9
    finally:
        driver.destroy_node()
        estimator.destroy_node()


@pytest.mark.parametrize('script, argument', [
    ('estimator', 'alpha:=5.0'), ('driver', 'queue_depth:=0'),
    ('calibrator', 'min_points:=abc')])
def test_console_script_prints_one_line_for_a_bad_start_up_value(script, argument, tmp_path):
    import os
    import subprocess
    import sys
    exe = os.path.join(os.path.dirname(sys.executable), script)
    proc = subprocess.run([exe, '--ros-args', '-p', argument, '-p', 'calibration_file:=""'
                           if script == 'calibrator' else 'use_sim_time:=false'],
                          capture_output=True, text=True, timeout=60, cwd=tmp_path)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and lines[0].startswith(f'{script}: error: '), proc.stderr
    assert argument.split(':=')[0] in lines[0]
