"""`imu-position process` on CSV and bag logs: read, run and written in blocks (memory does not
grow with the log), and a CSV row with a value beyond the format's range left out, counted and
named once, while the rest of the file is used."""
import os
import subprocess
import sys

import numpy as np
import pytest

from imu_position.io.logs import load_log

EXE = [sys.executable, '-c', 'import sys; from imu_position.cli import main; sys.exit(main())']
HEADER_LINES = 1


@pytest.fixture(scope='module')
def csv_rows(data_dir):
    """The real x-io export of the foot-mounted walk: its header and its data rows (cells after
    the packet number)."""
    with open(os.path.join(data_dir, 'ximu', 'straightLine_CalInertialAndMag.csv')) as f:
        header, *rows = f.read().splitlines(True)
    return header, [r.split(',', 1)[1] for r in rows]


def write_long_csv(path, csv_rows, minutes, rate=256):
    """`minutes` of the real walk's rows, repeated, numbered on."""
    header, body = csv_rows
    with open(path, 'w') as f:
        f.write(header)
        for i in range(int(minutes * 60 * rate)):
            f.write(f'{i},{body[i % len(body)]}')
    return str(path)


def peak_rss_mib(argv, cwd):
    """The peak RSS of one `imu-position` run (os.wait4 on that child alone)."""
    proc = subprocess.Popen(EXE + argv, cwd=cwd, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    err = proc.stderr.read().decode()
    proc.stderr.close()
    assert os.waitstatus_to_exitcode(status) == 0, err
    return usage.ru_maxrss / 1024.0


def test_process_memory_does_not_grow_with_a_csv_or_bag_log(tmp_path, csv_rows):
    """Issue 21 item 10: 30 minutes of CSV (and of a bag made from it) peak at most 1.25x the
    RSS of 5 minutes (before: 248 -> 578 MiB on CSV, 256 -> 419 MiB on a bag)."""
    peaks = {}
    for minutes in (5, 30):
        csv = write_long_csv(tmp_path / f'long{minutes}_CalInertialAndMag.csv', csv_rows, minutes)
        bag = str(tmp_path / f'bag{minutes}')
        subprocess.run(EXE + ['to-bag', csv, '-o', bag], check=True, capture_output=True)
        out = str(tmp_path / 'out.csv')
        peaks['csv', minutes] = peak_rss_mib(['process', csv, '-o', out, '--no-progress'],
                                             tmp_path)
        with open(out) as f:
            assert sum(1 for _ in f) == minutes * 60 * 256 + 1       # every row written
        peaks['bag', minutes] = peak_rss_mib(['process', bag, '-o', out, '--no-progress'],
                                             tmp_path)
        with open(out) as f:
            assert sum(1 for _ in f) == minutes * 60 * 256 + 1
        os.remove(out)
    print({k: round(v) for k, v in peaks.items()})
    for kind in ('csv', 'bag'):
        assert peaks[kind, 30] <= 1.25 * peaks[kind, 5], peaks


@pytest.mark.parametrize('kind', ['csv', 'bag'])
def test_blocks_are_the_whole_log_in_order(tmp_path, csv_rows, kind):
    """log_blocks hands out exactly load_log's samples, across block boundaries (magnetometer
    repeats, packet numbers, stamps), so the streamed run is the whole-log run."""
    path = write_long_csv(tmp_path / 'walk_CalInertialAndMag.csv', csv_rows, 1.5)
    if kind == 'bag':
        bag = str(tmp_path / 'bag')
        subprocess.run(EXE + ['to-bag', path, '-o', bag], check=True, capture_output=True)
        path = bag
    from imu_position.io.logs import log_blocks
    whole = load_log(path)
    reading = log_blocks(path, block_rows=1000)
    blocks = list(reading)
    assert len(blocks) > 15 and reading.samples == reading.total == len(whole)
    assert reading.sample_rate == pytest.approx(whole.sample_rate, rel=1e-6)
    for name in ('t', 'gyro', 'accel', 'mag'):
        joined = np.concatenate([getattr(b, name) for b in blocks])
        np.testing.assert_array_equal(joined, getattr(whole, name), err_msg=name)
    if kind == 'csv':
        for key in ('mag_repeated', 'mag_saturated', 'mag_new'):
            assert reading.meta[key] == whole.meta[key]
        assert whole.meta['mag_repeated'] > 0


def out_of_range_csv(tmp_path, csv_rows, bad_rows, name='walk_CalInertialAndMag.csv'):
    """The real export with the accelerometer X cell of `bad_rows` (data-row indices) 1e30 g."""
    header, body = csv_rows
    path = tmp_path / name
    with open(path, 'w') as f:
        f.write(header)
        for i, row in enumerate(body):
            cells = row.split(',')
            if i in bad_rows:
                cells[3] = '1e30'
            f.write(f'{i},' + ','.join(cells))
    return str(path)


def run_process(argv, cwd):
    return subprocess.run(EXE + ['process'] + argv, cwd=cwd, capture_output=True, text=True)


def test_one_out_of_range_row_is_left_out_named_once_and_the_rest_is_used(tmp_path, csv_rows):
    """Issue 21 item 11: a row with 1e30 g (beyond the format's +-16 g) used to refuse the
    whole file; now that row alone is left out, one warning names its line, and every other
    row is used at its own time."""
    bad = 1000                                      # line 1002 (the header is line 1)
    good = out_of_range_csv(tmp_path, csv_rows, set(), 'good_CalInertialAndMag.csv')
    spiked = out_of_range_csv(tmp_path, csv_rows, {bad})
    done = run_process([spiked, '-o', 'spiked.csv', '--no-progress'], tmp_path)
    assert done.returncode == 0, done.stderr
    warnings = [ln for ln in done.stderr.splitlines() if 'warning' in ln]
    # (the defaults also name the foot profile once: the log is a foot-mounted walk)
    rows = [ln for ln in warnings if 'motion_profile foot' not in ln]
    assert len(rows) == 1 and len(warnings) <= 2, done.stderr
    assert f'line {bad + 2}, column 5' in rows[0] and 'beyond the range' in rows[0]
    assert 'Traceback' not in done.stderr
    assert f'1 of {len(csv_rows[1])} rows rejected' in done.stderr.splitlines()[-1]
    assert run_process([good, '-o', 'good.csv', '--no-progress'], tmp_path).returncode == 0
    ours = np.loadtxt(tmp_path / 'spiked.csv', delimiter=',', skiprows=1)
    reference = np.loadtxt(tmp_path / 'good.csv', delimiter=',', skiprows=1)
    assert len(ours) == len(reference) - 1
    # every other row is there at its own time: nothing after the bad row shifts
    np.testing.assert_array_equal(ours[:, 0], np.delete(reference[:, 0], bad))
    # the same as the good file before the bad row, and within millimetres after 23 m
    np.testing.assert_array_equal(ours[:bad], reference[:bad])
    assert np.abs(ours[-1, 1:4] - reference[-1, 1:4]).max() < 5e-3
    log = load_log(spiked)
    assert len(log) == len(reference) - 1 and log.meta['rows_rejected'] == 1
    assert log.t[bad] == (bad + 1) / 256.0


def test_a_csv_where_most_rows_are_out_of_range_is_still_refused(tmp_path, csv_rows):
    n = len(csv_rows[1])
    path = out_of_range_csv(tmp_path, csv_rows, set(range(5, n)))
    done = run_process([path, '-o', 'out.csv', '--no-progress'], tmp_path)
    assert done.returncode == 2
    lines = [ln for ln in done.stderr.splitlines() if 'error' in ln]
    assert len(lines) == 1 and f'{n - 5} of {n} rows' in lines[0]
    assert 'line 7, column 5' in lines[0] and 'beyond the range' in lines[0]
    assert not (tmp_path / 'out.csv').exists()
