"""Parameters of the `estimator` node that are not part of the fusion core.

ROS-free on purpose: the node declares ESTIMATOR_PARAMETERS (the core's) plus
these, the offline command line ignores them, and config/estimator.yaml mirrors
both (a test checks that the YAML and the specs agree).
"""
from __future__ import annotations

from typing import Optional

from imu_position.frames import frame_id_problem
from imu_position.parameters import EXECUTOR_PARAMETER, ParameterSpec


def _frame_name(value: str) -> Optional[str]:
    return frame_id_problem(value, allow_empty=True)


def _world_frame_name(value: str) -> Optional[str]:
    return frame_id_problem(value)


NODE_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        'world_frame_id', 'odom',
        'Frame of odom and of the TF to the sensor (REP 105 odom: continuous, the corrections '
        'never jump it): the world frame the position is integrated in (ENU or NED, as the '
        'core parameter selects).',
        check=_world_frame_name),
    ParameterSpec(
        'map_frame_id', 'map',
        'Frame of pose and path, the corrected estimate (REP 105 map: it jumps when a motion is '
        'corrected at a rest). With publish_tf the node also broadcasts map_frame_id -> '
        'world_frame_id, the corrections\' sum, so that map -> odom -> sensor is the corrected '
        'pose.',
        check=_world_frame_name),
    ParameterSpec(
        'child_frame_id', '',
        "Sensor/base frame: odom.child_frame_id and the TF child. Empty = take the incoming "
        "Imu message's header.frame_id ('imu_link' when that is empty too).",
        check=_frame_name),
    ParameterSpec(
        'publish_tf', False,
        'Broadcast world_frame_id -> child frame (continuous) and map_frame_id -> '
        'world_frame_id (the corrections) on /tf for every estimate. Needs tf2_ros; without it '
        'the node logs one warning and publishes no TF.'),
    ParameterSpec(
        'path_max_length', 5000,
        'Most poses kept in the published nav_msgs/Path (oldest dropped first).',
        min=1, max=1_000_000),
    ParameterSpec(
        'path_stride', 8,
        'Keep every N-th estimate in the path (8 at 512 Hz = 64 poses/s), so a long path '
        'stays cheap to republish.',
        min=1, max=100_000),
    ParameterSpec(
        'path_publish_period', 1.0,
        'Seconds between routine republications of the path; it is also republished at once '
        'whenever a motion segment is corrected. 0 = only on corrections. Sent only while '
        'something subscribes (a long path takes milliseconds to serialise); a subscriber '
        'that comes later gets it within this period (1 s with 0).',
        min=0.0, max=3600.0),
    ParameterSpec(
        'constant_dt', 0.0,
        'Sample period (s) used when an Imu header stamp is zero (unset). 0 = infer it: from '
        'the spacing of earlier valid stamps, else from the message arrival times.',
        min=0.0, max=10.0),
    ParameterSpec(
        'max_stamp_jump', 5.0,
        'A header stamp more than this many seconds away from the previous one (ahead or '
        'behind) is a time jump: counted once (time_jumps), the pipeline re-aligns, and it '
        'is not counted as missed samples. Shorter forward steps count the samples missed.',
        min=0.01, max=1.0e6),
    ParameterSpec(
        'diagnostics_period', 1.0,
        'Seconds between /diagnostics messages (pipeline counters, input rate, rejections).',
        min=0.05, max=3600.0),
    ParameterSpec(
        'input_timeout', 1.0,
        'Diagnostics turn WARN when no Imu message arrived for this many seconds after the '
        'first one.',
        min=0.0, max=3600.0),
    ParameterSpec(
        'input_queue_depth', 50,
        'History depth of the imu/data_raw and imu/mag subscriptions (sensor-data QoS: best '
        'effort, volatile). The usual depth 5 is 10 ms at 512 Hz, so one scheduling hiccup '
        'drops samples; 50 rides out 0.1 s. Start-up only.',
        min=1, max=100_000, read_only=True),
    EXECUTOR_PARAMETER,
)

NODE_PARAMETER_NAMES = frozenset(s.name for s in NODE_PARAMETERS)


def node_cross_check(values: dict) -> Optional[str]:
    """What is wrong with a whole set of the node's values (None: nothing)."""
    if values.get('map_frame_id') == values.get('world_frame_id'):
        return (f"map_frame_id and world_frame_id are both {values.get('world_frame_id')!r}: "
                'the map -> odom transform needs two frames')
    return None
