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
MALFORMED = 'malformed'          # anything else a parser trips on (the decoder never raises)
_LF_RUN = re.compile(b'\n+')

# Timestamps are unsigned 64-bit microseconds on the wire (B5); from 2^63 on (292 000 years)
# one is corrupt, and would not fit the int64 arrays every reader keeps them in.
MAX_TIMESTAMP_US = (1 << 63) - 1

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
    """Undo the binary byte stuffing; raises ValueError on a bad escape sequence.

    ESC is never the second byte of a pair, so every ESC starts one: the pairs can be
    replaced with bytes.replace, and the message is valid exactly when every ESC is
    followed by ESC_END or ESC_ESC."""
    if ESC not in data:
        return data
    end_pairs = data.count(b'\xdb\xdc')
    esc_pairs = data.count(b'\xdb\xdd')
    if data.count(b'\xdb') != end_pairs + esc_pairs:
        raise ValueError('bad escape')
    return data.replace(b'\xdb\xdc', b'\n').replace(b'\xdb\xdd', b'\xdb')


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
    bytes_accepted: int = 0                              # in accepted messages, LF included
    bytes_pending: int = 0                               # of the current, unfinished message

    @property
    def messages(self) -> int:
        return sum(self.accepted.values())

    @property
    def bytes_rejected(self) -> int:
        return self.bytes_in - self.bytes_accepted - self.bytes_pending

    def as_dict(self):
        return {'accepted': dict(self.accepted), 'rejected': dict(self.rejected),
                'bytes_in': self.bytes_in, 'bytes_accepted': self.bytes_accepted}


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
                if self._message(message, out):
                    self.stats.bytes_accepted += len(message) + 1
            self._buffer.clear()
            self._overflow = False
            start = end + 1
            run = _LF_RUN.match(data, start)    # empty messages, counted at once (a file of
            if run:                             # line breaks: one Python step per byte)
                self.stats.rejected[EMPTY] += run.end() - start
                start = run.end()
        if start < len(data):
            if len(self._buffer) + len(data) - start > MAX_MESSAGE_LENGTH:
                self._overflow = True
                self._buffer.clear()
            else:
                self._buffer += data[start:]
        self.stats.bytes_pending = len(self._buffer)
        return out

    def finish(self) -> List[Any]:
        """End of the stream (or of a datagram): an unfinished message is dropped, counted."""
        if self._buffer or self._overflow:
            self.stats.rejected[UNTERMINATED] += 1
        self._buffer.clear()
        self._overflow = False
        self.stats.bytes_pending = 0
        return []

    def reset_stream(self) -> None:
        """Forget an unfinished message without counting it (the caller counts the cut)."""
        self._buffer.clear()
        self._overflow = False
        self.stats.bytes_pending = 0

    def _message(self, message: bytes, out: List[Any]) -> bool:
        try:
            record = self._parse(message)
        except _Reject as rej:
            self.stats.rejected[rej.reason] += 1
            return False
        except (ValueError, IndexError, OverflowError, RecursionError, struct.error):
            # a message no check above foresaw: dropped and counted, as every bad one, so
            # that a reader (a live driver worker) never stops on one
            self.stats.rejected[MALFORMED] += 1
            return False
        self.stats.accepted['command' if isinstance(record, Ximu3Command) else record.kind] += 1
        out.append(record)
        return True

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
        if body[0] < 0x80:              # an escaped first byte (DB DC: 0x0A) is no ID
            raise _Reject(UNKNOWN_ID)
        letter = chr(body[0] - 0x80)
        entry = CATALOGUE.get(letter)
        if entry is None:
            raise _Reject(UNKNOWN_ID)
        kind, count = entry
        if count is None:
            if len(body) < 9:
                raise _Reject(WRONG_LENGTH)
            timestamp = _binary_timestamp(body)
            text = body[9:].decode('ascii', errors='replace')
            return _make(kind, timestamp, (), text, True)
        if len(body) != 9 + 4 * count:          # spec B6 length minus the LF
            raise _Reject(WRONG_LENGTH)
        timestamp = _binary_timestamp(body)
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
        except (UnicodeDecodeError, ValueError, RecursionError):   # [[[[...: too deep
            raise _Reject(BAD_JSON) from None
        if not isinstance(obj, dict) or len(obj) != 1:
            raise _Reject(BAD_JSON)
        (key, value), = obj.items()
        return Ximu3Command(normalise_key(key), key, value)


def _parse_timestamp(text: str) -> int:
    if not text.isdigit() or len(text) > 19 or int(text) > MAX_TIMESTAMP_US:
        raise _Reject(BAD_FIELDS)
    return int(text)


def _binary_timestamp(body: bytes) -> int:
    timestamp = struct.unpack_from('<Q', body, 1)[0]
    if timestamp > MAX_TIMESTAMP_US:
        raise _Reject(BAD_FIELDS)
    return timestamp


def command_message(key: str, value: Any = None) -> bytes:
    """Host->device JSON command, e.g. command_message('ping') -> b'{"ping":null}\\n'."""
    return (json.dumps({key: value}, separators=(',', ':')) + '\n').encode('utf-8')


# ------------------------------------------------------------------ AHRS outputs, settings
AXES_CONVENTIONS = ('NWU', 'ENU', 'NED')        # ahrs_axes_convention 0, 1, 2 (spec B6)
AHRS_KINDS = ('quaternion', 'rotation_matrix', 'euler_angles', 'linear_acceleration',
              'earth_acceleration')


def _matrix_to_quaternion(m):
    """(w, x, y, z) of a rotation matrix given row-major (XX, XY, XZ, YX, ..., ZZ)."""
    xx, xy, xz, yx, yy, yz, zx, zy, zz = m
    trace = xx + yy + zz
    if trace > 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        return (0.25 * s, (zy - yz) / s, (xz - zx) / s, (yx - xy) / s)
    if xx > yy and xx > zz:
        s = 2.0 * math.sqrt(max(1e-300, 1.0 + xx - yy - zz))
        return ((zy - yz) / s, 0.25 * s, (xy + yx) / s, (xz + zx) / s)
    if yy > zz:
        s = 2.0 * math.sqrt(max(1e-300, 1.0 + yy - xx - zz))
        return ((xz - zx) / s, (xy + yx) / s, 0.25 * s, (yz + zy) / s)
    s = 2.0 * math.sqrt(max(1e-300, 1.0 + zz - xx - yy))
    return ((yx - xy) / s, (xz + zx) / s, (yz + zy) / s, 0.25 * s)


def _euler_to_quaternion(roll_deg, pitch_deg, yaw_deg):
    """Z-Y-X (yaw, then pitch, then roll) Euler angles in degrees -> (w, x, y, z)."""
    hr, hp, hy = (math.radians(a) * 0.5 for a in (roll_deg, pitch_deg, yaw_deg))
    cr, sr, cp, sp, cy, sy = (math.cos(hr), math.sin(hr), math.cos(hp), math.sin(hp),
                              math.cos(hy), math.sin(hy))
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def device_quaternion(message: Ximu3Message):
    """The on-board AHRS orientation a message carries, (w, x, y, z) normalised, sensor
    relative to the device's Earth axes; None for other kinds or a degenerate value.
    Q, R, A, L and E are alternative AHRS outputs (setting ahrs_message_type, spec B6); R
    maps sensor vectors into Earth axes row by row, A is roll, pitch, yaw (Z-Y-X)."""
    kind, v = message.kind, message.values
    if not all(math.isfinite(c) for c in v):     # a binary float may be inf: cos(inf) raises
        return None
    if kind in ('quaternion', 'linear_acceleration', 'earth_acceleration'):
        q = v[0:4]
    elif kind == 'rotation_matrix':
        q = _matrix_to_quaternion(v)
    elif kind == 'euler_angles':
        q = _euler_to_quaternion(*v)
    else:
        return None
    n = math.sqrt(sum(c * c for c in q))
    if not (math.isfinite(n) and n > 1e-6):
        return None
    return tuple(c / n for c in q)


def to_enu(q, axes_convention: str = 'NWU'):
    """A sensor -> device-Earth quaternion as sensor -> ENU (REP 103)."""
    return _quat_multiply(_TO_ENU[axes_convention], q)


def axes_convention_of(value) -> Optional[str]:
    """The ahrs_axes_convention setting's value (0/1/2, or its name) as 'NWU'/'ENU'/'NED'."""
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float)) and float(value).is_integer() and 0 <= value <= 2:
        return AXES_CONVENTIONS[int(value)]
    if isinstance(value, str):
        text = normalise_key(value)
        if text.isdigit():
            return axes_convention_of(int(text))
        for name in AXES_CONVENTIONS:
            if text.startswith(name.lower()):
                return name
        words = {'northwestup': 'NWU', 'eastnorthup': 'ENU', 'northeastdown': 'NED'}
        return words.get(text)
    return None


AXES_SETTING_KEY = 'ahrsaxesconvention'          # normalise_key('ahrs_axes_convention')
