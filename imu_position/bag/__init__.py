"""rosbag2 (MCAP) reading and writing without rosbag2, ROS-free (rosbags + mcap)."""
from imu_position.bag.reader import (TopicInfo, bag_topics, is_bag_path, iter_messages,
                                     iter_serialized, read_imu_bag, read_pose_topic)
from imu_position.bag.writer import BagWriter, jazzy_typestore

__all__ = ['BagWriter', 'TopicInfo', 'bag_topics', 'is_bag_path', 'iter_messages',
           'iter_serialized', 'jazzy_typestore', 'read_imu_bag', 'read_pose_topic']
