"""Bad input and output paths on the command line (issue 13): every case of
imu_position.testing.faults.bad_input_cases, run through the real `imu-position` console
script, exits 2 with one line (no traceback, no numpy warning), creates nothing and
changes no file. Then what still has to work: the good neighbours of those cases."""
from __future__ import annotations

import os
import stat
import subprocess
import sys

import numpy as np
import pytest

from imu_position.cli import main
from imu_position.testing import faults

HERE = os.path.dirname(os.path.abspath(__file__))
BIN = os.path.join(HERE, 'data', 'ximu', 'straightLine.BIN')
CSV = os.path.join(HERE, 'data', 'ximu', 'straightLine_CalInertialAndMag.csv')
EXE = os.path.join(os.path.dirname(sys.executable), 'imu-position')


def _inputs():
    with open(BIN, 'rb') as f, open(CSV, encoding='ascii') as g:
        return f.read(), g.read()


CASES = faults.bad_input_cases()


@pytest.fixture(scope='module')
def workdir(tmp_path_factory):
    directory = str(tmp_path_factory.mktemp('cases'))
    faults.write_bad_input_files(directory, *_inputs())
    return directory


def run_cli(argv, cwd, timeout=120):
    proc = subprocess.run([EXE] + argv, cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)
    return proc.returncode, [ln for ln in proc.stderr.splitlines() if ln.strip()], proc


@pytest.mark.parametrize('case', CASES, ids=[f"{c['group']}-{c['name']}" for c in CASES])
def test_bad_command_line_is_one_line_and_touches_nothing(workdir, case):
    before = faults.snapshot(workdir)
    rc, err, proc = run_cli(case['argv'], workdir)
    command = case['argv'][0]
    assert rc == 2, proc.stderr
    assert len(err) == 1 and err[0].startswith(f'imu-position {command}: error: '), proc.stderr
    assert case['needle'] in err[0], err[0]
    assert 'Traceback' not in proc.stderr and len(err[0]) < 400
    assert faults.snapshot(workdir) == before          # nothing new, nothing changed


def test_the_cases_cover_every_row_of_the_issue():
    issue = {c['name'] for c in CASES if c['group'] == 'issue'}
    assert {'output_is_input', 'packet_number_over_64_bits', 'waypoint_1e12',
            'bin_sample_rate_999', 'params_alias_bomb', 'params_duplicate_key',
            'plot_missing_folder', 'mag_1e300'} <= issue
    assert sum(n.startswith('csv_sample_rate_') for n in issue) == 4


def test_the_alias_bomb_is_refused_in_well_under_a_second_of_parsing(workdir):
    import time
    start = time.monotonic()
    rc, err, _ = run_cli(['process', 'X.BIN', '-o', 'out.csv', '--params', 'bomb.yaml'],
                         workdir)
    assert rc == 2 and 'line 1' in err[0] and 'bomb.yaml' in err[0]
    assert time.monotonic() - start < 30          # the interpreter start is most of it


# ---------------------------------------------------------------------------- still works
def test_a_matching_sample_rate_on_a_bin_is_accepted(tmp_path, capsys):
    out = tmp_path / 'out.csv'
    assert main(['process', BIN, '-o', str(out), '--sample-rate', '256', '--no-progress']) == 0
    assert out.exists()


def test_a_sample_rate_on_a_bag_that_disagrees_is_refused(tmp_path, capsys):
    bag = str(tmp_path / 'walk.mcap')
    assert main(['to-bag', BIN, '-o', bag]) == 0
    capsys.readouterr()
    assert main(['process', bag, '-o', str(tmp_path / 'o.csv'), '--sample-rate', '100']) == 2
    err = capsys.readouterr().err
    assert 'does not apply' in err and 'stamps' in err
    assert not (tmp_path / 'o.csv').exists()
    folder = str(tmp_path / 'bag')
    assert main(['to-bag', BIN, '-o', folder]) == 0
    capsys.readouterr()
    before = sorted(os.listdir(folder))
    assert main(['process', folder, '-o', os.path.join(folder, 'out.csv')]) == 2
    assert 'inside the input folder' in capsys.readouterr().err
    assert sorted(os.listdir(folder)) == before


def test_process_writes_csv_and_plot_together_with_ordinary_permissions(tmp_path, capsys):
    out, plot = tmp_path / 'out.csv', tmp_path / 'out.png'
    old = os.umask(0o022)
    try:
        assert main(['process', BIN, '-o', str(out), '--plot', str(plot), '--no-progress']) == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(out).st_mode) == 0o644
    assert plot.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert sorted(os.listdir(tmp_path)) == ['out.csv', 'out.png']     # no temporary file left


def test_rerunning_process_onto_its_own_output_replaces_it_atomically(tmp_path, capsys):
    out = tmp_path / 'out.csv'
    argv = ['process', CSV, '-o', str(out), '--no-progress']
    assert main(argv) == 0
    first = out.read_bytes()
    os.chmod(out, 0o640)
    assert main(argv) == 0
    assert out.read_bytes() == first and stat.S_IMODE(os.stat(out).st_mode) == 0o640


def test_decode_creates_only_its_own_folder_and_replaces_stale_exports(tmp_path, capsys):
    out = tmp_path / 'csv'
    assert main(['decode', BIN, '--out-dir', str(out)]) == 0
    names = sorted(os.listdir(out))
    assert 'straightLine_CalInertialAndMag.csv' in names
    stale = out / 'straightLine_PWMoutput.csv'           # not in this log
    stale.write_text('Packet number,AX0,AX2,AX4,AX6\n1,0,0,0,0\n')
    assert main(['decode', BIN, '--out-dir', str(out)]) == 2
    assert main(['decode', BIN, '--out-dir', str(out), '--force']) == 0
    assert sorted(os.listdir(out)) == names                # the stale export is gone
    assert 'removed' in capsys.readouterr().out


def test_simulate_leaves_no_folder_when_it_is_refused(tmp_path, capsys):
    assert main(['simulate', 'waypoints', '-o', str(tmp_path / 'sim'),
                 '--waypoints', '0,0,0;1e12,0,0']) == 2
    assert os.listdir(tmp_path) == []


def test_simulate_writes_every_file_atomically(tmp_path, capsys):
    assert main(['simulate', 'waypoints', '-o', str(tmp_path / 'sim'),
                 '--waypoints', '0,0,0;0.2,0,0', '--rest', '0.5']) == 0
    names = os.listdir(tmp_path / 'sim')
    assert 'waypoints_seed0.BIN' in names and not any(n.startswith('.') for n in names)


def test_to_bag_force_replaces_a_bag_only_when_the_new_one_is_complete(tmp_path, capsys):
    bag = tmp_path / 'bag'
    assert main(['to-bag', BIN, '-o', str(bag)]) == 0
    assert main(['to-bag', CSV, '-o', str(bag), '--force']) == 0
    assert sorted(os.listdir(bag)) == ['bag.mcap', 'metadata.yaml']
    assert sorted(os.listdir(tmp_path)) == ['bag']             # no temporary folder left


def test_csv_values_at_the_edge_of_the_format_are_accepted(tmp_path, capsys):
    header, *rows = open(CSV, encoding='ascii').read().splitlines(True)
    cells = rows[3].rstrip('\n').split(',')
    cells[1], cells[4], cells[7] = '-2048', '-16', '15.99951'      # full scale
    path = tmp_path / 'edge_CalInertialAndMag.csv'
    path.write_text(header + ''.join(rows[:3]) + ','.join(cells) + '\n' + ''.join(rows[4:]))
    from imu_position.io.logs import load_log
    log = load_log(str(path))
    assert np.isclose(log.gyro[3, 0], np.radians(-2048))


# ---------------------------------------------------------------------------- issue 22 item 9
def test_force_replaces_a_log_and_an_ordinary_output_needs_no_force(tmp_path, capsys):
    """Without --force, -o onto a raw log is refused (the cases above); with it the log is
    replaced; re-running onto the command's own earlier output needs nothing."""
    other = tmp_path / 'other.BIN'
    other.write_bytes(open(BIN, 'rb').read())
    assert main(['process', BIN, '-o', str(other), '--no-progress']) == 2
    assert other.read_bytes() == open(BIN, 'rb').read()
    assert main(['process', BIN, '-o', str(other), '--no-progress', '--force']) == 0
    assert other.read_bytes().startswith(b't,x,y,z')
    out = tmp_path / 'out.csv'                          # an earlier output: replaced freely
    assert main(['process', BIN, '-o', str(out), '--no-progress']) == 0
    assert main(['process', BIN, '-o', str(out), '--no-progress']) == 0
    sim = tmp_path / 'sim'
    argv = ['simulate', 'waypoints', '-o', str(sim), '--waypoints', '0,0,0;0.2,0,0', '--rest',
            '0.5']
    assert main(argv) == 0
    assert main(argv) == 2 and 'use --force' in capsys.readouterr().err
    assert main(argv + ['--force']) == 0


def test_decode_force_still_replaces_its_own_exports(tmp_path, capsys):
    out = tmp_path / 'csv'
    assert main(['decode', BIN, '--out-dir', str(out)]) == 0
    assert main(['decode', BIN, '--out-dir', str(out), '--force']) == 0     # CSV exports: yes
