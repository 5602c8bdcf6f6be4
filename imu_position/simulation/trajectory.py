"""Exact, smooth truth trajectories built from segments (holds, moves, rotations).

Every quantity is analytic, so the synthesised sensor signals are consistent with the
truth to machine precision:

* A move follows a smooth speed profile: a raised-cosine acceleration pulse
  a(τ) = A·sin²(πτ/Ta) up to the cruise speed V (Ta = 2V/A), a constant-velocity cruise,
  and the mirrored deceleration pulse. Acceleration is continuous and starts/ends at 0.
* A rotation turns about a fixed axis (in the world or the body frame) with the same
  profile applied to the angle, so the angular rate is smooth too.
* A segment may translate and rotate at once; both profiles then share one duration.

World frame ENU (x East, y North, z Up); orientation rotates sensor vectors into the
world frame; angular velocity is expressed in the sensor (body) frame, as a gyro reads it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import List, NamedTuple, Optional, Sequence

import numpy as np

from imu_position.errors import InputError
from imu_position.simulation import rotations as rot


class Step(NamedTuple):
    """One translation of the scenario, for scoring (positions in world frame, m)."""

    t_start: float
    t_end: float
    start_position: np.ndarray
    end_position: np.ndarray

    @property
    def displacement(self) -> np.ndarray:
        return np.asarray(self.end_position) - np.asarray(self.start_position)

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start


@dataclass
class Trajectory:
    t: np.ndarray                 # (N,) s from 0
    position: np.ndarray          # (N, 3) m, world
    velocity: np.ndarray          # (N, 3) m/s, world
    acceleration: np.ndarray      # (N, 3) m/s^2, world (kinematic, without gravity)
    orientation: np.ndarray       # (N, 4) w, x, y, z; sensor -> world
    angular_velocity: np.ndarray  # (N, 3) rad/s, sensor frame
    steps: List[Step] = field(default_factory=list)
    name: str = ''

    @property
    def rate_hz(self) -> float:
        return 1.0 / float(self.t[1] - self.t[0]) if len(self.t) > 1 else float('nan')

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def stationary(self, speed_eps: float = 1e-9, rate_eps: float = 1e-9) -> np.ndarray:
        """True where the sensor neither translates nor rotates."""
        return ((np.linalg.norm(self.velocity, axis=1) <= speed_eps)
                & (np.linalg.norm(self.acceleration, axis=1) <= speed_eps)
                & (np.linalg.norm(self.angular_velocity, axis=1) <= rate_eps))


# --------------------------------------------------------------------------- profiles

@dataclass(frozen=True)
class SmoothProfile:
    """Scalar 0 -> distance in `duration`, raised-cosine ramps of length `ramp` each end."""

    distance: float
    duration: float
    ramp: float

    @staticmethod
    def natural(distance: float, speed: float, accel: float) -> 'SmoothProfile':
        """Cruise at `speed` with peak acceleration `accel`; slower if the distance is short."""
        distance = abs(distance)
        if distance == 0.0:
            return SmoothProfile(0.0, 0.0, 0.0)
        if speed <= 0 or accel <= 0:
            raise ValueError('speed and acceleration must be positive')
        ramp = 2.0 * speed / accel
        if distance < speed * ramp:           # no room to cruise: lower the peak speed
            speed = math.sqrt(accel * distance / 2.0)
            ramp = 2.0 * speed / accel
        return SmoothProfile(distance, distance / speed + ramp, ramp)

    def stretched(self, duration: float) -> 'SmoothProfile':
        """Same ramp length, longer cruise (lower speed and peak acceleration)."""
        if duration < self.duration - 1e-12:
            raise ValueError('can only stretch a profile')
        return SmoothProfile(self.distance, duration, self.ramp)

    @property
    def speed(self) -> float:
        return self.distance / (self.duration - self.ramp) if self.distance else 0.0

    @property
    def peak_accel(self) -> float:
        return 2.0 * self.speed / self.ramp if self.distance else 0.0

    def evaluate(self, tau: np.ndarray):
        """(s, s', s'') at times tau in [0, duration]."""
        tau = np.clip(np.asarray(tau, dtype=float), 0.0, self.duration)
        s = np.zeros_like(tau)
        ds = np.zeros_like(tau)
        dds = np.zeros_like(tau)
        if self.distance == 0.0:
            return s, ds, dds
        v, a, ta, d, T = self.speed, self.peak_accel, self.ramp, self.distance, self.duration

        def ramp_up(x):
            w = 2.0 * math.pi / ta
            acc = a * np.sin(math.pi * x / ta) ** 2
            vel = a * (x / 2.0 - np.sin(w * x) / (2.0 * w))
            pos = a * (x * x / 4.0 + (np.cos(w * x) - 1.0) / (2.0 * w * w))
            return pos, vel, acc

        up = tau < ta
        down = tau > T - ta
        mid = ~(up | down)
        p, vv, aa = ramp_up(tau[up])
        s[up], ds[up], dds[up] = p, vv, aa
        s[mid] = v * ta / 2.0 + v * (tau[mid] - ta)
        ds[mid] = v
        p, vv, aa = ramp_up(T - tau[down])
        s[down], ds[down], dds[down] = d - p, vv, -aa
        return s, ds, dds


# --------------------------------------------------------------------------- segments

@dataclass(frozen=True)
class Segment:
    """A hold, a move, a rotation, or a move with a simultaneous rotation.

    displacement: world-frame translation (m). axis/angle: rotation, in `frame`
    ('world' or 'body'). A pure hold has a duration and nothing else.
    """

    duration: float = 0.0
    displacement: Sequence[float] = (0.0, 0.0, 0.0)
    speed: float = 0.1            # m/s cruise
    accel: float = 1.0            # m/s^2 peak
    axis: Sequence[float] = (0.0, 0.0, 1.0)
    angle: float = 0.0            # rad
    rate: float = math.radians(45.0)      # rad/s cruise
    angular_accel: float = math.radians(180.0)  # rad/s^2 peak
    frame: str = 'world'
    is_step: bool = True          # score this move as a step

    def profiles(self):
        d = np.asarray(self.displacement, dtype=float)
        lin = SmoothProfile.natural(float(np.linalg.norm(d)), self.speed, self.accel)
        ang = SmoothProfile.natural(abs(self.angle), self.rate, self.angular_accel)
        total = max(self.duration, lin.duration, ang.duration)
        if lin.distance:
            lin = lin.stretched(total)
        if ang.distance:
            ang = ang.stretched(total)
        return total, lin, ang


def hold(duration: float) -> Segment:
    return Segment(duration=duration)


def move(dx: float, dy: float, dz: float = 0.0, speed: float = 0.1, accel: float = 1.0,
         **kw) -> Segment:
    return Segment(displacement=(dx, dy, dz), speed=speed, accel=accel, **kw)


def turn(axis, angle_deg: float, rate_dps: float = 45.0, accel_dps2: float = 180.0,
         frame: str = 'world', **kw) -> Segment:
    return Segment(axis=tuple(axis), angle=math.radians(angle_deg), rate=math.radians(rate_dps),
                   angular_accel=math.radians(accel_dps2), frame=frame, **kw)


# Every sample of a simulation is held in memory (about 1 kB each, log and truth), so the
# size is bounded before anything is allocated: a typo (a waypoint at 1e12 m, a speed of
# 1e-9 m/s) is one clear line, not a MemoryError after minutes.
MAX_DURATION_S = 86_400.0         # one day
MAX_SAMPLES = 10_000_000          # about 10 GB; 5.4 h at 512 Hz


def check_size(duration: float, rate_hz: float) -> None:
    """InputError when a trajectory of `duration` s at `rate_hz` is too large to simulate."""
    if not math.isfinite(duration) or duration > MAX_DURATION_S:
        raise InputError(f'the trajectory would last {duration:.4g} s: longer than the '
                         f'bound of the simulator, one day ({MAX_DURATION_S:g} s); check the '
                         'distances, speed and pauses')
    samples = duration * rate_hz
    if samples > MAX_SAMPLES:
        raise InputError(f'the trajectory would have {samples:.4g} samples ({duration:.4g} s '
                         f'at {rate_hz:g} Hz): more than the simulator holds in memory '
                         f'({MAX_SAMPLES:g} samples, about 1 kB each); simulate a shorter or '
                         'slower-sampled piece')


def build_trajectory(segments: Sequence[Segment], rate_hz: float,
                     initial_orientation: Optional[np.ndarray] = None,
                     initial_position=(0.0, 0.0, 0.0), name: str = '') -> Trajectory:
    """Sample the segments at rate_hz, from t = 0 to the end of the last segment."""
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise ValueError('rate_hz must be positive')
    q0 = (np.array([1.0, 0.0, 0.0, 0.0]) if initial_orientation is None
          else rot.normalize(np.asarray(initial_orientation, dtype=float)))
    p0 = np.asarray(initial_position, dtype=float)

    plan = []
    t_cursor = 0.0
    for seg in segments:
        if seg.frame not in ('world', 'body'):
            raise ValueError(f"segment frame must be 'world' or 'body', got {seg.frame!r}")
        total, lin, ang = seg.profiles()
        plan.append((t_cursor, total, seg, lin, ang))
        t_cursor += total
    check_size(t_cursor, rate_hz)
    n = int(math.floor(t_cursor * rate_hz + 1e-9)) + 1
    t = np.arange(n) / rate_hz

    pos = np.tile(p0, (n, 1))
    vel = np.zeros((n, 3))
    acc = np.zeros((n, 3))
    quat = np.tile(q0, (n, 1))
    omega = np.zeros((n, 3))
    steps: List[Step] = []

    p_start, q_start = p0.copy(), q0.copy()
    for i, (t0, total, seg, lin, ang) in enumerate(plan):
        last = i == len(plan) - 1
        mask = (t >= t0 - 1e-12) & ((t < t0 + total - 1e-12) | last)
        tau = t[mask] - t0
        d = np.asarray(seg.displacement, dtype=float)
        dist = np.linalg.norm(d)
        if dist > 0:
            u = d / dist
            s, ds, dds = lin.evaluate(tau)
            pos[mask] = p_start + s[:, None] * u
            vel[mask] = ds[:, None] * u
            acc[mask] = dds[:, None] * u
            if seg.is_step:
                steps.append(Step(t0, t0 + total, p_start.copy(), p_start + d))
        else:
            pos[mask] = p_start
        if seg.angle != 0.0:
            axis = np.asarray(seg.axis, dtype=float)
            axis = axis / np.linalg.norm(axis)
            phi, dphi, _ = ang.evaluate(tau)
            phi *= math.copysign(1.0, seg.angle)
            dphi *= math.copysign(1.0, seg.angle)
            dq = rot.from_axis_angle(axis, phi)
            if seg.frame == 'world':
                q = rot.multiply(dq, q_start)
                quat[mask] = q
                omega[mask] = rot.rotate_inverse(q, dphi[:, None] * axis)
            else:
                quat[mask] = rot.multiply(q_start, dq)
                omega[mask] = dphi[:, None] * axis
            end_dq = rot.from_axis_angle(axis, seg.angle)
            q_end = rot.multiply(end_dq, q_start) if seg.frame == 'world' else rot.multiply(q_start, end_dq)
        else:
            quat[mask] = q_start
            q_end = q_start
        p_start = p_start + d
        q_start = rot.normalize(q_end)
    # Canonical sign (w >= 0) so truth and estimates compare without sign flips.
    quat = np.where(quat[:, :1] < 0, -quat, quat)
    return Trajectory(t, pos, vel, acc, quat, omega, steps, name)


def mount_orientation(roll_deg: float = 0.0, pitch_deg: float = 0.0,
                      yaw_deg: float = 0.0) -> np.ndarray:
    """Sensor -> world quaternion for a ZYX mounting; yaw 0 = sensor x projects onto world +x."""
    return rot.from_euler_zyx(math.radians(roll_deg), math.radians(pitch_deg), math.radians(yaw_deg))


def from_waypoints(waypoints: Sequence[Sequence[float]], rate_hz: float, speed: float = 0.1,
                   accel: float = 1.0, pause: float = 1.0, initial_rest: float = 2.0,
                   final_rest: float = 2.0, mount_rpy_deg=(0.0, 0.0, 0.0),
                   name: str = '') -> Trajectory:
    """Straight smooth moves between consecutive waypoints (world, m), resting in between."""
    pts = [np.asarray(p, dtype=float) for p in waypoints]
    if len(pts) < 2:
        raise ValueError('need at least two waypoints')
    segs = [hold(initial_rest)]
    for k in range(1, len(pts)):
        segs.append(Segment(displacement=tuple(pts[k] - pts[k - 1]), speed=speed, accel=accel))
        segs.append(hold(pause if k < len(pts) - 1 else final_rest))
    return build_trajectory(segs, rate_hz, mount_orientation(*mount_rpy_deg), pts[0], name)


def specific_force(traj: Trajectory, g: float = 9.80665) -> np.ndarray:
    """What an ideal accelerometer reads (sensor frame): R^T (a_world + g·e_z), ENU."""
    return rot.rotate_inverse(traj.orientation, traj.acceleration + np.array([0.0, 0.0, g]))
