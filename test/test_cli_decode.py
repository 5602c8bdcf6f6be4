"""`imu-position decode`: byte-identical x-io export, error cases exit non-zero with one line."""
import os
import subprocess
import sys

import pytest

from imu_position.cli import main

DATA = os.path.join(os.path.dirname(__file__), 'data', 'ximu')
BIN = os.path.join(DATA, 'straightLine.BIN')
CSV = os.path.join(DATA, 'straightLine_CalInertialAndMag.csv')


def test_decode_reproduces_xio_export_byte_for_byte(tmp_path, capsys):
    assert main(['decode', BIN, '--out-dir', str(tmp_path / 'out')]) == 0
    out = tmp_path / 'out'
    names = sorted(os.listdir(out))
    assert names == sorted(f'straightLine_{s}.csv' for s in (
        'Errors', 'Commands', 'DateTime', 'CalBattAndTherm', 'CalInertialAndMag', 'Quaternion',
        'RotationMatrix', 'EulerAngles'))
    with open(CSV, 'rb') as f:
        expected = f.read()
    assert (out / 'straightLine_CalInertialAndMag.csv').read_bytes() == expected
    printed = capsys.readouterr().out
    assert '15188 packets, 0 frames rejected' in printed and '9963 rows' in printed
    # row counts of the other files (spec A13)
    lines = {n: (out / n).read_text().splitlines() for n in names}
    assert len(lines['straightLine_Quaternion.csv']) == 4982 + 1
    assert len(lines['straightLine_DateTime.csv']) == 40 + 1
    assert lines['straightLine_DateTime.csv'][1] == '0,2000,1,1,10,20,54'
    assert lines['straightLine_CalBattAndTherm.csv'][1] == '2,3.985352,27.05469'
    assert lines['straightLine_Commands.csv'][1].startswith('15187,2,')
    assert lines['straightLine_Quaternion.csv'][1].startswith('4,0.990355')


def test_decode_crlf_matches_modulo_line_endings(tmp_path):
    assert main(['decode', BIN, '--out-dir', str(tmp_path), '--line-ending', 'crlf',
                 '--sample-rate', '256']) == 0
    got = (tmp_path / 'straightLine_CalInertialAndMag.csv').read_bytes()
    with open(CSV, 'rb') as f:
        assert got.replace(b'\r\n', b'\n') == f.read() and b'\r\n' in got


def test_decode_refuses_to_overwrite_without_force(tmp_path, capsys):
    assert main(['decode', BIN, '--out-dir', str(tmp_path)]) == 0
    assert main(['decode', BIN, '--out-dir', str(tmp_path)]) == 2
    assert 'use --force' in capsys.readouterr().err
    assert main(['decode', BIN, '--out-dir', str(tmp_path), '--force']) == 0


def run_cli(*args):
    # the installed console script's entry point, in a fresh interpreter
    code = 'import sys; from imu_position.cli import main; sys.exit(main(sys.argv[1:]))'
    return subprocess.run([sys.executable, '-c', code, *args],
                          capture_output=True, text=True, timeout=60)


def file_with(content):
    def make(folder):
        path = folder / 'log.BIN'
        path.write_bytes(content)
        return str(path)
    return make


@pytest.mark.parametrize('make, message', [
    (lambda d: str(d / 'missing.BIN'), 'no such file'),
    (file_with(b''), 'empty file'),
    (file_with(b'just text\n' * 100), 'not an x-IMU log'),
    (lambda d: str(d), 'is a directory'),
    (lambda d: CSV, 'not a CSV export'),
])
def test_decode_errors_exit_nonzero_with_one_line(tmp_path, make, message):
    path = make(tmp_path)
    result = run_cli('decode', path, '--out-dir', str(tmp_path / 'out'))
    assert result.returncode != 0
    err = result.stderr.strip()
    assert len(err.splitlines()) == 1 and message in err and 'Traceback' not in err


def test_decode_bad_sample_rate_and_out_dir_is_a_file(tmp_path):
    result = run_cli('decode', BIN, '--sample-rate', '-5', '--out-dir', str(tmp_path))
    assert result.returncode != 0 and len(result.stderr.strip().splitlines()) == 1
    f = tmp_path / 'file'
    f.write_text('x')
    result = run_cli('decode', BIN, '--out-dir', str(f))
    assert result.returncode != 0 and 'not a directory' in result.stderr


def test_decode_does_not_import_rclpy():
    code = ('import sys; from imu_position.cli import main; '
            f'main(["decode", {BIN!r}, "--out-dir", sys.argv[1]]); '
            'assert "rclpy" not in sys.modules')
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        result = subprocess.run([sys.executable, '-c', code, d], capture_output=True, text=True,
                                timeout=60)
    assert result.returncode == 0, result.stderr


def test_mostly_garbage_file_is_rejected_and_leaves_no_csv(tmp_path):
    import random
    with open(BIN, 'rb') as f:
        good = f.read(70_000)
    rng = random.Random(1)
    path = tmp_path / 'junk.BIN'
    path.write_bytes(good + bytes(rng.randrange(256) for _ in range(200_000)))
    result = run_cli('decode', str(path), '--out-dir', str(tmp_path / 'out'))
    assert result.returncode != 0 and 'not an x-IMU log' in result.stderr
    assert not (tmp_path / 'out').exists() or os.listdir(tmp_path / 'out') == []


def test_corrupted_log_still_decodes_with_rejections_reported(tmp_path, capsys):
    with open(BIN, 'rb') as f:
        data = bytearray(f.read())
    data[1000] ^= 0x01                  # a bit error in one frame
    path = tmp_path / 'hit.BIN'
    path.write_bytes(bytes(data))
    assert main(['decode', str(path), '--out-dir', str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert '1 frames rejected (checksum 1)' in out
    # the damaged frame (the one holding byte 1000) is the only packet missing
    ends = [i for i, b in enumerate(data) if b & 0x80]
    end = next(e for e in ends if e >= 1000)
    start = max(e for e in ends if e < 1000) + 1
    hit_is_inertial = end - start + 1 == 23
    rows = (tmp_path / 'hit_CalInertialAndMag.csv').read_text().splitlines()
    assert len(rows) - 1 == 9963 - hit_is_inertial
