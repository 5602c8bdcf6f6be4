"""The stationary detector: windowed acceleration magnitude and angular-rate energy.

Per sample it receives the world-frame linear acceleration (gravity and the
estimated offset removed) and the bias-corrected body rate. Over a sliding
window of `window` seconds it computes

  * |mean linear acceleration|   (m/s², a box low-pass: noise shrinks as 1/√N), and
  * mean |ω|²                    (rad²/s², the angular-rate energy).

A sample is *quiet* when the first is ≤ acc_threshold and the second ≤
gyro_threshold². The detector declares *stationary* once it has been quiet for
at least `min_duration` seconds AND the caller says the motion may have stopped
(`may_stop`: the pipeline's speed test, which tells a pause from a cruise at
constant velocity that looks just as quiet to an IMU). A quiet spell longer than
`timeout` counts as stationary whatever the speed (a way out when the speed
estimate has drifted). It leaves the stationary state at the first
sample that is not quiet, so motion onsets are caught within a fraction of a window.
"""
from __future__ import annotations

from collections import deque


class StationaryDetector:
    def __init__(self, window: float, acc_threshold: float, gyro_threshold: float,
                 min_duration: float, timeout: float = 0.0, initially_stationary: bool = True):
        self.window = window
        self.acc_threshold = acc_threshold
        self.gyro_threshold = gyro_threshold
        self.min_duration = min_duration
        self.timeout = timeout
        self.initially_stationary = initially_stationary
        self.reset()

    def reset(self) -> None:
        self.buf: deque = deque()
        self.sum = [0.0, 0.0, 0.0, 0.0]     # Σax, Σay, Σaz, Σ|ω|²
        self.quiet_time = 0.0
        self.stationary = self.initially_stationary
        self.acc_stat = 0.0
        self.gyro_stat = 0.0
        self.quiet = self.initially_stationary
        self._count = 0

    def update(self, t: float, dt: float, ax: float, ay: float, az: float,
               gx: float, gy: float, gz: float, may_stop: bool = True) -> bool:
        w2 = gx * gx + gy * gy + gz * gz
        buf = self.buf
        buf.append((t, ax, ay, az, w2))
        sx, sy, sz, sw = self.sum
        sx += ax
        sy += ay
        sz += az
        sw += w2
        # Keep samples with t_i > t - window (always at least the newest).
        window = self.window
        too_old = t - window
        while len(buf) > 1 and buf[0][0] <= too_old:
            _, ox, oy, oz, ow = buf.popleft()
            sx -= ox
            sy -= oy
            sz -= oz
            sw -= ow
        self.sum = [sx, sy, sz, sw]
        self._count += 1
        if self._count % 4096 == 0:      # bound the running sums' rounding drift
            self.sum = [sx, sy, sz, sw] = [sum(b[i] for b in buf) for i in range(1, 5)]
        n = len(buf)
        if t - buf[0][0] < 0.5 * window:
            # too few samples for a mean yet (start, re-alignment): keep the state
            return self.stationary
        mx, my, mz = sx / n, sy / n, sz / n
        self.acc_stat = acc_stat = (mx * mx + my * my + mz * mz) ** 0.5
        self.gyro_stat = gyro_stat = max(sw / n, 0.0)
        gyro_threshold = self.gyro_threshold
        self.quiet = (acc_stat <= self.acc_threshold
                      and gyro_stat <= gyro_threshold * gyro_threshold)
        if not self.quiet:
            self.quiet_time = 0.0
            self.stationary = False
            return False
        self.quiet_time += dt
        if not self.stationary and self.quiet_time >= self.min_duration:
            timed_out = self.timeout > 0.0 and self.quiet_time >= self.timeout
            if may_stop or timed_out:
                self.stationary = True
        return self.stationary

    def window_mean(self):
        n = len(self.buf)
        if n == 0:
            return (0.0, 0.0, 0.0)
        return (self.sum[0] / n, self.sum[1] / n, self.sum[2] / n)

    def shift(self, dx: float, dy: float, dz: float) -> None:
        """Subtract a constant from the buffered accelerations (the offset was re-estimated)."""
        self.buf = deque((t, ax - dx, ay - dy, az - dz, w2) for (t, ax, ay, az, w2) in self.buf)
        n = len(self.buf)
        self.sum[0] -= n * dx
        self.sum[1] -= n * dy
        self.sum[2] -= n * dz
        mx, my, mz = self.window_mean()
        self.acc_stat = (mx * mx + my * my + mz * mz) ** 0.5

    @property
    def accelerating(self) -> bool:
        """The window's mean acceleration is above threshold (used by the cruise model)."""
        return self.acc_stat > self.acc_threshold


def detect_stationary_array(t, lin_acc, gyro, window, acc_threshold, gyro_threshold,
                            min_duration):
    """Offline use of the same detector (no speed test), e.g. for paper mode."""
    import numpy as np
    det = StationaryDetector(window, acc_threshold, gyro_threshold, min_duration)
    out = np.zeros(len(t), dtype=bool)
    t_prev = t[0] if len(t) else 0.0
    for i in range(len(t)):
        dt = t[i] - t_prev if i else 0.0
        t_prev = t[i]
        a = lin_acc[i]
        g = gyro[i]
        out[i] = det.update(float(t[i]), float(dt), float(a[0]), float(a[1]), float(a[2]),
                            float(g[0]), float(g[1]), float(g[2]))
    return out
