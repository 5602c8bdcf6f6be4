"""Run the fault scenarios and write docs/reliability.md (the table of issue 6).

Each row: the fault, how many were injected, whether the pipeline survived (kept running,
or the command exited with one clear line), the good samples lost, and the command that
reproduces the row. Rows come from two kinds of runs:

  * measured here, ROS-free: byte-stream faults through both decoders (bit flips, garbage,
    cuts), every broken file through every command (in process, like the console script),
    every invalid parameter value against the specs;
  * bad command lines (issue 13: numbers out of range, outputs onto inputs or into missing
    folders, YAML alias bombs and duplicate keys; issue 22: outputs onto other logs, pipes,
    FIFOs and link loops, settings that reject every sample, absurd calibrations, a broken
    bag metadata.yaml), in process, in a folder of their files;
  * issue 22, measured here: hostile x-IMU3 messages, a .BIN joined to itself, and garbage
    files as large as a long log (peak memory and time, against a good log of that size);
  * node-level faults (real rclpy nodes): the fault tests are run with pytest and the row
    says whether they passed; their figures (counts injected and lost) are the tests'.

    python benchmarks/fault_report.py                         # all rows, writes the doc
    python benchmarks/fault_report.py --soak-json soak.json   # also the soak figures
    python benchmarks/fault_report.py --no-nodes              # ROS-free rows only (fast)
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import re
import shlex
import subprocess
import sys
import tempfile

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, 'test', 'data', 'ximu', 'straightLine.BIN')
CSV = os.path.join(ROOT, 'test', 'data', 'ximu', 'straightLine_CalInertialAndMag.csv')
DOC = os.path.join(ROOT, 'docs', 'reliability.md')
PYTEST = f'{os.path.relpath(sys.executable, ROOT)} -m pytest -q'


def serial_rows() -> list:
    from imu_position.protocol.bulk import decode_bulk
    from imu_position.protocol.decoder import XimuDecoder
    from imu_position.protocol.packets import InertialMagPacket
    from imu_position.testing import faults
    real = open(BIN, 'rb').read()
    inertial = faults.inertial_frames(real)
    originals = [raw for _, raw in inertial]

    def measure(what, injected, unit, command):
        dec = XimuDecoder()
        got = []
        for pos in range(0, len(injected.data), 4096):           # serial-sized reads
            got += [tuple(r.raw) for r in dec.feed(injected.data[pos:pos + 4096])
                    if type(r) is InertialMagPacket]
        dec.finish()
        bulk = decode_bulk(injected.data)
        same = ([tuple(int(v) for v in row) for row in bulk.inertial_raw] == got
                and bulk.stats == dec.stats)
        good = [raw for i, raw in inertial if injected.good[i]]
        merged = sum(1 for i, _ in inertial if injected.merged[i])
        lost = faults.count_lost(good, got)
        corrupted = faults.count_lost(got, originals)
        rejected = sum(dec.stats.rejected.values())
        return dict(fault=what, injected=f'{injected.count} {unit}',
                    survived='yes' if same else 'NO (decoders disagree)',
                    lost=f'{lost} of {len(good)}',
                    note=(f'{rejected} frames rejected and counted; {merged} intact frames '
                          f'lost to a damaged terminator before them (protocol, A4 X3/X4); '
                          f'{corrupted} corrupted samples passed the 8-bit checksum'),
                    command=command)

    rows = []
    for rate in (1e-4, 1e-3, 1e-2):
        rows.append(measure(f'bit flips {rate:g}/byte (decoders)',
                            faults.flip_bits(real, rate, np.random.default_rng(int(rate * 1e6))),
                            'bytes flipped',
                            f'{PYTEST} test/test_faults_serial.py -k "bit_flips and {rate:g}"'))
    rows.append(measure('garbage bursts, anywhere (decoders)',
                        faults.insert_garbage(real, 300, 64, np.random.default_rng(7)),
                        'bursts of 1-64 B',
                        f'{PYTEST} test/test_faults_serial.py -k "garbage and False"'))
    rows.append(measure('garbage bursts between packets (decoders)',
                        faults.insert_garbage(real, 300, 64, np.random.default_rng(7), True),
                        'bursts of 1-64 B',
                        f'{PYTEST} test/test_faults_serial.py -k "garbage and True"'))
    rows.append(measure('stream cut mid-packet (decoders)',
                        faults.truncate(real, len(real) // 3 + 5), 'cut',
                        f'{PYTEST} test/test_faults_serial.py -k cut'))
    return rows


def file_rows(workdir: str) -> list:
    from imu_position.cli import main
    from imu_position.testing import faults
    files = faults.bad_log_files(os.path.join(workdir, 'bad'), open(BIN, 'rb').read(),
                                 open(CSV, encoding='ascii').read())
    rows = []
    for name, (path, what) in files.items():
        results, lines = [], []
        for command in ('decode', 'process', 'calibrate', 'to-bag'):
            if command == 'decode' and not name.endswith('.BIN'):
                continue
            out = os.path.join(workdir, f'out_{command}_{name}')
            argv = {'decode': ['decode', path, '--out-dir', out],
                    'process': ['process', path, '-o', out + '.csv', '--no-progress'],
                    'calibrate': ['calibrate', path, '-o', out + '.yaml'],
                    'to-bag': ['to-bag', path, '-o', out + '.mcap']}[command]
            err = io.StringIO()
            try:
                with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                    rc = main(argv)
            except BaseException as exc:                  # a traceback: not survived
                rc = f'{type(exc).__name__}'
            errors = [ln for ln in err.getvalue().splitlines() if ln.strip()]
            results.append((command, rc, errors))
            if errors:   # the warning or error line, not the summary of a salvaged run
                line = next((e for e in errors if ': warning: ' in e or ': error: ' in e),
                            errors[-1])
                lines.append(line.replace(os.path.dirname(path) + '/', ''))
        if name == 'truncated.BIN':
            ok = all(rc == 0 for c, rc, _ in results if c != 'calibrate')
            lost = '0 beyond the cut packet'
        elif name == 'truncated_CalInertialAndMag.csv':
            ok = all(rc == 0 for c, rc, _ in results if c != 'calibrate')
            lost = '0 beyond the cut row'
        else:
            ok = all(rc == 2 and len(e) == 1 for _, rc, e in results)
            lost = 'n/a (refused)'
        rows.append(dict(fault=f'file: {what}', injected=f'{len(results)} commands',
                         survived='yes' if ok else 'NO', lost=lost,
                         note=('decode/process/to-bag use every complete packet'
                               if name == 'truncated.BIN' else lines[0] if lines else ''),
                         command=f'imu-position process DIR/bad/{name} -o out.csv'))
    return rows


def input_rows(workdir: str) -> list:
    """Issue 13: bad numbers, outputs onto inputs, strict YAML. Each command line runs in
    process (like the console script) in a folder of its files; survived = exit 2, one
    line naming the reason, no warning, nothing created and no file changed."""
    import warnings
    from imu_position.cli import main
    from imu_position.testing import faults
    folder = os.path.join(workdir, 'input')
    faults.write_bad_input_files(folder, open(BIN, 'rb').read(), open(CSV, encoding='ascii').read())
    results = []
    here = os.getcwd()
    for case in faults.bad_input_cases():
        before = faults.snapshot(folder)
        err = io.StringIO()
        os.chdir(folder)
        try:
            with warnings.catch_warnings(record=True) as caught, \
                    contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                warnings.simplefilter('always')
                rc = main(list(case['argv']))
        except BaseException as exc:               # a traceback: not survived
            rc, caught = type(exc).__name__, []
        finally:
            os.chdir(here)
        lines = [ln for ln in err.getvalue().splitlines() if ln.strip()]
        ok = (rc == 2 and len(lines) == 1 and case['needle'] in lines[0] and not caught
              and faults.snapshot(folder) == before)
        line = lines[-1].replace(folder + os.sep, '') if lines else f'exit {rc}'
        results.append((case, ok, line))

    def command(c):
        return 'cd DIR/input && imu-position ' + ' '.join(
            shlex.quote(a if len(a) < 40 else a[:12] + '...') for a in c['argv'])

    rows = []
    for case, ok, line in results:
        if case['group'] not in ('issue', 'issue22'):
            continue
        rows.append(dict(fault=f"input: {case['what']}", injected='1 command line',
                         survived='yes' if ok else 'NO', lost='n/a (refused)',
                         note=line[:220], command=command(case)))
    for group in sorted({c['group'] for c, _, _ in results} - {'issue', 'issue22'}):
        mine = [(c, ok, line) for c, ok, line in results if c['group'] == group]
        bad = [c['name'] for c, ok, _ in mine if not ok]
        rows.append(dict(fault=f'input: {group}: ' + '; '.join(c['what'] for c, _, _ in mine),
                         injected=f'{len(mine)} command lines',
                         survived='yes' if not bad else 'NO (' + ', '.join(bad) + ')',
                         lost='n/a (refused)', note=mine[0][2][:160],
                         command=f'{PYTEST} test/test_faults_input.py -k {group}'))
    return rows


def _run_cli(argv, cwd=None):
    """(exit status, stderr lines) of `imu-position argv` run in process (as the script)."""
    from imu_position.cli import main
    err = io.StringIO()
    here = os.getcwd()
    try:
        if cwd:
            os.chdir(cwd)
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            rc = main(list(argv))
    except BaseException as exc:                 # a traceback: not survived
        rc = type(exc).__name__
    finally:
        os.chdir(here)
    return rc, [ln for ln in err.getvalue().splitlines() if ln.strip()]


_PEAK = ('import resource, subprocess, sys, time\n'
         'start = time.monotonic()\n'
         'proc = subprocess.run(sys.argv[1:], capture_output=True, text=True)\n'
         'print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, proc.returncode, '
         'time.monotonic() - start)\n'
         'sys.stderr.write(proc.stderr)\n')


def _peak(argv):
    """(peak RSS MiB, exit status, wall s, stderr lines) of a console-script run."""
    proc = subprocess.run([sys.executable, '-c', _PEAK] + argv, capture_output=True, text=True,
                          timeout=900)
    kib, rc, wall = proc.stdout.split()
    return (int(kib) / 1024, int(rc), float(wall),
            [ln for ln in proc.stderr.splitlines() if ln.strip()])


def issue22_rows(workdir: str, megabytes: int = 100) -> list:
    """Issue 22 (bad input, round 3), measured here: hostile x-IMU3 messages, a .BIN joined
    to itself, and garbage files as large as long logs (peak memory and time of the refusal
    against a good log of the same size)."""
    sys.path.insert(0, os.path.join(ROOT, 'test'))
    from ximu3_simulator import make_stream
    from imu_position.io.logs import load_log
    from imu_position.protocol.ximu3 import encode_binary
    rows = []
    folder = os.path.join(workdir, 'issue22')
    os.makedirs(folder, exist_ok=True)
    # -- item 1: one of each message a decoder must not trust, between good ones
    hostile = [b'\xdb\xdc' + encode_binary('I', 1, (0.0,) * 6)[1:],
               b'\xdb\xdd' + encode_binary('M', 1, (0.0,) * 3)[1:],
               b'I,' + b'9' * 30 + b',1,2,3,4,5,6\n', b'N,' + b'9' * 4000 + b',a note\n',
               encode_binary('I', 1 << 63, (0.0,) * 6), b'{' + b'[' * 3000 + b'\n',
               encode_binary('A', 5, (float('inf'), 0.0, 0.0))]
    messages = make_stream(10.0, rate=100.0, binary=True)
    body = [m.data for m in messages]
    for i, bad in enumerate(hostile):
        body.insert(50 + 100 * i, bad)
    path = os.path.join(folder, 'hostile.ximu3')
    with open(path, 'wb') as f:
        f.write(b''.join(body))
    good = sum(1 for m in messages if m.record.kind == 'inertial')
    results = []
    for command, argv in (('process', ['-o', os.path.join(folder, 'h.csv'), '--no-progress']),
                          ('decode', ['--out-dir', os.path.join(folder, 'h_csv')]),
                          ('to-bag', ['-o', os.path.join(folder, 'h.mcap')])):
        results.append(_run_cli([command, path] + argv)[0])
    log = load_log(path)
    rejected = sum(log.meta['decoder']['rejected'].values())
    rows.append(dict(fault='x-IMU3: an escaped first byte unstuffing below 0x80, stamps beyond '
                           '64 bits / int64, JSON nested 3000 deep, binary Euler angles of inf',
                     injected=f'{len(hostile)} messages x 3 commands',
                     survived='yes' if results == [0, 0, 0] else f'NO ({results})',
                     lost=f'{good - len(log)} of {good}',
                     note=f'{rejected} rejected and counted, 1 AHRS message counted as '
                          f'orientation_invalid; was ValueError from chr(): a traceback, and '
                          'the driver worker stopped over TCP/UDP',
                     command=f'{PYTEST} test/test_ximu3_files.py -k "hostile or holding_inf"'))
    # -- item 2: a .BIN joined to itself
    with open(BIN, 'rb') as f:
        one = f.read()
    joined = os.path.join(folder, 'twice.BIN')
    with open(joined, 'wb') as f:
        f.write(one + one)
    rc, err = _run_cli(['process', joined, '-o', os.path.join(folder, 't.csv'), '--no-progress'])
    with contextlib.redirect_stderr(io.StringIO()):          # its warning: in the row
        rate = load_log(joined).sample_rate
    warning = next((ln for ln in err if ': warning: ' in ln and 'clock' in ln), '')
    rows.append(dict(fault='file: a .BIN joined to itself (`cat a.BIN a.BIN`)',
                     injected='1 join', survived='yes' if rc == 0 and rate == 256 and warning
                     else 'NO', lost='0', note=f'{rate:g} Hz (was 512 Hz, no word); '
                     + warning.replace(folder + '/', ''),
                     command=f'{PYTEST} test/test_logs.py -k "joined or disagree"'))
    # -- item 14: garbage as large as a long log, against a good log of that size
    size = megabytes << 20
    exe = os.path.join(os.path.dirname(sys.executable), 'imu-position')
    good_bin = os.path.join(folder, 'good.BIN')
    with open(good_bin, 'wb') as f:
        f.write(one * (size // len(one)))
    good_peak, _, good_wall, _ = _peak([exe, 'process', good_bin, '-o',
                                        os.path.join(folder, 'g.csv'), '--no-progress'])
    rng = np.random.default_rng(22)
    for what, name, content in (
            ('0xFF bytes named .BIN', 'ff.BIN', b'\xff' * size),
            ('random bytes named .BIN', 'random.BIN', rng.integers(0, 256, size, np.uint8)),
            ('line breaks named .ximu3', 'lf.ximu3', b'\n' * size),
            ('random bytes named .ximu3', 'random.ximu3', rng.integers(0, 256, size, np.uint8))):
        path = os.path.join(folder, name)
        with open(path, 'wb') as f:
            f.write(content if isinstance(content, bytes) else content.tobytes())
        peak, rc, wall, err = _peak([exe, 'process', path, '-o', os.path.join(folder, 'o.csv'),
                                     '--no-progress'])
        d_peak, d_rc, d_wall, d_err = _peak([exe, 'decode', path, '--out-dir',
                                             os.path.join(folder, 'd')])
        ok = rc == 2 and len(err) == 1 and d_rc == 2 and len(d_err) == 1 and \
            peak < 2 * good_peak
        rows.append(dict(fault=f'file: {megabytes} MB of {what}', injected='2 commands',
                         survived='yes' if ok else 'NO', lost='n/a (refused)',
                         note=(f'process {peak:.0f} MiB, {wall:.1f} s; decode {d_peak:.0f} '
                               f'MiB, {d_wall:.1f} s (a good {megabytes} MB .BIN: process '
                               f'{good_peak:.0f} MiB, {good_wall:.0f} s); '
                               + (err[0].replace(folder + '/', '') if err else '')),
                         command=f'{PYTEST} test/test_faults_files.py -k garbage_as_large'))
        os.unlink(path)
    os.unlink(good_bin)
    return rows


def parameter_rows() -> list:
    from imu_position.calibration.config import CALIBRATOR_PARAMETERS
    from imu_position.driver.config import DRIVER_PARAMETERS
    from imu_position.fusion.config import ESTIMATOR_PARAMETERS
    from imu_position.estimator.config import NODE_PARAMETERS
    from imu_position.testing.faults import invalid_values
    rows = []
    for node, specs in (('driver', DRIVER_PARAMETERS), ('calibrator', CALIBRATOR_PARAMETERS),
                        ('estimator', tuple(ESTIMATOR_PARAMETERS) + tuple(NODE_PARAMETERS))):
        n = sum(len(invalid_values(s)) for s in specs)
        rows.append(dict(fault=f'parameters: every invalid value, {node}',
                         injected=f'{n} values x2 (start-up, run time) over {len(specs)} '
                                  'parameters', survived=None, lost='n/a',
                         note='test decides', command=f'{PYTEST} test/test_faults_parameters.py '
                                                      f'-k {node}'))
    return rows


NODE_TESTS = [
    ('serial: bit flips 1e-4/1e-3/1e-2 through the driver on a pty, then a silent device, '
     'then unplug + replug', '1 stream, 1 silence, 1 replug',
     'test/test_faults_serial.py::test_driver_on_a_pty_survives_bit_flips_and_a_silent_device'),
    ('serial: garbage bursts + unplug/replug (one mid-frame) through the driver',
     '3 bursts, 2 unplugs', 'test/test_driver_serial.py -k garbage_unplug'),
    ('driver: replay at 10x and more (rate_factor 0), reliable depth-10 subscriber',
     '9963 samples', 'test/test_driver_replay.py -k fast_replay'),
    ('estimator: NaN/inf in Imu (12) and in MagneticField (1)', '13 messages',
     'test/test_faults_messages.py::test_nan_and_inf_are_rejected_counted_and_every_good_sample_published'),
    ('estimator: duplicated stamps mid-move', '6 messages',
     'test/test_faults_messages.py::test_stale_stamps_are_dropped_not_a_reset_mid_move[duplicated]'),
    ('estimator: out-of-order stamps mid-move (swapped pairs)', '6 swaps',
     'test/test_faults_messages.py::test_stale_stamps_are_dropped_not_a_reset_mid_move[out_of_order]'),
    ('estimator: zero stamps', '8 messages',
     'test/test_faults_messages.py::test_zero_stamps_are_good_samples_with_a_fallback_time'),
    ('estimator: time jump +5 s, then -10 s', '2 jumps',
     'test/test_faults_messages.py::test_time_jumps_forward_and_back_are_survived_and_counted'),
    ('estimator: bursts of 256 messages back to back (>10x rate), best effort', '3 bursts',
     'test/test_faults_messages.py::test_bursts_at_ten_times_the_rate_lose_nothing_uncounted'),
    ('calibrator: NaN, zero and duplicated stamps', '36 messages',
     'test/test_faults_messages.py::test_calibrator_passes_faulty_messages_on_unchanged_and_keeps_running'),
    ('estimator: one Imu stamp +1e6 s ahead, or one at 1970 (input_samples_missed jumped by '
     '5e8 / 8.7e11): now one time jump, 0 missed', '1 message each',
     'test/test_faults_nodes_input.py -k "wild_stamp or max_stamp_jump"'),
    ('frame ids of 100 kB, with spaces or a leading slash: estimator world_frame_id / '
     'child_frame_id and driver frame_id at start-up (exit 2), at run time through the '
     'parameter service (refused), and in incoming Imu messages (not used as TF child)',
     '5 values x 6 places', 'test/test_faults_nodes_input.py -k frame'),
    ('calibrator: calibration_file set at run time to an unrelated file, then fit_and_save',
     '1 parameter set', 'test/test_faults_nodes_input.py -k cannot_be_changed'),
    ('calibrator: fit_and_save through a symlink onto a 0644 file, into a new file (umask), '
     'into a missing folder', '3 saves',
     'test/test_faults_nodes_input.py -k "keeps_the_mode or umask_mode or creates_no_folder"'),
    ('calibrator: 300 NaN-only magnetometer readings, then fit_and_save', '300 messages',
     'test/test_faults_nodes_input.py -k nan_only'),
    # issue 22
    ('driver: an x-IMU3 over TCP, UDP and a pty sending escaped first bytes, stamps beyond '
     '64 bits, JSON nested 3000 deep among its garbage (the worker stopped for good)',
     '3 transports x 2 encodings', 'test/test_driver_ximu3.py -k "pty or tcp or udp"'),
    ('node --params-file of 48 MB (1.85 M keys): rcl parsed it 12+ min at full CPU, deaf to '
     'SIGINT/SIGTERM; now refused by its size before rclpy.init; 1 MiB still stops on SIGTERM',
     '2 files', 'test/test_faults_parameters.py -k "50_mb or largest"'),
    ('node --params-file that is a YAML list, a scalar, a value outside ros__parameters, '
     'malformed, with a duplicate key, missing (a 22-line RCLError traceback) or a FIFO (a '
     'hang): estimator, driver, calibrator, pipeline', '7 files x 4 scripts',
     'test/test_faults_parameters.py -k bad_params_file'),
    ('node parameters nobody declares (`-p no_such_param:=3`, a typo in a params file): now '
     'warned about at start', '3 names x 2 scripts',
     'test/test_faults_parameters.py -k "unknown_parameter or shipped"'),
    ('calibrator: calibration_file a FIFO (hung at start); accel_matrix 1000 x identity',
     '3 start-ups', 'test/test_faults_files.py::test_a_fifo_calibration_file_stops_the_'
     'calibrator_in_one_line test/test_faults_parameters.py -k absurd_accel_matrix'),
    ('calibrator: fit_and_save onto a .BIN put at calibration_file', '1 save',
     'test/test_faults_nodes_input.py -k never_overwrites'),
    ('estimator: Imu stamps with nanosec >= 1e9 (was 1017 missed samples and a re-align), one '
     'imu/mag; a bag stamp likewise; the calibrator\'s collection', '4 + 1 + 1 + 4 messages',
     'test/test_faults_nodes_input.py -k "nanosec or invalid_stamp"'),
    ('estimator: 2 s at 512 Hz, then a real 256 Hz stream (was 256 missed a second for ~4 s '
     'and a WARN), with 3 real losses after the change', '1 rate change, 3 losses',
     'test/test_faults_nodes_input.py -k steady_slower'),
    ('parameters: every invalid value, all nodes (start-up, run time, atomic sets, read-only, '
     'cross checks, console scripts)', 'see the rows above', 'test/test_faults_parameters.py'),
]
NODE_LOST = {
    'test_bursts': 'the dropped ones, every one counted (input_samples_missed)',
    'out_of_order': '1 per swap (the late one; counted)',
    'nanosec or invalid_stamp': '1 per invalid stamp (dropped; counted as invalid_stamps)',
    'steady_slower': 'the 3 lost upstream, counted',
}


def node_rows(env) -> tuple:
    rows, figures = [], {}
    for what, injected, test in NODE_TESTS:
        proc = subprocess.run([sys.executable, '-m', 'pytest', '-q', '-s', '-p', 'no:cacheprovider']
                              + shlex.split(test), cwd=ROOT, env=env, capture_output=True, text=True,
                              timeout=900)
        passed = proc.returncode == 0 and ' passed' in proc.stdout
        m = re.search(r'burst: sent (\d+), received (\d+), missed (\d+)', proc.stdout)
        note = ''
        if m:
            figures['burst'] = tuple(int(v) for v in m.groups())
            note = (f'sent {m.group(1)}, received {m.group(2)}, counted missing {m.group(3)}')
        lost = next((v for k, v in NODE_LOST.items() if k in test), '0')
        if m:
            lost = f'{m.group(3)} dropped by the best-effort input, all counted'
        rows.append(dict(fault=what, injected=injected, survived='yes' if passed else 'NO',
                         lost=lost if passed else 'see test', note=note or
                         ('passed' if passed else proc.stdout.strip().splitlines()[-1][:120]),
                         command=f'{PYTEST} {test}'))
    return rows, figures


def table(rows) -> str:
    out = ['| fault | injected | survived | good samples lost | notes | reproduce |',
           '|---|---|---|---|---|---|']
    for r in rows:
        out.append('| ' + ' | '.join(str(r[k]).replace('|', '/') for k in
                                    ('fault', 'injected', 'survived', 'lost', 'note')) +
                   f' | `{r["command"]}` |')
    return '\n'.join(out)


def soak_section(path) -> str:
    if not path or not os.path.exists(path):
        return '_No soak result given (run benchmarks/soak.py --json FILE, then this with --soak-json FILE)._\n'
    r = json.load(open(path))
    lines = [f"{r['minutes']:g} min of 512 Hz data ({r['samples']} samples), rate_factor "
             f"{r['rate_factor']:g}, estimator input_queue_depth "
             f"{r.get('estimator_input_queue_depth', 50)}, driver pace_window "
             f"{r.get('driver_pace_window', 0)} (0 = open loop): driver published "
             f"{r['driver_published']}, estimator received {r['estimator_received']}, lost "
             f"{r['lost_messages']} (counted by the estimator: {r['estimator_counted_missing']}); "
             f"wall {r['wall_s']:.0f} s"
             + (f", load average at the end {r['load_average_end'][0]:.1f} on 2 cores shared "
                'with other work' if r.get('load_average_end') else '') + '.', '',
             f"Reproduce: `python benchmarks/soak.py --minutes {r['minutes']:g} --rate-factor "
             f"{r['rate_factor']:g} --estimator-depth {r.get('estimator_input_queue_depth', 50)} "
             f"--pace-window {r.get('driver_pace_window', 0)} "
             "--json soak.json`, then `python benchmarks/fault_report.py --soak-only "
             "--soak-json soak.json`.", '',
             '| process | RSS start (MiB) | RSS end (MiB) | RSS peak (MiB) | CPU per message (µs) |',
             '|---|---|---|---|---|']
    for name, p in r['processes'].items():
        lines.append(f"| {name} | {p['rss_start_mib']} | {p['rss_end_mib']} | "
                     f"{p.get('rss_peak_mib', '')} | {p['cpu_us_per_message']} |")
    return '\n'.join(lines) + '\n'


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--no-nodes', action='store_true', help='skip the node-level tests')
    ap.add_argument('--soak-json', help='soak result (benchmarks/soak.py --json)')
    ap.add_argument('--out', default=DOC)
    ap.add_argument('--keep-files', metavar='DIR',
                    help='write the broken files here and keep them (to rerun a row by hand)')
    ap.add_argument('--template', default=os.path.join(ROOT, 'docs', 'reliability_notes.md'),
                    help='hand-written text placed after the generated table')
    ap.add_argument('--soak-only', action='store_true',
                    help='only replace the soak section of an existing report')
    ap.add_argument('--garbage-mb', type=int, default=100,
                    help='size of the garbage files of the issue 22 rows (MB)')
    args = ap.parse_args(argv)
    if args.soak_only:
        text = open(args.out).read()
        head, _, rest = text.partition('## Soak\n')
        notes = open(args.template).read() if os.path.exists(args.template) else ''
        with open(args.out, 'w') as f:
            f.write(head + '## Soak\n\n' + soak_section(args.soak_json) + '\n' + notes)
        print(f'updated the soak section of {args.out}')
        return 0
    env = dict(os.environ)
    env.setdefault('ROS_DOMAIN_ID', '28')
    if args.keep_files:
        os.makedirs(args.keep_files, exist_ok=True)
        rows = (serial_rows() + file_rows(args.keep_files) + input_rows(args.keep_files)
                + issue22_rows(args.keep_files, args.garbage_mb))
    else:
        with tempfile.TemporaryDirectory() as work:
            rows = (serial_rows() + file_rows(work) + input_rows(work)
                    + issue22_rows(work, args.garbage_mb))
    params = parameter_rows()
    if not args.no_nodes:
        nodes, _ = node_rows(env)
        passed = next(r for r in nodes if r['fault'].startswith('parameters'))['survived']
        for r in params:
            r['survived'] = passed
            r['note'] = 'each refused with a reason naming it; nothing half-applied'
        rows += [r for r in nodes if not r['fault'].startswith('parameters')]
    rows += params
    notes = open(args.template).read() if os.path.exists(args.template) else ''
    doc = ['# Reliability: faults, bad input and long runs', '',
           'Generated by `python benchmarks/fault_report.py` (the table and the soak figures); '
           'the text after them is docs/reliability_notes.md.', '',
           '## Fault table', '', table(rows), '', '## Soak', '', soak_section(args.soak_json),
           notes]
    with open(args.out, 'w') as f:
        f.write('\n'.join(doc))
    print(f'wrote {args.out}: {len(rows)} rows')
    return 0 if all(r['survived'] in ('yes', None) for r in rows) else 1


if __name__ == '__main__':
    sys.exit(main())
