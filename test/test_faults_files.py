"""File faults: truncated, zero-length and wrong-type logs, broken CSVs, broken parameter
files. Every command exits non-zero with ONE clear line (never a traceback), except on a
file cut short (.BIN, CSV, MCAP), where every complete packet, row or message is good data
and must come through, with a warning line for a cut CSV or MCAP."""
import csv
import os

import numpy as np
import pytest

from imu_position.cli import main
from imu_position.testing import faults

HERE = os.path.dirname(os.path.abspath(__file__))
BIN = os.path.join(HERE, 'data', 'ximu', 'straightLine.BIN')
CSV = os.path.join(HERE, 'data', 'ximu', 'straightLine_CalInertialAndMag.csv')
COMMANDS = ('decode', 'process', 'calibrate', 'to-bag')


@pytest.fixture(scope='module')
def bad_files(tmp_path_factory):
    with open(BIN, 'rb') as f:
        real_bin = f.read()
    with open(CSV, 'r', encoding='ascii') as f:
        real_csv = f.read()
    return faults.bad_log_files(str(tmp_path_factory.mktemp('bad')), real_bin, real_csv)


def _argv(command, log, out):
    return {'decode': ['decode', log, '--out-dir', out],
            'process': ['process', log, '-o', out + '.csv', '--no-progress'],
            'calibrate': ['calibrate', log, '-o', out + '.yaml'],
            'to-bag': ['to-bag', log, '-o', out + '.mcap']}[command]


def _run(capsys, argv):
    rc = main(argv)                       # an uncaught exception fails the test: a traceback
    captured = capsys.readouterr()
    return rc, [line for line in captured.err.splitlines() if line.strip()]


REJECTED = ['zero_length.BIN', 'zero_length_CalInertialAndMag.csv',
            'png.BIN', 'png_CalInertialAndMag.csv',
            'text.BIN', 'text_CalInertialAndMag.csv', 'header_only_CalInertialAndMag.csv',
            'missing_columns_CalInertialAndMag.csv', 'missing_cell_CalInertialAndMag.csv',
            'extra_columns_CalInertialAndMag.csv', 'non_numeric_CalInertialAndMag.csv',
            'nan_cell_CalInertialAndMag.csv', 'inf_cell_CalInertialAndMag.csv',
            'not_a_bag.mcap', 'directory.BIN', 'missing.BIN']


@pytest.mark.parametrize('command', COMMANDS)
@pytest.mark.parametrize('name', REJECTED)
def test_bad_log_is_one_clear_line(bad_files, tmp_path, capsys, command, name):
    path, _ = bad_files[name]
    if command == 'decode' and not name.endswith('.BIN'):
        pytest.skip('decode takes .BIN logs only')
    out = str(tmp_path / 'out')
    rc, err = _run(capsys, _argv(command, path, out))
    assert rc == 2
    assert len(err) == 1, err
    assert err[0].startswith(f'imu-position {command}: error: ')
    assert os.path.basename(path) in err[0]          # it names the file
    # nothing half-written is left behind
    leftovers = [p for p in os.listdir(tmp_path) if p.startswith('out')]
    if command == 'decode' and leftovers:
        assert os.listdir(tmp_path / 'out') == []
    else:
        assert leftovers == []


def _complete_inertial_packets(data: bytes, keep: int) -> list:
    injected = faults.truncate(data, keep)
    return [raw for i, raw in faults.inertial_frames(data) if injected.good[i]]


def test_truncated_bin_keeps_every_complete_packet(bad_files, tmp_path, capsys):
    path, _ = bad_files['truncated.BIN']
    with open(BIN, 'rb') as f:
        full = f.read()
    expected = len(_complete_inertial_packets(full, os.path.getsize(path)))
    assert 0 < expected < 9963

    rc, err = _run(capsys, _argv('decode', path, str(tmp_path / 'dec')))
    assert rc == 0, err
    exported = [p for p in os.listdir(tmp_path / 'dec') if p.endswith('_CalInertialAndMag.csv')]
    with open(tmp_path / 'dec' / exported[0], newline='') as f:
        rows = list(csv.reader(f))[1:]
    assert len(rows) == expected                      # only the cut packet is missing

    rc, err = _run(capsys, _argv('process', path, str(tmp_path / 'proc')))
    assert rc == 0, err
    out = np.genfromtxt(tmp_path / 'proc.csv', delimiter=',', names=True)
    assert len(out) == expected and np.isfinite(out['x']).all()

    rc, err = _run(capsys, _argv('to-bag', path, str(tmp_path / 'bag')))
    assert rc == 0, err
    from imu_position.bag.reader import read_imu_bag
    assert len(read_imu_bag(str(tmp_path / 'bag.mcap'))) == expected


def test_bad_parameter_files_are_one_clear_line(bad_files, tmp_path, capsys):
    png, _ = bad_files['png.BIN']
    broken = tmp_path / 'broken.yaml'
    broken.write_text('estimator:\n  ros__parameters: [1, 2\n')
    out_of_range = tmp_path / 'range.yaml'
    out_of_range.write_text('estimator:\n  ros__parameters:\n    alpha: 5.0\n')
    wrong_type = tmp_path / 'type.yaml'
    wrong_type.write_text('estimator:\n  ros__parameters:\n    alpha: "high"\n')
    for params, needle in ((png, 'not a YAML text file'), (str(broken), 'not valid YAML'),
                           (str(out_of_range), 'alpha'), (str(wrong_type), 'alpha'),
                           (str(tmp_path / 'none.yaml'), 'none.yaml')):
        rc, err = _run(capsys, ['process', BIN, '-o', str(tmp_path / 'o.csv'), '--no-progress',
                                '--params', params])
        assert rc == 2 and len(err) == 1 and needle in err[0], err
        assert not (tmp_path / 'o.csv').exists()


def test_binary_calibration_file_is_a_calibration_error(bad_files):
    from imu_position.calibration.calibration_file import load_calibration
    from imu_position.calibration.model import CalibrationError
    png, _ = bad_files['png.BIN']
    with pytest.raises(CalibrationError, match='not UTF-8'):
        load_calibration(png)


@pytest.mark.parametrize('rate', ['0', '-5', 'nan', 'inf'])
def test_bad_sample_rate_is_one_clear_line(tmp_path, capsys, rate):
    rc, err = _run(capsys, ['process', CSV, '-o', str(tmp_path / 'o.csv'), '--no-progress',
                            '--sample-rate', rate])
    assert rc == 2 and len(err) == 1 and 'sample' in err[0] and rate in err[0], err


def _process_rows(capsys, log, out):
    rc, err = _run(capsys, _argv('process', log, out))
    assert rc == 0, err
    return np.loadtxt(out + '.csv', delimiter=',', skiprows=1), err


def test_cut_csv_keeps_every_complete_row_with_one_warning(bad_files, tmp_path, capsys):
    path, _ = bad_files['truncated_CalInertialAndMag.csv']
    with open(path, 'rb') as f:
        complete_rows = f.read().count(b'\n') - 1      # lines ended by a break, minus the header
    full, _ = _process_rows(capsys, CSV, str(tmp_path / 'full'))
    cut, err = _process_rows(capsys, path, str(tmp_path / 'cut'))
    # (the defaults name the foot profile too: the log is a foot-mounted walk)
    warnings = [ln for ln in err if ': warning: ' in ln and 'motion_profile foot' not in ln]
    assert len(warnings) == 1 and 'ends in the middle of line' in warnings[0], err
    assert f'{complete_rows} complete rows kept' in warnings[0]
    # live mode is causal: the cut log's result is the full log's, up to the cut
    assert len(cut) == complete_rows
    np.testing.assert_array_equal(cut, full[:complete_rows])


def test_cut_bags_keep_every_complete_message_and_empty_ones_are_one_line(tmp_path, capsys):
    from imu_position.bag.reader import read_imu_bag
    assert main(['to-bag', BIN, '-o', str(tmp_path / 'good.mcap')]) == 0
    capsys.readouterr()
    data = (tmp_path / 'good.mcap').read_bytes()
    (tmp_path / 'cut.mcap').write_bytes(data[:len(data) // 2])
    (tmp_path / 'empty.mcap').write_bytes(b'')
    (tmp_path / 'header.mcap').write_bytes(data[:100])       # cut before any message
    full, _ = _process_rows(capsys, str(tmp_path / 'good.mcap'), str(tmp_path / 'full'))
    cut, err = _process_rows(capsys, str(tmp_path / 'cut.mcap'), str(tmp_path / 'cut'))
    warnings = [ln for ln in err if ': warning: ' in ln and 'motion_profile foot' not in ln]
    assert len(warnings) == 1 and 'ends early' in warnings[0] and 'kept' in warnings[0], err
    assert 0 < len(cut) < len(full)
    np.testing.assert_array_equal(cut, full[:len(cut)])     # causal: the same rows up to the cut
    rc, err = _run(capsys, _argv('to-bag', str(tmp_path / 'cut.mcap'), str(tmp_path / 'again')))
    assert rc == 0 and any('ends early' in ln for ln in err), err
    assert len(read_imu_bag(str(tmp_path / 'again.mcap'))) == len(cut)
    for name, reason in (('empty.mcap', 'empty file'), ('header.mcap', 'no complete message')):
        for command in ('process', 'calibrate', 'to-bag'):
            rc, err = _run(capsys, _argv(command, str(tmp_path / name), str(tmp_path / 'o')))
            assert rc == 2 and len(err) == 1 and reason in err[0], err


@pytest.mark.parametrize('script, parameter, name', [
    ('driver', 'log_file', 'png.BIN'), ('driver', 'log_file', 'zero_length.BIN'),
    ('driver', 'log_file', 'missing_cell_CalInertialAndMag.csv'),
    ('calibrator', 'calibration_file', 'png.BIN')])
def test_node_given_a_bad_file_prints_one_line(bad_files, script, parameter, name):
    import subprocess
    import sys
    path, _ = bad_files[name]
    exe = os.path.join(os.path.dirname(sys.executable), script)
    args = [exe, '--ros-args', '-p', f'{parameter}:={path}']
    if script == 'driver':
        args += ['-p', 'source:=file']
    proc = subprocess.run(args, capture_output=True, text=True, timeout=60)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and lines[0].startswith(f'{script}: error: ') and name in lines[0]


# ---------------------------------------------------------------------------- issue 22 item 14
_PEAK = ('import resource, subprocess, sys\n'
         'proc = subprocess.run(sys.argv[1:], capture_output=True, text=True)\n'
         'sys.stderr.write(proc.stderr)\n'
         'print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, proc.returncode)\n')


def _peak_rss_mib(argv):
    """(peak RSS of the command in MiB, exit status, stderr lines): measured by the kernel
    (getrusage of the child), not timed."""
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, '-c', _PEAK] + argv, capture_output=True, text=True,
                          timeout=300)
    kib, rc = proc.stdout.split()
    return int(kib) / 1024, int(rc), [ln for ln in proc.stderr.splitlines() if ln.strip()]


@pytest.mark.parametrize('content, name', [('0xFF', 'big.BIN'), ('random', 'big.BIN'),
                                           ('LF', 'big.ximu3'), ('random', 'big.ximu3')])
def test_garbage_as_large_as_a_long_log_is_refused_in_memory_of_its_size(tmp_path, content,
                                                                        name):
    """40 MB of 0xFF (every byte an x-IMU frame), of line breaks (every byte an x-IMU3
    message) or of random bytes: refused in one line with at most the file's size on top of
    a run on a small good log (was 18x the file for .BIN: the chunk boundaries were searched
    over the whole rest of the file, 8 bytes per terminator; 57x for .ximu3: ten arrays of 8
    bytes per byte, and one Python step per message). decode likewise (its check pass was a
    streaming decoder at one Python step per frame: 45 s per 100 MB of 0xFF)."""
    import sys
    size = 40 << 20
    path = tmp_path / name
    path.write_bytes({'0xFF': b'\xff' * size, 'LF': b'\n' * size}.get(content) or
                     np.random.default_rng(22).integers(0, 256, size, np.uint8).tobytes())
    exe = os.path.join(os.path.dirname(sys.executable), 'imu-position')
    base, rc, _ = _peak_rss_mib([exe, 'process', BIN, '-o', str(tmp_path / 'good.csv'),
                                 '--no-progress'])
    assert rc == 0
    peak, rc, err = _peak_rss_mib([exe, 'process', str(path), '-o', str(tmp_path / 'o.csv'),
                                   '--no-progress'])
    assert rc == 2 and len(err) == 1 and ('not an x-IMU log' in err[0]
                                          or 'not an x-IMU3 log' in err[0]), err
    assert peak - base < 2 * size / 2**20, (peak, base)
    decode_base, rc, _ = _peak_rss_mib([exe, 'decode', BIN, '--out-dir', str(tmp_path / 'g')])
    assert rc == 0
    peak, rc, err = _peak_rss_mib([exe, 'decode', str(path), '--out-dir', str(tmp_path / 'd')])
    assert rc == 2 and len(err) == 1 and 'not an x-IMU' in err[0], err
    assert peak < 2 * decode_base, (peak, decode_base)      # streamed: not the file's size
    assert not os.path.exists(tmp_path / 'o.csv') and not os.path.exists(tmp_path / 'd')


_OUT_OF_MEMORY = '''
import contextlib, io, resource, sys
from imu_position.cli import main
with contextlib.redirect_stderr(io.StringIO()):        # warm: the engine loaded, then a limit
    assert main(['process', sys.argv[1], '-o', sys.argv[3] + '.warm.csv', '--no-progress']) == 0
size = [int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmSize')][0]
limit = size * 1024 + (100 << 20)
resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
sys.exit(main(['process', sys.argv[2], '-o', sys.argv[3], '--no-progress']))
'''


def test_a_log_too_large_for_the_memory_left_is_one_line_not_a_traceback(tmp_path):
    """A good 40 MB log with 100 MB of address space left (RLIMIT_AS): numpy's MemoryError
    was a traceback; now one line, exit 2, no output file."""
    import subprocess
    import sys
    with open(BIN, 'rb') as f:
        one = f.read()
    big = tmp_path / 'long.BIN'
    big.write_bytes(one * 140)
    out = tmp_path / 'out.csv'
    proc = subprocess.run([sys.executable, '-c', _OUT_OF_MEMORY, BIN, str(big), str(out)],
                          capture_output=True, text=True, timeout=300)
    lines = [ln for ln in proc.stderr.splitlines() if ': error: ' in ln]
    assert proc.returncode == 2, proc.stderr
    assert 'Traceback' not in proc.stderr and len(lines) == 1 and 'out of memory' in lines[0]
    assert not out.exists()


# ---------------------------------------------------------------------------- issue 22 items 7, 8
def _special_input(kind, tmp_path):
    """A path that is not a readable regular file, and the words its error must say."""
    if kind == 'fifo':
        path = tmp_path / 'fifo.BIN'
        os.mkfifo(path)
        return str(path), 'is a pipe or FIFO, not a regular file'
    if kind == 'urandom':
        return '/dev/urandom', 'is a character device, not a regular file'
    if kind == 'null':
        return '/dev/null', 'is a character device, not a regular file'
    if kind == 'link_loop':
        os.symlink('b.BIN', tmp_path / 'a.BIN')
        os.symlink('a.BIN', tmp_path / 'b.BIN')
        return str(tmp_path / 'a.BIN'), 'is a symbolic link loop'
    os.symlink('gone.BIN', tmp_path / 'broken.BIN')
    return str(tmp_path / 'broken.BIN'), 'is a broken symbolic link'


def _console(argv, cwd, shell=False):
    """The real console script; a hang (a FIFO opened blocking) fails as a timeout."""
    import subprocess
    import sys
    exe = os.path.join(os.path.dirname(sys.executable), argv[0])
    cmd = ['bash', '-c', exe + ' ' + argv[1]] if shell else [exe] + argv[1:]
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=60)
    return proc.returncode, [ln for ln in proc.stderr.splitlines() if ln.strip()], proc


@pytest.mark.parametrize('command', COMMANDS)
def test_process_substitution_is_refused_as_a_pipe_not_as_empty(tmp_path, command):
    """`imu-position process <(cat log.BIN)`: was "empty file"."""
    out = {'decode': f'--out-dir {tmp_path}/dec', 'process': f'-o {tmp_path}/o.csv',
           'calibrate': f'-o {tmp_path}/c.yaml', 'to-bag': f'-o {tmp_path}/b.mcap'}[command]
    rc, err, proc = _console(['imu-position', f'{command} <(cat {BIN}) {out}'], tmp_path,
                             shell=True)
    assert rc == 2 and len(err) == 1, proc.stderr
    assert err[0].startswith(f'imu-position {command}: error: /dev/fd/')
    assert 'is a pipe or FIFO, not a regular file' in err[0]
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize('command', COMMANDS)
@pytest.mark.parametrize('kind', ['fifo', 'urandom', 'null', 'link_loop', 'broken_link'])
def test_a_log_that_is_not_a_regular_file_is_said_so_in_one_line(tmp_path, command, kind):
    """A FIFO hung or was "empty file", /dev/urandom "empty file", a link loop "no such
    file": each now one line that says what it is, at once, nothing written."""
    path, needle = _special_input(kind, tmp_path)
    out = str(tmp_path / 'out')
    argv = {'decode': ['decode', path, '--out-dir', out],
            'process': ['process', path, '-o', out + '.csv', '--no-progress'],
            'calibrate': ['calibrate', path, '-o', out + '.yaml'],
            'to-bag': ['to-bag', path, '-o', out + '.mcap']}[command]
    rc, err, proc = _console(['imu-position'] + argv, tmp_path)
    assert rc == 2 and len(err) == 1, proc.stderr
    assert err[0].startswith(f'imu-position {command}: error: ') and needle in err[0], err[0]
    assert not any(p.startswith('out') for p in os.listdir(tmp_path))


@pytest.mark.parametrize('option', ['--params', '--calibration', '--truth'])
def test_a_fifo_given_for_a_settings_file_is_refused_not_waited_on(tmp_path, option):
    """A FIFO as --params or --calibration hung the command at start (item 7); --truth too."""
    fifo = tmp_path / 'settings.yaml'
    os.mkfifo(fifo)
    argv = (['to-bag', BIN, '-o', str(tmp_path / 'b.mcap'), option, str(fifo)]
            if option == '--truth' else
            ['process', BIN, '-o', str(tmp_path / 'o.csv'), '--no-progress', option, str(fifo)])
    rc, err, proc = _console(['imu-position'] + argv, tmp_path)
    assert rc == 2 and len(err) == 1 and 'is a pipe or FIFO' in err[0], proc.stderr
    assert 'settings.yaml' in err[0]
    assert sorted(os.listdir(tmp_path)) == ['settings.yaml']


def test_a_fifo_calibration_file_stops_the_calibrator_in_one_line(tmp_path):
    """calibration_file a FIFO: the calibrator hung at start (item 7)."""
    fifo = tmp_path / 'calibration.yaml'
    os.mkfifo(fifo)
    rc, err, proc = _console(['calibrator', '--ros-args', '-p', f'calibration_file:={fifo}'],
                             tmp_path)
    assert rc == 2 and len(err) == 1, proc.stderr
    assert err[0].startswith('calibrator: error: ') and 'is a pipe or FIFO' in err[0]


_DRIVER_OUT_OF_MEMORY = '''
import resource, sys
from imu_position.nodes import driver
size = [int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmSize')][0]
limit = size * 1024 + (200 << 20)
resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
sys.exit(driver.main(['driver', '--ros-args', '-p', 'source:=file', '-p',
                      'log_file:=' + sys.argv[1]]))
'''


def test_a_replay_log_too_large_for_the_memory_left_stops_the_driver_in_one_line(tmp_path):
    """The driver loads its log_file whole: a MemoryError there was a traceback."""
    import subprocess
    import sys
    with open(BIN, 'rb') as f:
        one = f.read()
    big = tmp_path / 'long.BIN'
    big.write_bytes(one * 400)                       # 116 MB
    proc = subprocess.run([sys.executable, '-c', _DRIVER_OUT_OF_MEMORY, str(big)],
                          capture_output=True, text=True, timeout=300)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip() and 'warning' not in ln]
    assert proc.returncode == 2, proc.stderr
    assert 'Traceback' not in proc.stderr and lines[-1].startswith('driver: error: out of memory')
