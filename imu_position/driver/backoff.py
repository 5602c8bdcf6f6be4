"""Exponential reconnect backoff. ROS-free."""
from __future__ import annotations


class ReconnectBackoff:
    """Wait min_delay after the first failure, doubling up to max_delay; reset on success."""

    def __init__(self, min_delay: float = 0.5, max_delay: float = 10.0, factor: float = 2.0):
        if not 0 < min_delay <= max_delay:
            raise ValueError('need 0 < min_delay <= max_delay')
        self.min_delay = float(min_delay)
        self.max_delay = float(max_delay)
        self.factor = float(factor)
        self.failures = 0

    def next_delay(self) -> float:
        """The wait before the next attempt; counts one more failure."""
        delay = min(self.max_delay, self.min_delay * self.factor ** self.failures)
        self.failures += 1
        return delay

    def reset(self) -> None:
        self.failures = 0

    def configure(self, min_delay: float, max_delay: float) -> None:
        if not 0 < min_delay <= max_delay:
            raise ValueError('need 0 < min_delay <= max_delay')
        self.min_delay = float(min_delay)
        self.max_delay = float(max_delay)
