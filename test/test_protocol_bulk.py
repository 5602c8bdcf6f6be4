"""The numpy whole-buffer decoder gives exactly what the streaming decoder gives."""
import os

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from imu_position.protocol import (
    CommandPacket, DateTimePacket, ErrorPacket, InertialMagPacket, QuaternionPacket,
    RawScaling, RegisterPacket, decode_bytes, encode_packets)
from imu_position.protocol.bulk import decode_bulk, decode_bulk_chunked, stream_stats

BIN_PATH = os.path.join(os.path.dirname(__file__), 'data', 'ximu', 'straightLine.BIN')
with open(BIN_PATH, 'rb') as _f:
    REAL = _f.read()


def assert_same(data, scaling=None):
    records, dec = decode_bytes(data, scaling=scaling)
    bulk = decode_bulk(data, scaling=scaling)
    assert bulk.stats == dec.stats
    assert bulk.records() == records
    assert bulk.registers == dec.registers
    inertial = [r for r in records if isinstance(r, InertialMagPacket)]
    gyro, accel, mag, saturated = bulk.inertial_si()
    if inertial:
        np.testing.assert_allclose(gyro, [r.gyro for r in inertial], rtol=1e-12, atol=0)
        np.testing.assert_allclose(accel, [r.accel for r in inertial], rtol=1e-12, atol=0)
        np.testing.assert_allclose(mag, [r.mag for r in inertial], rtol=1e-12, atol=1e-300)
        np.testing.assert_array_equal(saturated, [r.mag_saturated for r in inertial])
    # decoded a few hundred bytes at a time (as load_log does 1 MiB at a time): the same
    chunked = decode_bulk_chunked(data, scaling=scaling, chunk_bytes=257)
    assert chunked.stats == dec.stats
    assert chunked.records() == records
    assert chunked.registers == dec.registers
    for whole, part in zip((gyro, accel, mag, saturated), chunked.inertial_si()):
        np.testing.assert_array_equal(part, whole)
    # the statistics of decode's check pass, read in chunks of any size: the same
    for size in (1, 7, 64, 257):
        chunks = (data[i:i + size] for i in range(0, len(data), size))
        assert stream_stats(chunks) == dec.stats, size
    return bulk


def test_real_log_identical():
    bulk = assert_same(REAL)
    assert len(bulk.inertial_number) == 9963 and len(bulk.quaternion_number) == 4982
    assert bulk.inertial_raw[0].tolist() == [-1, -4, -1, -31, 63, 1989, 55, 53, -663]


def test_real_log_cut_and_spliced():
    assert_same(REAL[1000:50_003] + b'\xff\x12' + REAL[60_001:70_000])


def test_raw_packets_follow_register_updates_in_order():
    sample = (164, 0, -4096, 0, 0, 266, -4096, 400, 3)
    records = [InertialMagPacket.from_raw(0, sample, calibrated=False),
               RegisterPacket(1, 9, 2099), InertialMagPacket.from_raw(2, sample, calibrated=False),
               RegisterPacket(3, 35, 4096), RegisterPacket(4, 0, 5),
               RegisterPacket(5, 36, 999), InertialMagPacket.from_raw(6, sample, calibrated=False),
               InertialMagPacket.from_raw(7, (1,) * 9), QuaternionPacket(8, (1, 2, 3, 4)),
               ErrorPacket(9, 99), CommandPacket(10, 1), DateTimePacket(11, 2001, 2, 3, 4, 5, 6)]
    bulk = assert_same(encode_packets(records), scaling=RawScaling(gyro_bias=(1.0, 2.0, 3.0)))
    assert bulk.stats.rejected == {'invalid_content': 1}        # error code 99


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=3000))
def test_random_bytes_identical(data):
    assert_same(data)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(min_value=0, max_value=len(REAL) - 2000),
       st.lists(st.tuples(st.integers(min_value=0, max_value=1999), st.integers(0, 255)),
                max_size=20))
def test_mutated_real_stream_identical(start, changes):
    data = bytearray(REAL[start:start + 2000])
    for pos, value in changes:
        data[pos] = value
    assert_same(bytes(data))


def test_batched_unpacking_gives_the_same_result(monkeypatch):
    import imu_position.protocol.bulk as bulk_module
    monkeypatch.setattr(bulk_module, '_BATCH', 997)
    assert_same(REAL)


def test_spec_corruption_vectors_identical():
    a = bytes.fromhex('04 7f 7f 7f 7f 73 7f 7f 7f 78 20 03 78 1f 0a 00 1b 40 06 5f 6b 26 fa')
    b = bytes.fromhex('05 1f 58 3e 75 34 07 24 00 43 33 b0')
    x2 = bytearray(a)
    x2[5] = 0x72
    streams = [a + b + a, bytes(x2) + b + a, a[:-5] + b + a, a[:-1] + b'\x7a' + b + a,
               a[7:] + b + a, a + b + a[:10],
               bytes.fromhex('08 7f 7f 7f 7f 73 7f 7f 7f 78 20 03 78 1f 0a 00 1b 40 06 5f 6b 27 8a')
               + b, bytes.fromhex('04 5f 58 3e 75 34 07 24 00 43 33 a0') + a, b'\xff' + a, b'',
               a[:10]]
    for stream in streams:
        assert_same(stream)


def test_runs_without_terminators_and_of_terminators_only_are_identical():
    """Issue 22 item 14: a file of 0xFF only (every byte a frame) or of 0x00 only (one frame
    without an end), and garbage around a real stretch: chunked and streamed alike."""
    for data in (b'\xff' * 5000, b'\x00' * 5000, b'\x00' * 3000 + REAL[:4000] + b'\xff' * 999):
        assert_same(data)
