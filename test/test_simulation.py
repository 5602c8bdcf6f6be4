"""The bench digital twin: truth consistency, the sensor model, writers and seeds."""
import math

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid

from imu_position.simulation import (SCENARIOS, XimuSensorModel, build_trajectory, hold,
                                     mount_orientation, move, simulate, specific_force, turn)
from imu_position.simulation import rotations as rot
from imu_position.simulation import sensor_model as sm
from imu_position.simulation.allan import allan_deviation, psd_density, white_noise_density
from imu_position.simulation.writers import read_truth_csv, write_simulation, write_truth_csv

G = 9.80665


def integrate_noise_free(result):
    """Exact chain: true orientation, world acceleration minus gravity, trapezoid twice."""
    log, truth = result.log, result.truth
    a_world = rot.rotate(truth.orientation, log.accel) - np.array([0.0, 0.0, G])
    v = cumulative_trapezoid(a_world, log.t, axis=0, initial=0.0) + truth.velocity[0]
    p = cumulative_trapezoid(v, log.t, axis=0, initial=0.0) + truth.position[0]
    return p, v


@pytest.mark.parametrize('name', sorted(SCENARIOS))
def test_noise_free_integration_reproduces_truth(name):
    result = simulate(name, seed=0, noise_free=True)
    p, v = integrate_noise_free(result)
    assert np.abs(p - result.truth.position).max() < 1e-3          # < 1 mm
    assert np.abs(v - result.truth.velocity).max() < 1e-4


def test_noise_free_gyro_integration_reproduces_orientation():
    result = simulate('rotation_sweep', seed=0, noise_free=True)
    q = result.truth.orientation[0].copy()
    dt = 1.0 / result.log.sample_rate
    out = [q]
    w = result.log.gyro
    for k in range(1, len(w)):
        wm = 0.5 * (w[k - 1] + w[k]) * dt        # midpoint rate over the interval
        q = rot.normalize(rot.multiply(q, rot.from_axis_angle(wm, np.linalg.norm(wm))
                                       if np.linalg.norm(wm) > 0 else np.array([1.0, 0, 0, 0])))
        out.append(q)
    err = np.degrees(rot.angle_between(np.array(out), result.truth.orientation))
    assert err.max() < 0.05


@pytest.mark.parametrize('rpy', [(0, 0, 0), (2.5, -1.5, 0), (30, -20, 0), (170, 10, 0)])
def test_specific_force_at_rest_is_plus_g_up(rpy):
    traj = build_trajectory([hold(1.0)], 100.0, mount_orientation(*rpy))
    f = specific_force(traj)
    # In the world frame the accelerometer reading is +g along +z (up) ...
    np.testing.assert_allclose(rot.rotate(traj.orientation, f), np.tile([0, 0, G], (len(f), 1)),
                               atol=1e-12)
    # ... and for a level sensor it is +g on the sensor's own z axis.
    if rpy == (0, 0, 0):
        np.testing.assert_allclose(f[0], [0, 0, G], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(f, axis=1), G, atol=1e-12)


def test_paper_bench_steps_match_the_scenario():
    result = simulate('paper_bench', seed=0)
    truth = result.truth
    steps = truth.steps
    assert len(steps) == 10
    disp = np.array([s.displacement for s in steps])
    expected_y = [0.1, 0.1, 0.1, 0.1, -0.4] * 2
    np.testing.assert_allclose(disp[:, 1], expected_y, atol=1e-12)
    np.testing.assert_allclose(disp[:, [0, 2]], 0.0, atol=1e-12)
    assert 24.0 <= truth.t[-1] <= 27.0
    for s in steps:
        i0 = np.searchsorted(truth.t, s.t_start)
        i1 = min(np.searchsorted(truth.t, s.t_end), len(truth.t) - 1)
        np.testing.assert_allclose(truth.position[i0], s.start_position, atol=1e-9)
        np.testing.assert_allclose(truth.position[i1], s.end_position, atol=1e-9)
        inside = (truth.t > s.t_start) & (truth.t < s.t_end)
        speed = np.linalg.norm(truth.velocity[inside], axis=1)
        assert speed.max() == pytest.approx(0.1, rel=1e-3)          # cruise 0.1 m/s
        acc = np.linalg.norm(truth.acceleration[inside], axis=1).max()
        assert 0.499 <= acc <= 1.5 + 1e-9                  # paper: 0.5-1.5 m/s^2 (sampled peak)
        assert not truth.stationary[inside].any()
    # stationary between steps and at both ends
    assert truth.stationary[truth.t < steps[0].t_start].all()
    assert truth.stationary[truth.t > steps[-1].t_end].all()
    # motion along the sensor's Y axis: the rail direction seen in the sensor frame
    u_sensor = rot.rotate_inverse(truth.orientation[0], [0.0, 1.0, 0.0])
    assert u_sensor[1] > 0.998 and abs(u_sensor[0]) < 0.05 and abs(u_sensor[2]) < 0.05
    # small tilt, initial yaw 0 (sensor x projects onto world +x)
    roll, pitch, yaw = np.degrees(rot.to_euler_zyx(truth.orientation[0]))
    assert 0.5 < math.hypot(roll, pitch) < 5.0
    assert abs(yaw) < 1e-9


@pytest.mark.parametrize('name', sorted(SCENARIOS))
def test_every_scenario_starts_at_rest_with_yaw_zero(name):
    traj = SCENARIOS[name](128.0)
    assert traj.stationary()[: int(1.0 * 128)].all()
    assert abs(rot.to_euler_zyx(traj.orientation[0])[2]) < 1e-12
    np.testing.assert_allclose(traj.position[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(traj.velocity[-1], 0.0, atol=1e-12)


def test_square_2d_turns_and_returns():
    truth = simulate('square_2d', seed=0, noise_free=True).truth
    np.testing.assert_allclose(truth.position[-1], 0.0, atol=1e-9)
    yaw = np.degrees(np.unwrap(rot.to_euler_zyx(truth.orientation)[:, 2]))
    assert yaw[-1] == pytest.approx(360.0, abs=1e-6)
    assert len(truth.steps) == 4


def test_quantisation_and_clipping():
    x = np.array([-10.0, -8.0, -1e-5, 0.0, 1.2345678, 7.9997, 8.0, 9.0])
    q = sm.quantise(x, 8.0, 16)
    step = 16.0 / 65536
    np.testing.assert_allclose(q / step, np.round(q / step))       # on the grid
    assert q.min() == -8.0 and q.max() == pytest.approx(8.0 - step)
    assert abs(q[4] - x[4]) <= step / 2
    clipped, where = sm.clip_to_range(x, 8.0, 16)
    assert where.tolist() == [True, False, False, False, False, False, True, True]
    # A 3000 °/s spin saturates the ±2000 °/s gyro; a 12 g pulse the ±8 g accelerometer.
    traj = build_trajectory([hold(0.2), turn((0, 0, 1), 720.0, rate_dps=3000.0,
                                                 accel_dps2=60000.0, frame='body'), hold(0.2)],
                            512.0)
    res = simulate(traj, seed=0)
    gz = np.degrees(res.log.gyro[:, 2])
    assert gz.max() <= 2000.0 and gz.max() > 1999.0
    assert res.meta['clipped_samples']['gyro'] > 0
    traj = build_trajectory([hold(0.2), move(0.5, 0, 0, speed=1.0, accel=12 * G), hold(0.2)], 512.0)
    res = simulate(traj, seed=0)
    assert np.abs(res.log.accel[:, 0]).max() <= 8.0 * G + 1e-9
    assert res.meta['clipped_samples']['accel'] > 0
    # Packet fixed point: every sample is a whole number of 1/16 °/s, 1/2048 g, 1/2048 G.
    res = simulate('paper_bench', seed=3)
    for values, step in ((np.degrees(res.log.gyro), 1 / 16), (res.log.accel / G, 1 / 2048)):
        np.testing.assert_allclose(values / step, np.round(values / step), atol=1e-6)
    mag = res.log.mag[~np.isnan(res.log.mag).any(axis=1)] * 1e4
    np.testing.assert_allclose(mag * 2048, np.round(mag * 2048), atol=1e-6)
    # 12-bit magnetometer at ±4 G: its step is 4 packet steps.
    np.testing.assert_allclose(mag * 512, np.round(mag * 512), atol=1e-6)


def test_magnetometer_rate_field_and_iron():
    model = XimuSensorModel()
    res = simulate('long_static', seed=0, model=model)
    new = ~np.isnan(res.log.mag).any(axis=1)
    assert new.sum() == pytest.approx(60.0 * model.mag_rate_hz, abs=2)
    ideal = simulate('rotation_sweep', seed=0, noise_free=True)
    m = ideal.log.mag[~np.isnan(ideal.log.mag).any(axis=1)]
    np.testing.assert_allclose(np.linalg.norm(m, axis=1) * 1e4,
                               np.linalg.norm(model.earth_field_enu), rtol=1e-9)
    # With iron: m = S b + h, recovered exactly on the noise-free orientation.
    q = res.truth.orientation[new]
    b = rot.rotate_inverse(q, np.asarray(model.earth_field_enu))
    expected = b @ np.asarray(model.mag_soft_iron).reshape(3, 3).T + np.asarray(model.mag_hard_iron)
    assert np.abs(res.log.mag[new] * 1e4 - expected).mean() < 3 * model.mag_noise


def test_noise_density_measured_back_matches_model():
    model = XimuSensorModel()
    res = simulate('long_static', seed=11, model=model)
    fs = res.log.sample_rate
    accel_g = res.log.accel / G
    gyro_dps = np.degrees(res.log.gyro)
    for data, density in ((accel_g, model.accel_noise_density), (gyro_dps, model.gyro_noise_density)):
        n_allan = white_noise_density(data, fs, tau_max=0.1)
        n_psd = psd_density(data, fs, band=(5.0, 200.0))
        np.testing.assert_allclose(n_allan, density, rtol=0.10)
        np.testing.assert_allclose(n_psd, density, rtol=0.10)


def test_allan_deviation_of_white_noise_and_random_walk():
    rng = np.random.default_rng(0)
    fs, n_density = 100.0, 0.02
    x = rng.normal(0, n_density * math.sqrt(fs), 200_000)
    taus, adev = allan_deviation(x, fs, taus=[0.01, 0.1, 1.0, 10.0])
    np.testing.assert_allclose(adev, n_density / np.sqrt(taus), rtol=0.1)
    k = 0.001
    walk = np.cumsum(rng.normal(0, k * math.sqrt(1 / fs), 400_000))
    taus, adev = allan_deviation(walk, fs, taus=[10.0, 100.0])
    np.testing.assert_allclose(adev, k * np.sqrt(taus / 3.0), rtol=0.25)


def test_seeds_reproduce_and_differ():
    a = simulate('paper_bench', seed=5)
    b = simulate('paper_bench', seed=5)
    c = simulate('paper_bench', seed=6)
    for name in ('gyro', 'accel', 'mag'):
        np.testing.assert_array_equal(getattr(a.log, name), getattr(b.log, name))
    assert not np.array_equal(a.log.accel, c.log.accel)
    np.testing.assert_array_equal(a.truth.position, c.truth.position)   # truth is seed-free


def test_rate_option_and_bad_inputs():
    r = simulate('paper_bench', seed=0, rate_hz=256.0)
    assert r.log.sample_rate == pytest.approx(256.0)
    np.testing.assert_allclose(np.diff(r.log.t), 1 / 256.0)
    from imu_position.errors import InputError
    with pytest.raises(InputError):
        simulate('no_such_scenario')
    with pytest.raises(InputError):
        simulate('paper_bench', rate_hz=0.0)


def test_truth_csv_round_trip(tmp_path):
    res = simulate('square_2d', seed=0, rate_hz=128.0)
    path = tmp_path / 'truth.csv'
    write_truth_csv(path, res.truth)
    header = path.read_text().splitlines()[0]
    assert header == 't,x,y,z,qw,qx,qy,qz,vx,vy,vz,stationary'
    back = read_truth_csv(path)
    np.testing.assert_allclose(back.position, res.truth.position, atol=1e-8)
    np.testing.assert_allclose(back.orientation, res.truth.orientation, atol=1e-8)
    np.testing.assert_array_equal(back.stationary, res.truth.stationary)


def test_bin_decodes_to_the_same_samples(tmp_path):
    pytest.importorskip('imu_position.protocol.decoder')
    from imu_position.protocol.decoder import XimuDecoder
    from imu_position.protocol.packets import DateTimePacket, InertialMagPacket
    res = simulate('paper_bench', seed=2, rate_hz=256.0)
    paths = write_simulation(res, tmp_path)
    decoder = XimuDecoder()
    records = list(decoder.feed(open(paths['bin'], 'rb').read()))
    inertial = [r for r in records if isinstance(r, InertialMagPacket)]
    dates = [r for r in records if isinstance(r, DateTimePacket)]
    assert len(inertial) == len(res.log)
    assert len(dates) == 2 + (len(res.log) - 1) // 256
    np.testing.assert_allclose(np.array([r.gyro for r in inertial]), res.log.gyro, atol=1e-12)
    np.testing.assert_allclose(np.array([r.accel for r in inertial]), res.log.accel, atol=1e-12)
    new = ~np.isnan(res.log.mag).any(axis=1)
    np.testing.assert_allclose(np.array([r.mag for r in inertial])[new], res.log.mag[new],
                               atol=1e-15)
    # The x-io CSV carries the same values.
    csv = np.loadtxt(paths['csv'], delimiter=',', skiprows=1)
    assert len(csv) == len(res.log)
    # 7 significant digits always recover the transmitted counts (spec A12)
    np.testing.assert_array_equal(np.round(csv[:, 1:4] * 16), np.round(np.degrees(res.log.gyro) * 16))
    np.testing.assert_array_equal(np.round(csv[:, 4:7] * 2048), np.round(res.log.accel / G * 2048))
    # packet numbers count every packet (date/time, battery, quaternion), as x-io's export does:
    # 0, 1 date/time, 2 battery, then the first inertial packet, like the real log
    np.testing.assert_array_equal(csv[:4, 0], [3, 5, 6, 8])      # as in straightLine.csv


def test_written_logs_load_back_with_the_rate_inferred(tmp_path):
    pytest.importorskip('imu_position.io.logs')
    from imu_position.io.logs import load_log
    from imu_position.simulation import from_waypoints
    # a short 2D path with 4 moves at 512 Hz (the .BIN must give its rate away by itself)
    traj = from_waypoints([(0, 0, 0), (0.1, 0, 0), (0.1, 0.1, 0), (0, 0.1, 0), (0, 0, 0)], 512.0,
                          speed=0.2, accel=1.5, pause=0.3, initial_rest=1.0, final_rest=0.5)
    res = simulate(traj, seed=4)
    paths = write_simulation(res, tmp_path)
    for path, rate in ((paths['bin'], None), (paths['csv'], 512.0)):
        log = load_log(path, sample_rate=rate)
        assert log.sample_rate == pytest.approx(512.0)
        assert len(log) == len(res.log)
        np.testing.assert_allclose(log.t, res.log.t, atol=1e-12)
        np.testing.assert_allclose(log.gyro, res.log.gyro, atol=1e-9)
        np.testing.assert_allclose(log.accel, res.log.accel, atol=2e-5)   # CSV: 7 digits
        # The loader finds new readings from changed values. A new reading identical to the
        # last on all three axes (12-bit step 1.95 mG vs 4 mG noise) is indistinguishable
        # from a repeat, on the real device too: allow those few, nothing else.
        sim_new = ~np.isnan(res.log.mag).any(axis=1)
        log_new = ~np.isnan(log.mag).any(axis=1)
        assert not (log_new & ~sim_new).any()
        assert (sim_new & ~log_new).sum() <= 0.01 * sim_new.sum()
        np.testing.assert_allclose(log.mag[log_new], res.log.mag[log_new], atol=1e-10)
    truth = read_truth_csv(paths['truth'])
    assert len(truth.steps) == len(res.truth.steps) == 4
    np.testing.assert_allclose(truth.steps[2].end_position, res.truth.steps[2].end_position)


def test_realised_bias_and_scale_show_in_the_static_mean():
    """At rest the mean reading is M·f_true + b (the drawn errors in meta), within the noise."""
    res = simulate('long_static', seed=21)
    err = res.meta['errors']
    f_true = specific_force_of(res) / G
    expected = f_true[0] @ np.array(err['accel_matrix']).T + np.array(err['accel_bias'])
    measured = (res.log.accel / G).mean(axis=0)
    # white noise of the 60 s mean is ~0.1 mg; the Gauss-Markov drift adds ~0.5 mg
    np.testing.assert_allclose(measured, expected, atol=2.5e-3)
    assert np.linalg.norm(np.array(err['accel_bias'])) > 1e-3      # errors really drawn
    g_expected = np.array(err['gyro_bias'])
    np.testing.assert_allclose(np.degrees(res.log.gyro).mean(axis=0), g_expected, atol=0.2)


def specific_force_of(res):
    return rot.rotate_inverse(res.truth.orientation, np.array([0.0, 0.0, G]))


def test_saturated_magnetometer_readings_are_nan_in_the_log():
    from dataclasses import replace
    model = replace(XimuSensorModel(), mag_hard_iron=(4.5, 0.0, 0.0))   # beyond ±4 G
    res = simulate('long_static', seed=0, model=model)
    assert res.meta['clipped_samples']['mag'] > 0
    assert np.isnan(res.log.mag).all()


def test_device_orientation_round_trips_through_the_bin(tmp_path):
    pytest.importorskip('imu_position.io.logs')
    from imu_position.io.logs import load_log
    res = simulate('rotation_sweep', seed=3, rate_hz=256.0)
    q = res.log.orientation
    assert np.isnan(q[0]).all() and not np.isnan(q[1:]).any()
    # the on-board AHRS reference: close to the truth, not equal (its own error model)
    err = np.degrees(rot.angle_between(q[1:], res.truth.orientation[1:]))
    assert 0.05 < np.median(err) < 6.0
    paths = write_simulation(res, tmp_path)
    log = load_log(paths['bin'])
    np.testing.assert_allclose(log.orientation[1:], q[1:], atol=2 / 32768)   # Q15 re-rounding
    assert {'quaternion', 'battery', 'datetime', 'rotation_matrix', 'euler_angles'} <= set(paths)
    # layout like the real log: ~half as many quaternion packets as inertial, battery at 4 Hz
    from imu_position.protocol.decoder import XimuDecoder
    from imu_position.protocol.packets import CalBatteryThermPacket, QuaternionPacket
    recs = XimuDecoder().feed(open(paths['bin'], 'rb').read())
    n_q = sum(isinstance(r, QuaternionPacket) for r in recs)
    n_b = sum(isinstance(r, CalBatteryThermPacket) for r in recs)
    assert n_q == (len(res.log) - 1) // 2 + 1 - (1 if (len(res.log) - 1) % 2 == 0 else 0)
    assert n_b == pytest.approx(res.log.t[-1] * 4, abs=2)


def test_a_walk_takes_its_gait_and_mounting_as_arguments():
    """motions.walk's gait and mounting (benchmarks/held_out.py draws them at random): the
    stances and swings last what is asked, and the mounting turns the sensor: no rate is left
    about the axis it turned away."""
    from imu_position.simulation import motions
    slow = motions.walk(256.0, kind='level', stance_s=0.3, swing_s=0.5, toe_off_pitch_deg=45.0,
                        mount_rpy_deg=(0.0, 0.0, 90.0))
    gaps = [b.t_start - a.t_end for a, b in zip(slow.steps, slow.steps[1:])]
    assert 0.27 <= min(gaps) and max(gaps) <= 0.33
    assert all(0.46 <= s.t_end - s.t_start <= 0.54 for s in slow.steps)
    # the rate about the foot's pitch axis (sensor x after a 90° yaw mount) reaches the 45°
    # toe-off's rate; none about the sensor's y
    assert np.abs(slow.angular_velocity[:, 0]).max() > np.abs(
        motions.walk(256.0, kind='level').angular_velocity[:, 1]).max()
    assert np.abs(slow.angular_velocity[:, 1]).max() < 1e-9
