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


def test_custom_linear_and_waypoints(tmp_path, capsys):
    from imu_position.simulation.writers import read_truth_csv
    assert main(['simulate', 'custom_linear', '-o', str(tmp_path), '--rate', '128', '--step', '0.2',
                 '--forward-steps', '2', '--cycles', '1', '--speed', '0.2', '--mount', '10,5',
                 '--direction', '0']) == 0
    truth = read_truth_csv(tmp_path / 'custom_linear_seed0_truth.csv')
    disp = [s.displacement for s in truth.steps]
    np.testing.assert_allclose(disp, [[0.2, 0, 0], [0.2, 0, 0], [-0.4, 0, 0]], atol=1e-9)
    assert np.abs(np.linalg.norm(truth.velocity, axis=1)).max() == pytest.approx(0.2, rel=1e-3)
    assert main(['simulate', 'waypoints', '-o', str(tmp_path), '--rate', '128',
                 '--waypoints', '1,1,0; 1.3,1,0; 1.3,1.2,0.1']) == 0
    truth = read_truth_csv(tmp_path / 'waypoints_seed0_truth.csv')
    np.testing.assert_allclose(truth.position[0], 0.0)
    np.testing.assert_allclose(truth.position[-1], [0.3, 0.2, 0.1], atol=1e-9)
    assert len(truth.steps) == 2


@pytest.mark.parametrize('argv, needle', [
    (['simulate', 'waypoints', '-o', 'x', '--waypoints', '0,0,0'], 'at least two'),
    (['simulate', 'waypoints', '-o', 'x'], '--waypoints'),
    (['simulate', 'waypoints', '-o', 'x', '--waypoints', '0,0;1,1'], '3 comma-separated'),
    (['simulate', 'custom_linear', '-o', 'x', '--mount', 'a,b'], '--mount'),
    (['simulate', 'custom_linear', '-o', 'x', '--accel', '0'], '--accel'),
    (['simulate', 'custom_linear', '-o', 'x', '--step', 'nan'], '--step'),
])
def test_custom_scenario_bad_options(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]


def test_csv_exports_equal_decoding_the_bin(tmp_path, capsys):
    """The simulator's x-io CSVs are byte-identical to `imu-position decode` of its .BIN."""
    pytest.importorskip('imu_position.cli.decode')
    sim_dir, dec_dir = tmp_path / 'sim', tmp_path / 'dec'
    assert main(['simulate', 'square_2d', '-o', str(sim_dir), '--rate', '128']) == 0
    assert main(['decode', str(sim_dir / 'square_2d_seed0.BIN'), '--out-dir', str(dec_dir)]) == 0
    decoded = sorted(p.name for p in dec_dir.glob('*.csv'))
    assert 'square_2d_seed0_CalInertialAndMag.csv' in decoded and len(decoded) == 6
    for name in decoded:
        assert (dec_dir / name).read_bytes() == (sim_dir / name).read_bytes(), name
