"""Property-based robustness of the x-IMU decoder (hypothesis): random and mutated streams."""
import dataclasses
import os

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from imu_position.protocol import XimuDecoder, decode_bytes, encode_packet

BIN_PATH = os.path.join(os.path.dirname(__file__), 'data', 'ximu', 'straightLine.BIN')
with open(BIN_PATH, 'rb') as _f:
    REAL = _f.read()
# (start, end) of every frame of the real log
_ENDS = [i + 1 for i, b in enumerate(REAL) if b & 0x80]
FRAMES = list(zip([0] + _ENDS[:-1], _ENDS))

FUZZ = settings(max_examples=150, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def check_stats(dec, records, finished):
    s = dec.stats
    assert s.bytes_in == s.bytes_accepted + s.bytes_rejected + s.bytes_pending
    if finished:
        assert s.bytes_pending == 0
    assert s.packets == len(records)
    assert [r.number for r in records] == list(range(len(records)))
    assert set(s.rejected) <= {'too_short', 'too_long', 'checksum', 'unknown_header',
                               'length_mismatch', 'invalid_content', 'unterminated'}


def feed_in_chunks(data, cuts):
    dec = XimuDecoder()
    records, last = [], 0
    for cut in sorted(set(c % (len(data) + 1) for c in cuts)) + [len(data)]:
        records += dec.feed(data[last:cut])
        last = cut
    dec.finish()
    return records, dec


@FUZZ
@given(st.binary(max_size=3000), st.lists(st.integers(min_value=0), max_size=20))
def test_random_bytes_never_raise_and_stats_add_up(data, cuts):
    records, dec = feed_in_chunks(data, cuts)
    check_stats(dec, records, finished=True)
    whole, dec_whole = decode_bytes(data)
    assert records == whole                      # chunking never changes the result
    assert dec.stats == dec_whole.stats


@FUZZ
@given(st.lists(st.binary(min_size=0, max_size=40), max_size=80))
def test_random_frames_with_terminators_never_raise(pieces):
    # pieces shaped like frames (7-bit bytes then a terminator) reach the deeper checks
    data = b''.join(bytes(b & 0x7F for b in p) + b'\x80' for p in pieces)
    dec = XimuDecoder()
    records = dec.feed(data)
    check_stats(dec, records, finished=False)
    assert dec.stats.rejected_frames + len(records) == len(pieces)


def strip_number(record):
    return dataclasses.replace(record, number=0)


mutation = st.tuples(st.sampled_from(['flip', 'delete', 'insert']),
                     st.integers(min_value=0), st.integers(min_value=0, max_value=255))


@FUZZ
@given(st.integers(min_value=0, max_value=len(FRAMES) - 60), st.lists(mutation, max_size=12),
       st.lists(st.integers(min_value=0), max_size=6))
def test_mutations_never_cost_an_intact_frame(first, mutations, cuts):
    start, end = FRAMES[first][0], FRAMES[first + 59][1]
    # the stream as (byte, index in REAL or None if not original)
    stream = [(REAL[i], i) for i in range(start, end)]
    for op, pos, value in mutations:
        pos %= len(stream) + (op == 'insert')
        if op == 'flip' and stream:
            b, _ = stream[pos % len(stream)]
            stream[pos % len(stream)] = (b ^ (1 << (value % 8)), None)
        elif op == 'delete' and stream:
            del stream[pos % len(stream)]
        elif op == 'insert':
            stream.insert(pos, (value, None))
    data = bytes(b for b, _ in stream)
    origin = [o for _, o in stream]
    where = {o: p for p, o in enumerate(origin) if o is not None}
    expected = []
    for s, e in FRAMES[first:first + 60]:
        p = where.get(s)
        if p is None or origin[p:p + e - s] != list(range(s, e)):
            continue                               # the frame itself was damaged
        if p == 0 or data[p - 1] & 0x80:           # it starts cleanly after a terminator
            expected.append(strip_number(decode_bytes(REAL[s:e])[0][0]))
    records, dec = feed_in_chunks(data, cuts)
    check_stats(dec, records, finished=True)
    got = iter(strip_number(r) for r in records)
    assert all(any(g == want for g in got) for want in expected), 'an intact frame was lost'


@FUZZ
@given(st.integers(min_value=0, max_value=len(FRAMES) - 1))
def test_every_real_frame_reencodes_identically(index):
    s, e = FRAMES[index]
    (record,), _ = decode_bytes(REAL[s:e])
    assert encode_packet(record) == REAL[s:e]
