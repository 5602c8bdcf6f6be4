"""Truth trajectories for motions unlike the bench: a hand that turns the sensor, continuous
oscillation about a fixed centre, and a foot that walks (on the level and on stairs).

Each builder is deterministic for its `variant` (the seed of a simulation only draws sensor
errors), starts at rest with ZYX yaw 0 (the package's initial-heading convention) and ends at
rest. Position, velocity, acceleration, orientation and angular velocity are analytic and
consistent with each other, as in trajectory.py.
"""
from __future__ import annotations

import math
from typing import List, Tuple

import numpy as np

from imu_position.simulation import rotations as rot
from imu_position.simulation.trajectory import (Segment, SmoothProfile, Step, Trajectory,
                                                build_trajectory, hold, mount_orientation)


def _random_axis(rng: np.random.Generator) -> Tuple[float, float, float]:
    v = rng.normal(size=3)
    return tuple(v / np.linalg.norm(v))


def _bell(duration: float, shift, axis, angle: float) -> Segment:
    """A turn about a body axis with a hand movement, both bell-shaped (sin² acceleration up,
    then down; no cruise) over `duration`: peak rate 2·angle/duration."""
    distance = float(np.linalg.norm(shift))
    return Segment(duration=duration, displacement=tuple(shift),
                   speed=max(2.0 * distance / duration, 1e-9),
                   accel=max(8.0 * distance / duration ** 2, 1e-9), axis=tuple(axis),
                   angle=angle, rate=2.0 * angle / duration,
                   angular_accel=8.0 * angle / duration ** 2, frame='body', is_step=False)


def _envelope(t: np.ndarray, start: float, end: float, ramp: float = 0.5):
    """1 between start + ramp and end - ramp, smooth ramps, 0 outside; with derivatives."""
    up, dup, ddup = _smooth_ramp(t - start, ramp)
    down, ddown, dddown = _smooth_ramp(t - (end - ramp), ramp)
    return up - down, dup - ddown, ddup - dddown


def with_hand_tremor(traj: Trajectory, rng: np.random.Generator, start: float,
                     end: float) -> Trajectory:
    """The trajectory as a hand holds it between `start` and `end` (picked up from a table
    and put down again): a slow sway (about 0.4° and 3 mm at 0.6-1.5 Hz) and a physiological
    tremor (about 0.05° and 0.05 mm at 8-11 Hz) on top, about random body axes and world
    directions. Exact: the tremor rotations compose as q ⊗ r1 ⊗ r2 about fixed body axes."""
    t = traj.t
    env, denv, ddenv = _envelope(t, start, end)
    components = [(math.radians(0.4), 0.003, 0.6, 1.5), (math.radians(0.05), 0.00005, 8.0, 11.0)]
    q = traj.orientation
    omega = traj.angular_velocity
    pos, vel, acc = traj.position.copy(), traj.velocity.copy(), traj.acceleration.copy()
    for angle, shift, f_lo, f_hi in components:
        f = rng.uniform(f_lo, f_hi)
        phase = rng.uniform(0.0, 2 * math.pi)
        w = 2 * math.pi * f
        s, c = np.sin(w * t + phase), np.cos(w * t + phase)
        x = env * s
        dx = denv * s + env * w * c
        ddx = ddenv * s + 2 * denv * w * c - env * w * w * s
        axis = np.asarray(_random_axis(rng))
        r = rot.from_axis_angle(axis, angle * x)
        # body rate of q ⊗ r: R(r)^T ω + the rate of r about its own fixed axis
        omega = rot.rotate_inverse(r, omega) + (angle * dx)[:, None] * axis
        q = rot.multiply(q, r)
        direction = np.asarray(_random_axis(rng))
        pos += shift * x[:, None] * direction
        vel += shift * dx[:, None] * direction
        acc += shift * ddx[:, None] * direction
    q = np.where(q[:, :1] < 0, -q, q)
    return Trajectory(t, pos, vel, acc, q, omega, traj.steps, traj.name)


def calibration_dance(rate_hz: float = 256.0, variant: int = 0) -> Trajectory:
    """What a user does to calibrate a magnetometer: 12 turns of 90-200° about random axes,
    about 1.5 s each, with 0.3 s pauses, the hand moving a few cm meanwhile; held by hand
    (sway and tremor) between a rest on a table at the start and at the end."""
    rng = np.random.default_rng(1000 + variant)
    segs: List[Segment] = [hold(2.0)]
    for _ in range(12):
        angle = math.radians(rng.uniform(90.0, 200.0))
        duration = rng.uniform(1.3, 1.7)
        shift = rng.normal(scale=0.03, size=3)
        segs.append(_bell(duration, shift, _random_axis(rng), angle))
        segs.append(hold(0.3))
    segs.append(hold(2.0))
    traj = build_trajectory(segs, rate_hz, mount_orientation(3.0, -2.0, 0.0),
                            name='calibration_dance')
    return with_hand_tremor(traj, rng, 1.5, traj.duration - 1.5)


def hand_held(rate_hz: float = 256.0, variant: int = 0) -> Trajectory:
    """A sensor turned by hand: 10 fast turns (peaks up to about 400 °/s) about random axes,
    each with a hand movement of 5-30 cm, and pauses of 0.5-2 s in between; held by hand
    (sway and tremor) between a rest on a table at the start and at the end."""
    rng = np.random.default_rng(2000 + variant)
    segs: List[Segment] = [hold(2.0)]
    for _ in range(10):
        angle = math.radians(rng.uniform(45.0, 180.0))
        duration = max(rng.uniform(0.6, 1.2), 2.0 * angle / math.radians(400.0))
        shift = rng.uniform(0.05, 0.30) * np.asarray(_random_axis(rng))
        segs.append(_bell(duration, shift, _random_axis(rng), angle))
        segs.append(hold(rng.uniform(0.5, 2.0)))
    segs.append(hold(2.0))
    traj = build_trajectory(segs, rate_hz, mount_orientation(-4.0, 6.0, 0.0), name='hand_held')
    return with_hand_tremor(traj, rng, 1.5, traj.duration - 1.5)


def _bump(tau: np.ndarray, duration: float):
    """sin²(π τ / T) on [0, T], zero outside, with its first two derivatives."""
    inside = (tau >= 0.0) & (tau <= duration)
    w = math.pi / duration
    s = np.where(inside, np.sin(w * tau) ** 2, 0.0)
    ds = np.where(inside, w * np.sin(2 * w * tau), 0.0)
    dds = np.where(inside, 2 * w * w * np.cos(2 * w * tau), 0.0)
    return s, ds, dds


def _smooth_bump(tau: np.ndarray, duration: float):
    """sin⁴(π τ / T) on [0, T]: a bump whose acceleration also starts and ends at zero."""
    s, ds, dds = _bump(tau, duration)
    return s * s, 2.0 * s * ds, 2.0 * (ds * ds + s * dds)


def _ramp(tau: np.ndarray, duration: float):
    """A smooth 0 -> 1 step over [0, T] (the integral of a sin² bump), with derivatives."""
    s, ds, dds = _bump(tau, duration)
    w = math.pi / duration
    clipped = np.clip(tau, 0.0, duration)
    value = (clipped - np.sin(2 * w * clipped) / (2 * w)) / duration
    return value, 2.0 * s / duration, 2.0 * ds / duration


def _smooth_ramp(tau: np.ndarray, duration: float):
    """A smoother 0 -> 1 step over [0, T] (the integral of a sin⁴ bump), with derivatives."""
    s, ds, dds = _smooth_bump(tau, duration)
    w = math.pi / duration
    x = np.clip(tau, 0.0, duration)
    integral = 3.0 * x / 8.0 - np.sin(2 * w * x) / (4 * w) + np.sin(4 * w * x) / (32 * w)
    k = 8.0 / (3.0 * duration)
    return k * integral, k * s, k * ds


def oscillation(rate_hz: float = 256.0, variant: int = 0, amplitude: float = 0.05,
                f_start: float = 1.0, f_end: float = 2.0, duration: float = 10.0,
                rest: float = 3.0) -> Trajectory:
    """Continuous oscillation about a fixed centre: ±`amplitude` m along a horizontal line,
    its frequency sweeping f_start -> f_end Hz over `duration` s (ramped in and out over 0.5 s),
    with a small rocking (±3°) at the same frequency; rest before and after."""
    rng = np.random.default_rng(3000 + variant)
    heading = rng.uniform(0.0, 2 * math.pi) if variant else 0.0
    line = np.array([math.cos(heading), math.sin(heading), 0.0])
    rock_axis = np.cross([0.0, 0.0, 1.0], line)
    n = int(math.floor((2 * rest + duration) * rate_hz)) + 1
    t = np.arange(n) / rate_hz
    tau = t - rest
    inside = (tau >= 0.0) & (tau <= duration)
    k = (f_end - f_start) / duration
    tc = np.clip(tau, 0.0, duration)
    phase = 2 * math.pi * (f_start * tc + 0.5 * k * tc * tc)
    dphase = np.where(inside, 2 * math.pi * (f_start + k * tc), 0.0)
    ddphase = np.where(inside, 2 * math.pi * k, 0.0)
    ramp_s = 0.5
    up, dup, ddup = _ramp(tau, ramp_s)
    down, ddown, dddown = _ramp(tau - (duration - ramp_s), ramp_s)
    env, denv, ddenv = up - down, dup - ddown, ddup - dddown
    s, c = np.sin(phase), np.cos(phase)
    x = env * s
    dx = denv * s + env * c * dphase
    ddx = ddenv * s + 2 * denv * c * dphase + env * (-s * dphase ** 2 + c * ddphase)
    pos = amplitude * x[:, None] * line
    vel = amplitude * dx[:, None] * line
    acc = amplitude * ddx[:, None] * line
    rock = math.radians(3.0)
    theta, dtheta = rock * x, rock * dx
    q_mount = mount_orientation(2.0, -3.0, 0.0)
    q = rot.multiply(rot.from_axis_angle(rock_axis, theta), q_mount)
    omega = rot.rotate_inverse(q, dtheta[:, None] * rock_axis)
    q = np.where(q[:, :1] < 0, -q, q)
    return Trajectory(t, pos, vel, acc, q, omega, [], 'oscillation')


# A stride of a foot: lift-off, swing, heel strike; the other foot's stride is the stance.
STANCE_S = 0.55
SWING_S = 0.75
TOE_OFF_PITCH = math.radians(35.0)      # toes down at push-off
HEEL_STRIKE_PITCH = math.radians(20.0)  # toes up before the heel lands


def _stride_plan(kind: str) -> List[Tuple[float, float, float]]:
    """(horizontal length m, rise m, clearance m) for each stride of a walk."""
    level = (1.35, 0.0, 0.10)
    up, down = (0.60, 0.34, 0.12), (0.60, -0.34, 0.08)   # two 0.17 m steps per stride
    if kind == 'level':
        return [level] * 12
    if kind == 'stairs':
        return [level] * 4 + [up] * 5 + [level] * 3 + [down] * 5 + [level] * 3
    raise ValueError(f'unknown walk {kind!r}')


def random_gait(rng: np.random.Generator) -> dict:
    """walk()'s gait and mounting drawn from wide ranges, for walks nobody tuned on: stance
    0.25-0.7 s, swing 0.45-0.9 s, toe-off 20-50°, heel strike 10-30°, the sensor rolled and
    pitched up to ±20° on the shoe at any yaw."""
    return dict(stance_s=float(rng.uniform(0.25, 0.7)), swing_s=float(rng.uniform(0.45, 0.9)),
                toe_off_pitch_deg=float(rng.uniform(20, 50)),
                heel_strike_pitch_deg=float(rng.uniform(10, 30)),
                mount_rpy_deg=(float(rng.uniform(-20, 20)), float(rng.uniform(-20, 20)),
                               float(rng.uniform(-180, 180))))


def walk(rate_hz: float = 256.0, variant: int = 0, kind: str = 'stairs',
         stance_s: float = STANCE_S, swing_s: float = SWING_S,
         toe_off_pitch_deg: float = math.degrees(TOE_OFF_PITCH),
         heel_strike_pitch_deg: float = math.degrees(HEEL_STRIKE_PITCH),
         mount_rpy_deg: Tuple[float, float, float] = (4.0, -8.0, 0.0)) -> Trajectory:
    """A sensor on a shoe: strides of a walk in a straight line (kind 'level': 12 strides of
    1.35 m; 'stairs': level, five strides up a stair of 0.17 m steps, a landing, five strides
    down, level), the foot pitching at push-off and before heel strike. Each stride is a step
    of the truth (from one stance to the next), for scoring. The gait (stance and swing
    durations, the foot's pitch) and the mounting are arguments, for walks unlike these."""
    rng = np.random.default_rng(4000 + variant)
    plan = _stride_plan(kind)
    rest = 2.0
    swings = swing_s * rng.uniform(0.93, 1.07, len(plan))
    stances = stance_s * rng.uniform(0.9, 1.1, len(plan))
    starts = rest + np.concatenate([[0.0], np.cumsum(swings + stances)[:-1]])
    total = starts[-1] + swings[-1] + rest
    n = int(math.floor(total * rate_hz)) + 1
    t = np.arange(n) / rate_hz
    pos = np.zeros((n, 3))
    vel = np.zeros((n, 3))
    acc = np.zeros((n, 3))
    pitch = np.zeros(n)
    dpitch = np.zeros(n)
    steps: List[Step] = []
    start = np.zeros(3)
    toe_off, heel_strike = math.radians(toe_off_pitch_deg), math.radians(heel_strike_pitch_deg)
    for (length, rise, clearance), t0, swing in zip(plan, starts, swings):
        tau = t - t0
        moving = (tau >= 0.0) & (tau <= swing)
        # bell-shaped speed: a sin² acceleration, then the mirrored deceleration
        s, ds, dds = SmoothProfile(length, swing, swing / 2.0).evaluate(tau)
        ds, dds = np.where(moving, ds, 0.0), np.where(moving, dds, 0.0)
        lift, dlift, ddlift = _smooth_bump(tau, swing)
        climb, dclimb, ddclimb = _smooth_ramp(tau - 0.1 * swing, 0.8 * swing)
        pos[:, 0] += s
        pos[:, 2] += clearance * lift + rise * climb
        vel[:, 0] += ds
        vel[:, 2] += clearance * dlift + rise * dclimb
        acc[:, 0] += dds
        acc[:, 2] += clearance * ddlift + rise * ddclimb
        # toes down at push-off (first half of the swing), up before the heel lands; the two
        # overlap, so the foot turns all through the swing, as a real one does
        p1, dp1, _ = _bump(tau, 0.5 * swing)
        p2, dp2, _ = _bump(tau - 0.35 * swing, 0.65 * swing)
        pitch += toe_off * p1 - heel_strike * p2
        dpitch += toe_off * dp1 - heel_strike * dp2
        end = start + np.array([length, 0.0, rise])
        steps.append(Step(t0, t0 + swing, start.copy(), end))
        start = end
    q_mount = mount_orientation(*mount_rpy_deg)
    y_axis = np.array([0.0, 1.0, 0.0])
    q = rot.multiply(rot.from_axis_angle(y_axis, pitch), q_mount)
    omega = rot.rotate_inverse(q, dpitch[:, None] * y_axis)
    q = np.where(q[:, :1] < 0, -q, q)
    return Trajectory(t, pos, vel, acc, q, omega, steps, f'walk_{kind}')
