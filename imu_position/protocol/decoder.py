"""Streaming x-IMU decoder (spec A4): bytes in, typed records out, bad frames counted.

The only delimiter is bit 7, so the decoder splits at every byte >= 0x80, unpacks the frame
and validates it in x-io's order (length, checksum, header, length for header, content).
Rejected frames cost no packet number, so numbering matches x-io's CSV exports (A12).
Any byte sequence is accepted without an exception; memory per partial frame is bounded
(at most 30 bytes are kept; longer frames are only counted).
"""
from __future__ import annotations

import dataclasses
import re
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional

from imu_position.protocol.framing import MAX_FRAME_LENGTH, MIN_FRAME_LENGTH
from imu_position.protocol.packets import (
    DEVICE_PACKET_LENGTHS, HEADER_KINDS, ContentError, Packet, RawScaling, RegisterPacket,
    parse_packet)
from imu_position.protocol.registers import REG_FIRMWARE_MAJOR

# Rejection reasons (keys of DecoderStats.rejected)
TOO_SHORT = 'too_short'
TOO_LONG = 'too_long'
CHECKSUM = 'checksum'
UNKNOWN_HEADER = 'unknown_header'
LENGTH_MISMATCH = 'length_mismatch'
INVALID_CONTENT = 'invalid_content'
UNTERMINATED = 'unterminated'
REJECTION_REASONS = (TOO_SHORT, TOO_LONG, CHECKSUM, UNKNOWN_HEADER, LENGTH_MISMATCH,
                     INVALID_CONTENT, UNTERMINATED)

_TERMINATOR = re.compile(rb'[\x80-\xff]')

# (unpack shift, decoded length) for every accepted encoded length M = 4..30
_UNPACK = {m: (7 * m - 8 * (7 * m // 8), 7 * m // 8)
           for m in range(MIN_FRAME_LENGTH, MAX_FRAME_LENGTH + 1)}


@dataclass
class DecoderStats:
    """Counts since the decoder was created.

    bytes_in == bytes_accepted + bytes_rejected + bytes_pending at all times.
    """

    accepted: Counter = field(default_factory=Counter)   # kind name -> packets
    rejected: Counter = field(default_factory=Counter)   # reason -> frames
    bytes_in: int = 0
    bytes_accepted: int = 0
    bytes_rejected: int = 0
    bytes_pending: int = 0     # bytes of the current unterminated frame

    @property
    def packets(self) -> int:
        return sum(self.accepted.values())

    @property
    def rejected_frames(self) -> int:
        return sum(self.rejected.values())

    def as_dict(self) -> dict:
        return {'accepted': dict(self.accepted), 'rejected': dict(self.rejected),
                'bytes_in': self.bytes_in, 'bytes_accepted': self.bytes_accepted,
                'bytes_rejected': self.bytes_rejected, 'bytes_pending': self.bytes_pending}


RejectCallback = Callable[[str, int, bytes], None]


class XimuDecoder:
    """Feed bytes, get packet records.

    >>> dec = XimuDecoder()
    >>> records = dec.feed(chunk)          # any chunking; partial frames carry over
    >>> dec.finish()                       # at end of file: count an unterminated tail

    `scaling` (copied) converts raw (0x08) inertial packets; register packets 9-11, 18-20,
    33-38, 46-54 in the stream update the decoder's copy, `decoder.scaling`, automatically (unless register 0 shows firmware < 6, whose
    register map differs). `registers` holds the latest value of every register seen.
    `on_reject(reason, stream_offset, frame_prefix)` is called for every rejected frame.
    """

    def __init__(self, scaling: Optional[RawScaling] = None,
                 on_reject: Optional[RejectCallback] = None, first_number: int = 0):
        # a copy: register packets update it, the caller's defaults stay as given
        self.scaling = (dataclasses.replace(scaling, from_registers=set(scaling.from_registers))
                        if scaling is not None else RawScaling())
        self.on_reject = on_reject
        self.stats = DecoderStats()
        self.registers: Dict[int, int] = {}
        self._next_number = first_number
        self._pending = bytearray()     # start of the current frame (at most 30 bytes kept)
        self._pending_len = 0           # its true length

    @property
    def next_number(self) -> int:
        return self._next_number

    # ------------------------------------------------------------------ streaming
    def feed(self, data: bytes) -> List[Packet]:
        out: List[Packet] = []
        if not data:
            return out
        data = bytes(data)
        self.stats.bytes_in += len(data)
        start = 0
        for match in _TERMINATOR.finditer(data):
            end = match.end()
            piece_len = end - start
            length = self._pending_len + piece_len
            offset = self.stats.bytes_in - len(data) + end - length
            if length > MAX_FRAME_LENGTH:
                self._reject(TOO_LONG, length, offset, bytes(self._pending))
            elif self._pending_len:
                self._frame(bytes(self._pending) + data[start:end], offset, out)
            else:
                self._frame(data[start:end], offset, out)
            self._pending.clear()
            self._pending_len = 0
            start = end
        if start < len(data):
            tail = len(data) - start
            room = MAX_FRAME_LENGTH - len(self._pending)   # longer frames are only counted
            if room > 0:
                self._pending += data[start:start + room]
            self._pending_len += tail
        self.stats.bytes_pending = self._pending_len
        return out

    def finish(self) -> List[Packet]:
        """End of stream: an unterminated tail is an incomplete packet; count and drop it."""
        if self._pending_len:
            offset = self.stats.bytes_in - self._pending_len
            self._reject(UNTERMINATED, self._pending_len, offset, bytes(self._pending))
            self._pending.clear()
            self._pending_len = 0
            self.stats.bytes_pending = 0
        return []

    def reset_stream(self) -> None:
        """Forget a partial frame without counting it (e.g. after a reconnect, where the
        caller counts the loss itself). Numbering continues."""
        self.stats.bytes_rejected += self._pending_len
        self._pending.clear()
        self._pending_len = 0
        self.stats.bytes_pending = 0

    # ------------------------------------------------------------------ internals
    def _reject(self, reason: str, length: int, offset: int, prefix: bytes) -> None:
        self.stats.rejected[reason] += 1
        self.stats.bytes_rejected += length
        if self.on_reject is not None:
            self.on_reject(reason, offset, prefix[:MAX_FRAME_LENGTH])

    def _frame(self, frame: bytes, offset: int, out: List[Packet]) -> None:
        m = len(frame)
        unpack = _UNPACK.get(m)
        if unpack is None:
            self._reject(TOO_SHORT, m, offset, frame)
            return
        shift, n = unpack
        value = 0
        for b in frame:
            value = (value << 7) | (b & 0x7F)
        data = (value >> shift).to_bytes(n, 'big')
        if (sum(data[:-1]) & 0xFF) != data[-1]:
            self._reject(CHECKSUM, m, offset, frame)
            return
        header = data[0]
        expected = DEVICE_PACKET_LENGTHS.get(header)
        if expected is None:
            self._reject(UNKNOWN_HEADER, m, offset, frame)
            return
        if expected != n:
            self._reject(LENGTH_MISMATCH, m, offset, frame)
            return
        try:
            record = parse_packet(data, self._next_number, self.scaling)
        except ContentError:
            self._reject(INVALID_CONTENT, m, offset, frame)
            return
        self._next_number += 1
        self.stats.accepted[HEADER_KINDS[header]] += 1
        self.stats.bytes_accepted += m
        if type(record) is RegisterPacket:
            self._register(record)
        out.append(record)

    def _register(self, record: RegisterPacket) -> None:
        self.registers[record.address] = record.value
        firmware = self.registers.get(REG_FIRMWARE_MAJOR)
        if firmware is not None and firmware < 6:
            return                      # older register map: addresses mean other things
        self.scaling.update_from_register(record.address, record.value)


def decode_bytes(data: bytes, scaling: Optional[RawScaling] = None):
    """Decode a whole byte string. Returns (records, decoder) so stats/registers are at hand."""
    decoder = XimuDecoder(scaling)
    records = decoder.feed(data)
    decoder.finish()
    return records, decoder
