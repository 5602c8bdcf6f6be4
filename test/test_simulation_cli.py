"""`imu-position simulate` end to end: files written, bad input as one clear line."""
import subprocess
import sys

import numpy as np
import pytest

from imu_position.cli import main


def test_simulate_writes_bin_csv_truth(tmp_path, capsys):
    rc = main(['simulate', 'paper_bench', '-o', str(tmp_path), '--seed', '7', '--rate', '256'])
    assert rc == 0
    out = capsys.readouterr().out
    assert '10 steps' in out
    base = tmp_path / 'paper_bench_seed7'
    for suffix in ('.BIN', '_CalInertialAndMag.csv', '_DateTime.csv', '_truth.csv',
                   '_truth_steps.csv', '_meta.json'):
        assert (tmp_path / (base.name + suffix)).stat().st_size > 0
    truth = np.loadtxt(str(base) + '_truth.csv', delimiter=',', skiprows=1)
    assert truth.shape[1] == 12
    np.testing.assert_allclose(np.diff(truth[:, 0]), 1 / 256, atol=2e-6)
    from imu_position.simulation import simulate
    ref = simulate('paper_bench', seed=7, rate_hz=256.0)
    np.testing.assert_allclose(truth[:, 1:4], ref.truth.position, atol=1e-8)


def test_simulate_list(capsys):
    assert main(['simulate', '--list']) == 0
    out = capsys.readouterr().out
    assert 'paper_bench' in out and 'square_2d' in out


@pytest.mark.parametrize('argv, needle', [
    (['simulate', 'nope', '-o', 'x'], 'unknown scenario'),
    (['simulate', 'paper_bench'], '-o DIR'),
    (['simulate', 'paper_bench', '-o', 'x', '--rate', '0'], '--rate'),
    (['simulate', 'paper_bench', '-o', 'x', '--rate', '33.3'], '--rate'),
])
def test_simulate_bad_input_is_one_line(argv, needle, tmp_path):
    proc = subprocess.run([sys.executable, '-c', 'import sys; from imu_position.cli import main; '
                           'sys.exit(main())'] + argv, cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and 'Traceback' not in proc.stderr
