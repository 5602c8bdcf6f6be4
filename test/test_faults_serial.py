"""Serial byte-stream faults on the real x-IMU log: bit flips at 1e-4, 1e-3 and 1e-2 per
byte, garbage bursts, a cut stream (unplug mid-packet). Good samples are the inertial
packets whose frame bytes were not touched; the streaming decoder (the driver's, fed in
serial-sized chunks) and the bulk decoder (load_log's) must return every one of them,
and count the damage by reason.

The one loss the protocol itself imposes is kept apart: an intact frame right after a
damaged terminator (or after garbage without one) runs on from the damage, and spec A4
(vectors X3/X4, x-io's own reader) drops it with the damage. Those are counted as
`merged`, and the decoder must lose nothing beyond them.

Serial faults that need the driver node on a pseudo-terminal (unplug/replug, a silent
device) belong with the driver's x-IMU simulator (test/ximu_simulator.py).
"""
import os

import numpy as np
import pytest

from imu_position.protocol.bulk import decode_bulk
from imu_position.protocol.decoder import XimuDecoder
from imu_position.protocol.packets import InertialMagPacket
from imu_position.testing import faults

BIN = os.path.join(os.path.dirname(__file__), 'data', 'ximu', 'straightLine.BIN')
with open(BIN, 'rb') as _f:
    REAL = _f.read()
INERTIAL = faults.inertial_frames(REAL)


def _streaming(data, rng):
    dec = XimuDecoder()
    out, pos = [], 0
    while pos < len(data):
        n = int(rng.integers(1, 4097))             # serial reads of any size
        out += dec.feed(data[pos:pos + n])
        pos += n
    dec.finish()
    return [tuple(r.raw) for r in out if type(r) is InertialMagPacket], dec.stats


def _bulk(data):
    b = decode_bulk(data)
    return [tuple(int(v) for v in row) for row in b.inertial_raw], b.stats


def _check(injected, seed):
    good = [raw for i, raw in INERTIAL if injected.good[i]]
    merged = sum(1 for i, _ in INERTIAL if injected.merged[i])
    got, stats = _streaming(injected.data, np.random.default_rng(seed))
    assert faults.count_lost(good, got) == 0, 'the streaming decoder lost a good sample'
    got_bulk, stats_bulk = _bulk(injected.data)
    assert got_bulk == got and stats_bulk == stats          # both decoders agree
    assert stats.bytes_in == stats.bytes_accepted + stats.bytes_rejected
    # Accepted samples that are no original one: corruptions the 8-bit additive checksum
    # cannot see (two flips that cancel in one frame). A protocol limit, bounded here and
    # reported; a touched frame may also decode to its own values (a flipped padding bit).
    corrupted = faults.count_lost(got, [raw for _, raw in INERTIAL])
    assert corrupted <= max(1, injected.count // 200), f'{corrupted} corrupted samples accepted'
    return len(good), merged, stats


@pytest.mark.parametrize('rate', [1e-4, 1e-3, 1e-2])
def test_bit_flips_lose_no_good_sample(rate):
    injected = faults.flip_bits(REAL, rate, np.random.default_rng(int(rate * 1e6)))
    assert injected.count > 0
    good, merged, stats = _check(injected, seed=1)
    touched = int(np.count_nonzero(injected.touched))
    assert stats.rejected_frames >= touched // 2 > 0          # the damage is counted
    assert merged <= touched                                  # runs on only from damage
    assert good >= len(INERTIAL) * (1 - 60 * rate)


@pytest.mark.parametrize('at_boundaries', [False, True])
def test_garbage_bursts_lose_no_good_sample(at_boundaries):
    injected = faults.insert_garbage(REAL, 300, 64, np.random.default_rng(7), at_boundaries)
    good, merged, stats = _check(injected, seed=2)
    assert stats.rejected_frames >= 300 * 0.5
    if at_boundaries:
        assert not injected.touched.any()          # no frame damaged, only run-ons
        assert good + merged == len(INERTIAL)


def test_a_cut_stream_loses_only_the_cut_packet():
    for keep in (len(REAL) // 3 + 5, len(REAL) - 3):
        injected = faults.truncate(REAL, keep)
        good, merged, stats = _check(injected, seed=3)
        assert merged == 0
        assert stats.rejected['unterminated'] == 1
        assert good == sum(1 for _, e in faults.frame_spans(REAL)
                           if e <= keep) - (len(faults.frame_spans(REAL)) - len(INERTIAL)
                                            - sum(1 for i, (_, e) in
                                                  enumerate(faults.frame_spans(REAL))
                                                  if e > keep and i not in
                                                  {j for j, _ in INERTIAL}))


def test_helpers_know_the_clean_stream():
    clean = faults.flip_bits(REAL, 0.0, np.random.default_rng(0))
    assert clean.count == 0 and clean.good.all() and clean.data == REAL
    assert len(INERTIAL) == 9963
