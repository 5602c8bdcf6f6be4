"""`imu-position process` on the real x-IMU log (.BIN and x-io CSV) and its error cases."""
import os
import subprocess
import sys

import numpy as np
import pytest

from imu_position.cli import main
from imu_position.data import ImuLog
from imu_position.fusion.batch import run_batch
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
    err = capsys.readouterr().err
    assert 'samples' in err
    fused = ref.stats['rests_fused']                     # and what taught the gyro bias
    assert fused > 0 and f'the gyro bias was learnt from {fused} rest windows' in err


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


def test_profile_is_a_preset_that_params_override(tmp_path):
    """--profile loads config/profiles/NAME.yaml; a value in --params wins over it; the file's
    own motion_profile is used when --profile is not given."""
    from imu_position.cli.process import load_params
    from imu_position.fusion.profiles import profile_values
    rail = profile_values('rail')
    values = load_params(None, 'rail')
    assert values['motion_profile'] == 'rail'
    assert all(values[k] == v for k, v in rail.items())
    own = tmp_path / 'own.yaml'
    own.write_text('estimator:\n  ros__parameters:\n    zupt_velocity_threshold: 0.04\n')
    values = load_params(str(own), 'rail')
    assert values['zupt_velocity_threshold'] == 0.04 and values['motion_model'] == 'cruise'
    own.write_text('estimator:\n  ros__parameters:\n    motion_profile: "foot"\n')
    assert load_params(str(own))['level_stride_height'] == profile_values('foot')[
        'level_stride_height'] > 0.0
    assert load_params(None)['motion_profile'] == ''


# ---------------------------------------------------------------------------- issue 22 items 3, 4
def _one_line_error(capsys, argv):
    rc = main(argv)
    err = [ln for ln in capsys.readouterr().err.splitlines() if ': error: ' in ln]
    assert rc == 2 and len(err) == 1, err
    return err[0]


def _csv_with_accel(csv_path, tmp_path, every, value='15.9'):
    """The real CSV with the accelerometer X of every `every`-th row at `value` g (15.9 g: in
    the format, beyond the default accel_range of 8.8 g)."""
    header, *rows = open(csv_path, encoding='ascii').read().splitlines(True)
    out = [header]
    for i, row in enumerate(rows):
        cells = row.rstrip('\n').split(',')
        if i % every == 0:
            cells[4] = value
        out.append(','.join(cells) + '\n')
    path = tmp_path / f'every{every}_CalInertialAndMag.csv'
    path.write_text(''.join(out))
    return path


@pytest.mark.parametrize('mode', [[], ['--corrected'], ['--mode', 'paper']])
def test_a_run_where_every_sample_is_rejected_fails_and_writes_nothing(csv_path, tmp_path,
                                                                       capsys, mode):
    """Was exit 0, a header-only CSV and "final position (nan, nan, nan), rejected 0"."""
    params = tmp_path / 'range.yaml'
    params.write_text('estimator:\n  ros__parameters:\n    accel_range: 1.0\n')
    out = tmp_path / 'out.csv'
    if mode == ['--mode', 'paper']:          # the paper chain has no range check: it runs
        assert main(['process', csv_path, '-o', str(out), '--no-progress', '--params',
                     str(params)] + mode) == 0
        return
    line = _one_line_error(capsys, ['process', csv_path, '-o', str(out), '--no-progress',
                                    '--params', str(params)] + mode)
    assert 'no sample was estimated: all 9963 were rejected (9963 beyond the sensor range)' \
        in line and 'accel_range 1 m/s^2' in line
    assert not out.exists() and os.listdir(tmp_path) == ['range.yaml']
    every = _csv_with_accel(csv_path, tmp_path, 1)            # each sample 15.9 g: the data
    line = _one_line_error(capsys, ['process', str(every), '-o', str(out), '--no-progress'] + mode)
    assert 'all 9963 were rejected (9963 beyond the sensor range)' in line
    assert not out.exists()


def test_the_summary_counts_every_kind_of_rejection(csv_path, tmp_path, capsys):
    """"rejected" counted the non-finite samples only: 3321 out-of-range rows said 0."""
    every3 = _csv_with_accel(csv_path, tmp_path, 3)
    assert main(['process', str(every3), '-o', str(tmp_path / 'o.csv'), '--no-progress']) == 0
    summary = capsys.readouterr().err.splitlines()[-1]
    assert 'rejected 3321 (3321 beyond the sensor range)' in summary
    # a bag with NaN and out-of-range samples: both kinds, and the total
    from imu_position.bag.conversions import write_log_bag
    log = load_log(csv_path)
    log.gyro[::100, 1] = np.nan
    log.accel[50::100, 2] = 150.0
    write_log_bag(log, tmp_path / 'both.mcap')
    assert main(['process', str(tmp_path / 'both.mcap'), '-o', str(tmp_path / 'b.csv'),
                 '--no-progress']) == 0
    summary = capsys.readouterr().err.splitlines()[-1]
    assert 'rejected 200 (100 not finite, 100 beyond the sensor range)' in summary


def _calibration_file(tmp_path, **values):
    from imu_position.calibration import save_calibration
    from imu_position.calibration.model import Calibration
    return save_calibration(str(tmp_path / 'calibration.yaml'), Calibration(**values))


def test_a_physically_absurd_calibration_is_refused(bin_path, tmp_path, capsys):
    """accel_matrix 1000 x identity: every sample 9800 m/s^2 at rest, all rejected, exit 0.
    Now refused when the file is read (a calibration scales by 0.8 to 1.25); an accel_bias
    within its bound that still makes |g| at rest 4.7 m/s^2 is refused by the data."""
    out = tmp_path / 'out.csv'
    thousand = _calibration_file(tmp_path, accel_matrix=1000 * np.eye(3))
    line = _one_line_error(capsys, ['process', bin_path, '-o', str(out), '--no-progress',
                                    '--calibration', str(thousand)])
    assert 'accel_matrix' in line and 'would read 9.81e+03' in line
    biased = _calibration_file(tmp_path, accel_bias=[0.0, 0.0, 4.9])
    line = _one_line_error(capsys, ['process', bin_path, '-o', str(out), '--no-progress',
                                    '--calibration', str(biased)])
    assert 'the calibrated accelerometer reads 4.66 m/s^2 at rest (9.54 before)' in line
    assert not out.exists()
    good = _calibration_file(tmp_path, accel_bias=[0.0, 0.0, 0.05])
    assert main(['process', bin_path, '-o', str(out), '--no-progress', '--calibration',
                 str(good)]) == 0


def test_a_log_in_the_wrong_unit_is_warned_about(bin_path, tmp_path, capsys):
    from imu_position.bag.conversions import write_log_bag
    log = load_log(bin_path)
    log.accel /= 9.80665                                       # g, not m/s^2
    write_log_bag(log, tmp_path / 'in_g.mcap')
    assert main(['process', str(tmp_path / 'in_g.mcap'), '-o', str(tmp_path / 'o.csv'),
                 '--no-progress']) == 0
    err = capsys.readouterr().err
    assert 'warning: ' in err and 'reads 0.973 m/s^2 at rest, not 9.8' in err


@pytest.mark.parametrize('mode', [[], ['--corrected'], ['--mode', 'paper']])
def test_a_log_of_non_finite_samples_only_is_one_line_in_every_mode(bin_path, tmp_path,
                                                                    capsys, mode):
    """A bag whose every gyro reading is NaN: paper mode raised ValueError (a traceback)."""
    from imu_position.bag.conversions import write_log_bag
    log = load_log(bin_path)
    log.gyro[:] = np.nan
    write_log_bag(log, tmp_path / 'nan.mcap')
    out = tmp_path / 'out.csv'
    line = _one_line_error(capsys, ['process', str(tmp_path / 'nan.mcap'), '-o', str(out),
                                    '--no-progress'] + mode)
    assert 'all 9963 were rejected (9963 not finite)' in line and not out.exists()
