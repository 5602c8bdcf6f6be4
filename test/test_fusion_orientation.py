"""Orientation: quaternion helpers, stationary attitudes in ENU and NED, constant rotation, filters."""
import math

import numpy as np
import pytest

from imu_position.data import ImuSample
from imu_position import quaternion as Q
from imu_position.fusion.batch import run_batch
from imu_position.fusion.kernel import frames, orientation, quaternion as kq
from imu_position.fusion.kernel.choices import COMPLEMENTARY, WORLD_FRAMES
from imu_position.fusion.pipeline import PositionPipeline
from kernel_helpers import ENGINES, kernel_fn, state_record
from test_fusion_synth import G, constant_rotation, linear_moves

ATTITUDES = [  # (yaw, pitch, roll) in degrees; yaw 0 = the project's initial-heading convention
    (0.0, 0.0, 0.0), (0.0, 20.0, -10.0), (0.0, -45.0, 30.0), (0.0, 5.0, 170.0),
    (0.0, 80.0, 0.0), (0.0, 0.0, -90.0)]


def q_deg(yaw, pitch, roll):
    return Q.from_euler_zyx(math.radians(yaw), math.radians(pitch), math.radians(roll))


def test_quaternion_basics():
    q = q_deg(30, 20, 10)
    v = (0.3, -1.2, 2.0)
    back = Q.rotate_inverse(q, Q.rotate(q, v))
    assert np.allclose(back, v)
    assert np.allclose(Q.to_matrix(q) @ np.array(v), Q.rotate(q, v))
    assert np.allclose(Q.from_matrix(Q.to_matrix(q)), q)
    yaw, pitch, roll = Q.to_euler_zyx(q)
    assert np.allclose(np.degrees([yaw, pitch, roll]), [30, 20, 10])
    r = Q.from_rotation_vector(0.1, -0.2, 0.3)
    assert np.allclose(Q.to_rotation_vector(r), (0.1, -0.2, 0.3))
    qa = np.array([q, r])
    va = np.array([v, v])
    assert np.allclose(Q.rotate_array(qa, va)[1], Q.rotate(r, v))


@pytest.mark.parametrize('engine', ENGINES)
@pytest.mark.parametrize('att', ATTITUDES)
def test_initial_attitude_matches_gravity_and_heading_convention(engine, att):
    q_true = q_deg(*att)
    accel = Q.rotate_inverse(q_true, (0.0, 0.0, G))
    q = kernel_fn(kq.initial_attitude, engine)(*accel, False, 0.0, 0.0, 0.0)
    up_s = Q.rotate(q, accel)
    assert np.allclose(up_s, (0.0, 0.0, G), atol=1e-9)
    if abs(att[1]) < 85:   # yaw is defined: sensor x projects onto world +x
        x_w = Q.rotate(q, (1.0, 0.0, 0.0))
        assert abs(x_w[1]) < 1e-9 and x_w[0] > 0
        assert Q.angle_between(q, q_true) < 1e-9


@pytest.mark.parametrize('filter_type', ['complementary', 'mahony', 'madgwick'])
@pytest.mark.parametrize('frame', ['enu', 'ned'])
@pytest.mark.parametrize('att', ATTITUDES[:4])
def test_stationary_attitudes_enu_and_ned(filter_type, frame, att):
    """At rest with noise and gyro bias: orientation equals truth in the chosen frame, position stays 0."""
    q_true = q_deg(*att)
    log, truth = linear_moves([], lead=3.0, q_sensor=q_true, accel_noise=0.1, gyro_noise=0.003,
                              gyro_bias=(0.004, -0.003, 0.002), seed=1)
    res = run_batch(log, {'filter_type': filter_type, 'world_frame': frame})
    to_frame = kernel_fn(frames.orientation_to_frame, 'python')
    q_expect = to_frame(WORLD_FRAMES.index(frame), *q_true)
    err = Q.angle_between_array(res.orientation[len(log) // 2:], np.array(q_expect)[None, :])
    assert np.degrees(err).max() < 0.5, np.degrees(err).max()
    assert np.abs(res.position).max() < 1e-3
    assert res.stationary[-len(log) // 2:].all()
    # in NED the specific force at rest points along -z (up), in ENU along +z
    f_world = Q.rotate(tuple(res.orientation[-1]), tuple(log.accel[-1]))
    assert f_world[2] == pytest.approx(G if frame == 'enu' else -G, abs=0.3)


def test_ned_is_enu_with_axes_swapped():
    c = frames.Q_ENU_TO_NED
    assert c == Q.from_matrix(frames.C_ENU_TO_NED)
    assert np.allclose(Q.rotate(c, (1.0, 0.0, 0.0)), (0.0, 1.0, 0.0))   # East -> y
    assert np.allclose(Q.rotate(c, (0.0, 1.0, 0.0)), (1.0, 0.0, 0.0))   # North -> x
    assert np.allclose(Q.rotate(c, (0.0, 0.0, 1.0)), (0.0, 0.0, -1.0))  # Up -> -z


@pytest.mark.parametrize('rate_vec', [(0.0, 0.0, 1.0), (0.7, -0.4, 0.2), (3.0, 0.0, 0.0)])
def test_constant_rotation_matches_analytic(rate_vec):
    """Gyro integration by the rectangle rule against the exact rotation (no accel correction
    while turning: the pipeline gates it because the rotation is not stationary)."""
    log, truth = constant_rotation(rate_vec, duration=2.0, q0=q_deg(0, 10, -5))
    res = run_batch(log, {'alignment_time': 0.0})
    err = np.degrees(Q.angle_between_array(res.orientation, truth['orientation']))
    # first-order steps at 512 Hz: well below 0.1° after 2 s even at 3 rad/s
    assert err.max() < 0.1, err.max()


@pytest.mark.parametrize('engine', ENGINES)
def test_complementary_alpha_and_time_constant(engine):
    gain = kernel_fn(orientation.complementary_gain, engine)
    assert gain(state_record(engine, {'alpha': 0.98}).params, 1 / 512) == pytest.approx(0.02)
    p = state_record(engine, {'alpha': 0.98, 'time_constant': 1.0}).params
    assert gain(p, 0.01) == pytest.approx(0.01 / 1.01)
    # tilt converges from a 10° error to the accelerometer with the expected time constant
    s = state_record(engine, {'alpha': 0.98})
    f = s.filter
    f.kind = COMPLEMENTARY
    kernel_fn(orientation.filter_reset, engine)(f, q_deg(0, 10, 0))
    update = kernel_fn(orientation.filter_update, engine)
    accel = (0.0, 0.0, G)
    for _ in range(int(512 * 0.0957)):   # one time constant dt·α/(1-α) ≈ 0.0957 s
        q = update(f, s.params, 0.0, 0.0, 0.0, *accel, False, 0.0, 0.0, 0.0, 1 / 512, 1.0, 1.0)
    assert tuple(f.q) == q
    left = math.degrees(Q.angle_between(q, Q.IDENTITY))
    assert left == pytest.approx(10.0 * math.exp(-1.0), rel=0.05)


def test_magnetometer_heading():
    """With use_magnetometer the heading follows magnetic north (ENU +y), tilted or not."""
    q_true = q_deg(40.0, 10.0, -20.0)
    field = np.array([0.0, 2e-5, -4e-5])            # north and down, ENU
    accel = Q.rotate_inverse(q_true, (0.0, 0.0, G))
    mag = Q.rotate_inverse(q_true, tuple(field))
    pipe = PositionPipeline({'use_magnetometer': True})
    est = None
    for i in range(1024):
        est = pipe.update(ImuSample(i / 512, np.zeros(3), np.array(accel),
                                    np.array(mag) if i % 3 == 0 else None))
    assert np.degrees(Q.angle_between(tuple(est.orientation), q_true)) < 0.5
    # starting 30° off in heading, the filter turns to north
    pipe = PositionPipeline({'use_magnetometer': True})
    wrong = Q.rotate_inverse(q_deg(10.0, 10.0, -20.0), tuple(field))
    pipe.update(ImuSample(0.0, np.zeros(3), np.array(accel), np.array(wrong)))
    for i in range(1, 2048):
        est = pipe.update(ImuSample(i / 512, np.zeros(3), np.array(accel), np.array(mag)))
    assert np.degrees(Q.angle_between(tuple(est.orientation), q_true)) < 1.0
