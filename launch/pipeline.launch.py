"""driver -> calibrator -> estimator, each with its config YAML.

    ros2 launch imu_position pipeline.launch.py port:=/dev/ttyUSB0           # x-IMU or x-IMU3
    ros2 launch imu_position pipeline.launch.py device:=ximu3 port:=/dev/ttyACM0 baudrate:=115200
    ros2 launch imu_position pipeline.launch.py source:=tcp host:=192.168.1.1 tcp_port:=7000
    ros2 launch imu_position pipeline.launch.py source:=udp udp_port:=9000
    ros2 launch imu_position pipeline.launch.py source:=file log_file:=/path/LOG.BIN rate_factor:=0
    ros2 launch imu_position pipeline.launch.py source:=file log_file:=LOG loop:=true rviz:=true
    ros2 launch imu_position pipeline.launch.py single_process:=true source:=file log_file:=LOG
    ros2 launch imu_position pipeline.launch.py port:=/dev/ttyUSB0 profile:=foot   # a foot sensor

The calibrator publishes imu/calibrated/data_raw and imu/calibrated/mag; the estimator's
inputs are remapped to those. Each node also takes a whole parameter file of your own
(driver_params, calibrator_params, estimator_params).

A replay (source:=file) loses nothing at its start. Each link waits until the publisher whose
samples must arrive has matched its subscriber (DDS matching, not the ROS graph): the
calibrator subscribes to imu/data_raw only once imu/calibrated/* have matched the
estimator's subscriptions (which exist once its kernel is loaded), and the driver starts
once imu/data_raw and imu/mag have matched wait_for_subscribers subscriptions (the
calibrator's); each up to wait_timeout seconds. wait_for_topic (empty: off) also waits for a
subscription on a topic of your own. A replay also makes the calibrator's and the
estimator's inputs reliable (qos_overrides), so that a subscription matched a moment after
its publisher still gets what was sent meanwhile. pace_topic (e.g. imu/data) closes the loop on the
estimator for a lossless replay as fast as it goes (rate_factor:=0). shutdown_when_done
(true) ends the launch when a replay that does not loop has ended. single_process:=true
runs the same three nodes in one process (`pipeline`, samples handed over without DDS;
output_every). profile is
the estimator's motion_profile (config/profiles/NAME.yaml; empty = none), given before the
estimator's params file so that the file's values override the preset; rviz:=true starts
rviz2 with rviz/imu_position.rviz when rviz2 is installed (one warning otherwise).
"""
import launch.logging
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, Shutdown
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'imu_position'
TRUE = ('true', '1', 'yes', 'on')


def _config(name):
    return PathJoinSubstitution([FindPackageShare(PACKAGE), 'config', name])


def _rviz(context):
    """rviz2 with the package's display config, when rviz2 is installed; else one warning."""
    if LaunchConfiguration('rviz').perform(context).strip().lower() not in TRUE:
        return []
    try:
        from ament_index_python.packages import get_package_prefix
        get_package_prefix('rviz2')
    except Exception:       # PackageNotFoundError, or no ament index at all
        launch.logging.get_logger('launch').warning(
            'rviz:=true but rviz2 is not installed; not starting it')
        return []
    return [Node(package='rviz2', executable='rviz2', name='rviz2', output='screen',
                 arguments=['-d', PathJoinSubstitution(
                     [FindPackageShare(PACKAGE), 'rviz', 'imu_position.rviz'])])]


def _launch_setup(context):
    single = LaunchConfiguration('single_process').perform(context).strip().lower() in TRUE
    replay = LaunchConfiguration('source').perform(context).strip() == 'file'
    # a replay that ends ends the launch (the process exits 0 after its last sample)
    shutdown = replay and \
        LaunchConfiguration('shutdown_when_done').perform(context).strip().lower() in TRUE
    on_exit = [Shutdown(reason='the replay has ended')] if shutdown else None
    # a replay: the chain's inputs reliable, so that a subscription whose own side of the match
    # comes a moment after its publisher's still gets the samples sent meanwhile (re-sent from
    # the publisher's history, deep enough for Fast DDS's heartbeat period), and deep (16 s
    # at 256 Hz), so that a node busy with its start does not overwrite its first samples
    def reliable():
        return {'subscription': {'reliability': 'reliable', 'depth': 4096}}
    calibrator_qos = {'qos_overrides': {
        '/imu/data_raw': reliable(), '/imu/mag': reliable(),
        '/imu/calibrated/data_raw': {'publisher': {'depth': 4096}},
        '/imu/calibrated/mag': {'publisher': {'depth': 4096}}}} if replay else {}
    estimator_qos = {'qos_overrides': {'/imu/calibrated/data_raw': reliable(),
                                       '/imu/calibrated/mag': reliable()}} if replay else {}
    driver_values = {
        'source': LaunchConfiguration('source'),
        'port': LaunchConfiguration('port'),
        'baudrate': ParameterValue(LaunchConfiguration('baudrate'), value_type=int),
        'device': LaunchConfiguration('device'),
        'host': LaunchConfiguration('host'),
        'tcp_port': ParameterValue(LaunchConfiguration('tcp_port'), value_type=int),
        'udp_port': ParameterValue(LaunchConfiguration('udp_port'), value_type=int),
        'log_file': LaunchConfiguration('log_file'),
        'rate_factor': ParameterValue(LaunchConfiguration('rate_factor'), value_type=float),
        'loop': ParameterValue(LaunchConfiguration('loop'), value_type=bool),
        'wait_for_subscribers': ParameterValue(LaunchConfiguration('wait_for_subscribers'),
                                               value_type=int),
        'wait_for_subscribers_timeout': ParameterValue(LaunchConfiguration('wait_timeout'),
                                                       value_type=float),
        'wait_for_topic': LaunchConfiguration('wait_for_topic'),
        'pace_topic': LaunchConfiguration('pace_topic'),
    }
    if single:
        # one process, the same three nodes (their names, so the same parameter files apply)
        pipeline = Node(
            package=PACKAGE, executable='pipeline', output='screen', on_exit=on_exit,
            parameters=[LaunchConfiguration('driver_params'),
                        LaunchConfiguration('calibrator_params'),
                        {'motion_profile': LaunchConfiguration('profile')},
                        LaunchConfiguration('estimator_params'),
                        _config('pipeline.yaml'), driver_values, {
                            'calibration_file': LaunchConfiguration('calibration_file'),
                            'output_every': ParameterValue(LaunchConfiguration('output_every'),
                                                           value_type=int),
                            'shutdown_when_done': shutdown,
                        }])
        return [pipeline] + _rviz(context)
    driver = Node(
        package=PACKAGE, executable='driver', name='driver', output='screen', on_exit=on_exit,
        parameters=[LaunchConfiguration('driver_params'), driver_values,
                    {'shutdown_when_done': shutdown}])
    calibrator = Node(
        package=PACKAGE, executable='calibrator', name='calibrator', output='screen',
        parameters=[LaunchConfiguration('calibrator_params'), {
            'calibration_file': LaunchConfiguration('calibration_file'),
            # a replay: take samples only once imu/calibrated/* have matched the estimator
            'wait_for_subscribers': 1 if replay else 0,
            'wait_for_subscribers_timeout': ParameterValue(LaunchConfiguration('wait_timeout'),
                                                           value_type=float),
        }, calibrator_qos])
    estimator = Node(
        package=PACKAGE, executable='estimator', name='estimator', output='screen',
        parameters=[{'motion_profile': LaunchConfiguration('profile')},
                    LaunchConfiguration('estimator_params'), estimator_qos],
        remappings=[('imu/data_raw', 'imu/calibrated/data_raw'),
                    ('imu/mag', 'imu/calibrated/mag')])
    return [driver, calibrator, estimator] + _rviz(context)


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
        DeclareLaunchArgument('loop', default_value='false', choices=['true', 'false'],
                              description='replay: start again after the end of the log'),
        DeclareLaunchArgument('wait_for_subscribers', default_value='1',
                              description='replay: start once imu/data_raw and imu/mag have '
                                          'matched this many subscriptions (the calibrator, '
                                          'which subscribes once its outputs have matched '
                                          'the estimator)'),
        DeclareLaunchArgument('wait_for_topic', default_value='',
                              description='replay: also wait for a subscription on this topic '
                                          '(empty: off)'),
        DeclareLaunchArgument('wait_timeout', default_value='120.0',
                              description='replay: start anyway after this many seconds of '
                                          'waiting (a first kernel compile takes minutes)'),
        DeclareLaunchArgument('shutdown_when_done', default_value='true',
                              choices=['true', 'false'],
                              description='replay: end the launch once a log that does not '
                                          'loop has been replayed'),
        DeclareLaunchArgument('pace_topic', default_value='',
                              description='replay: run at most pace_window samples ahead of '
                                          "this consumer output (e.g. imu/data); empty: off"),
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
        DeclareLaunchArgument('single_process', default_value='false', choices=['true', 'false'],
                              description='run driver, calibrator and estimator in one process '
                                          '(executable pipeline: no DDS between them)'),
        DeclareLaunchArgument('output_every', default_value='1',
                              description='single_process: publish every N-th estimate'),
        DeclareLaunchArgument('rviz', default_value='false', choices=['true', 'false'],
                              description='start rviz2 with rviz/imu_position.rviz (when rviz2 '
                                          'is installed)'),
    ]
    return LaunchDescription(arguments + [OpaqueFunction(function=_launch_setup)])
