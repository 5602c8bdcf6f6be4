"""`imu-position process` on the real x-IMU log (.BIN and x-io CSV) and its error cases."""
import os
import subprocess
import sys

import numpy as np
import pytest

from imu_position.cli import main
from imu_position.data import ImuLog
from imu_position.estimation.batch import run_batch
from imu_position.io.logs import load_log

HEADER = 't,x,y,z,qw,qx,qy,qz,vx,vy,vz,stationary'


@pytest.fixture(scope='module')
def bin_path(data_dir):
    return os.path.join(data_dir, 'ximu', 'straightLine.BIN')


@pytest.fixture(scope='module')
def csv_path(data_dir):
    return os.path.join(data_dir, 'ximu', 'straightLine_CalInertialAndMag.csv')


def read_out(path):
    with open(path) as f:
        assert f.readline().strip() == HEADER
    return np.loadtxt(path, delimiter=',', skiprows=1)


def test_process_bin_live_matches_run_batch(bin_path, tmp_path, capsys):
    out = tmp_path / 'out.csv'
    assert main(['process', bin_path, '-o', str(out), '--no-progress', '--profile', 'foot']) == 0
    rows = read_out(out)
    log = load_log(bin_path)
    assert len(rows) == len(log)
    assert rows[0, 0] == 0.0 and np.allclose(rows[0, 1:4], 0.0)
    assert np.allclose(np.diff(rows[:, 0]), 1 / 256, atol=1e-5)
    assert np.allclose(np.linalg.norm(rows[:, 4:8], axis=1), 1.0, atol=1e-6)
    ref = run_batch(log, {'motion_profile': 'foot'})     # --profile foot is the preset
    assert np.allclose(rows[:, 1:4], ref.position, atol=2e-6)
    assert np.allclose(rows[:, 4:8], ref.orientation, atol=2e-9)
    assert set(np.unique(rows[:, 11])) <= {0.0, 1.0}
    # the log starts with the foot at rest for several seconds
    assert rows[:256 * 5, 11].all() and np.abs(rows[:256 * 5, 1:4]).max() < 1e-9
    assert 'samples' in capsys.readouterr().err


def test_process_csv_same_as_bin(bin_path, csv_path, tmp_path):
    """The x-io CSV export of the same recording gives the same trajectory start."""
    a, b = tmp_path / 'a.csv', tmp_path / 'b.csv'
    assert main(['process', bin_path, '-o', str(a), '--no-progress']) == 0
    assert main(['process', csv_path, '-o', str(b), '--no-progress', '--sample-rate', '256']) == 0
    ra, rb = read_out(a), read_out(b)
    n = min(len(ra), len(rb), 256 * 8)
    assert np.allclose(ra[:n, 4:8], rb[:n, 4:8], atol=1e-3)


def test_process_paper_mode_corrected_params_and_plot(bin_path, tmp_path):
    params = tmp_path / 'p.yaml'
    params.write_text('estimator:\n  ros__parameters:\n    alpha: 0.99\n    world_frame: ned\n'
                      '    publish_tf: true\n')   # node-only keys are ignored
    out = tmp_path / 'paper.csv'
    png = tmp_path / 'paper.png'
    assert main(['process', bin_path, '-o', str(out), '--mode', 'paper', '--params', str(params),
                 '--plot', str(png), '--no-progress']) == 0
    rows = read_out(out)
    ref = run_batch(load_log(bin_path), {'alpha': 0.99, 'world_frame': 'ned'}, mode='paper')
    assert np.allclose(rows[:, 1:4], ref.position, atol=2e-6)
    assert png.stat().st_size > 10_000
    with open(png, 'rb') as f:
        assert f.read(8) == b'\x89PNG\r\n\x1a\n'
    corr = tmp_path / 'corr.csv'
    assert main(['process', bin_path, '-o', str(corr), '--corrected', '--no-progress']) == 0
    assert len(read_out(corr)) == len(rows)


def test_progress_bar_on_long_logs(tmp_path, capsys):
    n = 25_000
    t = np.arange(n) / 512
    log_arr = np.column_stack([np.zeros((n, 3)), np.tile([0.0, 0.0, 9.81], (n, 1))])
    from imu_position.cli.process import ProgressBar
    bar = ProgressBar('live')
    log = ImuLog(t, log_arr[:, :3], log_arr[:, 3:], np.full((n, 3), np.nan), 512.0)
    run_batch(log, progress=bar)
    err = capsys.readouterr().err
    assert '100%' in err and '[' in err


@pytest.mark.parametrize('argv, needle', [
    (['/nonexistent/log.BIN'], 'no such file'),
    (['{bin}', '--mode', 'paper', '--corrected'], '--corrected applies to live mode'),
    (['{bin}', '--sample-rate', '-5'], 'sample-rate'),
    (['{bin}', '--params', '{bad_params}'], 'alpha'),
    (['{bin}', '--params', '/nonexistent.yaml'], 'cannot read parameter file'),
    (['{empty}'], 'empty file'),
    (['{bin}', '--calibration', '/nonexistent/calibration.yaml'], 'cannot read calibration file'),
    (['{bin}', '--calibration', '{bad_params}'], 'calibrator'),
])
def test_bad_input_exits_nonzero_with_one_line(argv, needle, bin_path, tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('estimator:\n  ros__parameters:\n    alpha: 1.5\n')
    empty = tmp_path / 'empty.BIN'
    empty.write_bytes(b'')
    argv = [a.format(bin=bin_path, bad_params=bad, empty=empty) for a in argv]
    out = tmp_path / 'o.csv'
    cmd = [sys.executable, '-c', 'import sys; from imu_position.cli import main; sys.exit(main())']
    proc = subprocess.run(cmd + ['process', *argv, '-o', str(out), '--no-progress'],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert needle in lines[0] and 'Traceback' not in proc.stderr


def test_unwritable_output(bin_path, tmp_path, capsys):
    rc = main(['process', bin_path, '-o', str(tmp_path / 'missing' / 'o.csv'), '--no-progress'])
    assert rc == 2
    assert 'does not exist' in capsys.readouterr().err


def test_unknown_parameter_is_noted_not_fatal(bin_path, tmp_path, capsys):
    params = tmp_path / 'p.yaml'
    params.write_text('estimator:\n  ros__parameters:\n    alpah: 0.5\n    world_frame_id: odom\n')
    out = tmp_path / 'o.csv'
    assert main(['process', bin_path, '-o', str(out), '--params', str(params),
                 '--no-progress']) == 0
    err = capsys.readouterr().err
    assert 'ignoring unknown parameters' in err and 'alpah' in err
    assert 'world_frame_id' not in err.split('ignoring unknown parameters')[1].split('\n')[0]



def test_calibration_file_is_applied_before_the_pipeline(tmp_path):
    """A log distorted by a known sensor error, processed with the calibration that undoes
    it, gives the clean log's result; without it, the result is visibly off."""
    from imu_position.bag.conversions import write_log_bag
    from imu_position.calibration import save_calibration
    from imu_position.calibration.model import Calibration
    from imu_position.simulation import simulate
    clean = simulate('paper_bench', seed=3, rate_hz=256).log
    cal = Calibration(gyro_bias=[0.02, -0.01, 0.015], accel_bias=[0.15, -0.1, 0.2],
                      accel_matrix=[[1.03, 0.01, 0.0], [0.0, 0.98, -0.02], [0.0, 0.0, 1.02]],
                      date='2026-12-13T00:00:00Z', gyro_calibrated=True, accel_calibrated=True)
    # raw = M^-1 a + b, so that the calibration's M (raw - b) gives the clean reading back
    raw_accel = clean.accel @ np.linalg.inv(cal.accel_matrix).T + cal.accel_bias
    raw = ImuLog(clean.t, clean.gyro + cal.gyro_bias, raw_accel, clean.mag, clean.sample_rate)
    write_log_bag(raw, tmp_path / 'raw.mcap')
    write_log_bag(clean, tmp_path / 'clean.mcap')
    cal_path = save_calibration(str(tmp_path / 'calibration.yaml'), cal)
    outs = {}
    for name, log_name, extra in (('with', 'raw.mcap', ['--calibration', cal_path]),
                                  ('without', 'raw.mcap', []), ('clean', 'clean.mcap', [])):
        outs[name] = tmp_path / f'{name}.csv'
        assert main(['process', str(tmp_path / log_name), '-o', str(outs[name]),
                     '--no-progress', *extra]) == 0
    got, off, ref = (read_out(outs[k]) for k in ('with', 'without', 'clean'))
    np.testing.assert_allclose(got[:, 1:8], ref[:, 1:8], atol=1e-5)
    # uncorrected, the accelerometer error tilts the estimate (~0.9 degrees) and moves the path
    assert np.abs(off[:, 4:8] - ref[:, 4:8]).max() > 0.003
    assert np.abs(off[:, 1:4] - ref[:, 1:4]).max() > 0.005


@pytest.mark.skipif(__import__('importlib').util.find_spec('numba') is None,
                    reason='numba is not installed')
def test_process_names_its_engine_and_both_engines_write_the_same_csv(bin_path, tmp_path,
                                                                       capsys):
    outs = {}
    for engine in ('python', 'compiled'):
        params = tmp_path / f'{engine}.yaml'
        params.write_text(f'estimator:\n  ros__parameters:\n    engine: {engine}\n')
        outs[engine] = tmp_path / f'{engine}.csv'
        assert main(['process', bin_path, '-o', str(outs[engine]), '--no-progress',
                     '--params', str(params)]) == 0
        assert f'live mode ({engine} engine)' in capsys.readouterr().err
    assert outs['python'].read_bytes() == outs['compiled'].read_bytes()
