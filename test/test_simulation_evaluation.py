"""Scoring helpers (imu_position.evaluation) against constructed estimates with known errors."""
import math
import os

import numpy as np
import pytest

from imu_position.evaluation import (Estimate, orientation_errors, read_output_csv, score,
                                     step_noise_floor)
from imu_position.simulation import simulate
from imu_position.simulation import rotations as rot


@pytest.fixture(scope='module')
def bench():
    return simulate('paper_bench', seed=0, rate_hz=128.0, noise_free=True).truth


def test_perfect_estimate_scores_zero(bench):
    sc = score(Estimate(bench.t, bench.position, bench.orientation), bench, accel_noise_density=0.0098)
    assert len(sc.steps) == 10
    assert sc.mean_abs_step_error_pct == pytest.approx(0.0, abs=1e-9)
    assert sc.return_to_start_m == pytest.approx(0.0, abs=1e-12)
    assert sc.end_error_m == pytest.approx(0.0, abs=1e-12)
    assert sc.tilt_rms_deg == pytest.approx(0.0, abs=1e-5)
    assert sc.heading_rms_deg == pytest.approx(0.0, abs=1e-5)
    # floor of a 10 cm move at 0.1 m/s with 1 mg/√Hz: ~3.7 %, of the whole bench ~3.5 cm
    assert 3.0 < sc.steps[0].floor_pct < 4.5
    assert 0.030 < sc.floor_end_m < 0.040


def test_known_errors_are_reported(bench):
    pos = bench.position * 1.05                      # every move 5 % too long
    pos = pos + np.column_stack([0.002 * bench.t, np.zeros_like(bench.t), -0.001 * bench.t])
    yaw_err = rot.from_axis_angle([0, 0, 1], math.radians(3.0))
    tilt_err = rot.from_axis_angle([1, 0, 0], math.radians(2.0))
    q = rot.multiply(yaw_err, rot.multiply(bench.orientation, tilt_err))
    sc = score(Estimate(bench.t, pos, q), bench)
    along = [s.along_error_pct for s in sc.steps]
    np.testing.assert_allclose(along, 5.0, atol=1e-6)
    assert sc.worst_step_error_pct == pytest.approx(5.0, abs=1e-6)
    T = bench.t[-1]
    assert sc.end_error_m == pytest.approx(math.hypot(0.002 * T, 0.001 * T), rel=1e-3)
    assert sc.lateral_drift_m == pytest.approx(0.002 * T, rel=1e-3)   # x is lateral to a y rail
    assert sc.vertical_drift_m == pytest.approx(0.001 * T, rel=1e-3)
    assert sc.tilt_rms_deg == pytest.approx(2.0, abs=0.05)
    assert sc.heading_rms_deg == pytest.approx(3.0, abs=0.1)


def test_orientation_error_sign_and_wrap():
    q_true = np.tile([1.0, 0, 0, 0], (3, 1))
    q_est = np.array([rot.from_axis_angle([0, 0, 1], math.radians(a)) for a in (10, -170, 190)])
    tilt, heading = orientation_errors(q_est, q_true)
    np.testing.assert_allclose(tilt, 0.0, atol=1e-6)
    np.testing.assert_allclose(heading, [10, -170, -170], atol=1e-6)
    _, heading = orientation_errors(-q_est, q_true)          # double cover
    np.testing.assert_allclose(heading, [10, -170, -170], atol=1e-6)


def test_output_csv_round_trip(tmp_path, bench):
    path = tmp_path / 'out.csv'
    with open(path, 'w') as f:
        f.write('t,x,y,z,qw,qx,qy,qz,vx,vy,vz,stationary\n')
        for i in range(len(bench.t)):
            f.write(','.join('%.9g' % v for v in (bench.t[i], *bench.position[i], *bench.orientation[i],
                                                  *bench.velocity[i])) + ',%d\n' % bench.stationary[i])
    est = read_output_csv(path)
    sc = score(est, bench)
    assert sc.mean_abs_step_error_pct < 1e-5


def test_floor_formula():
    assert step_noise_floor(1.0, 0.01) == pytest.approx(0.01 / math.sqrt(12))


def test_end_to_end_simulate_process_score(tmp_path, capsys):
    """simulate -> .BIN -> imu-position process (live) -> output CSV scored against truth CSV."""
    pytest.importorskip('imu_position.cli.process')
    from imu_position.cli import main as cli
    from imu_position.evaluation import main as evaluate_main
    from imu_position.simulation.writers import read_truth_csv
    assert cli(['simulate', 'paper_bench', '-o', str(tmp_path), '--seed', '1', '--rate', '256']) == 0
    base = tmp_path / 'paper_bench_seed1'
    out = tmp_path / 'out.csv'
    assert cli(['process', str(base) + '.BIN', '-o', str(out), '--no-progress',
                '--profile', 'rail']) == 0         # a linear unit: the bench's profile
    capsys.readouterr()
    est = read_output_csv(out)
    truth = read_truth_csv(str(base) + '_truth.csv')
    assert len(est.t) == len(truth.t)
    sc = score(est, truth, accel_noise_density=0.0074)
    # The live estimate tracks the bench: well inside the paper's 25 % worst step.
    assert len(sc.steps) == 10
    assert sc.mean_abs_step_error_pct < 10.0
    assert sc.end_error_m < 0.10
    assert sc.tilt_rms_deg < 3.0
    # and the command-line scorer reads the same files
    assert evaluate_main([str(out), str(base) + '_truth.csv']) == 0
    text = capsys.readouterr().out
    assert 'steps: 10' in text and 'end error' in text


@pytest.mark.parametrize('command', ['evaluation', 'imu-position'])
def test_a_closed_pipe_ends_the_output_without_a_traceback(tmp_path, command):
    """Issue 21 item 5: `python -m imu_position.evaluation ... | head` ended in a BrokenPipeError
    traceback. The reader here has gone before the first byte: exit 141 (as a Unix tool killed
    by SIGPIPE), nothing on stderr."""
    import subprocess
    import sys
    CLI = 'import sys; from imu_position.cli import main; sys.exit(main())'
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    source = os.path.join(repo, 'bags', 'paper_bench_source')
    if command == 'evaluation':
        out = tmp_path / 'bench.csv'
        subprocess.run([sys.executable, '-c', CLI, 'process',
                        os.path.join(source, 'paper_bench.BIN'), '-o', str(out), '--no-progress'],
                       check=True, capture_output=True)
        argv = [sys.executable, '-m', 'imu_position.evaluation', str(out),
                os.path.join(source, 'paper_bench_truth.csv'), '--json']
    else:
        argv = [sys.executable, '-c', CLI, 'simulate', '--list']
    read_end, write_end = os.pipe()
    os.close(read_end)                      # the reader is gone: every write is EPIPE
    done = subprocess.run(argv, stdout=write_end, stderr=subprocess.PIPE, text=True)
    os.close(write_end)
    assert done.returncode == 141, done.stderr
    assert done.stderr == ''


def test_turned_onto_recovers_a_heading_and_keeps_the_height():
    """A path turned by 30° about the vertical is turned back exactly, heights untouched."""
    from imu_position.evaluation import turned_onto
    rng = np.random.default_rng(0)
    ref = rng.normal(size=(50, 3))
    a = math.radians(30.0)
    est = ref.copy()
    est[:, 0] = math.cos(a) * ref[:, 0] + math.sin(a) * ref[:, 1]
    est[:, 1] = -math.sin(a) * ref[:, 0] + math.cos(a) * ref[:, 1]
    turned, angle = turned_onto(est, ref)
    assert math.degrees(angle) == pytest.approx(30.0)
    np.testing.assert_allclose(turned, ref, atol=1e-12)
