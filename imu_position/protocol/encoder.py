"""x-IMU encoding: records -> frames (for .BIN writing and tests) and host->device requests.

All functions return the encoded frame bytes, ready to write to a serial port or a file.
"""
from __future__ import annotations

import datetime as _dt
from typing import Iterable, Sequence

from imu_position.protocol.framing import encode_frame, with_checksum
from imu_position.protocol.packets import (
    H_COMMAND, H_DIGITAL_IO, H_PWM, H_READ_DATETIME, H_READ_REGISTER, H_WRITE_REGISTER,
    DateTimePacket, Packet)


def encode_packet(record: Packet) -> bytes:
    """Any packet record -> its encoded frame (the record's `number` is not transmitted)."""
    return encode_frame(record.to_bytes())


def encode_packets(records: Iterable[Packet]) -> bytes:
    """Concatenated frames, e.g. the content of a .BIN file."""
    return b''.join(encode_frame(r.to_bytes()) for r in records)


def _u16(value: int, what: str) -> bytes:
    value = int(value)
    if not 0 <= value <= 0xFFFF:
        raise ValueError(f'{what} must be 0..65535, got {value}')
    return value.to_bytes(2, 'big')


def read_register(address: int) -> bytes:
    """Host->device: ask for one register; the device answers with a register packet."""
    return encode_frame(with_checksum(bytes((H_READ_REGISTER,)) + _u16(address, 'address')))


def write_register(address: int, value: int) -> bytes:
    """Host->device: write a register (u16 value; reinterpret fixed-point values yourself)."""
    return encode_frame(with_checksum(bytes((H_WRITE_REGISTER,)) + _u16(address, 'address')
                                      + _u16(value, 'value')))


def command(code: int) -> bytes:
    """Host->device: execute a command (A7); the device echoes it when done."""
    return encode_frame(with_checksum(bytes((H_COMMAND,)) + _u16(code, 'command code')))


def read_datetime() -> bytes:
    """Host->device: ask for the RTC (3-byte frame; the device answers with date/time)."""
    return encode_frame(with_checksum(bytes((H_READ_DATETIME,))))


def write_datetime(when: _dt.datetime) -> bytes:
    """Host->device: set the RTC (years 2000-2099, one-second resolution)."""
    if not 2000 <= when.year <= 2099:
        raise ValueError(f'x-IMU clock years are 2000-2099, got {when.year}')
    return encode_frame(DateTimePacket.from_datetime(when).to_bytes())


def digital_output(state: int) -> bytes:
    """Host->device: set AX0..AX7 output levels (bit n = AXn; inputs are unaffected)."""
    if not 0 <= state <= 0xFF:
        raise ValueError(f'digital output state must be 0..255, got {state}')
    return encode_frame(with_checksum(bytes((H_DIGITAL_IO, 0x00, state))))


def pwm_output(duty: Sequence[int]) -> bytes:
    """Host->device: PWM duty cycles (0..65535) for AX0, AX2, AX4, AX6."""
    if len(duty) != 4:
        raise ValueError('PWM output needs four duty cycles (AX0, AX2, AX4, AX6)')
    return encode_frame(with_checksum(bytes((H_PWM,)) + b''.join(_u16(d, 'duty cycle')
                                                                  for d in duty)))
