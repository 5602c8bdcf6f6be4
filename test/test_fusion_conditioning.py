"""Conditioning (the kernel's deadband and streaming low-pass, the low-pass design), the
kernel's stationary detector, the kernel's drift correction, and paper mode on a synthetic
profile."""
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy import signal

from imu_position.fusion.batch import run_batch
from imu_position.fusion.conditioning import (LowPassDesign, deadband_array, design_highpass,
                                              design_lowpass, lowpass_array, settling_time)
from imu_position.fusion.kernel import drift, lowpass, stationary
from imu_position.fusion.paper import detrend
from kernel_helpers import ENGINES, kernel_fn, ring, state_record
from test_fusion_synth import linear_moves


@pytest.mark.parametrize('engine', ENGINES)
def test_deadband_zeroes_inside_keeps_outside(engine):
    deadband = kernel_fn(lowpass.deadband, engine)
    assert deadband(0.05, 0.1) == 0.0 and deadband(-0.099, 0.1) == 0.0
    assert deadband(0.1, 0.1) == 0.1 and deadband(-0.5, 0.1) == -0.5
    x = np.array([-0.2, -0.05, 0.0, 0.08, 0.3])
    assert np.array_equal(deadband_array(x, 0.1), [-0.2, 0.0, 0.0, 0.0, 0.3])
    assert np.array_equal(deadband_array(x, 0.0), x)


def _load(lp, design):
    for i, s in enumerate(design.sections):
        lp.sections[i] = s
    lp.n_sections = len(design.sections)
    lp.sample_rate = design.sample_rate


@pytest.mark.parametrize('engine', ENGINES)
@pytest.mark.parametrize('order', [1, 2, 4])
def test_streaming_lowpass_equals_sosfilt(engine, order):
    rng = np.random.default_rng(0)
    x = rng.standard_normal((2000, 3))
    lp = state_record(engine).lowpass
    _load(lp, LowPassDesign(1.0, order, 512.0))
    step = kernel_fn(lowpass.step, engine)
    y = np.array([step(lp, *row) for row in x])
    assert np.allclose(y, lowpass_array(x, 1.0, 512.0, order), atol=1e-12)


def test_lowpass_gain_at_dc_cutoff_and_above():
    sos = design_lowpass(1.0, 512.0, 2)
    w, h = signal.sosfreqz(sos, worN=[0.0, 1.0, 10.0], fs=512.0)
    gain = np.abs(h)
    assert gain[0] == pytest.approx(1.0, abs=1e-9)
    assert gain[1] == pytest.approx(1 / math.sqrt(2), rel=1e-3)       # -3 dB at the cutoff
    assert gain[2] < 0.011                                             # -40 dB/decade, 2nd order
    assert design_lowpass(0.0, 512.0, 2) is None                      # 0 = off
    assert design_lowpass(300.0, 512.0, 2) is None                    # above Nyquist: off
    assert 0.5 < settling_time(1.0, 2, 512.0) < 1.5


@pytest.mark.parametrize('order', range(1, 9))
def test_design_equals_scipy_butter_to_rounding(order):
    """The closed-form design is scipy's filter, with scipy's section layout (gain first, pole
    pair nearest the unit circle last, an odd order's spare zero where scipy pairs it)."""
    for rate in (3.3, 20.0, 100.0, 512.0, 1000.0):
        for cutoff in np.geomspace(0.01, 0.449 * rate, 25):
            ours = design_lowpass(cutoff, rate, order)
            ref = signal.butter(order, cutoff, fs=rate, output='sos')
            assert np.array_equal(ours == 0, ref == 0)
            assert np.allclose(ours, ref, rtol=1e-12, atol=0), (order, rate, cutoff)
            if order == 2:
                ref = signal.butter(2, cutoff, btype='high', fs=rate, output='sos')
                assert np.allclose(design_highpass(cutoff, rate), ref, rtol=1e-12, atol=0)


def test_estimator_start_does_not_import_scipy_signal():
    """scipy.signal costs about a second to import: the live start keeps it out."""
    code = ('import sys, imu_position.nodes.estimator, imu_position.nodes.pipeline; '
            'print(sorted(m for m in sys.modules if m.startswith("scipy.signal")))')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == '[]'


@pytest.mark.parametrize('engine', ENGINES)
def test_lowpass_redesigned_when_rate_changes(engine):
    design = LowPassDesign(1.0, 2, 512.0)
    lp = state_record(engine).lowpass
    _load(lp, design)
    needs_design = kernel_fn(lowpass.needs_design, engine)
    first = design.sections
    assert not needs_design(lp, 530.0) and not design.retune(530.0)     # within 10 %: kept
    assert design.sections is first
    assert needs_design(lp, 256.0) and design.retune(256.0)
    assert design.sections != first


def _detector(engine, **params):
    s = state_record(engine, params)
    return s, kernel_fn(stationary.update, engine), kernel_fn(stationary.reset, engine)


@pytest.mark.parametrize('engine', ENGINES)
def test_detector_needs_min_duration_and_may_stop(engine):
    s, update, reset = _detector(engine, stationary_window=0.1, stationary_acc_threshold=0.1,
                                 stationary_gyro_threshold=0.05, stationary_min_duration=0.2,
                                 stationary_timeout=0.0)
    d, p, b, win = s.detector, s.params, s.buffers, ring()
    reset(d, b, False)
    dt = 1 / 500
    t = 0.0
    states = []
    for i in range(500):
        t += dt
        a = 1.0 if i < 100 else 0.0             # 0.2 s of acceleration, then quiet
        states.append(update(d, p, b, win, t, dt, a, 0.0, 0.0, 0.0, 0.0, 0.0, True, 0.0, 0.0, 0.0, 0.0,
                        p.stationary_timeout, 9.80665, False))
    states = np.array(states)
    first_still = np.argmax(states)
    # quiet once the window mean drops below 0.1 (~0.09 s after), stationary 0.2 s later
    assert 0.47 < first_still * dt < 0.52
    reset(d, b, False)
    for i in range(500):
        update(d, p, b, win, i * dt, dt, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, 0.0, 0.0, 0.0, 0.0,
                        p.stationary_timeout, 9.80665, False)
    assert not d.stationary                     # a quiet cruise is not a stop
    # rotation alone breaks stationarity at once
    assert not update(d, p, b, win, 2.0, dt, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, True, 0.0, 0.0, 0.0, 0.0,
                        p.stationary_timeout, 9.80665, False)


@pytest.mark.parametrize('engine', ENGINES)
def test_detector_turning_in_place_has_zero_velocity_by_the_magnitude_test(engine):
    """zupt_turning_mag_threshold (with vqf): turning while |a| stays at g is quiet (zero
    velocity, turning_zv); a turn whose |a| is 2 m/s^2 off g (centripetal, a move) is not,
    nor a turn when the test is off."""
    g = 9.80665
    s, update, reset = _detector(engine, stationary_window=0.1, stationary_acc_threshold=0.1,
                                 stationary_gyro_threshold=0.05, stationary_min_duration=0.2,
                                 stationary_timeout=0.0, zupt_turning_mag_threshold=1.0)
    d, p, b, win = s.detector, s.params, s.buffers, ring()
    dt = 1 / 500
    for na, on, expect in ((g + 0.3, True, True), (g + 2.0, True, False), (g, False, False)):
        reset(d, b, False)
        out = [update(d, p, b, win, i * dt, dt, 0.05, 0.0, 0.0, 0.0, 0.0, 1.0, True, 0.0, 0.0,
                      0.0, 0.0, p.stationary_timeout, na, on) for i in range(300)]
        assert out[-1] == expect and bool(d.turning_zv) == expect
        if expect:
            assert not any(out[:int(0.2 / dt)])   # after stationary_min_duration


def _timeout_detector(engine):
    """A reset detector with a 1 s plain-rest timeout: (update, detector, params, buffers,
    window)."""
    s, update, reset = _detector(engine, stationary_window=0.1, stationary_acc_threshold=0.1,
                                 stationary_gyro_threshold=0.05, stationary_min_duration=0.2,
                                 stationary_timeout=1.0)
    d, p, b, win = s.detector, s.params, s.buffers, ring()
    reset(d, b, False)
    return update, d, p, b, win


@pytest.mark.parametrize('engine', ENGINES)
def test_detector_timeout_declares_rest_whatever_the_speed(engine):
    update, d, p, b, win = _timeout_detector(engine)
    dt = 0.01
    out = [update(d, p, b, win, i * dt, dt, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, 0.0, 0.0, 0.0, 0.0,
                        p.stationary_timeout, 9.80665, False)
           for i in range(150)]
    assert not out[90] and out[110]


@pytest.mark.parametrize('engine', ENGINES)
def test_detector_timeout_counts_from_the_last_departure(engine):
    """A pulse across gravity leaves |a| at its rest value (the steady test cannot see it), so
    the plain-rest timer must restart when the detector leaves a rest: else a long rest
    followed by a move gets the move declared stationary again at the next sample, and the
    rest persists by timeout through every later pulse (a slow linear unit lost each step
    after its first 10 s)."""
    update, d, p, b, win = _timeout_detector(engine)
    dt = 0.01
    g = 9.80665

    def step(i, a):       # world linear acceleration a along x; |a| stays g to first order
        return update(d, p, b, win, i * dt, dt, a, 0.0, 0.0, 0.0, 0.0, 0.0, False, 0.0, 0.0,
                      0.0, 0.0, p.stationary_timeout, g, False)

    assert [step(i, 0.0) for i in range(300)][-1]           # 3 s quiet: a rest
    pulse = [step(i, 0.5) for i in range(300, 330)]          # a 0.3 s pulse of 0.5 m/s^2
    cruise = [step(i, 0.0) for i in range(330, 390)]         # 0.6 s of cruise
    assert not any(pulse[10:]) and not any(cruise)
    assert [step(i, 0.0) for i in range(390, 450)][-1]       # a steady second since it left


def _segment(t, dt, tau, positions):
    seg = np.zeros((len(t), 6))
    seg[:, 0], seg[:, 1], seg[:, 2], seg[:, 3:6] = t, dt, tau, positions
    return seg


@pytest.mark.parametrize('engine', ENGINES)
def test_drift_correction_exact_for_constant_offset(engine):
    """A constant acceleration offset b gives v_err = b t; removing the residual linearly is exact."""
    dt = np.full(500, 0.002)
    t = np.cumsum(dt)
    b = np.array([0.02, -0.01, 0.005])
    v_err = np.cumsum(np.outer(dt, b), axis=0)
    p_true = np.outer(np.sin(t), [0.1, 0.0, 0.0])
    seg = _segment(t, dt, t, p_true + np.cumsum(v_err * dt[:, None], axis=0))
    kernel_fn(drift.remove_residual_velocity, engine)(seg, len(t), *v_err[-1])
    assert np.abs(seg[:, 3:6] - p_true).max() < 1e-12


@pytest.mark.parametrize('engine', ENGINES)
def test_tilt_drift_removal_matches_direct_integration(engine):
    """A tilt error growing linearly to φ leaks g·(−φ_y, φ_x, 0)·t/T: its velocity at the end is
    the integral of that, and the positions lose its double integral."""
    dt = np.full(1000, 0.002)
    t = np.cumsum(dt)
    phi = np.array([0.002, -0.001, 0.0])
    seg = _segment(t, dt, t, np.zeros((len(t), 3)))
    v0, v1 = kernel_fn(drift.remove_tilt_drift, engine)(seg, len(t), 0.0, 9.8, phi[0], phi[1])
    frac = t / t[-1]
    a = np.column_stack([-9.8 * phi[1] * frac, 9.8 * phi[0] * frac, 0 * frac])
    v = np.cumsum(a * dt[:, None], axis=0)
    assert np.allclose((v0, v1), v[-1, :2])
    assert v1 == pytest.approx(9.8 * 0.002 * t[-1] / 2, rel=1e-2)
    assert np.allclose(seg[:, 3:6], -np.cumsum(v * dt[:, None], axis=0))
def test_detrend_removes_mean_and_line():
    t = np.linspace(0, 10, 1000)
    x = np.column_stack([3 + 0.5 * t + np.sin(t), -1 - 0.1 * t, np.zeros_like(t)])
    d = detrend(x, t)
    assert np.abs(d[:, 1]).max() < 1e-9
    assert abs(d[:, 0].mean()) < 1e-9


def test_paper_mode_on_a_synthetic_profile():
    """The paper's chain on a noise-free level profile: acceleration is zeroed (not the velocity)
    in stationary periods, α = 0.98 on every sample lets the tilt follow the pulses, and the
    result is far from the truth where the live chain is exact."""
    log, truth = linear_moves([0.1, 0.1, -0.2], pause=1.0)
    idx = [np.searchsorted(truth['t'], te + 0.9) for te in truth['move_ends']]
    paper = run_batch(log, mode='paper')
    assert paper.mode == 'paper' and paper.position.shape == (len(log), 3)
    assert paper.stationary[:100].all()
    assert np.all(paper.linear_acceleration[paper.stationary] == 0.0)
    assert np.abs(paper.velocity[paper.stationary]).max() > 1e-3    # velocity never reset
    # the tilt absorbs most of each pulse: the first step comes out far too short
    assert paper.position[idx[0], 1] < 0.05
    # without the tilt leak (α = 1), deadband and low-pass, only the stationary zeroing bites
    bare = run_batch(log, {'alpha': 1.0, 'deadband': 0.0, 'lowpass_hz': 0.0}, mode='paper')
    assert 0.07 < bare.position[idx[0], 1] < 0.1
    live = run_batch(log, {'deadband': 0.0, 'motion_profile': 'rail'})    # a linear unit
    assert abs(live.position[idx[0], 1] - 0.1) < 1e-3


def test_paper_mode_ned_and_bad_rows():
    log, _ = linear_moves([0.1], direction=(1.0, 0.0, 0.0))
    log.accel[200] = np.nan
    enu = run_batch(log, mode='paper')
    ned = run_batch(log, {'world_frame': 'ned'}, mode='paper')
    assert enu.stats['rejected_nonfinite'] == 1
    assert np.allclose(ned.position[:, 1], enu.position[:, 0])
    assert np.allclose(ned.position[:, 2], -enu.position[:, 2])
    assert np.all(np.isfinite(enu.position))


@pytest.mark.parametrize('engine', ENGINES)
def test_bias_refinement_weighs_the_tilt_drift_by_the_motion_duration(engine):
    """A tilt drift φ over a motion of T reads a bias error φ/T whose noise grows as 1/T: a
    long motion's drift corrects half the bias error (BIAS_REFINE_GAIN), a one-sample motion
    between two rests (a flickering stance, with the tilt known to 0.05°) must not move it
    (it moved a real walk's bias by 4 °/s)."""
    s = state_record(engine, {'filter_type': 'complementary'})
    s.filter.q[:] = (1.0, 0.0, 0.0, 0.0)
    refine = kernel_fn(drift.refine_gyro_bias, engine)
    bias_error = np.radians(0.1)                                     # rad/s about x
    refine(s, bias_error * 10.0, 0.0, 0.0, 10.0)                     # a 10 s motion
    assert -s.bias.gyro[0] == pytest.approx(0.5 * bias_error, rel=0.01)
    s.bias.gyro[:] = 0.0
    refine(s, np.radians(0.05), np.radians(-0.05), 0.0, 1 / 256)     # one sample
    assert np.degrees(np.abs(s.bias.gyro)).max() < 0.01
