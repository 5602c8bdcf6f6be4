"""x-IMU3 recordings as logs: .ximu3 logger files and x-io's CSV export folders (spec B8),
made by the project's own encoder from known samples, read back exactly; device detection;
Earth-axes conversion of the AHRS outputs; the CSV folder and the x-IMU CSV of the same
samples give the same estimate."""
import json
import math
import os

import numpy as np
import pytest

from ximu3_simulator import make_stream

from imu_position.errors import InputError
from imu_position.io.logs import load_log
from imu_position.protocol.detect import detect_device
from imu_position.protocol.ximu3 import (Ximu3Decoder, Ximu3Message, device_quaternion,
                                         encode_ascii, encode_binary, to_enu)
from imu_position.protocol.ximu3_files import write_ximu3_csv_folder
from imu_position.units import DEG_TO_RAD, STANDARD_GRAVITY

HERE = os.path.dirname(os.path.abspath(__file__))
BIN = os.path.join(HERE, 'data', 'ximu', 'straightLine.BIN')

PREAMBLE = (b'{"ping":{"interface":"USB","name":"x-IMU3","sn":"0123-4567"}}\n'
            b'{"time":"2024-05-01 10:00:00"}\n{"ahrs_axes_convention":2}\n'
            b'{"binary_mode_enabled":true}\n')


def rotate(q, v):
    w, x, y, z = q
    m = ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
         (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
         (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))
    return np.array([sum(m[i][j] * v[j] for j in range(3)) for i in range(3)])


def _records(messages):
    return [m.record for m in messages]


@pytest.mark.parametrize('binary', [True, False])
def test_ximu3_file_reads_every_sample_exactly(tmp_path, binary):
    messages = make_stream(2.0, rate=100.0, binary=binary)
    path = tmp_path / 'Log_0001.ximu3'
    # garbage and a cut message between the good ones: counted and skipped
    body = b''.join(m.data for m in messages)
    cut = sum(len(m.data) for m in messages[:len(messages) // 2])     # a message boundary
    body = body[:cut] + b'\xc9\x01\x02\n' + b'I,1,2\n' + body[cut:]
    path.write_bytes(PREAMBLE + body + messages[0].data[:7])
    log = load_log(str(path))
    inertial = [m.record for m in messages if m.record.kind == 'inertial']
    assert len(log) == len(inertial) == 200
    us = np.array([r.timestamp_us for r in inertial])
    np.testing.assert_array_equal(log.t, (us - us[0]) / 1e6)
    assert log.sample_rate == 100.0
    np.testing.assert_array_equal(log.gyro, np.array([r.values[0:3] for r in inertial])
                                  * DEG_TO_RAD)
    np.testing.assert_array_equal(log.accel, np.array([r.values[3:6] for r in inertial])
                                  * STANDARD_GRAVITY)
    # magnetometer: each reading at the first sample at or after it, a.u. x 5e-5 T
    mags = [m.record for m in messages if m.record.kind == 'magnetometer']
    rows = np.flatnonzero(np.isfinite(log.mag).all(axis=1))
    assert len(rows) == len(mags) == 40
    for row, m in zip(rows, mags):
        assert us[row] >= m.timestamp_us and (row == 0 or us[row - 1] < m.timestamp_us)
        np.testing.assert_array_equal(log.mag[row], np.array(m.values) * 5e-5)
    assert log.meta['decoder']['rejected'] == {'wrong_length': 1, 'bad_fields': 1,
                                               'unterminated': 1}
    assert log.meta['axes_convention'] == 'NED'                 # from the preamble
    assert log.meta['axes_convention_source'] == 'recording settings'
    assert log.meta['device']['serial'] == '0123-4567'
    assert len(log.meta['notifications']) == 2 and len(log.meta['device_errors']) == 1
    # orientation: the latest quaternion at each sample, NED -> ENU
    q = [m.record for m in messages if m.record.kind == 'quaternion']
    assert np.all(np.isfinite(log.orientation))
    np.testing.assert_allclose(log.orientation[5], to_enu(q[1].quaternion, 'NED'), atol=1e-12)


def test_ximu3_csv_folder_round_trip_and_units(tmp_path):
    messages = make_stream(2.0, rate=100.0, binary=True)
    folder = tmp_path / 'x-IMU3 0123-4567 (USB)'
    written = write_ximu3_csv_folder(_records(messages), str(folder), newline='\r\n')
    names = {os.path.basename(p) for p in written}
    assert {'Inertial.csv', 'Magnetometer.csv', 'Quaternion.csv', 'Battery.csv',
            'Temperature.csv', 'Notification.csv', 'Error.csv'} <= names
    with open(folder / 'Inertial.csv', newline='') as f:
        header = f.readline()
    assert header == ('Timestamp (us),Gyroscope X (deg/s),Gyroscope Y (deg/s),'
                      'Gyroscope Z (deg/s),Accelerometer X (g),Accelerometer Y (g),'
                      'Accelerometer Z (g)\r\n')
    (folder / 'Command.json').write_text(json.dumps([{'ping': {'sn': '0123-4567'}},
                                                     {'ahrs_axes_convention': 1}]))
    # the device folder, the export holding it, or the folder's Inertial.csv
    for given in (folder, tmp_path, folder / 'Inertial.csv'):
        log = load_log(str(given))
        assert log.meta['format'] == 'ximu3_csv' and len(log) == 200
        assert log.meta['axes_convention'] == 'ENU'
    inertial = [m.record for m in messages if m.record.kind == 'inertial']
    expected = np.round(np.array([r.values[0:3] for r in inertial]), 6) * DEG_TO_RAD
    np.testing.assert_allclose(log.gyro, expected, rtol=0, atol=1e-15)
    assert log.sample_rate == 100.0
    assert int(np.isfinite(log.mag).all(axis=1).sum()) == 40
    # a newer export with a cut last line and one malformed row: both skipped and counted
    text = (folder / 'Inertial.csv').read_text()
    lines = text.splitlines(keepends=True)
    lines[10] = '123,abc,1,2,3,4,5\r\n'
    (folder / 'Inertial.csv').write_text(''.join(lines) + '99999999,1.0,2')
    log = load_log(str(folder))
    assert len(log) == 199
    assert log.meta['skipped'] == {'Inertial.csv: cut last line': 1,
                                   'Inertial.csv: malformed rows': 1}


def test_older_export_header_wording_and_magnetometer_scale(tmp_path):
    folder = tmp_path / 'x-IMU3 - 0123 (USB)'
    folder.mkdir()
    (folder / 'Inertial.csv').write_text(
        'Timestamp (us),Gyroscope X (deg/s),Gyroscope Y (deg/s),Gyroscope Z (deg/s),'
        'Accelerometer X (g),Accelerometer Y (g),Accelerometer Z (g)\n'
        + ''.join(f'{1000 + 2500 * k},0.000000,0.000000,{k:.6f},0.000000,0.000000,1.000000\n'
                  for k in range(10)))
    (folder / 'Magnetometer.csv').write_text(
        'Timestamp (us),X Axis (a.u.),Y Axis (a.u.),Z Axis (a.u.)\n'
        '1000,1.000000,0.000000,0.000000\n6000,0.500000,0.500000,0.000000\n')
    (folder / 'EulerAngles.csv').write_text(
        'Timestamp (us),Roll (deg),Pitch (deg),Yaw (deg)\n1000,0.000000,0.000000,90.000000\n')
    log = load_log(str(folder), mag_scale=4.8e-5, axes_convention='ENU')
    assert log.sample_rate == 400.0 and len(log) == 10
    # the same with a trailing comma on every line
    text = (folder / 'Inertial.csv').read_text()
    (folder / 'Inertial.csv').write_text(text.replace('\n', ',\n'))
    np.testing.assert_array_equal(load_log(str(folder)).gyro, log.gyro)
    assert np.array_equal(np.flatnonzero(np.isfinite(log.mag[:, 0])), [0, 2])
    assert log.mag[0, 0] == 4.8e-5 and log.meta['mag_scale_source'] == 'argument'
    # yaw 90 deg in ENU: sensor x points north
    assert rotate(log.orientation[3], (1, 0, 0)) == pytest.approx((0, 1, 0), abs=1e-12)
    assert log.meta['axes_convention_source'] == 'argument'


@pytest.mark.parametrize('contents, needle', [
    ({}, 'nor an x-IMU3 CSV export'),
    ({'Inertial.csv': 'Packet number,a,b\n1,2,3\n'}, 'Timestamp'),
    ({'Inertial.csv': 'Timestamp (us),Gyroscope X (deg/s)\n1,2\n'}, '2 columns, expected 7'),
    ({'Inertial.csv': 'Timestamp (us),A,B,C,D,E,F\n1,2,3,4,5,6,7\n'}, 'not a gyroscope'),
    ({'Inertial.csv': ('Timestamp (us),Gyroscope X (deg/s),Gyroscope Y (deg/s),'
                       'Gyroscope Z (deg/s),Accelerometer X (g),Accelerometer Y (g),'
                       'Accelerometer Z (g)\n')}, 'no data rows'),
    ({'Inertial.csv': ('Timestamp (us),Gyroscope X (deg/s),Gyroscope Y (deg/s),'
                       'Gyroscope Z (deg/s),Accelerometer X (g),Accelerometer Y (g),'
                       'Accelerometer Z (g)\n' + 'x,y\n' * 5 + '1,0,0,0,0,0,1\n')},
     'rows are malformed'),
])
def test_bad_folders_are_one_line_errors(tmp_path, contents, needle):
    folder = tmp_path / 'export'
    folder.mkdir()
    for name, text in contents.items():
        (folder / name).write_text(text)
    with pytest.raises(InputError, match=needle):
        load_log(str(folder))


def test_two_device_folders_need_a_choice(tmp_path):
    for name in ('x-IMU3 A (USB)', 'x-IMU3 B (USB)'):
        write_ximu3_csv_folder(_records(make_stream(0.2, rate=50.0)), str(tmp_path / name))
    with pytest.raises(InputError, match='2 devices'):
        load_log(str(tmp_path))


def test_not_an_ximu3_file(tmp_path):
    path = tmp_path / 'noise.ximu3'
    path.write_bytes(bytes(range(256)) * 20)
    with pytest.raises(InputError, match='not an x-IMU3 log'):
        load_log(str(path))


def test_detection_from_the_first_bytes(tmp_path):
    binary = b''.join(m.data for m in make_stream(0.1, binary=True))
    ascii_ = b''.join(m.data for m in make_stream(0.1, binary=False))
    ximu = open(BIN, 'rb').read(2000)
    assert detect_device(binary) == detect_device(ascii_) == 'ximu3'
    assert detect_device(ximu) == 'ximu'
    assert detect_device(binary[7:300]) == 'ximu3'          # starting mid-message
    assert detect_device(bytes(range(256))) is None
    assert detect_device(b'') is None
    # an x-IMU3 capture under another name is read as one
    capture = tmp_path / 'capture.bin'
    capture.write_bytes(binary * 3)
    assert load_log(str(capture)).meta['format'] == 'ximu3_file'
    assert load_log(BIN).meta['format'] == 'ximu_bin'


def test_every_ahrs_output_gives_the_same_orientation():
    """Q, R, A, L and E are alternative AHRS outputs: the same attitude from each."""
    roll, pitch, yaw = 20.0, -35.0, 110.0
    r, p, y = (math.radians(a) for a in (roll, pitch, yaw))
    # R = Rz(yaw) Ry(pitch) Rx(roll): sensor -> Earth
    cz, sz, cy, sy, cx, sx = math.cos(y), math.sin(y), math.cos(p), math.sin(p), \
        math.cos(r), math.sin(r)
    m = (cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx,
         sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx,
         -sy, cy * sx, cy * cx)
    q_a = device_quaternion(Ximu3Message('euler_angles', 0, (roll, pitch, yaw)))
    q_r = device_quaternion(Ximu3Message('rotation_matrix', 0, m))
    assert np.allclose(q_a, q_r, atol=1e-12) or np.allclose(q_a, -np.array(q_r), atol=1e-12)
    q_l = device_quaternion(Ximu3Message('linear_acceleration', 0, tuple(q_a) + (0, 0, 0)))
    assert q_l == pytest.approx(q_a)
    for v in ((1, 0, 0), (0, 1, 0), (0, 0, 1)):
        assert rotate(q_a, v) == pytest.approx(np.array(m).reshape(3, 3) @ v, abs=1e-12)
    # the same decoded through the byte stream, ASCII and binary
    dec = Ximu3Decoder()
    out = dec.feed(encode_binary('A', 5, (roll, pitch, yaw)) + encode_ascii('R', 6, m))
    assert device_quaternion(out[0]) == pytest.approx(q_a, abs=1e-6)
    assert abs(np.dot(device_quaternion(out[1]), q_a)) == pytest.approx(1.0, abs=1e-4)
    assert device_quaternion(Ximu3Message('quaternion', 0, (0, 0, 0, 0))) is None


def test_process_folder_equals_the_same_samples_as_ximu_csv(tmp_path):
    """`imu-position process FOLDER` (x-IMU3 CSV export) gives the same estimate as the
    same samples written as an x-IMU CalInertialAndMag CSV: both forms hold values that
    each format prints exactly (multiples of 1/64), the same 400 Hz clock, and the same
    magnetometer readings (x-IMU3 at their own timestamps, x-IMU repeated in every row)."""
    from imu_position.cli import main
    from imu_position.protocol.xio_csv import HEADERS
    rng = np.random.default_rng(7)
    n, rate = 4000, 400.0
    t = np.arange(n) / rate
    moving = (t > 3) & (t < 6)
    gyro = np.round((rng.normal(0, 0.3, (n, 3)) + moving[:, None] * [0, 0, 20]) * 16) / 16
    accel = np.round((rng.normal(0, 0.01, (n, 3)) + [0, 0, 1]
                      + moving[:, None] * [0.05, 0, 0]) * 64) / 64
    mag_rows = np.arange(0, n, 20)                       # a new reading every 20th sample
    readings = np.round(np.column_stack([0.3 + 0.01 * np.sin(mag_rows), 0.1 + 0 * mag_rows,
                                         -0.4 + 0.001 * mag_rows / 20]) * 64) / 64
    readings[:, 2] += np.arange(len(mag_rows)) / 64         # every reading differs
    ximu_mag = readings[np.searchsorted(mag_rows, np.arange(n), side='right') - 1]
    # x-IMU form: packet numbers, deg/s, g, gauss (the reading repeated in every row)
    ximu_csv = tmp_path / 'same_CalInertialAndMag.csv'
    with open(ximu_csv, 'w') as f:
        f.write(HEADERS['CalInertialAndMag'] + '\n')
        for k in range(n):
            f.write(f'{k},' + ','.join(repr(float(v)) for v in
                                       np.concatenate([gyro[k], accel[k], ximu_mag[k]])) + '\n')
    # x-IMU3 form: timestamps 2500 us apart, magnetometer rows at the new readings only,
    # in a.u. with 1 a.u. = 1e-4 T (the x-IMU's gauss), passed as --mag-scale
    folder = tmp_path / 'x-IMU3 0001 (USB)'
    folder.mkdir()
    stamps = 7_000_000 + 2500 * np.arange(n)
    with open(folder / 'Inertial.csv', 'w') as f:
        f.write('Timestamp (us),Gyroscope X (deg/s),Gyroscope Y (deg/s),Gyroscope Z (deg/s),'
                'Accelerometer X (g),Accelerometer Y (g),Accelerometer Z (g)\n')
        for k in range(n):
            f.write(f'{stamps[k]},' + ','.join(f'{v:.6f}' for v in
                                               np.concatenate([gyro[k], accel[k]])) + '\n')
    with open(folder / 'Magnetometer.csv', 'w') as f:
        f.write('Timestamp (us),X (a.u.),Y (a.u.),Z (a.u.)\n')
        for row, m in zip(mag_rows, readings):
            f.write(f'{stamps[row]},' + ','.join(f'{v:.6f}' for v in m) + '\n')
    a, b = load_log(str(ximu_csv), sample_rate=rate), load_log(str(folder), mag_scale=1e-4)
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.gyro, b.gyro)
    np.testing.assert_array_equal(a.accel, b.accel)
    np.testing.assert_array_equal(a.mag, b.mag)
    out_a, out_b = tmp_path / 'a.csv', tmp_path / 'b.csv'
    assert main(['process', str(ximu_csv), '-o', str(out_a), '--sample-rate', '400',
                 '--no-progress']) == 0
    assert main(['process', str(folder), '-o', str(out_b), '--mag-scale', '1e-4',
                 '--no-progress']) == 0
    text_a, text_b = out_a.read_text(), out_b.read_text()
    assert text_a == text_b and len(text_a.splitlines()) == n + 1
    # and the motion was seen: the estimate moved
    last = np.array(text_a.splitlines()[-1].split(','), dtype=float)
    assert abs(last[3]) + abs(last[7]) > 0


def test_decode_writes_the_folder_that_reads_like_the_file(tmp_path, capsys):
    from imu_position.cli import main
    messages = make_stream(1.0, rate=100.0, binary=True)
    path = tmp_path / 'Log_0002.ximu3'
    path.write_bytes(PREAMBLE + b''.join(m.data for m in messages) + b'\xc9\x00\n')
    assert main(['decode', str(path)]) == 0
    out = capsys.readouterr().out
    assert 'x-IMU3' in out and 'wrong_length 1' in out
    folder = tmp_path / 'Log_0002'
    assert (folder / 'Inertial.csv').is_file() and (folder / 'Command.json').is_file()
    assert main(['decode', str(path)]) == 2                      # exists: --force needed
    assert main(['decode', str(path), '--force', '--line-ending', 'crlf']) == 0
    assert main(['decode', str(folder)]) == 2                    # a folder is decoded already
    a, b = load_log(str(path)), load_log(str(folder))
    assert b.meta['axes_convention'] == a.meta['axes_convention'] == 'NED'   # Command.json
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_allclose(a.gyro, b.gyro, rtol=0, atol=5e-7 * DEG_TO_RAD)
    np.testing.assert_array_equal(np.isnan(a.mag), np.isnan(b.mag))
    np.testing.assert_allclose(a.orientation, b.orientation, atol=1e-6)


def test_to_bag_and_calibrate_read_ximu3_logs(tmp_path):
    """to-bag writes every sample of a .ximu3 file; calibrate fits the magnetometer of an
    x-IMU3 CSV folder whose readings lie on a sphere around a known offset."""
    from imu_position.bag.reader import read_imu_bag
    from imu_position.calibration.calibration_file import load_calibration
    from imu_position.cli import main
    messages = make_stream(1.0, rate=100.0)
    path = tmp_path / 'Log_0003.ximu3'
    path.write_bytes(PREAMBLE + b''.join(m.data for m in messages))
    bag = tmp_path / 'bag.mcap'
    assert main(['to-bag', str(path), '-o', str(bag)]) == 0
    back = read_imu_bag(str(bag))
    log = load_log(str(path))
    assert len(back) == len(log) == 100
    np.testing.assert_allclose(back.accel, log.accel)
    # a folder with a magnetometer turned through every direction
    rng = np.random.default_rng(3)
    n = 3000
    folder = tmp_path / 'x-IMU3 0002 (USB)'
    folder.mkdir()
    stamps = 1_000_000 + 10_000 * np.arange(n)
    with open(folder / 'Inertial.csv', 'w') as f:
        f.write('Timestamp (us),Gyroscope X (deg/s),Gyroscope Y (deg/s),Gyroscope Z (deg/s),'
                'Accelerometer X (g),Accelerometer Y (g),Accelerometer Z (g)\n')
        for s in stamps:
            f.write(f'{s},0.010000,-0.020000,0.000000,0.000000,0.000000,1.000000\n')
    directions = rng.normal(size=(n // 2, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    offset_au = np.array([0.2, -0.1, 0.05])
    with open(folder / 'Magnetometer.csv', 'w') as f:
        f.write('Timestamp (us),X (a.u.),Y (a.u.),Z (a.u.)\n')
        for s, d in zip(stamps[::2], directions):
            f.write(f'{s},' + ','.join(f'{v:.6f}' for v in d + offset_au) + '\n')
    out = tmp_path / 'calibration.yaml'
    assert main(['calibrate', str(folder), '-o', str(out), '--mag-scale', '5e-5']) == 0
    cal = load_calibration(str(out))
    np.testing.assert_allclose(cal.mag_offset, offset_au * 5e-5, atol=5e-8)


@pytest.mark.parametrize('seed', range(6))
def test_bulk_file_decoding_equals_the_streaming_decoder(seed):
    """decode_recording (numpy for the common binary messages) gives exactly what the
    streaming decoder gives, on streams with escapes, garbage, NaNs, cuts and commands."""
    import random
    from ximu3_simulator import garbage
    from imu_position.protocol.ximu3_files import decode_recording, records_to_recording
    rng = random.Random(seed)
    parts = [m.data for m in make_stream(1.0, rate=100.0, binary=bool(seed % 2), start_us=10)]
    for _ in range(15):
        i = rng.randrange(len(parts))
        parts.insert(i, rng.choice([
            garbage(rng, 30), PREAMBLE, parts[i][:rng.randrange(1, 20)],
            encode_binary('I', 2570, (float('nan'),) + (1.0,) * 5),    # 0x0A in the stamp
            encode_binary('Q', 0xDB, (0.0, 0.0, 0.0, 0.0)), encode_binary('M', 5, (1, 2, 3)),
            encode_ascii('I', 7, (1, 2, 3, 4, 5, 6))]))
    data = b''.join(parts) + parts[3][:5]
    dec = Ximu3Decoder()
    want = records_to_recording(dec.feed(data) + dec.finish(), 'x', 'ximu3_file')
    data += b'\n' * 50 + b'\r\n'                       # empty messages: counted in bulk
    dec = Ximu3Decoder()
    want = records_to_recording(dec.feed(data) + dec.finish(), 'x', 'ximu3_file')
    for chunk_bytes in (1 << 20, 257, 1):              # in one piece, and piece by piece
        got, stats = decode_recording(data, 'x', chunk_bytes=chunk_bytes)
        assert stats == dec.stats
        for name in ('inertial_us', 'gyro_dps', 'accel_g', 'mag_us', 'mag_values', 'ahrs_us',
                     'ahrs_q'):
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name),
                                          err_msg=name)
        assert (got.notifications, got.errors, got.commands, got.axes_convention,
                got.skipped) == (want.notifications, want.errors, want.commands,
                                 want.axes_convention, want.skipped)


# ---------------------------------------------------------------------------- issue 22
HOSTILE = [b'\xdb\xdc' + encode_binary('I', 1, (0.0,) * 6)[1:],     # escaped ID: 0x0A
           b'\xdb\xdd' + encode_binary('M', 1, (0.0,) * 3)[1:],     # escaped ID: 0xDB
           b'I,' + b'9' * 30 + b',1,2,3,4,5,6\n',                    # stamp beyond 64 bits
           b'N,' + b'9' * 4000 + b',a note\n',                       # ... on a text message
           encode_binary('I', 1 << 63, (0.0,) * 6),                  # stamp beyond int64
           b'{' + b'[' * 3000 + b'\n']                               # JSON nested too deep


@pytest.mark.parametrize('command', ['process', 'decode', 'to-bag', 'calibrate'])
def test_hostile_messages_in_a_ximu3_file_are_counted_and_every_good_sample_kept(
        tmp_path, capsys, command):
    """One of each message a decoder must not trust, between good ones: each command runs
    (calibrate: refuses in one line, the log has too few magnetometer readings), no
    traceback, and every good sample is there (was: ValueError from chr(), a traceback)."""
    from imu_position.cli import main
    from imu_position.bag.reader import read_imu_bag
    messages = make_stream(2.0, rate=100.0, binary=True)
    body = [m.data for m in messages]
    for i, bad in enumerate(HOSTILE):
        body.insert(20 + 30 * i, bad)
    path = tmp_path / 'Log_0003.ximu3'
    path.write_bytes(PREAMBLE + b''.join(body))
    inertial = [m.record for m in messages if m.record.kind == 'inertial']
    log = load_log(str(path))
    assert len(log) == len(inertial)
    np.testing.assert_array_equal(log.gyro, np.array([r.values[0:3] for r in inertial])
                                  * DEG_TO_RAD)
    assert sum(log.meta['decoder']['rejected'].values()) == len(HOSTILE)
    argv = {'process': ['process', str(path), '-o', str(tmp_path / 'out.csv'), '--no-progress'],
            'decode': ['decode', str(path), '--out-dir', str(tmp_path / 'csv')],
            'to-bag': ['to-bag', str(path), '-o', str(tmp_path / 'out.mcap')],
            'calibrate': ['calibrate', str(path), '-o', str(tmp_path / 'cal.yaml')]}[command]
    rc = main(argv)
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    if command == 'calibrate':
        assert rc == 2 and len(err) == 1 and 'magnetometer readings' in err[0], err
        return
    assert rc == 0, err
    if command == 'decode':
        assert len(load_log(str(tmp_path / 'csv'))) == len(inertial)
    elif command == 'to-bag':
        assert len(read_imu_bag(str(tmp_path / 'out.mcap'))) == len(inertial)


def test_csv_export_timestamps_beyond_int64_and_deep_command_json_are_skipped(tmp_path):
    """A CSV export row stamped 1e300 or -5 us (was: a wrapped int64 stamp, a numpy warning),
    a Notification.csv stamped inf (was: OverflowError) and a Command.json nested 100 000
    deep (was: RecursionError): skipped and counted, the rest read."""
    messages = make_stream(1.0, rate=100.0, binary=False)
    folder = tmp_path / 'export'
    write_ximu3_csv_folder([m.record for m in messages], str(folder))
    inertial = (folder / 'Inertial.csv').read_text().splitlines(True)
    rows = inertial[1:]
    bad = [rows[10].replace(rows[10].split(',')[0], '1e300', 1),
           rows[20].replace(rows[20].split(',')[0], '-5', 1)]
    (folder / 'Inertial.csv').write_text(inertial[0] + ''.join(rows[:10]) + bad[0]
                                         + ''.join(rows[10:20]) + bad[1] + ''.join(rows[20:]))
    notes = folder / 'Notification.csv'
    notes.write_text(notes.read_text() + 'inf,a note at infinity\n')
    (folder / 'Command.json').write_text('[' * 100_000 + ']' * 100_000)
    log = load_log(str(folder))
    assert len(log) == len(rows)
    assert log.meta['skipped']['Inertial.csv: timestamps out of range'] == 2
    assert log.meta['skipped']['Command.json: unreadable'] == 1
    assert np.all(np.diff(log.meta['timestamps_us']) > 0)


def test_a_binary_ahrs_message_holding_inf_is_not_an_orientation(tmp_path):
    """Binary floats may be inf (ASCII ones are checked): Euler angles of inf raised ValueError
    from math.cos in device_quaternion (a traceback from every reader, a dead live worker)."""
    from imu_position.protocol.ximu3 import device_quaternion
    inf = float('inf')
    for letter, n in (('A', 3), ('R', 9), ('Q', 4), ('L', 7), ('E', 7)):
        message, = Ximu3Decoder().feed(encode_binary(letter, 5, (inf,) + (0.0,) * (n - 1)))
        assert device_quaternion(message) is None, letter
    messages = make_stream(1.0, rate=100.0, binary=True, ahrs_letter='A')
    body = [m.data for m in messages]
    body.insert(40, encode_binary('A', messages[40].record.timestamp_us, (inf, 0.0, 0.0)))
    path = tmp_path / 'Log_0004.ximu3'
    path.write_bytes(PREAMBLE + b''.join(body))
    body.insert(60, encode_binary('M', messages[60].record.timestamp_us, (float('nan'), 0, 0)))
    path.write_bytes(PREAMBLE + b''.join(body))
    log = load_log(str(path))
    assert len(log) == 100 and np.isfinite(log.orientation[1:]).all()
    # what was dropped is counted (the magnetometer's and the orientation's were not)
    assert log.meta['skipped'] == {'orientation_invalid': 1, 'magnetometer_not_finite': 1}
