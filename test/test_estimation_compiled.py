"""The compiled engine (numba kernel) against the python reference, sample for sample.

Both engines must give the same numbers: the kernel follows the Python code operation for
operation, so the comparison is exact where it can be (it is, on every case here when this
was written) and allows at most 1e-9 (m, m/s, quaternion) anywhere.
"""
import logging
import math
import sys

import numpy as np
import pytest

pytest.importorskip('numba')

from imu_position.data import ImuLog, ImuSample  # noqa: E402
from imu_position.estimation.compiled_pipeline import CompiledPositionPipeline  # noqa: E402
from imu_position.estimation.pipeline import (PositionPipeline, resolve_engine,  # noqa: E402
                                              run_batch)
from imu_position.io.logs import load_log  # noqa: E402
from imu_position.parameters import ParameterError  # noqa: E402
from imu_position.simulation.scenarios import SCENARIOS  # noqa: E402
from imu_position.simulation.simulate import simulate  # noqa: E402
import os  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
REAL_LOG = os.path.join(HERE, 'data', 'ximu', 'straightLine.BIN')
TOL = 1e-9
BATCH_FIELDS = ('position', 'orientation', 'velocity', 'linear_acceleration')


def head(log: ImuLog, seconds: float) -> ImuLog:
    n = min(len(log), int(seconds * log.sample_rate))
    return ImuLog(log.t[:n].copy(), log.gyro[:n].copy(), log.accel[:n].copy(),
                  log.mag[:n].copy(), log.sample_rate)


def with_faults(log: ImuLog) -> ImuLog:
    """NaN and inf samples and magnetometer rows, a gap, a long gap, dt = 0, time going back."""
    t, g, a, m = log.t.copy(), log.gyro.copy(), log.accel.copy(), log.mag.copy()
    g[1000] = np.nan
    a[2000, 1] = np.inf
    m[3000:3005] = np.nan
    m[3100] = (np.inf, 0.0, 0.0)
    t[4000:] += 0.05
    t[6000:] += 2.0
    t[8000] = t[7999]
    t[9000:] -= 0.5
    return ImuLog(t, g, a, m, log.sample_rate)


def assert_batches_agree(log, params, corrected=False):
    rc = run_batch(log, dict(params, engine='compiled'), corrected=corrected)
    rp = run_batch(log, dict(params, engine='python'), corrected=corrected)
    for name in BATCH_FIELDS:
        a, b = getattr(rc, name), getattr(rp, name)
        assert a.shape == b.shape and np.array_equal(np.isnan(a), np.isnan(b)), name
        diff = np.nanmax(np.abs(a - b)) if a.size else 0.0
        assert diff <= TOL, (name, diff)
    assert np.array_equal(rc.stationary, rp.stationary)
    assert rc.stats == rp.stats
    assert rc.corrections == rp.corrections
    return rc, rp


def estimate_row(e):
    if e is None:
        return [math.nan] * 27
    return [e.t, *e.orientation, *e.orientation_covariance.ravel(), *e.angular_velocity,
            *e.linear_acceleration, *e.position, *e.velocity, float(e.stationary)]


def assert_streams_agree(samples, params, history_limit=100_000, between=None):
    """update() on both engines: every Estimate field, each correction, the corrected
    history, stats and biases. `between(i, pipe)` may act on both pipelines before sample i."""
    pc = PositionPipeline(dict(params, engine='compiled'), history_limit=history_limit)
    pp = PositionPipeline(dict(params, engine='python'), history_limit=history_limit)
    assert isinstance(pc, CompiledPositionPipeline) and pp.engine == 'python'
    rows_c, rows_p = [], []
    for i, s in enumerate(samples):
        if between is not None:
            between(i, pc)
            between(i, pp)
        ec, ep = pc.update(s), pp.update(s)
        assert (ec is None) == (ep is None), i
        rows_c.append(estimate_row(ec))
        rows_p.append(estimate_row(ep))
        if ec is not None:
            assert type(ec.stationary) is bool
            assert (ec.correction is None) == (ep.correction is None), i
            if ec.correction is not None:
                assert np.array_equal(ec.correction.t, ep.correction.t)
                assert np.abs(ec.correction.position - ep.correction.position).max() <= TOL
    a, b = np.array(rows_c), np.array(rows_p)
    assert np.array_equal(np.isnan(a), np.isnan(b))
    assert np.nanmax(np.abs(a - b)) <= TOL
    (tc, hc), (tp, hp) = pc.corrected_history(), pp.corrected_history()
    assert np.array_equal(tc, tp) and (hc.size == 0 or np.abs(hc - hp).max() <= TOL)
    assert pc.stats == pp.stats
    assert np.abs(np.subtract(pc.gyro_bias, pp.gyro_bias)).max() <= TOL
    assert np.abs(np.subtract(pc.acc_offset, pp.acc_offset)).max() <= TOL
    assert np.abs(np.subtract(pc.filter.q, pp.filter.q)).max() <= TOL
    return pc, pp


@pytest.fixture(scope='module')
def paper_log():
    return simulate('paper_bench', seed=0).log


@pytest.mark.parametrize('name', sorted(SCENARIOS))
def test_every_scenario_batch(name):
    log = simulate(name, seed=1).log
    if name != 'paper_bench':
        log = head(log, 12.0)
    assert_batches_agree(log, {})


def test_paper_bench_full_length_batch_and_stream(paper_log):
    rc, rp = assert_batches_agree(paper_log, {})
    assert rc.corrections > 5     # the case exercises drift correction, rail, levelling
    assert rc.stats.get('pulses_on_rail', 0) > 0
    assert_batches_agree(paper_log, {}, corrected=True)
    assert_streams_agree(list(paper_log.samples()), {})


@pytest.mark.parametrize('params', [
    {'world_frame': 'ned'},
    {'filter_type': 'mahony', 'mahony_ki': 0.1},
    {'filter_type': 'madgwick'},
    {'use_magnetometer': True},
    {'filter_type': 'mahony', 'use_magnetometer': True},
    {'filter_type': 'madgwick', 'use_magnetometer': True},
    {'accel_bias_estimation': False},
    {'motion_model': 'free'},
    {'zero_rate_update': False},
    {'drift_correction': False},
    {'drift_correction': False, 'zupt': False, 'motion_model': 'free'},
    {'world_frame': 'ned', 'time_constant': 0.5, 'moving_accel_weight': 0.3},
    {'integrate_filtered': True, 'motion_model': 'free', 'zupt_velocity_threshold': 0.0},
    {'lowpass_hz': 0.0, 'deadband': 0.0, 'gyro_bias_while_moving': False},
    {'rail_constraint': False},
    {'acc_offset_estimation': False},
    {'gyro_bias_estimation': False},
    {'alignment_time': 0.0},
    {'rest_memory_angle': 0.0, 'stationary_timeout': 0.0},
    {'zupt_velocity_threshold': 0.0, 'cruise_min_pulse': 0.0},
    {'lowpass_order': 8, 'lowpass_hz': 5.0},
    {'accel_rejection': 0.0},
    {'moving_accel_weight': 1.0, 'accel_bias_estimation': False},
    {'time_constant': 0.2, 'use_magnetometer': True, 'accel_bias_estimation': False},
], ids=lambda p: ','.join(f'{k}={v}' for k, v in p.items()))
def test_parameter_sets_on_turning_gantry(params):
    log = head(simulate('square_2d', seed=0).log, 14.0)
    assert_batches_agree(log, params)


# a few values of each parameter, drawn at random (seeded) into whole sets
CHOICES = {
    'world_frame': ['enu', 'ned'], 'filter_type': ['complementary', 'mahony', 'madgwick'],
    'alpha': [0.98, 0.9, 1.0], 'time_constant': [0.0, 0.3], 'mahony_kp': [1.0, 0.3],
    'mahony_ki': [0.0, 0.2], 'madgwick_beta': [0.1, 0.5], 'use_magnetometer': [False, True],
    'accel_rejection': [0.1, 0.02], 'moving_accel_weight': [0.0, 0.2],
    'accel_bias_estimation': [True, False], 'accel_bias_prior': [0.2, 0.05],
    'accel_model_error': [0.1, 0.5], 'gyro_bias_estimation': [True, False],
    'gyro_bias_while_moving': [True, False], 'zero_rate_update': [True, False],
    'gyro_bias_time_constant': [3.0, 0.5], 'acc_offset_estimation': [True, False],
    'acc_offset_time_constant': [10.0, 1.0], 'alignment_time': [0.25, 0.0, 1.0],
    'deadband': [0.1, 0.0, 0.3], 'lowpass_hz': [1.0, 0.0, 4.0], 'lowpass_order': [2, 1, 5],
    'stationary_window': [0.1, 0.05, 0.3], 'stationary_acc_threshold': [0.15, 0.4],
    'stationary_gyro_threshold': [0.05, 0.2], 'stationary_min_duration': [0.15, 0.05],
    'zupt_velocity_threshold': [0.025, 0.0], 'zupt_speed_ratio': [0.5, 0.9],
    'rest_memory_angle': [2.0, 0.0, 30.0], 'stationary_timeout': [10.0, 0.0, 1.0],
    'motion_model': ['cruise', 'free'], 'rail_constraint': [True, False],
    'cruise_min_pulse': [0.02, 0.0], 'gap_factor': [5.0, 1.5], 'realign_gap': [1.0, 0.1],
}


@pytest.mark.parametrize('seed', range(8))
def test_random_parameter_sets(seed):
    from imu_position.estimation.config import ESTIMATOR_PARAMETERS, cross_check
    from imu_position.parameters import validate
    rng = np.random.default_rng(seed)
    while True:
        params = {k: v[rng.integers(len(v))] for k, v in CHOICES.items()}
        params['integrate_filtered'] = bool(params['lowpass_hz'] > 0 and rng.integers(2))
        try:
            validate(ESTIMATOR_PARAMETERS, params, cross_check=cross_check)
            break
        except ParameterError:
            continue
    scenario = sorted(SCENARIOS)[seed % len(SCENARIOS)]
    log = head(simulate(scenario, seed=seed).log, 20.0 if seed % 2 else 10.0)
    if seed % 2:
        log = with_faults(log)     # (its last fault is at sample 9000)
    assert_batches_agree(log, params)


def test_real_log_default_and_gait():
    from imu_position.cli.process import load_params
    real = load_log(REAL_LOG)
    gait = load_params(os.path.join(HERE, '..', 'config', 'estimator_gait.yaml'))
    assert_batches_agree(real, {})
    assert_batches_agree(real, gait)
    assert_streams_agree(list(real.samples()), dict(gait, use_magnetometer=True))


def test_fault_inputs_counted_and_logged_alike(paper_log, caplog):
    bad = with_faults(paper_log)
    with caplog.at_level(logging.WARNING, logger='imu_position.estimation'):
        rc = run_batch(bad, {'engine': 'compiled'})
    lines_c = [r.getMessage() for r in caplog.records]
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger='imu_position.estimation'):
        rp = run_batch(bad, {'engine': 'python'})
    lines_p = [r.getMessage() for r in caplog.records]
    assert lines_c == lines_p and len(lines_c) >= 5
    assert rc.stats == rp.stats
    st = rc.stats
    assert st['rejected_nonfinite'] == 2 and st['rejected_mag_nonfinite'] >= 1
    assert st['dt_resets'] == 2 and st['gaps'] >= 2 and st['realigns'] >= 3
    assert_batches_agree(bad, {})
    assert_batches_agree(bad, {'motion_model': 'free', 'use_magnetometer': True})
    samples = list(bad.samples())
    samples[500] = ImuSample(samples[500].t, [0.0, 0.0], samples[500].accel)   # wrong shape
    samples[501] = ImuSample(samples[501].t, None, samples[501].accel)
    samples[502] = ImuSample(samples[502].t, [0, 0, 0], [0, 0, 9], [1e-5, 0.0])  # ints, bad mag
    assert_streams_agree(samples, {'use_magnetometer': True})


def test_buffers_grow_history_unbounded_and_bounded(paper_log):
    # a 2 s detector window holds 1024 samples (the rings start with 256 rows); a detector
    # that never finds a rest makes one motion segment of the whole log (4096 rows at first)
    params = {'stationary_window': 2.0, 'stationary_min_duration': 2.0}
    assert_batches_agree(paper_log, params, corrected=True)
    samples = list(paper_log.samples())
    assert_streams_agree(samples[:6000], params, history_limit=None)
    assert_streams_agree(samples[:3000], {}, history_limit=100)
    assert_streams_agree(samples[:3000], {}, history_limit=0)
    free = {'motion_model': 'free', 'stationary_acc_threshold': 0.0}
    assert_batches_agree(head(paper_log, 12.0), free, corrected=True)


def test_pulse_history_buffer_grows_alike(paper_log):
    # a detector that never finds a rest and a deadband far below the noise keep every sample
    # in one pulse (about 7000 samples here): more than the 4096 rows of pulse history the
    # compiled engine starts with
    import imu_position.estimation.kernel as K
    params = {'stationary_acc_threshold': 0.0, 'deadband': 1e-6}
    log = head(paper_log, 14.0)
    arrays = (log.t, log.gyro, log.accel, log.mag)
    compiled = CompiledPositionPipeline(dict(params, engine='compiled'), history_limit=0)
    rows_c = compiled.run_rows(*arrays)
    assert compiled._I[K.I_BUF_CAP + K.B_DPH] > 4096       # it did grow
    rows_p = PositionPipeline(dict(params, engine='python'), history_limit=0).run_rows(*arrays)
    assert np.nanmax(np.abs(rows_c - rows_p)) <= TOL
    assert np.array_equal(np.isnan(rows_c), np.isnan(rows_p))


def test_rate_change_retunes_the_low_pass_alike(paper_log):
    log = head(paper_log, 14.0)
    t = log.t.copy()
    k = 3000
    t[k:] = t[k - 1] + (t[k:] - t[k - 1]) * 1.5     # 512 Hz -> 341 Hz
    changed = ImuLog(t, log.gyro, log.accel, log.mag, log.sample_rate)
    assert_batches_agree(changed, {})
    assert_batches_agree(changed, {'lowpass_hz': 200.0})   # too close to Nyquist: off


def test_run_time_changes_and_reset_mid_stream(paper_log):
    samples = list(head(paper_log, 16.0).samples())

    def between(i, pipe):
        if i == 2500:
            pipe.set_parameters({'world_frame': 'ned', 'filter_type': 'madgwick',
                                 'lowpass_order': 4, 'stationary_window': 0.08,
                                 'accel_bias_prior': 0.1})
        elif i == 4000:
            pipe.set_parameters({'filter_type': 'mahony', 'mahony_ki': 0.2,
                                 'accel_bias_estimation': False, 'motion_model': 'free'})
        elif i == 5000:
            pipe.reset()
        elif i == 5600:
            pipe.set_parameters({'accel_bias_estimation': True, 'world_frame': 'enu',
                                 'filter_type': 'complementary', 'lowpass_hz': 2.0})
    pc, pp = assert_streams_agree(samples, {}, between=between)
    assert dict(pc.params, engine='') == dict(pp.params, engine='')
    assert pc.filter.name == 'complementary'
    assert pc.lowpass.order == 4 and pc.detector.window == 0.08


def test_progress_is_reported_alike(paper_log):
    log = head(paper_log, 5.0)
    calls = {'compiled': [], 'python': []}
    for engine in calls:
        run_batch(log, {'engine': engine}, progress=lambda i, n, e=engine: calls[e].append((i, n)))
    assert calls['compiled'] == calls['python'] and calls['python'][-1] == (len(log), len(log))


def test_engine_selection(monkeypatch):
    assert resolve_engine('auto') == 'compiled' and resolve_engine('python') == 'python'
    assert type(PositionPipeline({'engine': 'python'})) is PositionPipeline
    pipe = PositionPipeline()
    assert pipe.engine == 'compiled' and pipe.params['engine'] == 'auto'
    with pytest.raises(ParameterError, match='engine'):
        pipe.set_parameters({'engine': 'python'})
    with pytest.raises(AttributeError):
        pipe.filter = None          # its filter is the kernel's: it cannot be swapped
    with pytest.raises(ParameterError, match='engine'):
        PositionPipeline({'engine': 'fast'})
    monkeypatch.setitem(sys.modules, 'numba', None)       # numba not importable
    with pytest.raises(ParameterError, match="engine 'compiled' needs numba"):
        PositionPipeline({'engine': 'compiled'})
    with pytest.raises(ParameterError, match="needs numba"):
        run_batch(head(simulate('paper_bench', seed=0).log, 1.0), {'engine': 'compiled'})
    assert type(PositionPipeline()) is PositionPipeline      # auto falls back to python


def test_kernel_constants_are_the_python_engines(monkeypatch):
    """kernel.py keeps its own copy of the constants (numba's cache would not see a change in
    another module); a copy that differs makes the kernel refuse to load."""
    from imu_position.estimation import kernel, pipeline
    kernel._check_constants()
    monkeypatch.setattr(pipeline, 'RAIL_COS', 0.5)
    with pytest.raises(kernel.StaleKernelError, match='RAIL_COS'):
        kernel._check_constants()
