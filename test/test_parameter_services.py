"""Run-time parameters through the ROS 2 parameter services, as `ros2 param set/describe/get`
calls them (rcl_interfaces SetParameters, DescribeParameters, GetParameters from another
node): an integer for a double is stored as a double, arrays arrive from rclpy as
array.array and are accepted, integers in a double array are converted, and a value of the
wrong kind is refused with a reason. Also the start-up side: `-p alpha:=1` is a double."""
import array
import subprocess
import sys

import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter

from ros_helpers import Spinner, wait_for

from imu_position.nodes.calibrator import CalibratorNode
from imu_position.nodes.driver import DriverNode
from imu_position.nodes.estimator import EstimatorNode


def _value(kind, value):
    """A ParameterValue as ros2cli builds it from the command line's YAML."""
    v = ParameterValue(type=kind)
    field = {ParameterType.PARAMETER_INTEGER: 'integer_value',
             ParameterType.PARAMETER_DOUBLE: 'double_value',
             ParameterType.PARAMETER_STRING: 'string_value',
             ParameterType.PARAMETER_BOOL: 'bool_value',
             ParameterType.PARAMETER_DOUBLE_ARRAY: 'double_array_value',
             ParameterType.PARAMETER_INTEGER_ARRAY: 'integer_array_value'}[kind]
    setattr(v, field, value)
    return v


class ParamClient:
    """The three services ros2cli's param verbs use, called from a node of its own."""

    def __init__(self, node: Node, target: str):
        self.node = node
        self.set = node.create_client(SetParameters, f'{target}/set_parameters')
        self.describe = node.create_client(DescribeParameters, f'{target}/describe_parameters')
        self.get = node.create_client(GetParameters, f'{target}/get_parameters')
        for client in (self.set, self.describe, self.get):
            assert client.wait_for_service(timeout_sec=10.0), client.srv_name

    def _call(self, client, request):
        future = client.call_async(request)
        assert wait_for(future.done, timeout=10.0)
        return future.result()

    def set_one(self, name, kind, value):
        request = SetParameters.Request(parameters=[ParameterMsg(name=name,
                                                                 value=_value(kind, value))])
        return self._call(self.set, request).results[0]

    def describe_one(self, name):
        return self._call(self.describe, DescribeParameters.Request(names=[name])).descriptors[0]

    def get_one(self, name):
        return self._call(self.get, GetParameters.Request(names=[name])).values[0]


@pytest.fixture
def client_node(rclpy_context):
    node = Node('param_client', context=rclpy_context)
    yield node
    node.destroy_node()


def test_integer_for_a_double_is_stored_as_a_double(rclpy_context, client_node):
    estimator = EstimatorNode(context=rclpy_context)
    try:
        with Spinner(rclpy_context, estimator, client_node):
            client = ParamClient(client_node, '/estimator')
            assert client.describe_one('alpha').type == ParameterType.PARAMETER_DOUBLE
            result = client.set_one('alpha', ParameterType.PARAMETER_INTEGER, 1)
            assert result.successful, result.reason
            value = client.get_one('alpha')
            assert value.type == ParameterType.PARAMETER_DOUBLE and value.double_value == 1.0
            assert client.describe_one('alpha').type == ParameterType.PARAMETER_DOUBLE
            assert estimator.get_parameter('alpha').type_ == Parameter.Type.DOUBLE
            assert type(estimator._values['alpha']) is float
            # an integer out of the double's range is still refused, with the range
            result = client.set_one('alpha', ParameterType.PARAMETER_INTEGER, 5)
            assert not result.successful and result.reason
            assert client.get_one('alpha').double_value == 1.0
            # a string for a double: refused with a reason, nothing changes
            result = client.set_one('alpha', ParameterType.PARAMETER_STRING, 'high')
            assert not result.successful and result.reason == "alpha: expected a number, got 'high'"
            assert client.get_one('alpha').type == ParameterType.PARAMETER_DOUBLE
    finally:
        estimator.destroy_node()


def test_calibration_arrays_can_be_set_at_run_time(rclpy_context, client_node):
    calibrator = CalibratorNode(context=rclpy_context,
                                parameter_overrides=[Parameter('calibration_file', value='')])
    try:
        with Spinner(rclpy_context, calibrator, client_node):
            client = ParamClient(client_node, '/calibrator')
            # `ros2 param set /calibrator mag_offset "[1e-6,2e-6,3e-6]"`
            result = client.set_one('mag_offset', ParameterType.PARAMETER_DOUBLE_ARRAY,
                                    [1e-6, 2e-6, 3e-6])
            assert result.successful, result.reason
            assert list(calibrator.calibration.mag_offset) == [1e-6, 2e-6, 3e-6]
            stored = client.get_one('mag_offset')
            assert stored.type == ParameterType.PARAMETER_DOUBLE_ARRAY
            assert list(stored.double_array_value) == [1e-6, 2e-6, 3e-6]
            soft_iron = [1.01, 0.0, 0.0, 0.0, 0.99, 0.0, 0.0, 0.0, 1.0]
            assert client.set_one('mag_soft_iron', ParameterType.PARAMETER_DOUBLE_ARRAY,
                                  soft_iron).successful
            assert client.set_one('gyro_bias', ParameterType.PARAMETER_DOUBLE_ARRAY,
                                  [0.001, -0.002, 0.003]).successful
            assert client.set_one('accel_matrix', ParameterType.PARAMETER_DOUBLE_ARRAY,
                                  [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.02]).successful
            # `ros2 param set /calibrator accel_bias "[0, 0, 1]"`: integers, converted
            result = client.set_one('accel_bias', ParameterType.PARAMETER_INTEGER_ARRAY,
                                    [0, 0, 1])
            assert result.successful, result.reason
            stored = client.get_one('accel_bias')
            assert stored.type == ParameterType.PARAMETER_DOUBLE_ARRAY
            assert list(stored.double_array_value) == [0.0, 0.0, 1.0]
            cal = calibrator.calibration
            assert list(cal.mag_soft_iron.ravel()) == soft_iron
            assert list(cal.gyro_bias) == [0.001, -0.002, 0.003]
            assert list(cal.accel_bias) == [0.0, 0.0, 1.0]
            assert cal.accel_matrix[2, 2] == 1.02
            assert client.describe_one('accel_bias').type == \
                ParameterType.PARAMETER_DOUBLE_ARRAY
            # still validated: a wrong length is refused with the reason, nothing changes
            result = client.set_one('mag_offset', ParameterType.PARAMETER_DOUBLE_ARRAY,
                                    [1e-6, 2e-6])
            assert not result.successful and 'mag_offset' in result.reason
            assert list(calibrator.calibration.mag_offset) == [1e-6, 2e-6, 3e-6]
    finally:
        calibrator.destroy_node()


def test_driver_double_and_array_parameters(rclpy_context, client_node):
    driver = DriverNode(context=rclpy_context, parameter_overrides=[
        Parameter('port', value='loop://'), Parameter('query_device', value=False)])
    try:
        with Spinner(rclpy_context, driver, client_node):
            client = ParamClient(client_node, '/driver')
            result = client.set_one('gyro_stddev', ParameterType.PARAMETER_INTEGER, 0)
            assert result.successful, result.reason
            assert client.get_one('gyro_stddev').type == ParameterType.PARAMETER_DOUBLE
            # the driver's arrays (sensitivities, biases) are start-up only: refused as such
            result = client.set_one('gyro_sensitivity', ParameterType.PARAMETER_INTEGER_ARRAY,
                                    [16, 16, 16])
            assert not result.successful and 'read-only' in result.reason
    finally:
        driver.destroy_node()


def test_array_array_values_set_in_process(rclpy_context):
    """set_parameters() with the array.array rclpy itself builds from a message."""
    calibrator = CalibratorNode(context=rclpy_context,
                                parameter_overrides=[Parameter('calibration_file', value='')])
    try:
        result = calibrator.set_parameters([Parameter(
            'gyro_bias', Parameter.Type.DOUBLE_ARRAY, array.array('d', [0.01, 0.02, 0.03]))])[0]
        assert result.successful, result.reason
        assert list(calibrator.calibration.gyro_bias) == [0.01, 0.02, 0.03]
    finally:
        calibrator.destroy_node()


def test_integer_start_up_values_for_doubles_are_doubles(rclpy_context):
    estimator = EstimatorNode(context=rclpy_context, parameter_overrides=[
        Parameter('alpha', value=1), Parameter('path_publish_period', value=2)])
    calibrator = CalibratorNode(context=rclpy_context, parameter_overrides=[
        Parameter('calibration_file', value=''), Parameter('mag_offset', value=[0, 0, 0])])
    try:
        assert estimator.get_parameter('alpha').type_ == Parameter.Type.DOUBLE
        assert estimator.get_parameter('alpha').value == 1.0
        assert estimator.describe_parameter('path_publish_period').type == \
            ParameterType.PARAMETER_DOUBLE
        assert calibrator.get_parameter('mag_offset').type_ == Parameter.Type.DOUBLE_ARRAY
    finally:
        estimator.destroy_node()
        calibrator.destroy_node()


def test_console_script_takes_an_integer_for_a_double(tmp_path):
    """`ros2 run imu_position calibrator --ros-args -p min_coverage:=1 -p
    mag_offset:=[0,0,0]`: starts (no type error), i.e. the values were converted."""
    code = ('import rclpy, sys\n'
            'from rclpy.parameter import Parameter\n'
            'from imu_position.nodes.calibrator import CalibratorNode\n'
            'rclpy.init(args=sys.argv)\n'
            'node = CalibratorNode()\n'
            'p = node.get_parameter("min_coverage"); q = node.get_parameter("mag_offset")\n'
            'print(p.type_.name, p.value, q.type_.name, list(q.value))\n'
            'node.destroy_node(); rclpy.try_shutdown()\n')
    out = subprocess.run([sys.executable, '-c', code, '--ros-args', '-p', 'min_coverage:=1',
                          '-p', 'mag_offset:=[0,0,0]', '-p', 'calibration_file:=""'],
                         capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[:3] == ['DOUBLE', '1.0', 'DOUBLE_ARRAY']
