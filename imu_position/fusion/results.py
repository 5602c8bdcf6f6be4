"""What the estimator returns (world frame as the parameters select): an Estimate per sample,
a SegmentCorrection when a motion is corrected, a BatchResult for a whole log."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np


@dataclass
class SegmentCorrection:
    """Made when a motion segment ends in a stationary period."""
    t: np.ndarray                 # (K,) stamps of the corrected samples
    position: np.ndarray          # (K, 3) corrected positions (world)


@dataclass
class Estimate:
    t: float
    orientation: np.ndarray       # (4,) w, x, y, z sensor -> world
    orientation_covariance: np.ndarray  # (3, 3) rad^2 (roll, pitch, yaw about world axes)
    angular_velocity: np.ndarray  # (3,) rad/s sensor frame, bias-corrected
    linear_acceleration: np.ndarray  # (3,) m/s^2 world frame, gravity removed
    position: np.ndarray          # (3,) m world, starts at 0
    velocity: np.ndarray          # (3,) m/s world
    stationary: bool
    correction: Optional[SegmentCorrection] = None
    jumps: Optional[np.ndarray] = None   # (3,) m: the sum of the corrections' jumps so far

    @property
    def odom_position(self) -> np.ndarray:
        """The position without the corrections' jumps: continuous, as REP 105 wants odom
        (the corrected one is `position`; their difference is the map -> odom offset)."""
        return self.position if self.jumps is None else self.position - self.jumps


@dataclass
class BatchResult:
    t: np.ndarray                 # (N,) s
    position: np.ndarray          # (N, 3) m world
    orientation: np.ndarray       # (N, 4) w, x, y, z
    velocity: np.ndarray          # (N, 3) m/s world
    stationary: np.ndarray        # (N,) bool
    linear_acceleration: np.ndarray  # (N, 3) m/s^2 world, conditioned (for plots)
    mode: str = 'live'
    stats: dict = field(default_factory=dict)
    corrections: int = 0
    field_offset: Optional[object] = None   # calibration.field_check.FieldOffset, or None
    field_offset_reason: Optional[str] = None   # what the warning about it says

    def __len__(self) -> int:
        return len(self.t)
