"""Named truth scenarios: the paper's linear-unit bench and a few others.

Every scenario is a callable `f(rate_hz) -> Trajectory`, deterministic (the seed of a
simulation only draws sensor errors). All start at rest with ZYX yaw 0 (the horizontal
projection of the sensor x axis along world +x), the package's initial-heading convention,
so an estimator's output can be scored against the truth without alignment.
"""
from __future__ import annotations

import math
from typing import Callable, Dict, Sequence

import numpy as np

from imu_position.simulation import motions
from imu_position.simulation.trajectory import (Segment, Trajectory, build_trajectory, hold,
                                                mount_orientation, turn)

# Peak accelerations of the paper bench's moves, one per step, all inside the paper's
# 0.5-1.5 m/s^2 so that ramps of different sharpness are exercised.
PAPER_BENCH_ACCELS = (1.0, 0.7, 1.3, 0.5, 1.5, 1.2, 0.6, 1.4, 0.8, 1.1)


def linear_bench(rate_hz: float, step_m: float = 0.10, forward_steps: int = 4, cycles: int = 2,
                 speed: float = 0.10, accels: Sequence[float] = PAPER_BENCH_ACCELS,
                 direction_deg: float = 90.0, mount_rpy_deg=(2.5, -1.5, 0.0),
                 initial_rest: float = 1.5, pause: float = 0.5, final_rest: float = 1.5,
                 name: str = 'linear_bench') -> Trajectory:
    """`forward_steps` steps of `step_m`, then one move all the way back; `cycles` times.

    The rail is level; direction_deg is its heading in the world x-y plane measured from +x
    (90 = world +y, which is the sensor's Y axis for yaw-0 mounting).
    """
    a = math.radians(direction_deg)
    u = np.array([math.cos(a), math.sin(a), 0.0])
    segs = [hold(initial_rest)]
    k = 0
    for c in range(cycles):
        for _ in range(forward_steps):
            segs.append(Segment(displacement=tuple(step_m * u), speed=speed,
                                accel=accels[k % len(accels)]))
            segs.append(hold(pause))
            k += 1
        segs.append(Segment(displacement=tuple(-forward_steps * step_m * u), speed=speed,
                            accel=accels[k % len(accels)]))
        k += 1
        segs.append(hold(pause if c < cycles - 1 else final_rest))
    return build_trajectory(segs, rate_hz, mount_orientation(*mount_rpy_deg), name=name)


def paper_bench(rate_hz: float = 512.0) -> Trajectory:
    """The paper's experiment: 4 x 10 cm forward, 40 cm back, twice; 0.1 m/s; ~25 s.

    Motion along the sensor's Y axis (rail along world +y), sensor mounted with a small
    tilt (roll 2.5°, pitch -1.5°), 1.5 s rest at both ends and 0.5 s pauses between moves.
    """
    return linear_bench(rate_hz, name='paper_bench')


def tilted_steps(rate_hz: float = 512.0) -> Trajectory:
    """Other step sizes and speeds, steep mounting, rail not along a sensor axis."""
    u = np.array([math.cos(math.radians(60.0)), math.sin(math.radians(60.0)), 0.0])
    moves = [(0.05, 0.05, 0.5), (0.15, 0.15, 1.0), (0.20, 0.20, 1.5), (-0.40, 0.10, 0.8),
             (0.30, 0.25, 1.2), (-0.30, 0.05, 0.6)]
    segs = [hold(2.0)]
    for dist, speed, acc in moves:
        segs.append(Segment(displacement=tuple(dist * u), speed=speed, accel=acc))
        segs.append(hold(0.8))
    segs.append(hold(1.2))
    return build_trajectory(segs, rate_hz, mount_orientation(20.0, -15.0, 0.0), name='tilted_steps')


def square_2d(rate_hz: float = 512.0) -> Trajectory:
    """A 30 cm square in the horizontal plane, turning 90° on the spot at every corner,
    so each edge is driven along the sensor's own Y axis (a 2D path with heading changes)."""
    segs = [hold(2.0)]
    heading = math.radians(90.0)              # the sensor's Y axis starts along world +y
    for corner in range(4):
        u = (math.cos(heading), math.sin(heading), 0.0)
        segs.append(Segment(displacement=tuple(0.30 * np.array(u)), speed=0.10, accel=1.0))
        segs.append(hold(0.8))
        segs.append(turn((0, 0, 1), 90.0, rate_dps=60.0, accel_dps2=240.0, is_step=False))
        segs.append(hold(0.8))
        heading += math.radians(90.0)
    segs.append(hold(1.2))
    return build_trajectory(segs, rate_hz, mount_orientation(2.0, 1.0, 0.0), name='square_2d')


def long_static(rate_hz: float = 512.0) -> Trajectory:
    """60 s at rest, slightly tilted: drift, bias estimation and false-motion check."""
    return build_trajectory([hold(60.0)], rate_hz, mount_orientation(4.0, -3.0, 0.0),
                            name='long_static')


def rotation_sweep(rate_hz: float = 512.0) -> Trajectory:
    """Rotations about each body axis (±60° roll and pitch, a full yaw turn), no translation."""
    segs = [hold(2.0)]
    for axis, angle in (((1, 0, 0), 60.0), ((1, 0, 0), -60.0), ((0, 1, 0), 60.0),
                        ((0, 1, 0), -60.0), ((0, 0, 1), 180.0), ((0, 0, 1), 180.0),
                        ((1, 1, 0), 45.0), ((1, 1, 0), -45.0)):
        segs.append(turn(axis, angle, rate_dps=90.0, accel_dps2=360.0, frame='body',
                         is_step=False))
        segs.append(hold(1.0))
    segs.append(hold(1.0))
    return build_trajectory(segs, rate_hz, mount_orientation(0.0, 0.0, 0.0),
                            name='rotation_sweep')


def vertical_steps(rate_hz: float = 512.0) -> Trajectory:
    """Lift: 3 x 10 cm up and 30 cm down, twice (motion along gravity)."""
    segs = [hold(1.5)]
    for _ in range(2):
        for acc in (1.0, 0.6, 1.4):
            segs.append(Segment(displacement=(0.0, 0.0, 0.10), speed=0.10, accel=acc))
            segs.append(hold(0.6))
        segs.append(Segment(displacement=(0.0, 0.0, -0.30), speed=0.10, accel=0.9))
        segs.append(hold(0.6))
    segs.append(hold(1.0))
    return build_trajectory(segs, rate_hz, mount_orientation(-3.0, 2.0, 0.0),
                            name='vertical_steps')


def fast_bench(rate_hz: float = 512.0) -> Trajectory:
    """The paper's profile at 0.3 m/s with 20 cm steps (faster, sharper)."""
    return linear_bench(rate_hz, step_m=0.20, speed=0.30, accels=(1.5, 1.2, 1.4, 1.0, 1.5),
                        mount_rpy_deg=(-4.0, 3.0, 0.0), name='fast_bench')


def walk_level(rate_hz: float = 512.0) -> Trajectory:
    """A foot-mounted sensor: 12 strides of 1.35 m on the level, in a straight line."""
    return motions.walk(rate_hz, kind='level')


def walk_stairs(rate_hz: float = 512.0) -> Trajectory:
    """A foot-mounted sensor: level, up a stair (five strides of two 0.17 m steps), a landing,
    down again, level."""
    return motions.walk(rate_hz, kind='stairs')


SCENARIOS: Dict[str, Callable[[float], Trajectory]] = {
    'paper_bench': paper_bench,
    'tilted_steps': tilted_steps,
    'fast_bench': fast_bench,
    'square_2d': square_2d,
    'vertical_steps': vertical_steps,
    'long_static': long_static,
    'rotation_sweep': rotation_sweep,
    'calibration_dance': motions.calibration_dance,
    'hand_held': motions.hand_held,
    'oscillation': motions.oscillation,
    'walk_level': walk_level,
    'walk_stairs': walk_stairs,
}


def describe(name: str) -> str:
    """First paragraph of the scenario's docstring, on one line."""
    doc = (SCENARIOS[name].__doc__ or '').strip().split('\n\n')[0]
    return ' '.join(line.strip() for line in doc.splitlines())
