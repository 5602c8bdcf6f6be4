"""x-IMU3 byte stream (spec Part B): ASCII and binary data messages, JSON commands.

Messages end with LF (0x0A). The first byte classifies them: '{' a JSON command, an
upper-case letter an ASCII data message, a byte >= 0x80 a binary data message (0x80 + the
letter) whose bytes before the LF are SLIP-style stuffed (0x0A -> DB DC, 0xDB -> DB DD).
Everything that fails to parse is dropped and counted by reason; the decoder never raises
and resynchronises at the next LF.

Units: inertial records carry SI (rad/s, m/s^2) and the device units (deg/s, g). The
magnetometer is in arbitrary units (a.u.) whose scale depends on the firmware, so it is
kept as is (spec B6): converting it to tesla needs an explicit, user-supplied scale.
Timestamps are the device's microseconds since power-on.
"""
from __future__ import annotations

import json
import math
import re
import struct
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, List, Optional, Tuple

from imu_position.units import DEG_TO_RAD, STANDARD_GRAVITY

LF = 0x0A
ESC = 0xDB
ESC_END = 0xDC
ESC_ESC = 0xDD
MAX_MESSAGE_LENGTH = 4096        # bytes kept per message; longer ones are only counted

# letter -> (kind, number of float arguments, or None for a text message)  (spec B6)
CATALOGUE = {
    'I': ('inertial', 6), 'M': ('magnetometer', 3), 'Q': ('quaternion', 4),
    'R': ('rotation_matrix', 9), 'A': ('euler_angles', 3), 'L': ('linear_acceleration', 7),
    'E': ('earth_acceleration', 7), 'U': ('ahrs_status', 4), 'H': ('high_g_accelerometer', 3),
    'T': ('temperature', 1), 'B': ('battery', 3), 'W': ('rssi', 2),
    'S': ('serial_accessory', None), 'N': ('notification', None), 'F': ('error', None),
}
KIND_OF_LETTER = {letter: kind for letter, (kind, _) in CATALOGUE.items()}

# Rejection reasons
BAD_ESCAPE = 'bad_escape'
WRONG_LENGTH = 'wrong_length'
UNKNOWN_ID = 'unknown_id'
BAD_FIELDS = 'bad_fields'
BAD_JSON = 'bad_json'
TOO_LONG = 'too_long'
EMPTY = 'empty'
UNTERMINATED = 'unterminated'

_H = math.sqrt(0.5)
# sensor->world quaternion of the device's Earth axes -> ENU (ahrs_axes_convention 0/1/2)
_TO_ENU = {'NWU': (_H, 0.0, 0.0, _H), 'ENU': (1.0, 0.0, 0.0, 0.0),
           'NED': (0.0, _H, _H, 0.0)}


def _quat_multiply(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


@dataclass(frozen=True)
class Ximu3Message:
    """A data message. `values` are the arguments in catalogue order (device units)."""

    kind: str
    timestamp_us: int
    values: Tuple[float, ...] = ()
    text: Optional[str] = None          # serial accessory / notification / error messages
    binary: bool = False

    @property
    def timestamp(self) -> float:
        """Seconds since the device was switched on."""
        return self.timestamp_us * 1e-6


@dataclass(frozen=True)
class Ximu3Inertial(Ximu3Message):
    @property
    def gyro_dps(self):
        return self.values[0:3]

    @property
    def accel_g(self):
        return self.values[3:6]

    @property
    def gyro(self):
        """rad/s"""
        return tuple(v * DEG_TO_RAD for v in self.values[0:3])

    @property
    def accel(self):
        """m/s^2"""
        return tuple(v * STANDARD_GRAVITY for v in self.values[3:6])


@dataclass(frozen=True)
class Ximu3Magnetometer(Ximu3Message):
    @property
    def mag_au(self):
        """Arbitrary units; scale to tesla only with a calibrated, explicit factor."""
        return self.values


@dataclass(frozen=True)
class Ximu3Quaternion(Ximu3Message):
    @property
    def quaternion(self):
        """(w, x, y, z), sensor relative to the device's Earth axes, normalised."""
        n = math.sqrt(sum(v * v for v in self.values)) or math.nan
        return tuple(v / n for v in self.values)

    def ros_orientation(self, axes_convention: str = 'NWU'):
        """(w, x, y, z) sensor -> ENU. `axes_convention` is the device's
        `ahrs_axes_convention` setting ('NWU' default, 'ENU', 'NED'; spec B6, C.12)."""
        return _quat_multiply(_TO_ENU[axes_convention], self.quaternion)


@dataclass(frozen=True)
class Ximu3Temperature(Ximu3Message):
    @property
    def temperature(self) -> float:
        """degC"""
        return self.values[0]


@dataclass(frozen=True)
class Ximu3Command:
    """A JSON command message: one key and its value. `key` is normalised (lower case,
    alphanumeric only), as the device matches keys; `raw_key` is as received."""

    key: str
    raw_key: str
    value: Any

    @property
    def is_error(self) -> bool:
        return isinstance(self.value, dict) and 'error' in self.value


_CLASSES = {'inertial': Ximu3Inertial, 'magnetometer': Ximu3Magnetometer,
            'quaternion': Ximu3Quaternion, 'temperature': Ximu3Temperature}


def normalise_key(key: str) -> str:
    return re.sub(r'[^0-9a-z]', '', key.lower())


def _make(kind, timestamp, values, text, binary):
    return _CLASSES.get(kind, Ximu3Message)(kind, timestamp, tuple(values), text, binary)


class _Reject(Exception):
    def __init__(self, reason):
        self.reason = reason


def unstuff(data: bytes) -> bytes:
    """Undo the binary byte stuffing; raises ValueError on a bad escape sequence."""
    if ESC not in data:
        return data
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        b = data[i]
        if b == ESC:
            if i + 1 >= n or data[i + 1] not in (ESC_END, ESC_ESC):
                raise ValueError('bad escape')
            out.append(LF if data[i + 1] == ESC_END else ESC)
            i += 2
        else:
            out.append(b)
            i += 1
    return bytes(out)


def stuff(data: bytes) -> bytes:
    return data.replace(bytes((ESC,)), bytes((ESC, ESC_ESC))).replace(bytes((LF,)),
                                                                      bytes((ESC, ESC_END)))


def encode_binary(letter: str, timestamp_us: int, values=(), text: bytes = b'') -> bytes:
    """A binary data message on the wire (stuffed, LF-terminated); for tests/simulators."""
    body = bytes((0x80 + ord(letter),)) + struct.pack('<Q', int(timestamp_us))
    body += struct.pack(f'<{len(values)}f', *values) if values else b''
    return stuff(body + text) + b'\n'


def encode_ascii(letter: str, timestamp_us: int, values=(), text: str = '') -> bytes:
    parts = [letter, str(int(timestamp_us))]
    parts += [f'{v:.4f}' for v in values] if CATALOGUE[letter][1] is not None else [text]
    return (','.join(parts) + '\n').encode('ascii', errors='replace')


@dataclass
class Ximu3Stats:
    accepted: Counter = field(default_factory=Counter)   # kind -> messages ('command' too)
    rejected: Counter = field(default_factory=Counter)   # reason -> messages
    bytes_in: int = 0

    def as_dict(self):
        return {'accepted': dict(self.accepted), 'rejected': dict(self.rejected),
                'bytes_in': self.bytes_in}


class Ximu3Decoder:
    """Streaming x-IMU3 decoder: `feed(bytes) -> [Ximu3Message | Ximu3Command]`, `finish()`."""

    def __init__(self):
        self.stats = Ximu3Stats()
        self._buffer = bytearray()
        self._overflow = False          # current message exceeded MAX_MESSAGE_LENGTH

    def feed(self, data: bytes) -> List[Any]:
        out: List[Any] = []
        if not data:
            return out
        self.stats.bytes_in += len(data)
        start = 0
        while True:
            end = data.find(b'\n', start)
            if end < 0:
                break
            if self._overflow or len(self._buffer) + end - start > MAX_MESSAGE_LENGTH:
                self.stats.rejected[TOO_LONG] += 1
            else:
                message = bytes(self._buffer) + data[start:end] if self._buffer else data[start:end]
                self._message(message, out)
            self._buffer.clear()
            self._overflow = False
            start = end + 1
        if start < len(data):
            if len(self._buffer) + len(data) - start > MAX_MESSAGE_LENGTH:
                self._overflow = True
                self._buffer.clear()
            else:
                self._buffer += data[start:]
        return out

    def finish(self) -> List[Any]:
        if self._buffer or self._overflow:
            self.stats.rejected[UNTERMINATED] += 1
        self._buffer.clear()
        self._overflow = False
        return []

    def _message(self, message: bytes, out: List[Any]) -> None:
        try:
            record = self._parse(message)
        except _Reject as rej:
            self.stats.rejected[rej.reason] += 1
            return
        self.stats.accepted['command' if isinstance(record, Ximu3Command) else record.kind] += 1
        out.append(record)

    def _parse(self, message: bytes):
        if not message or message == b'\r':
            raise _Reject(EMPTY)
        first = message[0]
        if first >= 0x80:
            return self._parse_binary(message)
        if message.endswith(b'\r'):
            message = message[:-1]          # older firmware sent CR LF
        if first == 0x7B:
            return self._parse_command(message)
        if 0x41 <= first <= 0x5A:
            return self._parse_ascii(message)
        raise _Reject(UNKNOWN_ID)

    @staticmethod
    def _parse_binary(message: bytes):
        try:
            body = unstuff(message)
        except ValueError:
            raise _Reject(BAD_ESCAPE) from None
        letter = chr(body[0] - 0x80)
        entry = CATALOGUE.get(letter)
        if entry is None:
            raise _Reject(UNKNOWN_ID)
        kind, count = entry
        if count is None:
            if len(body) < 9:
                raise _Reject(WRONG_LENGTH)
            timestamp = struct.unpack_from('<Q', body, 1)[0]
            text = body[9:].decode('ascii', errors='replace')
            return _make(kind, timestamp, (), text, True)
        if len(body) != 9 + 4 * count:          # spec B6 length minus the LF
            raise _Reject(WRONG_LENGTH)
        timestamp = struct.unpack_from('<Q', body, 1)[0]
        values = struct.unpack_from(f'<{count}f', body, 9)
        return _make(kind, timestamp, values, None, True)

    @staticmethod
    def _parse_ascii(message: bytes):
        try:
            text = message.decode('ascii')
        except UnicodeDecodeError:
            raise _Reject(BAD_FIELDS) from None
        letter = text[0]
        entry = CATALOGUE.get(letter)
        if entry is None or (len(text) > 1 and text[1] != ','):
            raise _Reject(UNKNOWN_ID)
        kind, count = entry
        if count is None:
            parts = text.split(',', 2)
            if len(parts) != 3:
                raise _Reject(BAD_FIELDS)
            timestamp = _parse_timestamp(parts[1])
            return _make(kind, timestamp, (), parts[2], False)
        parts = text.split(',')
        if len(parts) != 2 + count:
            raise _Reject(BAD_FIELDS)
        timestamp = _parse_timestamp(parts[1])
        try:
            values = tuple(float(p) for p in parts[2:])
        except ValueError:
            raise _Reject(BAD_FIELDS) from None
        if not all(math.isfinite(v) for v in values):
            raise _Reject(BAD_FIELDS)
        return _make(kind, timestamp, values, None, False)

    @staticmethod
    def _parse_command(message: bytes):
        try:
            obj = json.loads(message.decode('utf-8'))
        except (UnicodeDecodeError, ValueError):
            raise _Reject(BAD_JSON) from None
        if not isinstance(obj, dict) or len(obj) != 1:
            raise _Reject(BAD_JSON)
        (key, value), = obj.items()
        return Ximu3Command(normalise_key(key), key, value)


def _parse_timestamp(text: str) -> int:
    if not text.isdigit():
        raise _Reject(BAD_FIELDS)
    return int(text)


def command_message(key: str, value: Any = None) -> bytes:
    """Host->device JSON command, e.g. command_message('ping') -> b'{"ping":null}\\n'."""
    return (json.dumps({key: value}, separators=(',', ':')) + '\n').encode('utf-8')
