"""Whole-buffer x-IMU decoding with numpy: the same result as XimuDecoder, much faster.

For files (load_log, benchmarks) the frames of a whole .BIN are split, unpacked and
validated as arrays; only the rare non-inertial packets become Python records. The packet
numbering, the accepted/rejected statistics and the values are identical to feeding the
same bytes to XimuDecoder and calling finish() (a test checks this on the real log and on
fuzzed streams). The streaming decoder stays the one for live serial data.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Dict, Iterable, List, Optional

import numpy as np

from imu_position.protocol.decoder import (
    CHECKSUM, INVALID_CONTENT, LENGTH_MISMATCH, TOO_LONG, TOO_SHORT, UNKNOWN_HEADER,
    UNTERMINATED, DecoderStats)
from imu_position.protocol.framing import MAX_FRAME_LENGTH, MIN_FRAME_LENGTH
from imu_position.protocol.packets import (
    ACCEL_SCALE, CAL_SATURATED, DEVICE_PACKET_LENGTHS, GYRO_SCALE, H_CAL_INERTIAL_MAG,
    H_QUATERNION, H_RAW_INERTIAL_MAG, HEADER_KINDS, MAG_SCALE, RAW_MAG_SATURATED,
    ContentError, InertialMagPacket, Packet, QuaternionPacket, RawScaling, RegisterPacket,
    parse_packet)
from imu_position.protocol.registers import REG_FIRMWARE_MAJOR
from imu_position.units import DEG_TO_RAD, GAUSS_TO_TESLA, STANDARD_GRAVITY

_REASONS = (None, TOO_SHORT, TOO_LONG, CHECKSUM, UNKNOWN_HEADER, LENGTH_MISMATCH,
            INVALID_CONTENT)
_ACCEPTED, _SHORT, _LONG, _CHECKSUM, _UNKNOWN, _MISMATCH, _CONTENT = range(7)

_EXPECTED_LENGTH = np.full(256, -1, dtype=np.int64)
for _h, _n in DEVICE_PACKET_LENGTHS.items():
    _EXPECTED_LENGTH[_h] = _n
_GROUP_SHIFTS = (7 * np.arange(7, -1, -1)).astype(np.uint64)     # 8 x 7 bits -> 56 bits
_BYTE_SHIFTS = (8 * np.arange(6, -1, -1)).astype(np.uint64)      # 56 bits -> 7 bytes


@dataclass
class BulkDecode:
    """Result of decode_bulk: inertial and quaternion packets as arrays, the rest as records."""

    stats: DecoderStats
    inertial_number: np.ndarray          # (N,) int64 packet numbers
    inertial_raw: np.ndarray             # (N, 9) int16 as sent
    inertial_calibrated: np.ndarray      # (N,) bool (0x09) vs raw (0x08)
    quaternion_number: np.ndarray        # (Q,) int64
    quaternion_raw: np.ndarray           # (Q, 4) int16
    other: List[Packet]                  # every other accepted packet, in stream order
    registers: Dict[int, int] = field(default_factory=dict)
    initial_scaling: RawScaling = field(default_factory=RawScaling)

    def inertial_si(self):
        """(gyro rad/s, accel m/s^2, mag T, mag_saturated per axis), each (N, 3)."""
        counts = self.inertial_raw
        # int16 * float64 straight into each output (no float copy of the whole raw block)
        gyro = np.multiply(counts[:, 0:3], GYRO_SCALE, dtype=float)
        accel = np.multiply(counts[:, 3:6], ACCEL_SCALE, dtype=float)
        mag = np.multiply(counts[:, 6:9], MAG_SCALE, dtype=float)
        mag_counts = counts[:, 6:9]
        saturated = np.isin(mag_counts, CAL_SATURATED)
        raw_rows = ~self.inertial_calibrated
        if raw_rows.any():
            saturated[raw_rows] = mag_counts[raw_rows] == RAW_MAG_SATURATED
            for rows, scaling in self._raw_segments():
                g, a, m = _apply_scaling(counts[rows].astype(float), scaling)
                gyro[rows], accel[rows], mag[rows] = g, a, m
        return gyro, accel, mag, saturated

    def _raw_segments(self):
        """(row mask, RawScaling) for raw inertial rows, following the register packets in
        stream order exactly as XimuDecoder applies them."""
        scaling = dataclasses.replace(self.initial_scaling,
                                      from_registers=set(self.initial_scaling.from_registers))
        raw_rows = ~self.inertial_calibrated
        seen: Dict[int, int] = {}
        previous = -1
        for record in self.other:
            if type(record) is not RegisterPacket:
                continue
            rows = raw_rows & (self.inertial_number > previous) & (
                self.inertial_number < record.number)
            if rows.any():
                yield rows, dataclasses.replace(scaling)
            seen[record.address] = record.value
            firmware = seen.get(REG_FIRMWARE_MAJOR)
            if firmware is None or firmware >= 6:
                scaling.update_from_register(record.address, record.value)
            previous = record.number
        rows = raw_rows & (self.inertial_number > previous)
        if rows.any():
            yield rows, scaling

    def records(self) -> List[Packet]:
        """All packets as records in stream order (what XimuDecoder would have returned)."""
        out: List[Packet] = []
        segments = list(self._raw_segments()) if (~self.inertial_calibrated).any() else []
        scaling_of_row = {}
        for rows, scaling in segments:
            for i in np.flatnonzero(rows):
                scaling_of_row[int(i)] = scaling
        for i, (number, raw, cal) in enumerate(zip(self.inertial_number.tolist(),
                                                   self.inertial_raw.tolist(),
                                                   self.inertial_calibrated.tolist())):
            out.append(InertialMagPacket.from_raw(number, raw, cal, scaling_of_row.get(i)))
        for number, raw in zip(self.quaternion_number.tolist(), self.quaternion_raw.tolist()):
            out.append(QuaternionPacket(number, tuple(raw)))
        out.extend(self.other)
        out.sort(key=lambda r: r.number)
        return out


def _apply_scaling(raw: np.ndarray, s: RawScaling):
    g = (raw[:, 0:3] - np.asarray(s.gyro_bias)) / np.asarray(s.gyro_sensitivity) * DEG_TO_RAD
    a = (raw[:, 3:6] - np.asarray(s.accel_bias)) / np.asarray(s.accel_sensitivity) \
        * STANDARD_GRAVITY
    m = ((raw[:, 6:9] - np.asarray(s.mag_bias)) / np.asarray(s.mag_sensitivity)
         - np.asarray(s.mag_hard_iron)) * GAUSS_TO_TESLA
    return g, a, m


_BATCH = 1 << 16        # frames unpacked at once: bounds the uint64 work arrays (~16 MB)


def _unpack(arr: np.ndarray, starts: np.ndarray, m: int) -> np.ndarray:
    """(k,) frame starts of encoded length m -> (k, floor(7m/8)) decoded bytes."""
    if len(starts) > _BATCH:
        return np.concatenate([_unpack_batch(arr, starts[i:i + _BATCH], m)
                               for i in range(0, len(starts), _BATCH)])
    return _unpack_batch(arr, starts, m)


def _unpack_batch(arr: np.ndarray, starts: np.ndarray, m: int) -> np.ndarray:
    # Every 8 encoded bytes carry exactly 7 decoded bytes; pad the frame with zero bytes
    # (= zero padding bits at the end) to whole groups and unpack group-wise in uint64.
    k = len(starts)
    groups = -(-m // 8)
    frames = np.zeros((k, 8 * groups), dtype=np.uint64)
    frames[:, :m] = arr[starts[:, None] + np.arange(m)] & 0x7F
    values = (frames.reshape(k, groups, 8) << _GROUP_SHIFTS).sum(axis=2, dtype=np.uint64)
    decoded = ((values[:, :, None] >> _BYTE_SHIFTS) & 0xFF).astype(np.uint8)
    return decoded.reshape(k, 7 * groups)[:, :7 * m // 8]


def decode_bulk(data: bytes, scaling: Optional[RawScaling] = None) -> BulkDecode:
    arr = np.frombuffer(bytes(data), dtype=np.uint8)
    stats = DecoderStats(bytes_in=len(arr))
    initial = scaling if scaling is not None else RawScaling()
    initial = dataclasses.replace(initial, from_registers=set(initial.from_registers))
    term = np.flatnonzero(arr >= 0x80)
    tail = len(arr) - (int(term[-1]) + 1 if len(term) else 0)
    starts = np.concatenate(([0], term[:-1] + 1)) if len(term) else np.zeros(0, np.int64)
    lengths = term - starts + 1
    status = np.full(len(starts), _ACCEPTED, dtype=np.int8)
    status[lengths < MIN_FRAME_LENGTH] = _SHORT
    status[lengths > MAX_FRAME_LENGTH] = _LONG
    headers = np.full(len(starts), -1, dtype=np.int64)
    decoded_of: Dict[int, np.ndarray] = {}           # m -> decoded bytes of those frames
    index_of: Dict[int, np.ndarray] = {}             # m -> frame indices
    pending_other = []                               # (frame index, decoded bytes)
    for m in np.unique(lengths[(lengths >= MIN_FRAME_LENGTH) & (lengths <= MAX_FRAME_LENGTH)]):
        m = int(m)
        idx = np.flatnonzero(lengths == m)
        dec = _unpack(arr, starts[idx], m)
        n = dec.shape[1]
        ok_sum = (dec[:, :-1].sum(axis=1, dtype=np.int64) & 0xFF) == dec[:, -1]
        header = dec[:, 0].astype(np.int64)
        expected = _EXPECTED_LENGTH[header]
        st = np.where(~ok_sum, _CHECKSUM,
                      np.where(expected < 0, _UNKNOWN, np.where(expected != n, _MISMATCH,
                                                                _ACCEPTED)))
        status[idx] = st
        headers[idx] = header
        decoded_of[m], index_of[m] = dec, idx
        good = st == _ACCEPTED
        for j in np.flatnonzero(good & (header != H_CAL_INERTIAL_MAG)
                                & (header != H_RAW_INERTIAL_MAG) & (header != H_QUATERNION)):
            pending_other.append((int(idx[j]), dec[j].tobytes()))
    # content checks (A4 step 7) of the few other packets decide their acceptance too
    other_records = {}
    for frame_index, packet in pending_other:
        try:
            other_records[frame_index] = parse_packet(packet, 0, None)
        except ContentError:
            status[frame_index] = _CONTENT
    accepted = status == _ACCEPTED
    numbers = np.cumsum(accepted) - 1
    # statistics
    for code in range(1, 7):
        count = int(np.count_nonzero(status == code))
        if count:
            stats.rejected[_REASONS[code]] = count
    if tail:
        stats.rejected[UNTERMINATED] += 1
    accepted_headers, counts = np.unique(headers[accepted], return_counts=True)
    for h, c in zip(accepted_headers.tolist(), counts.tolist()):
        stats.accepted[HEADER_KINDS[h]] = c
    stats.bytes_accepted = int(lengths[accepted].sum())
    stats.bytes_rejected = len(arr) - stats.bytes_accepted
    # inertial and quaternion arrays
    inertial_rows, quaternion_rows = [], []
    for m, dec in decoded_of.items():
        idx = index_of[m]
        good = status[idx] == _ACCEPTED
        h = dec[:, 0]
        sel = good & ((h == H_CAL_INERTIAL_MAG) | (h == H_RAW_INERTIAL_MAG))
        if sel.any():
            inertial_rows.append((idx[sel], dec[sel]))
        sel = good & (h == H_QUATERNION)
        if sel.any():
            quaternion_rows.append((idx[sel], dec[sel]))
    i_idx, i_dec = _merge(inertial_rows, 20)
    q_idx, q_dec = _merge(quaternion_rows, 10)
    inertial_raw = i_dec[:, 1:19].copy().view('>i2').astype(np.int16)
    quaternion_raw = q_dec[:, 1:9].copy().view('>i2').astype(np.int16)
    other: List[Packet] = []
    registers: Dict[int, int] = {}
    for frame_index in sorted(i for i in other_records if status[i] == _ACCEPTED):
        record = dataclasses.replace(other_records[frame_index],
                                     number=int(numbers[frame_index]))
        if type(record) is RegisterPacket:
            registers[record.address] = record.value
        other.append(record)
    return BulkDecode(stats, numbers[i_idx].astype(np.int64), inertial_raw,
                      i_dec[:, 0] == H_CAL_INERTIAL_MAG, numbers[q_idx].astype(np.int64),
                      quaternion_raw, other, registers, initial)


def decode_bulk_chunked(data: bytes, scaling: Optional[RawScaling] = None,
                        chunk_bytes: int = 1 << 20) -> BulkDecode:
    """decode_bulk(data), the same result, decoding about chunk_bytes at a time: its temporary
    arrays (several times the input) then stay the size of a chunk, not of the file. Chunks
    end right after a frame terminator, so every frame is decoded exactly as in one piece."""
    arr = np.frombuffer(data, dtype=np.uint8)
    cuts = [0]
    while len(arr) - cuts[-1] > chunk_bytes:
        end = _next_terminator(arr, cuts[-1] + chunk_bytes)
        if end < 0:
            break
        cuts.append(end + 1)
    cuts.append(len(arr))
    if len(cuts) == 2:
        return decode_bulk(data, scaling)
    stats = DecoderStats()
    parts, others, registers, offset = [], [], {}, 0
    first = None
    for a, b in zip(cuts[:-1], cuts[1:]):
        part = decode_bulk(data[a:b], scaling)
        first = first or part
        s = part.stats
        stats.accepted.update(s.accepted)
        stats.rejected.update(s.rejected)
        stats.bytes_in += s.bytes_in
        stats.bytes_accepted += s.bytes_accepted
        stats.bytes_rejected += s.bytes_rejected
        parts.append((part.inertial_number + offset, part.inertial_raw, part.inertial_calibrated,
                      part.quaternion_number + offset, part.quaternion_raw))
        others.extend(dataclasses.replace(r, number=r.number + offset) for r in part.other)
        registers.update(part.registers)
        offset += s.packets           # a frame's number counts the accepted frames before it
        del part
    return BulkDecode(stats, *(np.concatenate([p[k] for p in parts]) for k in range(5)),
                      others, registers, first.initial_scaling)


def stream_stats(chunks: Iterable[bytes]) -> DecoderStats:
    """The DecoderStats that XimuDecoder would count over the chunks, fed one after another
    and finished, with decode_bulk on each chunk's whole frames: a check of a file read in
    chunks at numpy speed (a file of terminators only is 100 M frames per 100 MB, minutes in
    the streaming decoder) and in memory of a chunk. Of the frame left open at the end of a
    chunk only its first bytes are kept: beyond MAX_FRAME_LENGTH it is rejected whole."""
    stats = DecoderStats()
    head, pending = b'', 0              # the open frame: its first bytes, its true length

    def add(part: DecoderStats) -> None:
        stats.accepted.update(part.accepted)
        stats.rejected.update(part.rejected)
        stats.bytes_accepted += part.bytes_accepted
        stats.bytes_rejected += part.bytes_rejected

    for data in chunks:
        stats.bytes_in += len(data)
        arr = np.frombuffer(data, dtype=np.uint8)
        first = _next_terminator(arr, 0)
        if first < 0:
            pending += len(data)
            head = (head + data[:MAX_FRAME_LENGTH + 1])[:MAX_FRAME_LENGTH + 1]
            continue
        length = pending + first + 1        # the open frame ends here
        if length > MAX_FRAME_LENGTH:
            stats.rejected[TOO_LONG] += 1
            stats.bytes_rejected += length
        else:
            add(decode_bulk(head + data[:first + 1]).stats)
        last = len(arr) - 1 - int(np.argmax(arr[::-1] >= 0x80))
        if last > first:
            add(decode_bulk(data[first + 1:last + 1]).stats)
        pending = len(data) - last - 1
        head = data[last + 1:last + 2 + MAX_FRAME_LENGTH]
    if pending:
        stats.rejected[UNTERMINATED] += 1
        stats.bytes_rejected += pending
    return stats


def find_from(arr: np.ndarray, start: int, match=lambda window: window >= 0x80) -> int:
    """Index of the first byte from `start` on for which `match` holds (default: an x-IMU frame
    terminator), or -1. Searched in growing windows: a search of the whole rest of the file
    for every chunk cost O(n^2) time and 8 bytes of index per hit (1.8 GB and 11 s on 100 MB
    of 0xFF)."""
    window = 4096
    while start < len(arr):
        hits = np.flatnonzero(match(arr[start:start + window]))
        if len(hits):
            return start + int(hits[0])
        start += window
        window = min(window * 2, 1 << 24)
    return -1


_next_terminator = find_from


def _merge(parts, n):
    if not parts:
        return np.zeros(0, np.int64), np.zeros((0, n), np.uint8)
    idx = np.concatenate([p[0] for p in parts])
    dec = np.concatenate([p[1] for p in parts])
    order = np.argsort(idx, kind='stable')
    return idx[order], dec[order]
