"""The in-memory sample types every part of the package exchanges.

All quantities are SI and in the sensor frame (REP 103): angular rate in rad/s,
specific force (what an accelerometer reads, +g up when at rest) in m/s^2,
magnetic flux density in tesla. Time is in seconds.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np


@dataclass
class ImuSample:
    """One inertial sample, as the streaming pipeline consumes it."""

    t: float                                  # s
    gyro: np.ndarray                          # (3,) rad/s
    accel: np.ndarray                         # (3,) m/s^2
    mag: Optional[np.ndarray] = None          # (3,) T, only when a *new* reading arrived


@dataclass
class ImuLog:
    """A whole recording as arrays, as the batch pipeline and the CLI consume it.

    mag rows are NaN where no new magnetometer reading arrived with that sample
    (or where the reading was saturated). orientation, when present, is the
    device's own on-board estimate as a ROS quaternion (w, x, y, z) rotating
    sensor vectors into the world frame, NaN where absent.
    """

    t: np.ndarray                             # (N,) s, starting at 0 for a log
    gyro: np.ndarray                          # (N, 3) rad/s
    accel: np.ndarray                         # (N, 3) m/s^2
    mag: np.ndarray                           # (N, 3) T (NaN = no new reading)
    sample_rate: float                        # Hz, nominal
    orientation: Optional[np.ndarray] = None  # (N, 4) w, x, y, z
    source: str = ''
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        n = len(self.t)
        for name in ('gyro', 'accel', 'mag'):
            arr = getattr(self, name)
            if arr.shape != (n, 3):
                raise ValueError(f'{name} has shape {arr.shape}, expected ({n}, 3)')
        if self.orientation is not None and self.orientation.shape != (n, 4):
            raise ValueError(f'orientation has shape {self.orientation.shape}, expected ({n}, 4)')

    def __len__(self) -> int:
        return len(self.t)

    def samples(self):
        """Iterate as ImuSample, the way a live stream would deliver them."""
        for i in range(len(self.t)):
            m = self.mag[i]
            yield ImuSample(float(self.t[i]), self.gyro[i], self.accel[i],
                            None if np.isnan(m).any() else m)
