"""Levelling at rest with accelerometer-bias estimation (the kernel's levelling.py), on truth."""
import math
from dataclasses import replace

import numpy as np
import pytest

from imu_position import quaternion as Q
from imu_position.fusion.kernel import levelling
from imu_position.fusion.batch import run_batch
from imu_position.fusion.pipeline import PositionPipeline
from imu_position.evaluation import orientation_errors
from imu_position.simulation import XimuSensorModel, simulate
from imu_position.simulation.trajectory import build_trajectory, hold, mount_orientation, turn
from kernel_helpers import ENGINES, kernel_fn, state_record

G = 9.80665
RATE = 128.0
# the levelling filter is the complementary filter's (with vqf the attitude engine has the tilt);
# these gantry turns rest 1.5 s, so the gyro bias is learnt from rests of 0.5 s (as the rail
# profile's 0.4 s for the bench's pauses)
OWN = {'filter_type': 'complementary', 'bias_rest_time': 0.5}


class Levelling:
    """The kernel's levelling filter on one engine, with the default parameters (g, prior
    0.2 m/s², model error 0.1 m/s²/rad, horizon 10 s)."""

    def __init__(self, engine):
        s = state_record(engine)
        self.lev, self.p, self.align = s.levelling, s.params, s.align
        self._fn = {name: kernel_fn(getattr(levelling, name), engine)
                    for name in ('init', 'add_rest_sample', 'apply_step', 'end_rest', 'moving')}
        self._fn['init'](self.lev, self.p)

    @property
    def bias(self):
        return np.array(self.lev.bias, dtype=float)

    def add_rest_sample(self, dt, ax, ay, az, q):
        """The rest sample; q with the update applied if one was due."""
        self._fn['add_rest_sample'](self.lev, self.p, dt, ax, ay, az, *q)
        if not self.lev.has_step:
            return q
        # (use_mag: the plain tilt exp(step) ⊗ q, no alignment heading reference here)
        return self._fn['apply_step'](self.lev, self.align, True, *q)

    def end_rest(self, q):
        self._fn['end_rest'](self.lev, *q)

    def moving(self, dt, q, wx, wy, wz):
        self._fn['moving'](self.lev, dt, *q, wx, wy, wz)


def _rest(lev, q, up_true, bias, seconds, rng, noise=0.05):
    """Feed `seconds` of at-rest readings g·up + bias + noise; returns the corrected attitude."""
    dt = 1.0 / RATE
    for _ in range(int(seconds * RATE)):
        a = G * up_true + bias + rng.normal(0.0, noise, 3)
        q = lev.add_rest_sample(dt, *a, q)
    return q


def _tilt_deg(q, up_true):
    up = np.array(Q.rotate_inverse(q, (0.0, 0.0, 1.0)))
    return math.degrees(math.acos(min(1.0, float(up @ up_true))))


@pytest.mark.parametrize('engine', ENGINES)
def test_one_attitude_levels_on_the_accelerometer_and_leaves_the_bias_alone(engine):
    """At one attitude the horizontal bias is unobservable: the tilt follows the accelerometer
    (error = the bias angle, as for any filter) and the bias estimate takes only the part along
    gravity."""
    rng = np.random.default_rng(1)
    q_true = Q.from_euler_zyx(0.0, math.radians(4.0), math.radians(-3.0))
    up = np.array(Q.rotate_inverse(q_true, (0.0, 0.0, 1.0)))
    bias = np.array([0.15, -0.10, 0.08])
    lev = Levelling(engine)
    q = _rest(lev, q_true, up, bias, 2.0, rng)
    expected = math.degrees(math.asin(np.linalg.norm(bias - (bias @ up) * up) / G))
    assert _tilt_deg(q, up) == pytest.approx(expected, abs=0.05)
    b = lev.bias
    assert abs(b @ up - bias @ up) < 0.02                  # along gravity: measured
    assert np.linalg.norm(b - (b @ up) * up) < 0.01       # across: left at the prior (0)


@pytest.mark.parametrize('engine', ENGINES)
def test_a_yaw_turn_reveals_the_horizontal_bias(engine):
    """Rest, exact 90° yaw turns, rest: the bias fixed in the sensor frame moves in the world
    frame, so it separates from the tilt; the tilt error drops well below the bias angle."""
    rng = np.random.default_rng(2)
    q_true = Q.from_euler_zyx(0.0, math.radians(2.0), math.radians(1.0))
    up = np.array(Q.rotate_inverse(q_true, (0.0, 0.0, 1.0)))
    bias = np.array([0.2, -0.15, 0.05])
    lev = Levelling(engine)
    q = _rest(lev, q_true, up, bias, 1.0, rng)
    floor = _tilt_deg(q, up)
    assert floor > 1.2
    yaw90 = Q.from_rotation_vector(0.0, 0.0, math.pi / 2)
    for _ in range(3):
        lev.end_rest(q)
        # a yaw about the world vertical; the gyro reads it exactly, as a body-frame turn
        body_turn = Q.multiply(Q.conjugate(q_true), Q.multiply(yaw90, q_true))
        q_true = Q.multiply(yaw90, q_true)
        q = Q.normalize(Q.multiply(q, body_turn))
        for _ in range(int(1.5 * RATE)):
            lev.moving(1.0 / RATE, q, 0.0, 0.0, math.pi / 3)   # (attitude held for brevity)
        q = _rest(lev, q_true, np.array(Q.rotate_inverse(q_true, (0.0, 0.0, 1.0))), bias, 1.0,
                  rng)
    up = np.array(Q.rotate_inverse(q_true, (0.0, 0.0, 1.0)))
    # (each turn may itself have tilted the estimate by the gyro's cross-axis error, 0.5 % of
    # the angle, so one turn does not settle it; three bring it to under half)
    assert _tilt_deg(q, up) < 0.5 * floor
    b = lev.bias
    across = lambda v: v - (v @ up) * up
    assert np.linalg.norm(across(b - bias)) < 0.5 * np.linalg.norm(across(bias))


def _square_of_turns(rate):
    """A gantry turning 90° on the spot four times, with rests (no translation)."""
    segs = [hold(2.0)]
    for _ in range(4):
        segs.append(turn((0, 0, 1), 90.0, rate_dps=60.0, accel_dps2=240.0, is_step=False))
        segs.append(hold(1.5))
    return build_trajectory(segs, rate, mount_orientation(2.0, 1.0, 0.0), name='turns')


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_turning_on_the_spot_gets_below_the_accelerometer_bias_floor(seed):
    """The x-IMU model with a 30 mg accelerometer bias: levelling on the accelerometer alone
    (accel_bias_estimation false, the old behaviour) keeps a tilt error of about the bias angle;
    the default learns the bias from the turns and ends well below it, and says so in the
    published covariance."""
    model = replace(XimuSensorModel(), accel_bias_sigma=0.03)
    sim = simulate(_square_of_turns(RATE), seed=seed, model=model)
    last_rest = sim.truth.t > sim.truth.t[-1] - 1.0
    old = run_batch(sim.log, {**OWN, 'accel_bias_estimation': False})
    new = run_batch(sim.log, OWN)
    tilt_old, _ = orientation_errors(old.orientation[last_rest], sim.truth.orientation[last_rest])
    tilt_new, _ = orientation_errors(new.orientation[last_rest], sim.truth.orientation[last_rest])
    bias = np.asarray(sim.meta['errors']['accel_bias']) * G
    up = np.array(Q.rotate_inverse(tuple(sim.truth.orientation[-1]), (0.0, 0.0, 1.0)))
    floor = math.degrees(np.linalg.norm(bias - (bias @ up) * up) / G)
    assert tilt_old.mean() > 0.6 * floor
    assert tilt_new.mean() < max(0.4 * floor, 0.35)
    assert tilt_new.mean() < 0.6 * tilt_old.mean()

    pipe = PositionPipeline(OWN)
    covs = []
    for s in sim.log.samples():
        est = pipe.update(s)
        covs.append(est.orientation_covariance[0, 0])
    assert math.degrees(math.sqrt(covs[int(1.9 * RATE)])) > 0.9       # before any turn
    assert math.degrees(math.sqrt(covs[-1])) < 0.7                     # after four


def test_levelling_off_and_on_agree_where_nothing_turns():
    """Without turns the bias is unobservable: the levelling filter gives the same tilt as
    levelling on the at-rest mean (within noise), on a tilted static log."""
    sim = simulate('long_static', seed=3, rate_hz=RATE)
    n = int(20 * RATE)
    from imu_position.data import ImuLog
    log = ImuLog(sim.log.t[:n], sim.log.gyro[:n], sim.log.accel[:n], sim.log.mag[:n], RATE)
    old = run_batch(log, {**OWN, 'accel_bias_estimation': False})
    new = run_batch(log, OWN)
    sel = slice(int(2 * RATE), n)
    t_old, _ = orientation_errors(old.orientation[sel], sim.truth.orientation[:n][sel])
    t_new, _ = orientation_errors(new.orientation[sel], sim.truth.orientation[:n][sel])
    assert abs(t_new.mean() - t_old.mean()) < 0.05
    assert np.allclose(new.position, 0.0, atol=1e-3)


def test_better_up_also_corrects_the_alignment_heading():
    """Without a magnetometer, heading 0 is defined by the alignment (sensor x's horizontal
    projection along world +x). At a steep mounting a biased up puts that reference off too;
    once the turns reveal the bias, the heading gets corrected with the tilt. Gyro errors are off,
    so what is left is that reference error."""
    model = replace(XimuSensorModel(), accel_bias_sigma=0.03, gyro_scale_sigma=0.0,
                    gyro_misalignment_sigma=0.0, gyro_bias_sigma=0.0, gyro_bias_instability=0.0)
    segs = [hold(2.0)]
    for _ in range(4):
        segs.append(turn((0, 0, 1), 90.0, rate_dps=60.0, accel_dps2=240.0, is_step=False))
        segs.append(hold(1.5))
    traj = build_trajectory(segs, RATE, mount_orientation(20.0, -15.0, 0.0), name='steep turns')
    errs_old, errs_new = [], []
    for seed in range(3):
        sim = simulate(traj, seed=seed, model=model)
        last_rest = sim.truth.t > sim.truth.t[-1] - 1.0
        # (a perfect gyro: learning its bias from 1.5 s rests would only add their noise)
        perfect = {**OWN, 'gyro_bias_estimation': False}
        for params, out in (({**perfect, 'accel_bias_estimation': False}, errs_old),
                            (perfect, errs_new)):
            r = run_batch(sim.log, params)
            _, heading = orientation_errors(r.orientation[last_rest],
                                            sim.truth.orientation[last_rest])
            out.append(np.sqrt(np.mean(heading ** 2)))
    assert np.mean(errs_old) > 0.2
    assert np.mean(errs_new) < 0.6 * np.mean(errs_old)
