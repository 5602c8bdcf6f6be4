"""x-IMU framing (spec A2/A3): 7-bit packing with an end-of-packet flag, and the checksum.

A decoded packet of N bytes (header, payload, checksum) travels as M = ceil(8N/7) bytes,
each carrying 7 bits; bit 7 is set only on the last byte of the frame.
"""
from __future__ import annotations

MIN_FRAME_LENGTH = 4      # encoded bytes; shorter frames are never accepted (A4-2)
MAX_FRAME_LENGTH = 30     # encoded bytes; the largest packet (ADXL345) needs 30
END_FLAG = 0x80


def checksum(data: bytes) -> int:
    """Sum modulo 256 of the decoded bytes before the checksum byte."""
    return sum(data) & 0xFF


def with_checksum(body: bytes) -> bytes:
    """header + payload -> the full decoded packet (checksum appended)."""
    return bytes(body) + bytes((checksum(body),))


def encoded_length(decoded_length: int) -> int:
    return -(-8 * decoded_length // 7)


def decoded_length(encoded_length: int) -> int:
    return 7 * encoded_length // 8


def encode_frame(decoded: bytes) -> bytes:
    """Pack decoded bytes (header..checksum) into 7-bit groups and set the end flag."""
    n = len(decoded)
    if n == 0:
        raise ValueError('cannot encode an empty packet')
    m = encoded_length(n)
    value = int.from_bytes(decoded, 'big') << (7 * m - 8 * n)   # zero padding at the end
    out = bytearray(m)
    for i in range(m - 1, -1, -1):
        out[i] = value & 0x7F
        value >>= 7
    out[-1] |= END_FLAG
    return bytes(out)


def decode_frame(frame: bytes) -> bytes:
    """Unpack an encoded frame (bit 7 of every byte ignored) to floor(7M/8) bytes.

    The padding bits are not checked, like x-io's reader.
    """
    m = len(frame)
    value = 0
    for b in frame:
        value = (value << 7) | (b & 0x7F)
    n = decoded_length(m)
    return (value >> (7 * m - 8 * n)).to_bytes(n, 'big')
