"""Telling lost samples from a jump of the clock, in a stream of header stamps. ROS-free.

A stamp step of k periods means k - 1 samples were lost upstream, as long as the step is
plausible as a gap. One stamp a million seconds ahead (a clock glitch), or one at 1970 (an
unset clock), is not half a billion lost samples: a step longer than `max_jump` in either
direction is a time jump, counted once. When the stream comes back to the timeline it
left (within `max_jump` of the last stamp before the jump), that return belongs to the
same jump: it is not counted again, and the samples missed across the excursion are
counted from that last stamp.
"""
from __future__ import annotations

from typing import Optional

NS_PER_S = 1_000_000_000


def stamp_ns(sec: int, nanosec: int) -> Optional[int]:
    """The nanoseconds of a builtin_interfaces/Time, or None when it is no valid time: nanosec
    beyond its field's 0..999 999 999 (a stamp with nanosec 3e9 was taken as 3 s later: 1017
    missed samples and a re-align), or seconds before 1970."""
    if not 0 <= nanosec < NS_PER_S or sec < 0:
        return None
    return sec * NS_PER_S + nanosec


class StampJumps:
    """Classifies stamp steps (integer nanoseconds). `jumps` counts the time jumps."""

    def __init__(self):
        self.jumps = 0
        self._left_ns: Optional[int] = None      # last stamp before an unresolved jump
        self._landed_ns: Optional[int] = None    # first stamp after it
        self._excursion = 0                      # samples taken since the jump

    def reset(self) -> None:
        self._left_ns = self._landed_ns = None
        self._excursion = 0

    def missed(self, last_ns: int, stamp_ns: int, period_ns: int, max_jump_ns: int
               ) -> Optional[int]:
        """Samples missed between the previous stamp `last_ns` and `stamp_ns` (period_ns: the
        stream's sample period, 0 if not known yet); None when the step is a time jump."""
        step = stamp_ns - last_ns
        if abs(step) > max_jump_ns:
            left = self._left_ns
            if left is not None and 0 < stamp_ns - left <= max_jump_ns:
                # back on the timeline the stream left: the end of the same jump
                excursion = self._excursion
                self.reset()
                return max(0, _lost(stamp_ns - left, period_ns) - excursion)
            self.jumps += 1
            self._left_ns, self._landed_ns, self._excursion = last_ns, stamp_ns, 1
            return None
        if self._landed_ns is not None:
            self._excursion += 1
            if abs(stamp_ns - self._landed_ns) > max_jump_ns:
                self.reset()               # the stream stayed: a new time base, not a glitch
        return _lost(step, period_ns)


def _lost(step_ns: int, period_ns: int) -> int:
    """Samples lost in a forward step: more than 1.5 periods means some are missing."""
    if period_ns <= 0 or step_ns <= 1.5 * period_ns:
        return 0
    return int(round(step_ns / period_ns)) - 1
