"""load_log: .BIN and x-io CSV agree, rate inference, mag NaN rules, orientation, bad files."""
import datetime as dt
import os

import numpy as np
import pytest

from imu_position.errors import InputError
from imu_position.io.logs import device_to_ros_orientation, load_log
from imu_position.protocol import (
    DateTimePacket, InertialMagPacket, QuaternionPacket, RegisterPacket, encode_packets)
from imu_position.protocol.xio_csv import (
    format_number, read_inertial_csv, write_csv_files)
from imu_position.units import DEG_TO_RAD, STANDARD_GRAVITY

DATA = os.path.join(os.path.dirname(__file__), 'data', 'ximu')
BIN = os.path.join(DATA, 'straightLine.BIN')
CSV = os.path.join(DATA, 'straightLine_CalInertialAndMag.csv')


@pytest.fixture(scope='module')
def bin_log():
    return load_log(BIN)


@pytest.fixture(scope='module')
def csv_log():
    return load_log(CSV)


def test_bin_log_shape_rate_units(bin_log):
    assert len(bin_log) == 9963
    assert bin_log.sample_rate == 256.0
    assert 'date/time' in bin_log.meta['sample_rate_source']
    assert bin_log.t[1] == 1 / 256 and bin_log.t[0] == 0
    assert bin_log.meta['packet_number'][0] == 3 and bin_log.meta['packet_number'][-1] == 15185
    # at rest in the first second the accelerometer reads ~1 g
    a = np.linalg.norm(bin_log.accel[:256], axis=1)
    assert abs(np.median(a) - 9.81) < 0.4
    assert bin_log.accel[0] == pytest.approx(np.array([-31, 63, 1989]) / 2048 * STANDARD_GRAVITY)


def test_bin_and_csv_agree_to_half_a_fixed_point_step(bin_log, csv_log):
    assert len(csv_log) == len(bin_log)
    np.testing.assert_array_equal(csv_log.meta['packet_number'], bin_log.meta['packet_number'])
    np.testing.assert_array_equal(csv_log.t, bin_log.t)
    assert np.max(np.abs(csv_log.gyro - bin_log.gyro)) <= 0.5 / 16 * DEG_TO_RAD
    assert np.max(np.abs(csv_log.accel - bin_log.accel)) <= 0.5 / 2048 * STANDARD_GRAVITY
    np.testing.assert_array_equal(np.isnan(csv_log.mag), np.isnan(bin_log.mag))
    ok = ~np.isnan(bin_log.mag)
    assert np.max(np.abs(csv_log.mag[ok] - bin_log.mag[ok])) <= 0.5 / 2048 * 1e-4
    assert csv_log.meta['mag_repeated'] == bin_log.meta['mag_repeated']


def test_mag_nan_where_repeated(bin_log):
    raw = np.rint(read_inertial_csv(CSV).mag_gauss * 2048).astype(int)
    repeated = np.r_[False, np.all(raw[1:] == raw[:-1], axis=1)]
    np.testing.assert_array_equal(np.isnan(bin_log.mag[:, 0]), repeated)
    assert bin_log.meta['mag_repeated'] == int(repeated.sum()) > 0
    assert bin_log.meta['mag_saturated'] == 0
    assert bin_log.meta['mag_new'] == 9963 - int(repeated.sum())


def test_bin_orientation_is_latest_quaternion(bin_log):
    q = bin_log.orientation
    assert q.shape == (9963, 4)
    assert np.isnan(q[0]).all()                         # packet 3 precedes the first quaternion
    # packet 5 follows quaternion packet 4 = T4 (32451, -4435, 932, 269)
    expected = device_to_ros_orientation(np.array([[32451, -4435, 932, 269]], dtype=float))[0]
    assert q[1] == pytest.approx(expected)
    assert np.allclose(np.linalg.norm(q[1:], axis=1), 1.0)


def test_device_to_ros_orientation_matches_packet_property():
    p = QuaternionPacket(0, (12000, -20000, 5000, 17000))
    assert device_to_ros_orientation(np.array([p.raw], dtype=float))[0] == pytest.approx(
        p.ros_orientation)


def test_csv_with_quaternion_beside_it(tmp_path, bin_log):
    from imu_position.protocol import decode_bytes
    with open(BIN, 'rb') as f:
        records, _ = decode_bytes(f.read())
    write_csv_files(records, str(tmp_path / 'walk'))
    log = load_log(tmp_path / 'walk_CalInertialAndMag.csv')
    assert log.meta['quaternion_csv'].endswith('walk_Quaternion.csv')
    ok = ~np.isnan(bin_log.orientation[:, 0])
    np.testing.assert_array_equal(np.isnan(log.orientation[:, 0]), ~ok)
    assert np.max(np.abs(log.orientation[ok] - bin_log.orientation[ok])) < 1e-6


def test_csv_sample_rate_argument_and_crlf_and_case(tmp_path):
    with open(CSV, 'rb') as f:
        text = f.read().decode('ascii')
    lines = text.splitlines()
    lines[0] = lines[0].upper().replace('PACKET NUMBER', 'Packet Number')
    path = tmp_path / 'old_CalInertialMagnetic.csv'
    path.write_bytes(('\r\n'.join(lines[:501]) + '\r\n').encode())
    log = load_log(path, sample_rate=128)
    assert len(log) == 500 and log.sample_rate == 128 and log.t[-1] == 499 / 128
    assert log.meta['sample_rate_source'] == 'sample_rate argument'
    assert load_log(path).sample_rate == 256


def bin_with(records):
    return encode_packets(records)


def test_rate_from_register_69_when_no_date_time(tmp_path):
    records = [RegisterPacket(0, 69, 8)] + [
        InertialMagPacket.from_raw(i + 1, (0,) * 9) for i in range(10)]
    path = tmp_path / 'reg.BIN'
    path.write_bytes(bin_with(records))
    log = load_log(path, sample_rate=50)
    assert log.sample_rate == 128 and log.meta['sample_rate_source'] == 'register 69'
    assert log.meta['sample_rate_ignored'] == 50


def test_rate_from_argument_then_default(tmp_path):
    path = tmp_path / 'plain.BIN'
    path.write_bytes(bin_with([InertialMagPacket.from_raw(i, (0,) * 9) for i in range(10)]))
    assert load_log(path, sample_rate=100).sample_rate == 100
    assert load_log(path).sample_rate == 256


def test_rate_from_2_hz_date_time_packets(tmp_path):
    start = dt.datetime(2020, 5, 1, 12, 0, 0)
    records, number = [DateTimePacket.from_datetime(start, 0)], 1
    for k in range(20):                     # 2 Hz date/time, 64 inertial each -> 128 Hz
        records.append(DateTimePacket.from_datetime(start + dt.timedelta(seconds=k // 2),
                                                    number))
        number += 1
        for _ in range(64):
            records.append(InertialMagPacket.from_raw(number, (1,) * 9))
            number += 1
    path = tmp_path / 'dt2.BIN'
    path.write_bytes(bin_with(records))
    log = load_log(path)
    assert log.sample_rate == 128, log.meta['sample_rate_source']


def test_saturated_mag_is_nan_and_counted(tmp_path):
    raws = [(0,) * 6 + (10, 20, 30), (0,) * 6 + (32767, 20, 31), (0,) * 6 + (32767, 20, 31),
            (0,) * 6 + (11, 21, 31), (0,) * 6 + (11, 21, 31), (0,) * 6 + (5, -32768, 1)]
    path = tmp_path / 'sat.BIN'
    path.write_bytes(bin_with([InertialMagPacket.from_raw(i, r) for i, r in enumerate(raws)]))
    log = load_log(path)
    np.testing.assert_array_equal(np.isnan(log.mag[:, 0]),
                                  [False, True, True, False, True, True])
    assert log.meta['mag_saturated'] == 2 and log.meta['mag_repeated'] == 2
    assert log.meta['mag_new'] == 2
    assert log.mag[3] == pytest.approx(np.array([11, 21, 31]) / 2048 * 1e-4)


def test_truncated_bin_keeps_the_good_packets(tmp_path):
    with open(BIN, 'rb') as f:
        data = f.read()
    path = tmp_path / 'cut.BIN'
    path.write_bytes(data[:100_000 + 7])
    log = load_log(path)
    full = load_log(BIN)
    n = len(log)
    assert 0 < n < len(full)
    np.testing.assert_array_equal(log.gyro, full.gyro[:n])
    assert log.meta['decoder']['rejected'].get('unterminated', 0) <= 1


@pytest.mark.parametrize('content, message', [
    (b'', 'empty file'),
    (b'hello, this is not a log\n' * 50, 'not an x-IMU log'),
    (bytes(range(256)) * 20, 'not an x-IMU log'),
])
def test_bad_bin_files(tmp_path, content, message):
    path = tmp_path / 'bad.BIN'
    path.write_bytes(content)
    with pytest.raises(InputError, match=message):
        load_log(path)


def test_bin_without_inertial_packets(tmp_path):
    path = tmp_path / 'dt.BIN'
    path.write_bytes(bin_with([DateTimePacket(0), DateTimePacket(1)]))
    with pytest.raises(InputError, match='without inertial'):
        load_log(path)


def write_csv(tmp_path, lines, name='x_CalInertialAndMag.csv'):
    path = tmp_path / name
    path.write_text('\n'.join(lines) + '\n')
    return path


HEADER = open(CSV).readline().strip()
ROW = '3,-0.0625,-0.25,-0.0625,-0.01513672,0.03076172,0.9711914,0.02685547,0.02587891,-0.3237305'


@pytest.mark.parametrize('lines, message', [
    ([HEADER], 'header only'),
    ([HEADER, ROW, ROW.rsplit(',', 1)[0]], r'line 3: 9 columns, expected 10'),
    ([HEADER, ROW + ',1'], r'line 2: 11 columns'),
    ([HEADER, ROW.replace('-0.25', 'abc')], r'line 2, column 3: .abc. is not a number'),
    ([HEADER, 'x' + ROW], r'line 2, column 1: packet number'),
    ([HEADER, ROW, ROW], r'line 3: packet numbers do not increase'),
    ([HEADER.replace('Gyroscope X', 'Temperature'), ROW], 'line 1'),
    (['a,b,c', '1,2,3'], 'line 1: header has 3 columns'),
    ([HEADER, ROW.replace('-0.25', 'nan')], 'not a finite number'),
])
def test_malformed_csv_names_file_line_and_column(tmp_path, lines, message):
    path = write_csv(tmp_path, lines)
    with pytest.raises(InputError, match=message) as info:
        load_log(path)
    assert str(path) in str(info.value) and '\n' not in str(info.value)


def test_other_exports_and_paths_are_rejected_clearly(tmp_path):
    q = write_csv(tmp_path, ['Packet number,Element 1, Element 2, Element 3, Element 4',
                             '4,1,0,0,0'], name='x_Quaternion.csv')
    with pytest.raises(InputError, match='not a CalInertialAndMag export'):
        load_log(q)
    with pytest.raises(InputError, match='no such file'):
        load_log(tmp_path / 'nope.BIN')
    with pytest.raises(InputError, match='not a rosbag2 bag'):
        load_log(tmp_path)
    (tmp_path / 'empty.csv').write_bytes(b'')
    with pytest.raises(InputError, match='empty'):
        load_log(tmp_path / 'empty.csv')
    (tmp_path / 'bin_CalInertialAndMag.csv').write_bytes(b'\x00\xff' * 100)
    with pytest.raises(InputError, match='not'):
        load_log(tmp_path / 'bin_CalInertialAndMag.csv')
    with pytest.raises(InputError, match='sample rate'):
        load_log(BIN, sample_rate=-1)


def test_bag_paths_dispatch_to_the_bag_reader(tmp_path):
    bag = tmp_path / 'bag'
    bag.mkdir()
    (bag / 'metadata.yaml').write_text('not: a real bag\n')
    with pytest.raises(InputError):          # the bag reader (or its absence) says why
        load_log(bag)


def test_format_number_examples():
    assert format_number(-31 / 2048) == '-0.01513672'
    assert format_number(1 / 2048) == '0.0004882813'
    assert format_number(24323 / 16) == '1520.188'
    assert format_number(1 / 32768) == '3.051758E-05'
    assert format_number(-1 / 32768) == '-3.051758E-05'
    assert format_number(0.0) == '0' and format_number(-0.0) == '0'
    assert format_number(16.0) == '16' and format_number(-0.0625) == '-0.0625'
    assert format_number(12345678.0) == '1.234568E+07'
    assert format_number(1234567.0) == '1234567'
    assert format_number(0.5e-4) == '5E-05'
    assert format_number(float('nan')) == 'NaN'
    assert format_number(1 + 2 ** -20) == '1.000001'       # 1.00000095367...
    # exact ties in the 8th significant digit round away from zero
    assert format_number(0.15625) == '0.15625'
    assert format_number(1520.1875) == '1520.188' and format_number(-1520.1875) == '-1520.188'
    assert format_number(1519.8125) == '1519.813'      # half-even would give 1519.812


def test_rate_uses_register_67_for_the_date_time_rate(tmp_path):
    # date/time at 4 Hz (register 67 = 3) with 32 inertial packets each -> 128 Hz; the RTC
    # alone (one-second resolution, only 1 s elapsed) could not tell
    start = dt.datetime(2020, 5, 1, 12, 0, 0)
    records, number = [RegisterPacket(0, 67, 3), DateTimePacket.from_datetime(start, 1)], 2
    for k in range(5):
        records.append(DateTimePacket.from_datetime(start + dt.timedelta(seconds=k // 4),
                                                    number))
        number += 1
        for _ in range(32):
            records.append(InertialMagPacket.from_raw(number, (1,) * 9))
            number += 1
    path = tmp_path / 'dt4.BIN'
    path.write_bytes(bin_with(records))
    log = load_log(path)
    assert log.sample_rate == 128 and 'register 67' in log.meta['sample_rate_source']


# ---------------------------------------------------------------------------- issue 22 item 2
def _date_time_log(seconds, per_interval, dt_per_second=1, registers=(), start=None):
    """A .BIN: `registers` first, then date/time packets at dt_per_second Hz (RTC at one-second
    resolution) with per_interval inertial packets between them."""
    start = start or dt.datetime(2020, 5, 1, 12, 0, 0)
    records = [RegisterPacket(i, a, v) for i, (a, v) in enumerate(registers)]
    number = len(records)
    for k in range(seconds * dt_per_second):
        records.append(DateTimePacket.from_datetime(
            start + dt.timedelta(seconds=k // dt_per_second), number))
        number += 1
        for _ in range(per_interval):
            records.append(InertialMagPacket.from_raw(number, (1,) * 9))
            number += 1
    return bin_with(records)


def test_a_bin_joined_to_itself_keeps_its_rate_and_the_jump_back_is_reported(tmp_path, caplog):
    """`cat a.BIN a.BIN` was read as 512 Hz (twice the date/time intervals over the same RTC
    span): the rate comes from the steps the RTC ticks on, and the step back is noted."""
    with open(BIN, 'rb') as f:
        one = f.read()
    path = tmp_path / 'twice.BIN'
    path.write_bytes(one + one)
    with caplog.at_level('WARNING', logger='imu_position.io'):
        log = load_log(path)
    assert log.sample_rate == 256.0 and len(log) == 2 * 9963
    assert len(log.meta['clock_notes']) == 1 and 'goes back 39 s' in log.meta['clock_notes'][0]
    assert any('goes back' in r.getMessage() for r in caplog.records)
    assert 'clock_notes' not in load_log(BIN).meta                  # the log alone: nothing
    # five copies: four jumps back, one line, the same rate
    path.write_bytes(one * 5)
    log = load_log(path)
    assert log.sample_rate == 256.0
    assert '(4 such jumps)' in log.meta['clock_notes'][0]


def test_a_clock_set_forward_and_registers_that_disagree_are_reported(tmp_path):
    # 10 s at 128 Hz, then the RTC set an hour ahead, 10 s more: 128 Hz, one jump ahead
    first = _date_time_log(10, 128)
    later = _date_time_log(10, 128, start=dt.datetime(2020, 5, 1, 13, 0, 10))
    path = tmp_path / 'ahead.BIN'
    path.write_bytes(first + later)
    log = load_log(path)
    assert log.sample_rate == 128.0
    assert 'jumps ahead 3601 s' in log.meta['clock_notes'][0]
    # register 69 says 256 Hz, register 67 says 4 Hz; the packets: 1 Hz date/time, 128 per
    path.write_bytes(_date_time_log(10, 128, registers=((69, 9), (67, 3))))
    log = load_log(path)
    assert log.sample_rate == 128.0 and 'from RTC' in log.meta['sample_rate_source']
    notes = ' '.join(log.meta['clock_notes'])
    assert 'register 67 states a date/time rate of 4 Hz' in notes
    assert 'register 69 states an inertial rate of 256 Hz' in notes
    # registers that agree: no note
    path.write_bytes(_date_time_log(10, 128, registers=((69, 8), (67, 1))))
    assert 'clock_notes' not in load_log(path).meta


def test_process_on_a_joined_bin_warns_in_one_line_and_runs_at_the_log_rate(tmp_path, capsys):
    from imu_position.cli import main
    with open(BIN, 'rb') as f:
        one = f.read()
    path = tmp_path / 'twice.BIN'
    path.write_bytes(one + one)
    assert main(['process', str(path), '-o', str(tmp_path / 'out.csv'), '--no-progress']) == 0
    err = capsys.readouterr().err
    assert 'warning: ' in err and 'goes back 39 s' in err
    assert 'at 256 Hz' in err and '77.8 s' in err


def test_a_log_of_two_rates_is_reported(tmp_path):
    """Two logs of different rates joined (256 Hz, then 128 Hz): one rate times both halves;
    the packets per date/time interval say so, and it is noted."""
    path = tmp_path / 'two_rates.BIN'
    path.write_bytes(_date_time_log(10, 256) + _date_time_log(10, 128,
                     start=dt.datetime(2020, 5, 1, 12, 0, 10)))
    log = load_log(path)
    assert log.sample_rate in (128.0, 256.0)
    assert any('vary (128 to 256' in note for note in log.meta['clock_notes'])
    # jitter of a packet or two per interval (a command paused sampling): no note
    records = _date_time_log(10, 128) + _date_time_log(2, 127,
                                                       start=dt.datetime(2020, 5, 1, 12, 0, 10))
    path.write_bytes(records)
    assert 'clock_notes' not in load_log(path).meta
