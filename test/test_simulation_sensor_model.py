"""The sensor model's noise values agree with the real x-IMU log they were measured on."""
import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                'benchmarks'))

from imu_position.simulation import XimuSensorModel, simulate  # noqa: E402

noise_analysis = pytest.importorskip('noise_analysis')
pytest.importorskip('imu_position.protocol.decoder')


@pytest.fixture(scope='module')
def real(data_dir):
    gyro, accel, mag = noise_analysis.load_bin(os.path.join(data_dir, 'ximu', 'straightLine.BIN'))
    periods = noise_analysis.stationary_periods(gyro, accel, noise_analysis.RATE)
    return gyro, accel, mag, periods, noise_analysis.analyse(gyro, accel, mag,
                                                             noise_analysis.RATE, periods)


def test_rest_periods_of_the_real_log_are_found(real):
    _, _, _, periods, _ = real
    spans = [(i0 / 256.0, i1 / 256.0) for i0, i1 in periods]
    # standing still before and after the walk (6-25 s is walking; see SOURCE.md)
    assert len(spans) == 2
    assert spans[0][0] < 1.0 and 7.0 < spans[0][1] < 8.0
    assert 24.5 < spans[1][0] < 26.0 and 33.0 < spans[1][1] < 35.0


def test_model_noise_matches_the_real_log(real):
    model = XimuSensorModel()
    rows = real[4]
    accel = np.mean([r["accel_density_psd"] for r in rows])
    gyro = np.mean([r['gyro_density_psd'] for r in rows])
    assert model.accel_noise_density == pytest.approx(accel, rel=0.10)
    assert model.gyro_noise_density == pytest.approx(gyro, rel=0.10)
    mag_rate = np.mean([r['mag_rate_hz'] for r in rows])
    assert model.mag_rate_hz == pytest.approx(mag_rate, rel=0.02)
    mag_noise = np.mean([r['mag_noise'] for r in rows])
    assert model.mag_noise == pytest.approx(mag_noise, rel=0.25)
    # |a| at rest 0.974 g: a few-% error, inside what the bias/scale draws produce (2σ)
    norm_err = abs(np.mean([r['accel_norm_mean'] for r in rows]) - 1.0)
    assert norm_err < 2 * math.hypot(model.accel_bias_sigma, model.accel_scale_sigma)


def test_simulated_rest_looks_like_the_real_rest(real):
    """Per-sample rms at rest of a simulated 256 Hz static log vs the real one (accelerometer:
    white noise dominates; the real gyro also carries the foot's sway, so only a bound)."""
    rows = real[4]
    sim = simulate('long_static', seed=0, rate_hz=256.0)
    a = sim.log.accel[:2048] / 9.80665
    g = np.degrees(sim.log.gyro[:2048])
    real_a = np.mean([r['accel_std'] for r in rows], axis=0)
    real_g = np.mean([r['gyro_std'] for r in rows], axis=0)
    np.testing.assert_allclose(a.std(axis=0), real_a, rtol=0.15)
    assert np.all(g.std(axis=0) < real_g)
