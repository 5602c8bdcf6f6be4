"""driver -> calibrator -> estimator, each with its config YAML.

    ros2 launch imu_position pipeline.launch.py port:=/dev/ttyUSB0           # x-IMU or x-IMU3
    ros2 launch imu_position pipeline.launch.py device:=ximu3 port:=/dev/ttyACM0 baudrate:=115200
    ros2 launch imu_position pipeline.launch.py source:=tcp host:=192.168.1.1 tcp_port:=7000
    ros2 launch imu_position pipeline.launch.py source:=udp udp_port:=9000
    ros2 launch imu_position pipeline.launch.py source:=file log_file:=/path/LOG.BIN rate_factor:=0
    ros2 launch imu_position pipeline.launch.py port:=/dev/ttyUSB0 profile:=foot   # a foot sensor

The calibrator publishes imu/calibrated/data_raw and imu/calibrated/mag; the estimator's
inputs are remapped to those. Each node also takes a whole parameter file of your own
(driver_params, calibrator_params, estimator_params).
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'imu_position'


def _config(name):
    return PathJoinSubstitution([FindPackageShare(PACKAGE), 'config', name])


def generate_launch_description():
    arguments = [
        DeclareLaunchArgument('source', default_value='serial',
                              choices=['serial', 'file', 'tcp', 'udp'],
                              description='serial: a live x-IMU or x-IMU3 (USB, serial); '
                                          'tcp/udp: an x-IMU3 over Wi-Fi; file: replay log_file'),
        DeclareLaunchArgument('device', default_value='auto', choices=['auto', 'ximu', 'ximu3'],
                              description='auto: from the first bytes (serial) or the file'),
        DeclareLaunchArgument('port', default_value='/dev/ttyUSB0',
                              description='serial port of the x-IMU (source:=serial)'),
        DeclareLaunchArgument('baudrate', default_value='115200',
                              description='serial baud rate (x-IMU USB: 115200)'),
        DeclareLaunchArgument('host', default_value='',
                              description="x-IMU3 address (source:=tcp; udp: where commands go)"),
        DeclareLaunchArgument('tcp_port', default_value='7000',
                              description="x-IMU3 TCP port (source:=tcp)"),
        DeclareLaunchArgument('udp_port', default_value='9000',
                              description='local port the x-IMU3 sends to (source:=udp)'),
        DeclareLaunchArgument('log_file', default_value='',
                              description='.BIN, x-io *_CalInertialAndMag.csv, rosbag2 bag, '
                                          '.ximu3 or x-IMU3 CSV folder to replay '
                                          '(source:=file)'),
        DeclareLaunchArgument('rate_factor', default_value='1.0',
                              description='replay speed: 1 real time, k faster, 0 as fast as '
                                          'subscribers acknowledge'),
        DeclareLaunchArgument('calibration_file',
                              default_value='~/.ros/imu_position/calibration.yaml',
                              description='calibration YAML for the calibrator'),
        DeclareLaunchArgument('driver_params', default_value=_config('driver.yaml'),
                              description='driver parameter file'),
        DeclareLaunchArgument('calibrator_params', default_value=_config('calibrator.yaml'),
                              description='calibrator parameter file'),
        DeclareLaunchArgument('estimator_params', default_value=_config('estimator_launch.yaml'),
                              description='estimator parameter file (its values override the '
                                          "profile's preset)"),
        DeclareLaunchArgument('profile', default_value='',
                              choices=['', 'rail', 'foot', 'oscillating', 'free'],
                              description='estimator motion_profile (config/profiles/NAME.yaml): '
                                          'rail, foot, oscillating, free; empty = none'),
    ]
    driver = Node(
        package=PACKAGE, executable='driver', name='driver', output='screen',
        parameters=[LaunchConfiguration('driver_params'), {
            'source': LaunchConfiguration('source'),
            'port': LaunchConfiguration('port'),
            'baudrate': ParameterValue(LaunchConfiguration('baudrate'), value_type=int),
            'device': LaunchConfiguration('device'),
            'host': LaunchConfiguration('host'),
            'tcp_port': ParameterValue(LaunchConfiguration('tcp_port'), value_type=int),
            'udp_port': ParameterValue(LaunchConfiguration('udp_port'), value_type=int),
            'log_file': LaunchConfiguration('log_file'),
            'rate_factor': ParameterValue(LaunchConfiguration('rate_factor'), value_type=float),
        }])
    calibrator = Node(
        package=PACKAGE, executable='calibrator', name='calibrator', output='screen',
        parameters=[LaunchConfiguration('calibrator_params'), {
            'calibration_file': LaunchConfiguration('calibration_file'),
        }])
    estimator = Node(
        package=PACKAGE, executable='estimator', name='estimator', output='screen',
        parameters=[{'motion_profile': LaunchConfiguration('profile')},
                    LaunchConfiguration('estimator_params')],
        remappings=[('imu/data_raw', 'imu/calibrated/data_raw'),
                    ('imu/mag', 'imu/calibrated/mag')])
    return LaunchDescription(arguments + [driver, calibrator, estimator])
