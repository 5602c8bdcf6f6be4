"""x-IMU protocol: spec test vectors (A14), numbering, encode/decode round trip, real log."""
import datetime as dt
import math
import os

import pytest

from imu_position.protocol import (
    CalADXL345Packet, CalAnalogueInputPacket, CalBatteryThermPacket, CommandPacket,
    DateTimePacket, DigitalIOPacket, ErrorPacket, InertialMagPacket, PWMPacket,
    QuaternionPacket, RawADXL345Packet, RawAnalogueInputPacket, RawBatteryThermPacket,
    RawScaling, RegisterPacket, XimuDecoder, checksum, command, decode_bytes, decode_frame,
    digital_output, encode_frame, encode_packet, pwm_output, read_datetime, read_register,
    write_datetime, write_register)
from imu_position.units import STANDARD_GRAVITY


def hx(s):
    return bytes.fromhex(s)


T1 = hx('02 40 00 10 08 40 40 54 45 c0')
T2 = hx('03 4f 78 41 58 38 e6')
T3 = hx('04 7f 7f 7f 7f 73 7f 7f 7f 78 20 03 78 1f 0a 00 1b 40 06 5f 6b 26 fa')
T4 = hx('05 1f 58 3e 75 34 07 24 00 43 33 b0')
T5 = hx('00 00 00 20 90')
T6 = hx('04 40 31 55 78 0c 01 69 7e 18 5f 61 48 3d 64 01 5b 40 09 0f 7c 65 e0')
T7 = hx('00 40 00 20 98')
A, B, C = T3, T4, T3

BIN_PATH = os.path.join(os.path.dirname(__file__), 'data', 'ximu', 'straightLine.BIN')


def decode_all(data, chunk=None):
    dec = XimuDecoder()
    if chunk is None:
        records = dec.feed(data)
    else:
        records = []
        for i in range(0, len(data), chunk):
            records += dec.feed(data[i:i + chunk])
    dec.finish()
    return records, dec


# ------------------------------------------------------------------ T1-T7: real packets
def test_t1_datetime():
    assert decode_frame(T1) == hx('05 00 01 01 10 20 54 8b')
    (p,), _ = decode_all(T1)
    assert isinstance(p, DateTimePacket)
    assert p.datetime == dt.datetime(2000, 1, 1, 10, 20, 54)
    assert p.number == 0


def test_t2_calibrated_battery_thermometer():
    assert decode_frame(T2) == hx('07 3f c4 1b 0e 33')
    (p,), _ = decode_all(T2)
    assert isinstance(p, CalBatteryThermPacket)
    assert p.voltage == 16324 / 4096 and abs(p.voltage - 3.985352) < 1e-6
    assert p.temperature == 6926 / 256


def test_t3_calibrated_inertial_in_si():
    assert decode_frame(T3) == hx('09 ff ff ff fc ff ff ff e1 00 3f 07 c5 00 37 00 35 fd 69 bd')
    (p,), _ = decode_all(T3)
    assert isinstance(p, InertialMagPacket) and p.calibrated
    assert p.raw == (-1, -4, -1, -31, 63, 1989, 55, 53, -663)
    assert p.gyro_device == (-0.0625, -0.25, -0.0625)
    assert p.gyro == pytest.approx(tuple(math.radians(v) for v in (-0.0625, -0.25, -0.0625)))
    assert p.accel == pytest.approx(tuple(v / 2048 * STANDARD_GRAVITY for v in (-31, 63, 1989)))
    assert p.mag == pytest.approx((55 / 2048 * 1e-4, 53 / 2048 * 1e-4, -663 / 2048 * 1e-4))
    assert p.mag_saturated == (False, False, False) and not p.any_mag_saturated
    assert p.kind == 'cal_inertial_mag'


def test_t4_quaternion_normalised_and_ros_orientation():
    assert decode_frame(T4) == hx('0a 7e c3 ee ad 03 a4 01 0d 9b')
    (p,), _ = decode_all(T4)
    assert p.raw == (32451, -4435, 932, 269)
    assert p.quaternion == pytest.approx((0.9903555, -0.1353495, 0.0284432, 0.0082095), abs=1e-6)
    w, x, y, z = p.ros_orientation
    assert math.isclose(w * w + x * x + y * y + z * z, 1.0, rel_tol=1e-12)
    # ros = (cos45, 0, 0, sin45) (x) conj(q): check by rotating the sensor z axis into ENU.
    q0, q1, q2, q3 = p.quaternion
    # device matrix R (A10) maps sensor -> NWU; third column = sensor z in NWU
    z_nwu = (2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 2 * q0 * q0 - 1 + 2 * q3 * q3)
    z_enu_expected = (-z_nwu[1], z_nwu[0], z_nwu[2])     # E = -W, N = N, U = U
    z_enu = rotate((w, x, y, z), (0.0, 0.0, 1.0))
    assert z_enu == pytest.approx(z_enu_expected, abs=1e-12)


def rotate(q, v):
    w, x, y, z = q
    # v' = q v q*, written out as the rotation matrix
    m = ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
         (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
         (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))
    return tuple(sum(m[i][j] * v[j] for j in range(3)) for i in range(3))


def test_quaternion_world_frames_and_inverse():
    (p,), _ = decode_all(T4)
    nwu = p.world_orientation('NWU')
    ned = p.world_orientation('NED')
    v = (0.3, -0.5, 0.8)
    a, b, c = rotate(nwu, v)
    assert rotate(ned, v) == pytest.approx((a, -b, -c), abs=1e-12)
    # the packet is not exactly unit length, so the inverse matches it to one count
    again = QuaternionPacket.from_orientation(p.ros_orientation)
    assert all(abs(a - b) <= 1 for a, b in zip(again.raw, p.raw))
    assert again.ros_orientation == pytest.approx(p.ros_orientation, abs=1e-4)


def test_t5_error_and_t7_command():
    (e,), _ = decode_all(T5)
    assert isinstance(e, ErrorPacket) and e.code == 2
    (c,), _ = decode_all(T7)
    assert isinstance(c, CommandPacket) and c.code == 2


def test_t6_large_gyro():
    (p,), _ = decode_all(T6)
    assert p.raw == (397, 24323, 233, -926, -487, 3954, 439, 72, -103)
    assert p.gyro_device == (24.8125, 1520.1875, 14.5625)


# ------------------------------------------------------------------ S1-S6: synthetic
def test_s1_write_register_frame_and_decode():
    assert write_register(69, 9) == hx('01 40 08 50 00 25 a2')
    (p,), dec = decode_all(hx('01 40 08 50 00 25 a2'))
    assert isinstance(p, RegisterPacket) and (p.address, p.value) == (69, 9)
    assert p.name == 'InertialAndMagneticDataRate'
    assert dec.registers == {69: 9}


def test_s2_s3_s4_host_requests():
    assert read_register(69) == hx('01 00 08 54 b8')
    assert decode_frame(read_register(69)) == hx('02 00 45 47')
    assert command(0) == hx('00 40 00 00 88')
    assert read_datetime() == hx('02 01 80')
    # a host-side reader never accepts host->device requests
    records, dec = decode_all(read_register(69) + read_datetime())
    assert records == []
    assert dec.stats.rejected == {'unknown_header': 1, 'too_short': 1}


def test_s5_digital_io_and_s6_pwm():
    assert digital_output(0x81) == hx('05 40 10 18 e0')
    (p,), _ = decode_all(hx('05 40 10 18 e0'))
    assert isinstance(p, DigitalIOPacket)
    assert p.state_bits == (1, 0, 0, 0, 0, 0, 0, 1) and p.direction_bits == (0,) * 8
    assert pwm_output((0x8000, 0, 0xFFFF, 0x1234)) == hx('07 20 00 00 00 03 7f 7f 09 0d 1a a0')
    (q,), _ = decode_all(hx('07 20 00 00 00 03 7f 7f 09 0d 1a a0'))
    assert isinstance(q, PWMPacket) and q.duty == (0x8000, 0, 0xFFFF, 0x1234)


def test_write_datetime_and_bad_host_arguments():
    frame = write_datetime(dt.datetime(2024, 2, 29, 23, 59, 58))
    (p,), _ = decode_all(frame)
    assert p.datetime == dt.datetime(2024, 2, 29, 23, 59, 58)
    assert p.bcd == (0x24, 0x02, 0x29, 0x23, 0x59, 0x58)
    with pytest.raises(ValueError):
        write_datetime(dt.datetime(2100, 1, 1))
    with pytest.raises(ValueError):
        write_register(70000, 0)
    with pytest.raises(ValueError):
        pwm_output((1, 2, 3))


def test_checksum_examples():
    assert checksum(hx('00 00 02')) == 0x02
    assert checksum(hx('01 00 02')) == 0x03


# ------------------------------------------------------------------ X1-X9: corruption
def numbers_and_types(records):
    return [(type(r).__name__, r.number) for r in records]


def test_x1_clean_stream_numbering():
    records, dec = decode_all(A + B + C)
    assert numbers_and_types(records) == [('InertialMagPacket', 0), ('QuaternionPacket', 1),
                                          ('InertialMagPacket', 2)]
    assert dec.stats.rejected_frames == 0


def test_x2_bit_error_checksum():
    bad = bytearray(A)
    bad[5] = 0x72
    records, dec = decode_all(bytes(bad) + B + C)
    assert numbers_and_types(records) == [('QuaternionPacket', 0), ('InertialMagPacket', 1)]
    assert dec.stats.rejected == {'checksum': 1}


def test_x3_lost_bytes_merge_with_next():
    records, dec = decode_all(A[:-5] + B + C)
    assert numbers_and_types(records) == [('InertialMagPacket', 0)]
    assert dec.stats.rejected == {'checksum': 1}
    assert decode_frame(A[:-5] + B) == hx(
        '09 ff ff ff fc ff ff ff e1 00 3f 07 c5 00 37 00 29 fb 0f ba b4 0e 90 04 36 6c')


def test_x4_lost_framing_bit_too_long():
    records, dec = decode_all(A[:-1] + b'\x7a' + B + C)
    assert numbers_and_types(records) == [('InertialMagPacket', 0)]
    assert dec.stats.rejected == {'too_long': 1}


def test_x5_join_mid_packet():
    records, dec = decode_all(A[7:] + B + C)
    assert numbers_and_types(records) == [('QuaternionPacket', 0), ('InertialMagPacket', 1)]
    assert dec.stats.rejected_frames == 1
    assert set(dec.stats.rejected) <= {'checksum', 'length_mismatch'}


def test_x6_file_cut_mid_packet():
    records, dec = decode_all(A + B + C[:10])
    assert numbers_and_types(records) == [('InertialMagPacket', 0), ('QuaternionPacket', 1)]
    assert dec.stats.rejected == {'unterminated': 1}
    assert dec.stats.bytes_rejected == 10


def test_x7_unknown_header():
    frame = hx('08 7f 7f 7f 7f 73 7f 7f 7f 78 20 03 78 1f 0a 00 1b 40 06 5f 6b 27 8a')
    records, dec = decode_all(frame + B)
    assert numbers_and_types(records) == [('QuaternionPacket', 0)]
    assert dec.stats.rejected == {'unknown_header': 1}


def test_x8_length_does_not_match_header():
    records, dec = decode_all(hx('04 5f 58 3e 75 34 07 24 00 43 33 a0') + C)
    assert numbers_and_types(records) == [('InertialMagPacket', 0)]
    assert dec.stats.rejected == {'length_mismatch': 1}


def test_x9_stray_byte_too_short():
    records, dec = decode_all(b'\xff' + A)
    assert numbers_and_types(records) == [('InertialMagPacket', 0)]
    assert dec.stats.rejected == {'too_short': 1}


def test_content_checks_reject_like_xio():
    bad_error = encode_frame(ErrorPacket(0, 24).to_bytes())
    bad_command = encode_frame(CommandPacket(0, 17).to_bytes())
    bad_register = encode_frame(RegisterPacket(0, 113, 0).to_bytes())
    bad_month = encode_frame(DateTimePacket(0, bcd=(0, 0x13, 1, 0, 0, 0)).to_bytes())
    ok_register = encode_frame(RegisterPacket(0, 112, 0).to_bytes())
    records, dec = decode_all(bad_error + bad_command + bad_register + bad_month + ok_register)
    assert numbers_and_types(records) == [('RegisterPacket', 0)]
    assert dec.stats.rejected == {'invalid_content': 4}


def test_reject_callback_reports_offsets():
    seen = []
    dec = XimuDecoder(on_reject=lambda reason, offset, prefix: seen.append((reason, offset)))
    dec.feed(A + b'\xff' + B[:3])
    dec.feed(B[3:] + hx('04 5f 58 3e 75 34 07 24 00 43 33 a0'))
    assert seen == [('too_short', len(A)), ('length_mismatch', len(A) + 1 + len(B))]


# ------------------------------------------------------------------ round trip
def every_packet_type():
    return [
        ErrorPacket(0, 2), CommandPacket(1, 16), RegisterPacket(2, 69, 9),
        RegisterPacket(3, 62, 0xFFFF), DateTimePacket(4, 2099, 12, 31, 23, 59, 59),
        RawBatteryThermPacket(5, 2475, -12), CalBatteryThermPacket(6, 16324, -6926),
        InertialMagPacket.from_raw(7, (1, -2, 3, -4096, 4095, 7, -4096, 0, 12), calibrated=False),
        InertialMagPacket.from_raw(8, (32767, -32768, 0, 1, 2, 3, 32767, -5, -32768)),
        QuaternionPacket(9, (32451, -4435, 932, 269)), DigitalIOPacket(10, 0xF0, 0x81),
        RawAnalogueInputPacket(11, tuple(range(0, 4096, 512))),
        CalAnalogueInputPacket(12, tuple(range(-4, 4))), PWMPacket(13, (0x8000, 0, 0xFFFF, 9)),
        RawADXL345Packet(14, tuple(range(-6, 6))),
        CalADXL345Packet(15, tuple(range(-1200, 1200, 200))),
    ]


def test_encode_decode_round_trip_every_packet_type():
    originals = every_packet_type()
    stream = b''.join(encode_packet(r) for r in originals)
    records, dec = decode_all(stream, chunk=7)
    assert dec.stats.rejected_frames == 0
    assert records == [r if not isinstance(r, DateTimePacket) else
                       DateTimePacket(r.number, r.year, r.month, r.day, r.hours, r.minutes,
                                      r.seconds, tuple(r.payload())) for r in originals]
    assert b''.join(encode_packet(r) for r in records) == stream
    assert len(dec.stats.accepted) == 15      # every device->host kind


def test_saturation_flags():
    raw_packet = InertialMagPacket.from_raw(0, (0,) * 6 + (-4096, 5, -4096), calibrated=False)
    assert raw_packet.mag_saturated == (True, False, True) and raw_packet.any_mag_saturated
    cal = InertialMagPacket.from_raw(0, (0,) * 6 + (32767, -32768, 100))
    assert cal.mag_saturated == (True, True, False)
    # quantising a field that does not fit saturates, like the device
    big = InertialMagPacket.from_si((0, 0, 0), (0, 0, 9.8), (0, 0, 20e-4))
    assert big.raw[8] == 32767 and big.mag_saturated[2]


def test_from_si_quantises_to_the_fixed_point_step():
    p = InertialMagPacket.from_si((0.1, -0.2, 0.3), (0.0, 1.0, 9.81), (2e-5, -3e-5, 4e-5))
    assert p.gyro == pytest.approx((0.1, -0.2, 0.3), abs=math.radians(1 / 32))
    assert p.accel == pytest.approx((0.0, 1.0, 9.81), abs=STANDARD_GRAVITY / 4096)
    assert p.mag == pytest.approx((2e-5, -3e-5, 4e-5), abs=1e-4 / 4096)


def test_raw_scaling_from_registers_in_stream():
    # sensitivity X = 16.4 lsb/(deg/s) (Q7 -> 2099), accel sens Z 256 lsb/g (Q4 -> 4096),
    # accel bias Z 10 lsb (Q8 -> 2560), mag sens Y 400 lsb/G (Q4 -> 6400)
    regs = [RegisterPacket(0, 9, 2099), RegisterPacket(1, 35, 4096), RegisterPacket(2, 38, 2560),
            RegisterPacket(3, 47, 6400)]
    sample = InertialMagPacket.from_raw(0, (164, 0, 0, 0, 0, 266, 0, 400, 0), calibrated=False)
    stream = b''.join(encode_packet(r) for r in regs) + encode_packet(sample)
    records, dec = decode_all(stream)
    p = records[-1]
    assert p.gyro[0] == pytest.approx(math.radians(164 / (2099 / 128)))
    assert p.accel[2] == pytest.approx((266 - 10) / 256 * STANDARD_GRAVITY)
    assert p.mag[1] == pytest.approx(400 / 400 * 1e-4)
    assert dec.scaling.from_registers == {9, 35, 38, 47}
    # given values when the stream has no registers
    given = RawScaling(accel_sensitivity=(100.0, 100.0, 100.0))
    (q,), _ = decode_bytes(encode_packet(sample), scaling=given)
    assert q.accel[2] == pytest.approx(266 / 100 * STANDARD_GRAVITY)


def test_old_firmware_registers_do_not_change_scaling():
    stream = encode_packet(RegisterPacket(0, 0, 5)) + encode_packet(RegisterPacket(1, 9, 2099))
    _, dec = decode_all(stream)
    assert dec.scaling.gyro_sensitivity == RawScaling().gyro_sensitivity
    assert dec.registers == {0: 5, 9: 2099}


# ------------------------------------------------------------------ the real log
@pytest.fixture(scope='module')
def real_log():
    with open(BIN_PATH, 'rb') as f:
        data = f.read()
    return data


def test_real_log_counts_and_order(real_log):
    records, dec = decode_all(real_log)
    assert dec.stats.accepted == {'cal_inertial_mag': 9963, 'quaternion': 4982,
                                  'cal_battery_therm': 156, 'date_time': 40, 'error': 46,
                                  'command': 1}
    assert dec.stats.rejected_frames == 0 and dec.stats.bytes_accepted == len(real_log)
    assert [r.number for r in records] == list(range(15188))
    assert isinstance(records[-1], CommandPacket) and records[-1].code == 2
    assert records[15].code == 2    # T5 at packet 15
    assert records[4417].gyro_device == (24.8125, 1520.1875, 14.5625)   # T6


def test_real_log_chunking_does_not_matter(real_log):
    whole, _ = decode_all(real_log)
    for chunk in (1, 13, 4096):
        part = real_log[:20000]
        assert decode_all(part, chunk)[0] == decode_all(part)[0]
    assert decode_all(real_log, 4096)[0] == whole


def test_real_log_reencodes_to_identical_bytes(real_log):
    records, _ = decode_all(real_log)
    assert b''.join(encode_packet(r) for r in records) == real_log
