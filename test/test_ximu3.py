"""x-IMU3 decoding (spec Part B): test vectors B9, stuffing, classification, robustness."""
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imu_position.protocol.ximu3 import (
    Ximu3Command, Ximu3Decoder, Ximu3Inertial, Ximu3Magnetometer, Ximu3Quaternion,
    Ximu3Temperature, command_message, encode_ascii, encode_binary, stuff, unstuff)
from imu_position.units import STANDARD_GRAVITY

U1 = b'I,1000000,0.0000,0.0000,0.0000,0.0000,0.0000,1.0000\n'
U2 = bytes.fromhex('C9 40 42 0F 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 '
                   '00 00 00 00 00 00 80 3F 0A')
U3 = bytes.fromhex('C2 40 42 0F 00 00 00 00 00 00 00 C8 42 66 66 86 40 00 00 00 40 0A')
U4_UNSTUFFED = bytes.fromhex('D4 0A 00 00 00 00 00 00 00 00 00 C8 41 0A')
U4 = bytes.fromhex('D4 DB DC 00 00 00 00 00 00 00 00 00 C8 41 0A')
U6 = b'{"ping":null}\n'


def rotate(q, v):
    w, x, y, z = q
    m = ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
         (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
         (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))
    return tuple(sum(m[i][j] * v[j] for j in range(3)) for i in range(3))


def decode(data):
    dec = Ximu3Decoder()
    out = dec.feed(data)
    dec.finish()
    return out, dec


def test_u1_ascii_inertial():
    (m,), dec = decode(U1)
    assert isinstance(m, Ximu3Inertial) and not m.binary
    assert m.timestamp_us == 1_000_000 and m.timestamp == 1.0
    assert m.gyro_dps == (0, 0, 0) and m.accel_g == (0, 0, 1)
    assert m.accel == (0, 0, STANDARD_GRAVITY)
    assert dec.stats.accepted == {'inertial': 1}


def test_u2_binary_inertial_same_values():
    assert len(U2) == 34
    (m,), _ = decode(U2)
    assert isinstance(m, Ximu3Inertial) and m.binary
    assert m.timestamp_us == 1_000_000 and m.values == (0, 0, 0, 0, 0, 1.0)
    assert encode_binary('I', 1_000_000, (0, 0, 0, 0, 0, 1.0)) == U2
    assert encode_ascii('I', 1_000_000, (0, 0, 0, 0, 0, 1.0)) == U1


def test_u3_binary_battery():
    (m,), _ = decode(U3)
    assert m.kind == 'battery'
    assert m.values == pytest.approx((100.0, 4.2, 2.0), abs=1e-6)


def test_u4_stuffed_timestamp():
    assert stuff(U4_UNSTUFFED[:-1]) + b'\n' == U4 and len(U4) == 15
    (m,), _ = decode(U4)
    assert isinstance(m, Ximu3Temperature)
    assert m.timestamp_us == 10 and m.temperature == 25.0


def test_u5_stuffing_examples():
    assert stuff(bytes.fromhex('45 0A 41')) == bytes.fromhex('45 DB DC 41')
    assert stuff(bytes.fromhex('DB 4D')) == bytes.fromhex('DB DD 4D')
    assert unstuff(bytes.fromhex('45 DB DC 41 DB DD 4D')) == bytes.fromhex('45 0A 41 DB 4D')


def test_u6_command():
    assert command_message('ping') == U6
    (c,), dec = decode(U6)
    assert isinstance(c, Ximu3Command) and c.key == 'ping' and c.value is None
    assert dec.stats.accepted == {'command': 1}
    out, _ = decode(b'{"Serial Number":"0123ABCD"}\r\n{"time":{"error":"Invalid"}}\n')
    assert out[0].key == 'serialnumber' and out[0].value == '0123ABCD'
    assert out[1].is_error


def test_bad_escape_is_dropped_and_neighbours_survive():
    bad = bytes.fromhex('D4 DB 41 00 00 00 00 00 00 00 00 C8 41 0A')
    out, dec = decode(U1 + bad + U4)
    assert [m.kind for m in out] == ['inertial', 'temperature']
    assert dec.stats.rejected == {'bad_escape': 1}


def test_wrong_binary_length_is_dropped():
    short = U2[:-2] + b'\n'
    out, dec = decode(short + U2)
    assert len(out) == 1 and dec.stats.rejected == {'wrong_length': 1}


def test_stream_starting_mid_message_synchronises_at_first_lf():
    out, dec = decode(U1[20:] + U2 + U1)
    assert [m.binary for m in out] == [True, False]
    assert sum(dec.stats.rejected.values()) == 1


def test_magnetometer_quaternion_and_text_messages():
    stream = (encode_binary('M', 5, (0.5, -1.0, 0.25)) + encode_ascii('M', 6, (1, 2, 3))
              + encode_binary('Q', 7, (math.cos(0.3), 0, 0, math.sin(0.3)))
              + encode_binary('N', 8, text=b'hello, world') + encode_ascii('F', 9, text='oops, no')
              + b'A,10,1.0000,2.0000,3.0000\n' + b'U,11,1.0000,0.0000,0.0000,0.0000\n')
    out, dec = decode(stream)
    assert [m.kind for m in out] == ['magnetometer', 'magnetometer', 'quaternion',
                                     'notification', 'error', 'euler_angles', 'ahrs_status']
    assert isinstance(out[0], Ximu3Magnetometer) and out[0].mag_au == (0.5, -1.0, 0.25)
    q = out[2]
    assert isinstance(q, Ximu3Quaternion)
    # NWU yaw 0.6 rad -> ENU: +90 deg about z on top
    w, x, y, z = q.ros_orientation('NWU')
    assert 2 * math.atan2(z, w) == pytest.approx(0.6 + math.pi / 2, abs=1e-6)
    assert q.ros_orientation('ENU') == pytest.approx(q.quaternion)
    # device aligned with NED: sensor x points north, z down -> in ENU (0,1,0) and (0,0,-1)
    aligned = Ximu3Quaternion('quaternion', 0, (1.0, 0.0, 0.0, 0.0))
    r = aligned.ros_orientation('NED')
    assert rotate(r, (1, 0, 0)) == pytest.approx((0, 1, 0), abs=1e-12)
    assert rotate(r, (0, 0, 1)) == pytest.approx((0, 0, -1), abs=1e-12)
    assert out[3].text == 'hello, world' and out[4].text == 'oops, no'
    assert dec.stats.rejected == {}


@pytest.mark.parametrize('message, reason', [
    (b'I,1,2,3\n', 'bad_fields'),
    (b'I,abc,0,0,0,0,0,1\n', 'bad_fields'),
    (b'I,1,0,0,0,0,0,x\n', 'bad_fields'),
    (b'Z,1,2\n', 'unknown_id'),
    (b'\xfa\x00\n', 'unknown_id'),
    (b'{"a":1,"b":2}\n', 'bad_json'),
    (b'{not json\n', 'bad_json'),
    (b'\n', 'empty'),
    (b'hello\n', 'unknown_id'),
    # issue 22: an escaped first byte unstuffs to no ID (it raised ValueError from chr())
    (b'\xdb\xdc' + U2[1:], 'unknown_id'),
    (b'\xdb\xdd' + U2[1:], 'unknown_id'),
    (b'\xdb\xdc\n', 'unknown_id'),
    # a timestamp beyond the 64-bit field (ASCII) or beyond int64 (binary) is corrupt
    (b'I,' + b'9' * 30 + b',0,0,0,0,0,1\n', 'bad_fields'),
    (b'I,9223372036854775808,0,0,0,0,0,1\n', 'bad_fields'),
    (encode_binary('I', 1 << 63, (0.0,) * 6), 'bad_fields'),
    (b'N,' + b'9' * 4000 + b',text\n', 'bad_fields'),
    (b'{' + b'[' * 3000 + b'\n', 'bad_json'),                 # RecursionError in json
])
def test_bad_messages_counted_by_reason(message, reason):
    out, dec = decode(message)
    assert out == [] and dec.stats.rejected == {reason: 1}


def test_every_first_byte_after_unstuffing_is_dropped_or_decoded_never_raised():
    """Each of the 256 values as the (stuffed) first byte of a binary-length message, between
    two good ones: the good ones always come through, the other is accepted or counted."""
    for first in range(256):
        body = stuff(bytes((first,)) + U2[1:-1]) + b'\n'
        out, dec = decode(U1 + body + U1)
        assert [m.kind for m in out if m.kind == 'inertial'][:1] == ['inertial']
        assert out[0] == out[-1] and len(out) in (2, 3), first
        assert len(out) - 2 + sum(dec.stats.rejected.values()) == 1, first


def test_unterminated_and_overlong():
    out, dec = decode(U1 + U1[:10])
    assert len(out) == 1 and dec.stats.rejected == {'unterminated': 1}
    dec = Ximu3Decoder()
    for _ in range(10):
        dec.feed(b'x' * 1000)               # no LF: memory stays bounded
    assert len(dec._buffer) <= 4096
    assert [m.kind for m in dec.feed(b'\n' + U1)] == ['inertial']
    assert dec.stats.rejected == {'too_long': 1}


@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=2000), st.integers(min_value=1, max_value=50))
def test_random_bytes_never_raise_and_chunking_is_irrelevant(data, chunk):
    whole, dec_whole = decode(data)
    dec = Ximu3Decoder()
    parts = []
    for i in range(0, len(data), chunk):
        parts += dec.feed(data[i:i + chunk])
    dec.finish()
    assert parts == whole and dec.stats == dec_whole.stats
    messages = data.count(b'\n') + (0 if data.endswith(b'\n') or not data else 1)
    assert sum(dec.stats.accepted.values()) + sum(dec.stats.rejected.values()) == messages
