"""The two ways of running the kernel give the same numbers, bit for bit: compiled (numba) and
interpreted (the same functions run by CPython). Also engine selection and the kernel's cache.

The compiled functions differ from CPython where numba does (pow, hypot, min/max with NaN,
integer fields of records, BLAS through scipy instead of numpy): every output is compared by
its bytes, on every case of benchmarks/pipeline_identity.py (shortened: the interpreted run is
slow) and on random whole parameter sets, faults, buffer growth, rate changes, run-time
changes and resets.
"""
import logging
import math
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from imu_position.data import ImuLog, ImuSample
from imu_position.fusion.batch import run_batch
from imu_position.fusion.config import ESTIMATOR_PARAMETERS, cross_check
from imu_position.fusion.engine import resolve_engine
from imu_position.fusion.kernel import jit
from imu_position.fusion.pipeline import PositionPipeline
from imu_position.parameters import ParameterError, validate
from imu_position.simulation.scenarios import SCENARIOS
from imu_position.simulation.simulate import simulate

pytestmark = pytest.mark.skipif(not jit.JIT, reason='needs numba with its JIT on')

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, os.path.join(REPO, 'benchmarks'))
import pipeline_identity  # noqa: E402

CASE_SECONDS = 6.0          # the fault case keeps its faults (the last at sample 9000)


def head(log: ImuLog, seconds: float) -> ImuLog:
    n = min(len(log), int(seconds * log.sample_rate))
    return ImuLog(log.t[:n].copy(), log.gyro[:n].copy(), log.accel[:n].copy(),
                  log.mag[:n].copy(), log.sample_rate)


def assert_same_bits(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key, x in a.items():
        y = b[key]
        if isinstance(x, list):
            assert x == y, key
        else:
            assert x.shape == y.shape and x.dtype == y.dtype, key
            assert x.tobytes() == y.tobytes(), (key, np.nanmax(np.abs(x.astype(float)
                                                                      - y.astype(float))))


@pytest.fixture(scope='module')
def identity_cases():
    return {name: (head(log, 19.0 if name.startswith('faulty') else CASE_SECONDS), params)
            for name, log, params in pipeline_identity.cases()}


@pytest.mark.parametrize('name', [name for name, _, _ in pipeline_identity.cases(load=False)])
def test_every_identity_case_on_both_engines(identity_cases, name):
    log, params = identity_cases[name]
    logging.getLogger('imu_position').setLevel(logging.ERROR)
    try:
        compiled = pipeline_identity.run_case(name, log, params, 'compiled')
        interpreted = pipeline_identity.run_case(name, log, params, 'python')
    finally:
        logging.getLogger('imu_position').setLevel(logging.NOTSET)
    assert_same_bits(compiled, interpreted)


def batch_outputs(log, params, corrected=False) -> dict:
    r = run_batch(log, params, corrected=corrected)
    out = {k: getattr(r, k) for k in ('position', 'orientation', 'velocity', 'stationary',
                                      'linear_acceleration')}
    out['stats'] = sorted(r.stats.items())
    return out


def assert_batches_agree(log, params, corrected=False):
    assert_same_bits(batch_outputs(log, dict(params, engine='compiled'), corrected),
                     batch_outputs(log, dict(params, engine='python'), corrected))


def stream_outputs(pipe, samples, between=None) -> dict:
    """update() on every sample: every Estimate field, the corrections, the corrected history,
    stats, biases, the filter's attitude."""
    rows, corrections = [], []
    for i, s in enumerate(samples):
        if between is not None:
            between(i, pipe)
        e = pipe.update(s)
        if e is None:
            rows.append([math.nan] * 27)
            continue
        assert type(e.stationary) is bool
        rows.append([e.t, *e.orientation, *e.orientation_covariance.ravel(),
                     *e.angular_velocity, *e.linear_acceleration, *e.position, *e.velocity,
                     float(e.stationary)])
        if e.correction is not None:
            corrections.append(np.column_stack([e.correction.t, e.correction.position]))
    th, ph = pipe.corrected_history()
    return {'rows': np.array(rows), 'history': np.column_stack([th, ph]),
            'corrections': np.concatenate(corrections) if corrections else np.zeros((0, 4)),
            'stats': sorted(pipe.stats.items()),
            'state': np.array(pipe.gyro_bias + pipe.acc_offset + list(pipe.filter.q))}


def assert_streams_agree(samples, params, history_limit=100_000, between=None):
    out = {}
    for engine in ('compiled', 'python'):
        pipe = PositionPipeline(dict(params, engine=engine), history_limit=history_limit)
        assert pipe.engine == engine
        out[engine] = stream_outputs(pipe, samples, between)
    assert_same_bits(out['compiled'], out['python'])
    return out['compiled']


@pytest.fixture(scope='module')
def paper_log():
    return simulate('paper_bench', seed=0).log


CHOICES = {   # a few values of each parameter, drawn at random (seeded) into whole sets
    'world_frame': ['enu', 'ned'], 'filter_type': ['complementary', 'mahony', 'madgwick'],
    'alpha': [0.98, 0.9, 1.0], 'time_constant': [0.0, 0.3], 'mahony_kp': [1.0, 0.3],
    'mahony_ki': [0.0, 0.2], 'madgwick_beta': [0.1, 0.5], 'use_magnetometer': [False, True],
    'accel_rejection': [0.1, 0.02], 'moving_accel_weight': [0.0, 0.2],
    'accel_bias_estimation': [True, False], 'accel_bias_prior': [0.2, 0.05],
    'accel_model_error': [0.1, 0.5], 'gyro_bias_estimation': [True, False],
    'zero_rate_update': [True, False], 'bias_rest_time': [1.5, 0.4],
    'acc_offset_estimation': [True, False],
    'acc_offset_time_constant': [10.0, 1.0], 'alignment_time': [0.25, 0.0, 1.0],
    'deadband': [0.1, 0.0, 0.3], 'lowpass_hz': [1.0, 0.0, 4.0], 'lowpass_order': [2, 1, 5],
    'stationary_window': [0.1, 0.05, 0.3], 'stationary_acc_threshold': [0.15, 0.4],
    'stationary_gyro_threshold': [0.05, 0.2], 'stationary_min_duration': [0.15, 0.05],
    'zupt_velocity_threshold': [0.025, 0.0], 'zupt_speed_ratio': [0.5, 0.9],
    'rest_memory_angle': [2.0, 0.0, 30.0], 'stationary_timeout': [10.0, 0.0, 1.0],
    'motion_model': ['cruise', 'free'], 'rail_constraint': [True, False],
    'cruise_min_pulse': [0.02, 0.0], 'gap_factor': [5.0, 1.5], 'realign_gap': [1.0, 0.1],
}


@pytest.mark.parametrize('seed', range(6))
def test_random_parameter_sets(seed):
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
    log = head(simulate(scenario, seed=seed).log, 8.0)
    assert_batches_agree(log, params)


def test_odd_inputs_through_update(paper_log):
    """Lists, ints, wrong shapes, None, a bad magnetometer: the same numbers and rejections."""
    samples = list(head(paper_log, 2.0).samples())
    samples[500] = ImuSample(samples[500].t, [0.0, 0.0], samples[500].accel)   # wrong shape
    samples[501] = ImuSample(samples[501].t, None, samples[501].accel)
    samples[502] = ImuSample(samples[502].t, [0, 0, 0], [0, 0, 9], [1e-5, 0.0])  # ints, bad mag
    samples[503] = ImuSample(samples[503].t, samples[503].gyro, samples[503].accel,
                             np.array([np.inf, 0.0, 0.0]))
    out = assert_streams_agree(samples, {'use_magnetometer': True})
    stats = dict(out['stats'])
    assert stats['rejected_nonfinite'] == 2 and stats['rejected_mag_nonfinite'] == 2


def test_fault_inputs_are_logged_alike(paper_log, caplog):
    bad = pipeline_identity.with_faults(head(paper_log, 19.0))
    lines = {}
    for engine in ('compiled', 'python'):
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger='imu_position.fusion'):
            run_batch(bad, {'engine': engine})
        lines[engine] = [r.getMessage() for r in caplog.records]
    assert lines['compiled'] == lines['python'] and len(lines['python']) >= 5
    assert any('gap of' in line for line in lines['python'])
    assert any('time did not advance' in line for line in lines['python'])


def test_buffers_grow_alike(paper_log):
    # a 5 s detector window holds 2560 samples (rings start with 2048 rows); a detector that
    # never finds a rest makes one motion segment of the whole log; a deadband far below the
    # noise keeps every sample in one pulse
    long_window = {'stationary_window': 5.0, 'stationary_min_duration': 5.0,
                   'stationary_timeout': 0.0}
    samples = list(head(paper_log, 12.0).samples())
    assert_streams_agree(samples, long_window, history_limit=None)
    assert_streams_agree(samples[:3000], {}, history_limit=100)
    assert_streams_agree(samples[:3000], {}, history_limit=0)
    never_rests = {'stationary_acc_threshold': 0.0, 'stationary_timeout': 0.0,
                   'deadband': 1e-6, 'motion_profile': 'rail'}
    assert_batches_agree(head(paper_log, 12.0), never_rests, corrected=True)
    pipe = PositionPipeline(never_rests, history_limit=0)
    log = head(paper_log, 12.0)
    pipe.run_rows(log.t, log.gyro, log.accel, log.mag)
    from imu_position.fusion.kernel.buffers import PULSE_HISTORY, SEGMENT
    assert pipe._rec.buffers.capacity[PULSE_HISTORY] > 4096      # they did grow
    assert pipe._rec.buffers.capacity[SEGMENT] > 4096


def test_rate_change_redesigns_the_low_pass_alike(paper_log):
    log = head(paper_log, 10.0)
    t = log.t.copy()
    k = 3000
    t[k:] = t[k - 1] + (t[k:] - t[k - 1]) * 1.5     # 512 Hz -> 341 Hz
    changed = ImuLog(t, log.gyro, log.accel, log.mag, log.sample_rate)
    assert_batches_agree(changed, {})
    assert_batches_agree(changed, {'lowpass_hz': 200.0})   # too close to Nyquist: off


def test_run_time_changes_and_reset_mid_stream(paper_log):
    samples = list(head(paper_log, 9.0).samples())

    def between(i, pipe):
        if i == 1500:
            pipe.set_parameters({'world_frame': 'ned', 'filter_type': 'madgwick',
                                 'lowpass_order': 4, 'stationary_window': 0.08,
                                 'accel_bias_prior': 0.1})
        elif i == 2500:
            pipe.set_parameters({'filter_type': 'mahony', 'mahony_ki': 0.2,
                                 'accel_bias_estimation': False, 'motion_model': 'free'})
        elif i == 3200:
            pipe.reset()
        elif i == 3700:
            pipe.set_parameters({'accel_bias_estimation': True, 'world_frame': 'enu',
                                 'filter_type': 'complementary', 'lowpass_hz': 2.0})
    assert_streams_agree(samples, {'filter_type': 'complementary'}, between=between)


def test_progress_is_reported_alike(paper_log):
    log = head(paper_log, 3.0)
    calls = {'compiled': [], 'python': []}
    for engine in calls:
        run_batch(log, {'engine': engine}, progress=lambda i, n, e=engine: calls[e].append((i, n)))
    assert calls['compiled'] == calls['python'] and calls['python'][-1] == (len(log), len(log))
    assert len(calls['python']) >= 100


def test_engine_selection():
    assert resolve_engine('auto') == 'compiled' and resolve_engine('python') == 'python'
    assert PositionPipeline({'engine': 'python'}).engine == 'python'
    pipe = PositionPipeline()
    assert pipe.engine == 'compiled' and pipe.params['engine'] == 'auto'
    with pytest.raises(ParameterError, match='engine'):
        pipe.set_parameters({'engine': 'python'})
    with pytest.raises(AttributeError):
        pipe.filter.q = (1.0, 0.0, 0.0, 0.0)     # the kernel's: read-only
    with pytest.raises(ParameterError, match='engine'):
        PositionPipeline({'engine': 'fast'})


def run_python(code: str, env_extra: dict, pythonpath: str = REPO, timeout: float = 300):
    env = dict(os.environ, PYTHONPATH=pythonpath, **env_extra)
    return subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True,
                          timeout=timeout, cwd=HERE)


def test_without_jit_auto_is_interpreted_and_compiled_refused():
    code = '''
from imu_position.fusion.engine import resolve_engine
from imu_position.fusion.pipeline import PositionPipeline
from imu_position.parameters import ParameterError
assert resolve_engine('auto') == 'python' and PositionPipeline().engine == 'python'
try:
    PositionPipeline({'engine': 'compiled'})
except ParameterError as exc:
    print('refused:', exc)
'''
    r = run_python(code, {'NUMBA_DISABLE_JIT': '1'})
    assert r.returncode == 0, r.stderr
    assert "refused: engine 'compiled' needs numba with its JIT on (NUMBA_DISABLE_JIT is set)" \
        in r.stdout


def copy_package(dest) -> str:
    shutil.copytree(os.path.join(REPO, 'imu_position'), os.path.join(dest, 'imu_position'),
                    ignore=shutil.ignore_patterns('__pycache__'))
    return str(dest)


def test_the_cache_is_one_per_kernel_version_and_any_copy_loads_it(tmp_path):
    """A copy of the package elsewhere (an install tree) hashes the same and loads the cache
    this process's warm-up filled, without compiling; editing any kernel module, here one
    that only other modules call, is another kernel version."""
    PositionPipeline()      # (the cache is ready: conftest warmed it)
    assert jit.cache_is_ready()
    same = copy_package(tmp_path / 'same')
    code = '''
import time
from imu_position.fusion.kernel import jit, step
from imu_position.fusion.pipeline import PositionPipeline
t0 = time.perf_counter()
PositionPipeline()
print(jit.SOURCE_HASH, jit.cache_is_ready(), sum(step.update_one.stats.cache_hits.values()),
      sum(step.update_one.stats.cache_misses.values()), time.perf_counter() - t0)
'''
    r = run_python(code, {}, pythonpath=same)
    assert r.returncode == 0, r.stderr
    source_hash, ready, hits, misses, seconds = r.stdout.split()
    assert source_hash == jit.SOURCE_HASH and ready == 'True'
    assert (int(hits), int(misses)) == (1, 0) and float(seconds) < 60
    assert 'compiling' not in r.stderr
    edited = copy_package(tmp_path / 'edited')
    with open(os.path.join(edited, 'imu_position', 'fusion', 'kernel', 'lowpass.py'),
              'a') as f:
        f.write('\n# an edit\n')
    r = run_python('from imu_position.fusion.kernel import jit\n'
                   'print(jit.SOURCE_HASH, jit.cache_is_ready(), jit.cache_dir())',
                   {'NUMBA_CACHE_DIR': str(tmp_path / 'cache')}, pythonpath=edited)
    assert r.returncode == 0, r.stderr
    other_hash, ready, other_dir = r.stdout.split()
    assert other_hash != jit.SOURCE_HASH and ready == 'False'
    assert other_dir == str(tmp_path / 'cache' / 'imu_position-kernel' / other_hash)
