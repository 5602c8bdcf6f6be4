"""Play a bag into the estimator.

    ros2 launch imu_position replay.launch.py                       # the shipped bench bag
    ros2 launch imu_position replay.launch.py bag:=/path/bag rate:=2.0

The player is `ros2 bag play` when the ros2 command exists (a full Jazzy install), else
`imu-position play` from this package (no rosbag2 needed); use_ros2_bag:=false forces
the latter. The bags hold imu/data_raw and imu/mag, which the estimator subscribes to.
"""
import shutil

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import ExecutableInPackage, FindPackageShare

PACKAGE = 'imu_position'


def generate_launch_description():
    bag = LaunchConfiguration('bag')
    rate = LaunchConfiguration('rate')
    arguments = [
        DeclareLaunchArgument('bag', default_value=PathJoinSubstitution(
            [FindPackageShare(PACKAGE), 'bags', 'paper_bench']),
            description='rosbag2 directory or .mcap file to play'),
        DeclareLaunchArgument('rate', default_value='1.0', description='playback speed factor'),
        DeclareLaunchArgument('use_ros2_bag',
                              default_value='true' if shutil.which('ros2') else 'false',
                              description='play with `ros2 bag play` (default: when installed)'),
        DeclareLaunchArgument('estimator_params', default_value=PathJoinSubstitution(
            [FindPackageShare(PACKAGE), 'config', 'estimator_launch.yaml']),
            description="estimator parameter file (its values override the profile's preset)"),
        DeclareLaunchArgument('profile', default_value='',
                              choices=['', 'rail', 'foot', 'oscillating', 'free'],
                              description='estimator motion_profile (config/profiles/NAME.yaml); '
                                          'the shipped bench bag fits rail'),
    ]
    estimator = Node(package=PACKAGE, executable='estimator', name='estimator', output='screen',
                     parameters=[{'motion_profile': LaunchConfiguration('profile')},
                                 LaunchConfiguration('estimator_params')])
    ros2_bag = ExecuteProcess(
        cmd=['ros2', 'bag', 'play', bag, '--rate', rate,
             '--topics', '/imu/data_raw', '/imu/mag'],
        output='screen', condition=IfCondition(LaunchConfiguration('use_ros2_bag')))
    our_player = ExecuteProcess(
        cmd=[ExecutableInPackage('imu-position', PACKAGE), 'play', bag, '--rate', rate,
             '--topics', '/imu/data_raw', '/imu/mag', '--wait-for-subscribers', '10'],
        output='screen', condition=UnlessCondition(LaunchConfiguration('use_ros2_bag')))
    return LaunchDescription(arguments + [estimator, ros2_bag, our_player])
