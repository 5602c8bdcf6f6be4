"""Which device wrote a byte stream: the original x-IMU (spec Part A) or the x-IMU3 (Part B).

Both decoders run over the first bytes; the one that accepts more bytes in valid messages
wins, if it accepted at least `min_messages`. The formats barely overlap: an x-IMU frame
needs a matching checksum and length, an x-IMU3 message a known first byte, the right
field count or binary length and an LF at its end, so random or foreign bytes satisfy
neither for long.
"""
from __future__ import annotations

from typing import Optional

from imu_position.protocol.decoder import XimuDecoder
from imu_position.protocol.ximu3 import Ximu3Decoder

XIMU = 'ximu'
XIMU3 = 'ximu3'
DEVICES = (XIMU, XIMU3)


def _ximu_score(data: bytes) -> tuple:
    dec = XimuDecoder()
    dec.feed(data)
    return dec.stats.packets, dec.stats.bytes_accepted


def _ximu3_score(data: bytes) -> tuple:
    dec = Ximu3Decoder()
    dec.feed(data)
    return dec.stats.messages, dec.stats.bytes_accepted


def detect_device(data: bytes, min_messages: int = 3) -> Optional[str]:
    """'ximu', 'ximu3', or None when neither decodes `min_messages` messages."""
    ximu_n, ximu_bytes = _ximu_score(data)
    ximu3_n, ximu3_bytes = _ximu3_score(data)
    best = max((ximu_bytes, ximu_n, XIMU), (ximu3_bytes, ximu3_n, XIMU3))
    return best[2] if best[1] >= min_messages else None
