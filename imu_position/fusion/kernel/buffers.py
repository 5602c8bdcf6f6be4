"""The kernel's buffers, rings (FIFO) and linear ones: blocks of rows of one float64 array B
(offsets, capacities, heads, counts in the BUFFERS record). A step never overflows one: when
one is full it returns before touching any state, Python doubles it and calls again.
"""
from __future__ import annotations

import numpy as np

from imu_position.fusion.kernel.jit import njit

# buffer ids, and the columns of their rows
WINDOW = 0           # detector window (t, ax, ay, az, |w|², |a|²)
PENDING = 1          # stationary samples younger than a window (t, dt, gx, gy, gz, ax, ay, az,
                     # the window's mean |w|² then)
LOOKBACK = 2         # held back for a late motion onset (t, dt, ax, ay, az)
HELD_RATE = 3        # zero-rate update's held rotation (t, rx, ry, rz)
HISTORY = 4          # (t, x, y, z), bounded to history_max rows (-1: unbounded)
SEGMENT = 5          # linear: the motion segment (t, dt, tau, x, y, z)
PULSE_HISTORY = 6    # linear: a cruise pulse's displacement (x, y, z) per sample
COUNT = 7
COLUMNS = (6, 9, 5, 4, 4, 6, 3)
WIDTH = 9
RINGS = (WINDOW, PENDING, LOOKBACK, HELD_RATE, HISTORY)
# rings: 2 s at 1024 Hz, so they do not grow in use (a growth copies every buffer); SEGMENT and
# PULSE_HISTORY: the pipeline allocates them at their bound (max_correction_time) at once
INITIAL_ROWS = (2048, 2048, 2048, 2048, 1024, 4096, 4096)

BUFFERS_FIELDS = [
    ('offset', np.int64, COUNT),     # first row in B
    ('capacity', np.int64, COUNT),
    ('head', np.int64, COUNT),       # rings: the oldest row
    ('count', np.int64, COUNT),
    ('grow', np.int64),              # the full one, when a step returned GROW
    ('history_max', np.int64),
    ('segment_max', np.int64),       # rows SEGMENT and PULSE_HISTORY may grow to
]


@njit
def block(B, b, k):
    """Buffer k's rows and columns in B."""
    o = b.offset[k]
    return B[o:o + b.capacity[k], :COLUMNS[k]]


@njit
def row(buf, b, k, i):
    """Row of the i-th oldest entry of ring k."""
    return (b.head[k] + i) % buf.shape[0]


@njit
def push(buf, b, k):
    """Row of a new newest entry of ring k (the caller fills it; the ring was checked)."""
    r = (b.head[k] + b.count[k]) % buf.shape[0]
    b.count[k] += 1
    return r


@njit
def pop(buf, b, k):
    """Row of the oldest entry of ring k, removed (valid until the next push)."""
    r = b.head[k]
    b.head[k] = (r + 1) % buf.shape[0]
    b.count[k] -= 1
    return r


@njit
def clear(b, k):
    b.head[k] = 0
    b.count[k] = 0


@njit
def full(b, k):
    return b.count[k] >= b.capacity[k]
