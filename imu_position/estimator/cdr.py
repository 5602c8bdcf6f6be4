"""The estimator's outputs as serialised CDR bytes, for rclpy's Publisher.publish(bytes).

Publishing a message object makes rclpy convert it from Python to C and rmw serialise it:
to a reliable subscriber at 512 Hz that costs about 30 us of CPU more per PoseStamped than
publishing the same bytes packed here (benchmarks/bench_publish.py). The subscribers receive
the same message either way: test/test_cdr.py compares every layout with rclpy's
serialisation (the same bytes but for alignment padding, which rclpy leaves uninitialised and
this writes as zeros).

Each output here is a std_msgs/Header, optionally more strings, then only float64 fields, in
message order:
  geometry_msgs/PoseStamped  header; position xyz, orientation xyzw              (7)
  sensor_msgs/Imu            header; orientation xyzw + covariance 9, angular_velocity
                             xyz + covariance 9, linear_acceleration xyz + covariance 9 (37)
  nav_msgs/Odometry          header, child_frame_id; pose (position, orientation),
                             covariance 36, twist (linear, angular), covariance 36   (85)
Encoding: plain CDR, little endian (the encapsulation header 00 01 00 00, what rmw_fastrtps
writes for ROS 2 messages), each field aligned to its size from the end of that header; a
string is its uint32 length with the terminating NUL, its UTF-8 bytes and the NUL.
"""
from __future__ import annotations

import struct
from typing import Sequence, Tuple

_ENCAPSULATION = b'\x00\x01\x00\x00'
_MAX_CACHED_LAYOUTS = 16     # one per set of frame ids: few in practice, bounded anyway

POSE_STAMPED_DOUBLES = 7
IMU_DOUBLES = 37
ODOMETRY_DOUBLES = 85


def _pad(offset: int, alignment: int) -> int:
    return -offset % alignment


class StampedDoubles:
    """Packs a message laid out as a Header, `extra_strings` more strings and `count` float64.

    pack(sec, nanosec, strings, values): strings = (frame_id, *extra strings), values the
    float64 fields in message order. The struct for one set of strings is made once."""

    def __init__(self, count: int, extra_strings: int = 0):
        if count < 0 or extra_strings < 0:
            raise ValueError('count and extra_strings must be >= 0')
        self.count = int(count)
        self.strings = 1 + int(extra_strings)
        self._layouts: dict = {}

    def _layout(self, strings: Tuple[str, ...]) -> Tuple[struct.Struct, tuple]:
        if len(strings) != self.strings:
            raise ValueError(f'expected {self.strings} strings, got {len(strings)}')
        fmt = ['<4siI']
        offset = 8                      # sec, nanosec; offsets count from after the encapsulation
        fixed = []
        for text in strings:
            data = text.encode('utf-8') + b'\x00'
            pad = _pad(offset, 4)
            fmt.append(f'{pad}xI{len(data)}s')
            offset += pad + 4 + len(data)
            fixed += [len(data), data]
        if self.count:
            pad = _pad(offset, 8)
            fmt.append(f'{pad}x{self.count}d')
        layout = (struct.Struct(''.join(fmt)), tuple(fixed))
        if len(self._layouts) >= _MAX_CACHED_LAYOUTS:
            self._layouts.clear()
        self._layouts[strings] = layout
        return layout

    def pack(self, sec: int, nanosec: int, strings: Tuple[str, ...],
             values: Sequence[float]) -> bytes:
        layout = self._layouts.get(strings)
        if layout is None:
            layout = self._layout(strings)
        packer, fixed = layout
        if len(values) != self.count:
            raise ValueError(f'expected {self.count} float64 values, got {len(values)}')
        return packer.pack(_ENCAPSULATION, sec, nanosec, *fixed, *values)
