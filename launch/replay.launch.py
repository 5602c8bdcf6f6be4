"""Play a bag into the estimator.

    ros2 launch imu_position replay.launch.py                       # the shipped bench bag
    ros2 launch imu_position replay.launch.py bag:=/path/bag rate:=2.0 rviz:=true

The player is `ros2 bag play` when the bag verb itself is installed (ros2cli with ros2bag and
rosbag2_py: a full Jazzy install), else `imu-position play` from this package (no rosbag2
needed); use_ros2_bag:=false forces the latter. A `ros2` command without the bag verb (ros2cli
alone) is not enough: its player would die with "invalid choice: 'bag'". The bags hold
imu/data_raw and imu/mag, which the estimator subscribes to. Either player starts only when
the estimator is ready, so the start of the bag is not lost to its start-up: `imu-position
play` waits for the subscribers itself; `ros2 bag play` is started when the estimator logs that
it is estimating (its subscriptions exist from then on). Either starts anyway after
player_wait_timeout seconds; shutdown_when_done (true) ends the launch when the player has
played the bag (it exits 0, also on Ctrl-C). profile is the estimator's
motion_profile (the shipped bench bag fits rail); rviz:=true starts rviz2 with
rviz/imu_position.rviz when rviz2 is installed (one warning otherwise).
"""
import importlib.util
import shutil

import launch.logging
from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, ExecuteProcess, OpaqueFunction,
                            RegisterEventHandler, Shutdown, TimerAction)
from launch.event_handlers import OnProcessIO
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import ExecutableInPackage, FindPackageShare

PACKAGE = 'imu_position'
TRUE = ('true', '1', 'yes', 'on')
READY_LINE = 'estimating in world frame'    # the estimator's log line once it subscribes


def ros2_bag_available() -> bool:
    """Whether `ros2 bag play` works here: the ros2 command and its bag verb (the ros2bag
    package, which needs rosbag2_py)."""
    if shutil.which('ros2') is None:
        return False
    try:
        return all(importlib.util.find_spec(name) is not None
                   for name in ('ros2bag', 'rosbag2_py'))
    except (ImportError, ValueError):
        return False


def start_once_when_ready(player, ready_line: str = READY_LINE):
    """An event callback that returns [player] the first time it sees ready_line in a
    process's output (an OnProcessIO event), or when called without an event (the timeout);
    None on every other call, so the player starts once."""
    started = []

    def start(event=None):
        if started:
            return None
        if event is not None and ready_line not in event.text.decode('utf-8', 'replace'):
            return None
        started.append(True)
        return [player]
    return start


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




def generate_launch_description():
    bag = LaunchConfiguration('bag')
    rate = LaunchConfiguration('rate')
    wait = LaunchConfiguration('player_wait_timeout')
    arguments = [
        DeclareLaunchArgument('bag', default_value=PathJoinSubstitution(
            [FindPackageShare(PACKAGE), 'bags', 'paper_bench']),
            description='rosbag2 directory or .mcap file to play'),
        DeclareLaunchArgument('rate', default_value='1.0', description='playback speed factor'),
        DeclareLaunchArgument('use_ros2_bag',
                              default_value='true' if ros2_bag_available() else 'false',
                              description='play with `ros2 bag play` (default: when its bag '
                                          'verb is installed)'),
        DeclareLaunchArgument('estimator_params', default_value=PathJoinSubstitution(
            [FindPackageShare(PACKAGE), 'config', 'estimator_launch.yaml']),
            description="estimator parameter file (its values override the profile's preset)"),
        DeclareLaunchArgument('profile', default_value='',
                              choices=['', 'rail', 'foot', 'oscillating', 'free'],
                              description='estimator motion_profile (config/profiles/NAME.yaml); '
                                          'the shipped bench bag fits rail'),
        DeclareLaunchArgument('rviz', default_value='false', choices=['true', 'false'],
                              description='start rviz2 with rviz/imu_position.rviz (when rviz2 '
                                          'is installed)'),
        DeclareLaunchArgument('shutdown_when_done', default_value='true',
                              choices=['true', 'false'],
                              description='end the launch once the player has played the bag'),
        DeclareLaunchArgument('player_wait_timeout', default_value='120.0',
                              description='seconds either player waits for the estimator '
                                          'before it starts anyway (a first start may compile '
                                          'its kernel: minutes)'),
    ]
    estimator = Node(package=PACKAGE, executable='estimator', name='estimator', output='screen',
                     parameters=[{'motion_profile': LaunchConfiguration('profile')},
                                 LaunchConfiguration('estimator_params')])
    # the bag played: the launch ends (shutdown_when_done)
    played = [OpaqueFunction(function=lambda context: [Shutdown(reason='the bag was played')]
                             if LaunchConfiguration('shutdown_when_done').perform(context)
                             .strip().lower() in TRUE else [])]
    ros2_bag = ExecuteProcess(
        cmd=['ros2', 'bag', 'play', bag, '--rate', rate,
             '--topics', '/imu/data_raw', '/imu/mag'],
        output='screen', condition=IfCondition(LaunchConfiguration('use_ros2_bag')),
        on_exit=played)
    our_player = ExecuteProcess(
        cmd=[ExecutableInPackage('imu-position', PACKAGE), 'play', bag, '--rate', rate,
             '--topics', '/imu/data_raw', '/imu/mag', '--wait-for-subscribers', wait],
        output='screen', condition=UnlessCondition(LaunchConfiguration('use_ros2_bag')),
        on_exit=played)
    # ros2 bag play cannot wait for subscribers: start it when the estimator is ready
    start_ros2_bag = start_once_when_ready(ros2_bag)
    wait_for_estimator = [
        RegisterEventHandler(OnProcessIO(target_action=estimator, on_stdout=start_ros2_bag,
                                         on_stderr=start_ros2_bag)),
        TimerAction(period=wait,
                    actions=[OpaqueFunction(function=lambda context: start_ros2_bag() or [])]),
    ]
    return LaunchDescription(arguments + [estimator, OpaqueFunction(function=_rviz),
                                          *wait_for_estimator, our_player])
