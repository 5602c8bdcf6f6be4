"""x-io CSV export format (A12): row-for-row reproduction, number format, every writer."""
import csv
import math
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imu_position.protocol import (
    CalADXL345Packet, CalAnalogueInputPacket, CalBatteryThermPacket, CommandPacket,
    DateTimePacket, DigitalIOPacket, ErrorPacket, InertialMagPacket, PWMPacket,
    QuaternionPacket, RawADXL345Packet, RawAnalogueInputPacket, RawBatteryThermPacket,
    RegisterPacket, decode_bytes)
from imu_position.protocol.xio_csv import (
    HEADERS, csv_rows, euler_angles_deg, format_number, normalised_quaternion_f32,
    read_inertial_csv, rotation_matrix_f32, write_csv_files)

DATA = os.path.join(os.path.dirname(__file__), 'data', 'ximu')
BIN = os.path.join(DATA, 'straightLine.BIN')
CSV = os.path.join(DATA, 'straightLine_CalInertialAndMag.csv')


@pytest.fixture(scope='module')
def decoded():
    with open(BIN, 'rb') as f:
        return decode_bytes(f.read())[0]


def test_decoded_log_reproduces_xio_csv_row_for_row(decoded):
    inertial = [r for r in decoded if isinstance(r, InertialMagPacket)]
    with open(CSV, newline='') as f:
        rows = list(csv.reader(f))
    header, rows = rows[0], rows[1:]
    assert ','.join(header) == HEADERS['CalInertialAndMag']
    assert len(rows) == len(inertial) == 9963
    with open(CSV) as f:
        text_rows = f.read().splitlines()[1:]
    steps = [16] * 3 + [2048] * 6
    for record, row, text in zip(inertial, rows, text_rows):
        assert int(row[0]) == record.number
        values = [float(v) for v in row[1:]]
        # within half a fixed-point step, and inverting recovers the sent integers exactly
        assert all(abs(v - raw / s) <= 0.5 / s for v, raw, s in zip(values, record.raw, steps))
        assert [round(v * s) for v, s in zip(values, steps)] == list(record.raw)
        assert csv_rows(record) == [('CalInertialAndMag', text)]


def test_quaternion_rows_use_single_precision_and_a10(decoded):
    q = next(r for r in decoded if isinstance(r, QuaternionPacket))
    rows = dict((s, row) for s, row in csv_rows(q))
    assert set(rows) == {'Quaternion', 'RotationMatrix', 'EulerAngles'}
    assert rows['Quaternion'] == '4,' + ','.join(format_number(v) for v in
                                                 normalised_quaternion_f32(q.raw))
    matrix = [float(v) for v in rows['RotationMatrix'].split(',')[1:]]
    assert np.allclose(np.reshape(matrix, (3, 3)), q.rotation_matrix, atol=1e-6)
    angles = [float(v) for v in rows['EulerAngles'].split(',')[1:]]
    assert np.allclose(angles, np.degrees(q.euler_angles), atol=1e-4)
    # the matrix rotates sensor vectors into x-io's Earth frame: orthonormal, det +1
    r = np.array(q.rotation_matrix)
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-12) and np.linalg.det(r) == pytest.approx(1)


def test_euler_angles_match_matrix_definition():
    q = normalised_quaternion_f32((20000, 12000, -9000, 15000))
    roll, pitch, yaw = euler_angles_deg(q)
    m = rotation_matrix_f32(q)
    assert math.radians(roll) == pytest.approx(math.atan2(m[7], m[8]), abs=1e-6)
    assert math.radians(pitch) == pytest.approx(-math.asin(m[6]), abs=1e-6)
    assert math.radians(yaw) == pytest.approx(math.atan2(m[3], m[0]), abs=1e-6)


def every_kind():
    return [
        ErrorPacket(0, 2), CommandPacket(1, 0), RegisterPacket(2, 69, 9),
        RegisterPacket(3, 9, 0xFF00), DateTimePacket(4, 2012, 3, 4, 5, 6, 7),
        RawBatteryThermPacket(5, 2475, -12), CalBatteryThermPacket(6, 16324, 6926),
        InertialMagPacket.from_raw(7, (1, -2, 3, -4096, 4095, 7, -4096, 0, 12), calibrated=False),
        InertialMagPacket.from_raw(8, (-1, -4, -1, -31, 63, 1989, 55, 53, -663)),
        QuaternionPacket(9, (32451, -4435, 932, 269)), DigitalIOPacket(10, 0xF0, 0x81),
        RawAnalogueInputPacket(11, (0, 1, 2, 3, 4, 5, 6, 4095)),
        CalAnalogueInputPacket(12, (4096, -1, 0, 1, 2, 3, 4, 5)),
        PWMPacket(13, (0x8000, 0, 0xFFFF, 9)), RawADXL345Packet(14, tuple(range(-6, 6))),
        CalADXL345Packet(15, tuple(range(-1200, 1200, 200))),
    ]


def test_every_writer_file_name_header_and_row(tmp_path):
    written = write_csv_files(every_kind(), str(tmp_path / 'log'))
    expected_rows = {
        'Errors': '0,2,Low battery', 'Commands': '1,0,Null command',
        'DateTime': '4,2012,3,4,5,6,7', 'RawBattAndTherm': '5,2475,-12',
        'CalBattAndTherm': '6,3.985352,27.05469',
        'RawInertialAndMag': '7,1,-2,3,-4096,4095,7,-4096,0,12',
        'CalInertialAndMag': ('8,-0.0625,-0.25,-0.0625,-0.01513672,0.03076172,0.9711914,'
                              '0.02685547,0.02587891,-0.3237305'),
        'DigitalIO': '10,0,0,0,0,1,1,1,1,1,0,0,0,0,0,0,1,',
        'RawAnalogueInput': '11,0,1,2,3,4,5,6,4095',
        'CalAnalogueInput': '12,1,-0.0002441406,0,0.0002441406,0.0004882813,0.0007324219,'
                            '0.0009765625,0.001220703',
        'PWMoutput': '13,32768,0,65535,9',
        'RawADXL345bus': '14,-6,-5,-4,-3,-2,-1,0,1,2,3,4,5',
        'CalADXL345bus': '15,' + ','.join(format_number(v / 1024)
                                         for v in range(-1200, 1200, 200)),
    }
    assert sorted(os.path.basename(p) for p in written) == sorted(
        f'log_{s}.csv' for s in HEADERS)
    for suffix, header in HEADERS.items():
        lines = (tmp_path / f'log_{suffix}.csv').read_text().splitlines()
        assert lines[0] == header
        if suffix in expected_rows:
            assert lines[1] == expected_rows[suffix], suffix
    registers = (tmp_path / 'log_Registers.csv').read_text().splitlines()
    assert registers[1] == '2,69,9,NaN,InertialAndMagneticDataRate'
    assert registers[2] == '3,9,65280,-2,GyroscopeSensitivityX'      # 0xFF00 = -256 / 2^7
    # DigitalIO header keeps x-io's trailing comma; RawADXL345 header names lsb
    assert HEADERS['DigitalIO'].endswith('AX7 state,')
    assert '(lsb)' in HEADERS['RawADXL345bus'] and '(g)' not in HEADERS['RawADXL345bus']


def test_written_inertial_csv_reads_back(tmp_path, decoded):
    write_csv_files(decoded, str(tmp_path / 'walk'), newline='\r\n')
    back = read_inertial_csv(str(tmp_path / 'walk_CalInertialAndMag.csv'))
    inertial = [r for r in decoded if isinstance(r, InertialMagPacket)]
    assert back.packet_number.tolist() == [r.number for r in inertial]
    assert np.array_equal(np.rint(back.accel_g * 2048), [r.raw[3:6] for r in inertial])


@settings(max_examples=300, deadline=None)
@given(st.integers(min_value=-32768, max_value=32767), st.sampled_from([4, 8, 10, 11, 12, 15]))
def test_fixed_point_values_invert_exactly(raw, q):
    text = format_number(raw / 2 ** q)
    assert round(float(text) * 2 ** q) == raw                      # A12 inversion property
    mantissa = text.lstrip('-').split('E')[0].replace('.', '').lstrip('0')
    assert len(mantissa) <= 7 and not (('.' in text) and text.split('E')[0].endswith('0'))


@settings(max_examples=300, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False, width=32))
def test_format_is_7_significant_digits_of_the_float32(value):
    text = format_number(value)
    if value == 0:
        assert text == '0'
        return
    assert float(text) == pytest.approx(value, rel=5.01e-7)
    exponent = math.floor(math.log10(abs(float(text))))
    assert ('E' in text) == (exponent < -4 or exponent > 6)
