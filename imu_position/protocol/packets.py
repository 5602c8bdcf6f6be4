"""Typed x-IMU packet records (spec A6) and their conversion to/from decoded packet bytes.

Every record is a frozen dataclass with `number` (x-io's running packet number, A12: the
count of packets accepted before it in the stream) and the raw integers it was sent as,
plus SI values. `kind` (class attribute) names the packet type; it is the key of
`XimuDecoder.stats.accepted`.

Units: angular rate rad/s, acceleration m/s^2 (1 g = 9.80665 m/s^2, spec C.4), magnetic
flux density T, voltage V, temperature degC. The device's own units (deg/s, g, gauss) are
available as `*_device` properties where a CSV export needs them.
"""
from __future__ import annotations

import datetime as _dt
import math
import struct
from dataclasses import dataclass, field
from typing import ClassVar, Optional, Sequence, Tuple, Union

from imu_position.protocol.framing import with_checksum
from imu_position.protocol.registers import (
    COMMAND_MESSAGES, ERROR_MESSAGES, MAX_COMMAND_CODE, MAX_ERROR_CODE, REGISTER_END_OF_LIST,
    REGISTER_NAMES, register_fixed_point)
from imu_position.units import DEG_TO_RAD, GAUSS_TO_TESLA, STANDARD_GRAVITY

# Header bytes (A6)
H_ERROR, H_COMMAND, H_READ_REGISTER, H_WRITE_REGISTER = 0x00, 0x01, 0x02, 0x03
H_READ_DATETIME, H_DATETIME = 0x04, 0x05
H_RAW_BATT_THERM, H_CAL_BATT_THERM = 0x06, 0x07
H_RAW_INERTIAL_MAG, H_CAL_INERTIAL_MAG = 0x08, 0x09
H_QUATERNION, H_DIGITAL_IO = 0x0A, 0x0B
H_RAW_ANALOGUE, H_CAL_ANALOGUE, H_PWM = 0x0C, 0x0D, 0x0E
H_RAW_ADXL345, H_CAL_ADXL345 = 0x0F, 0x10

# Fixed-point fraction bits of calibrated quantities (A9)
Q_GYRO, Q_ACCEL, Q_MAG = 4, 11, 11
Q_BATTERY, Q_TEMPERATURE, Q_QUATERNION = 12, 8, 15
Q_ANALOGUE, Q_ADXL345 = 12, 10

RAW_MAG_SATURATED = -4096                 # raw magnetometer ADC value meaning saturation
CAL_SATURATED = (32767, -32768)           # calibrated counts clipped at the 16-bit range

GYRO_SCALE = DEG_TO_RAD / (1 << Q_GYRO)                 # counts -> rad/s
ACCEL_SCALE = STANDARD_GRAVITY / (1 << Q_ACCEL)         # counts -> m/s^2
MAG_SCALE = GAUSS_TO_TESLA / (1 << Q_MAG)               # counts -> T

_S16 = struct.Struct('>h')
Vec3 = Tuple[float, float, float]


def _s16_tuple(payload: bytes, count: int) -> tuple:
    return struct.unpack(f'>{count}h', payload[:2 * count])


def _pack_s16(values: Sequence[int]) -> bytes:
    return struct.pack(f'>{len(values)}h', *values)


def _pack_u16(values: Sequence[int]) -> bytes:
    return struct.pack(f'>{len(values)}H', *values)


def _clip_s16(value: float) -> int:
    # Round half away from zero, then clip: what a fixed-point device would send.
    r = math.floor(abs(value) + 0.5)
    r = int(r if value >= 0 else -r)
    return max(-32768, min(32767, r))


# --------------------------------------------------------------------------- raw scaling
@dataclass
class RawScaling:
    """How raw (uncalibrated) ADC values become SI: calibrated = (raw - bias) / sensitivity.

    Sensitivities in lsb per deg/s, lsb per g, lsb per gauss; biases in lsb; magnetometer
    hard-iron bias in gauss (subtracted after scaling), per axis X, Y, Z (spec A8). The
    defaults are nominal values only; real ones come from the stream's register packets
    (registers 9-11, 18-20, 33-38, 46-54, applied automatically by XimuDecoder) or from the
    user. The gyroscope temperature term and the on-board drift estimate are not applied.
    """

    gyro_sensitivity: Vec3 = (16.4, 16.4, 16.4)       # lsb/(deg/s), nominal for +-2000 deg/s
    gyro_bias: Vec3 = (0.0, 0.0, 0.0)                 # lsb
    accel_sensitivity: Vec3 = (512.0, 512.0, 512.0)   # lsb/g, nominal for +-8 g, 13-bit
    accel_bias: Vec3 = (0.0, 0.0, 0.0)                # lsb
    mag_sensitivity: Vec3 = (512.0, 512.0, 512.0)     # lsb/G, nominal for +-4 G, 12-bit
    mag_bias: Vec3 = (0.0, 0.0, 0.0)                  # lsb
    mag_hard_iron: Vec3 = (0.0, 0.0, 0.0)             # G
    from_registers: set = field(default_factory=set)  # register addresses applied so far

    # (first register address, attribute) for the per-axis register triples
    REGISTER_TRIPLES: ClassVar[tuple] = (
        (9, 'gyro_sensitivity'), (18, 'gyro_bias'),
        (33, 'accel_sensitivity'), (36, 'accel_bias'),
        (46, 'mag_sensitivity'), (49, 'mag_bias'), (52, 'mag_hard_iron'))

    def update_from_register(self, address: int, value: int) -> bool:
        """Apply one register packet; True if it changed the scaling."""
        for first, attr in self.REGISTER_TRIPLES:
            if first <= address < first + 3:
                fixed = register_fixed_point(address, value)
                if attr.endswith('sensitivity') and fixed <= 0:
                    return False            # a zero/negative sensitivity would divide by 0
                triple = list(getattr(self, attr))
                triple[address - first] = fixed
                setattr(self, attr, tuple(triple))
                self.from_registers.add(address)
                return True
        return False

    def to_si(self, raw: Sequence[int]) -> Tuple[Vec3, Vec3, Vec3]:
        g = tuple((raw[i] - self.gyro_bias[i]) / self.gyro_sensitivity[i] * DEG_TO_RAD
                  for i in range(3))
        a = tuple((raw[3 + i] - self.accel_bias[i]) / self.accel_sensitivity[i]
                  * STANDARD_GRAVITY for i in range(3))
        m = tuple(((raw[6 + i] - self.mag_bias[i]) / self.mag_sensitivity[i]
                   - self.mag_hard_iron[i]) * GAUSS_TO_TESLA for i in range(3))
        return g, a, m


# --------------------------------------------------------------------------- records
@dataclass(frozen=True)
class Packet:
    """Base of all records. `number`: x-io's running packet number (A12)."""

    number: int
    kind: ClassVar[str] = ''
    header: ClassVar[int] = -1

    def payload(self) -> bytes:       # pragma: no cover - every subclass overrides
        raise NotImplementedError

    def to_bytes(self) -> bytes:
        """The decoded packet: header, payload, checksum."""
        return with_checksum(bytes((self.header,)) + self.payload())


@dataclass(frozen=True)
class ErrorPacket(Packet):
    code: int = 0
    kind: ClassVar[str] = 'error'
    header: ClassVar[int] = H_ERROR

    @property
    def message(self) -> str:
        """Firmware >= 6 meaning; older firmware numbered errors differently (A7)."""
        return ERROR_MESSAGES[self.code] if 0 <= self.code <= MAX_ERROR_CODE else 'Unknown error'

    def payload(self):
        return _pack_u16((self.code,))


@dataclass(frozen=True)
class CommandPacket(Packet):
    code: int = 0
    kind: ClassVar[str] = 'command'
    header: ClassVar[int] = H_COMMAND

    @property
    def message(self) -> str:
        """Firmware >= 6 meaning; older firmware numbered commands differently (A7)."""
        return (COMMAND_MESSAGES[self.code] if 0 <= self.code <= MAX_COMMAND_CODE
                else 'Unknown command')

    def payload(self):
        return _pack_u16((self.code,))


@dataclass(frozen=True)
class RegisterPacket(Packet):
    address: int = 0
    value: int = 0          # unsigned 16-bit as sent
    kind: ClassVar[str] = 'register'
    header: ClassVar[int] = H_WRITE_REGISTER

    @property
    def name(self) -> str:
        return REGISTER_NAMES.get(self.address, f'Register{self.address}')

    @property
    def fixed_point_value(self) -> Optional[float]:
        return register_fixed_point(self.address, self.value)

    def payload(self):
        return _pack_u16((self.address, self.value))


def _bcd_to_int(b: int) -> int:
    return 10 * (b >> 4) + (b & 0x0F)          # as x-io's reader does, without digit checks


def _int_to_bcd(v: int) -> int:
    if not 0 <= v <= 99:
        raise ValueError(f'BCD field out of range: {v}')
    return ((v // 10) << 4) | (v % 10)


@dataclass(frozen=True)
class DateTimePacket(Packet):
    """Real-time clock value. Fields are the converted BCD values; `bcd` keeps the bytes sent."""

    year: int = 2000
    month: int = 1
    day: int = 1
    hours: int = 0
    minutes: int = 0
    seconds: int = 0
    bcd: Optional[Tuple[int, int, int, int, int, int]] = None
    kind: ClassVar[str] = 'date_time'
    header: ClassVar[int] = H_DATETIME

    @classmethod
    def from_datetime(cls, when: _dt.datetime, number: int = 0) -> 'DateTimePacket':
        return cls(number, when.year, when.month, when.day, when.hour, when.minute, when.second)

    @property
    def datetime(self) -> Optional[_dt.datetime]:
        try:
            return _dt.datetime(self.year, self.month, self.day, self.hours, self.minutes,
                                self.seconds)
        except ValueError:          # e.g. 31 February passes x-io's field checks
            return None

    def payload(self):
        if self.bcd is not None:
            return bytes(self.bcd)
        return bytes(_int_to_bcd(v) for v in (self.year - 2000, self.month, self.day,
                                               self.hours, self.minutes, self.seconds))


@dataclass(frozen=True)
class RawBatteryThermPacket(Packet):
    """ADC values: battery 0-4095 <-> 0-6.6 V; thermometer in lsb (needs registers 6-7)."""

    battery_raw: int = 0
    thermometer_raw: int = 0
    kind: ClassVar[str] = 'raw_battery_therm'
    header: ClassVar[int] = H_RAW_BATT_THERM

    @property
    def battery_voltage_nominal(self) -> float:
        """V, from the nominal ADC range only (the device's calibration is registers 4-5)."""
        return self.battery_raw * 6.6 / 4095

    def payload(self):
        return _pack_s16((self.battery_raw, self.thermometer_raw))


@dataclass(frozen=True)
class CalBatteryThermPacket(Packet):
    battery_raw: int = 0           # Q12 V
    thermometer_raw: int = 0       # Q8 degC
    kind: ClassVar[str] = 'cal_battery_therm'
    header: ClassVar[int] = H_CAL_BATT_THERM

    @property
    def voltage(self) -> float:
        return self.battery_raw / (1 << Q_BATTERY)

    @property
    def temperature(self) -> float:
        return self.thermometer_raw / (1 << Q_TEMPERATURE)

    @classmethod
    def from_values(cls, voltage: float, temperature: float, number: int = 0):
        return cls(number, _clip_s16(voltage * (1 << Q_BATTERY)),
                   _clip_s16(temperature * (1 << Q_TEMPERATURE)))

    def payload(self):
        return _pack_s16((self.battery_raw, self.thermometer_raw))


@dataclass(frozen=True)
class InertialMagPacket(Packet):
    """Gyroscope, accelerometer, magnetometer sample (header 0x08 raw or 0x09 calibrated).

    `raw`: the nine s16 values as sent (gyro XYZ, accel XYZ, mag XYZ). `gyro` rad/s,
    `accel` m/s^2, `mag` T, all in the sensor frame. For raw packets these come from the
    RawScaling in effect when the packet was decoded. `mag_saturated` per axis: raw -4096
    (raw packets) or a count clipped at +32767/-32768 (calibrated packets).
    """

    calibrated: bool = True
    raw: Tuple[int, ...] = (0,) * 9
    gyro: Vec3 = (0.0, 0.0, 0.0)
    accel: Vec3 = (0.0, 0.0, 0.0)
    mag: Vec3 = (0.0, 0.0, 0.0)
    mag_saturated: Tuple[bool, bool, bool] = (False, False, False)

    @property
    def header(self) -> int:            # type: ignore[override]
        return H_CAL_INERTIAL_MAG if self.calibrated else H_RAW_INERTIAL_MAG

    @property
    def kind(self) -> str:              # type: ignore[override]
        return 'cal_inertial_mag' if self.calibrated else 'raw_inertial_mag'

    @property
    def any_mag_saturated(self) -> bool:
        return any(self.mag_saturated)

    @classmethod
    def from_raw(cls, number: int, raw: Sequence[int], calibrated: bool = True,
                 scaling: Optional[RawScaling] = None) -> 'InertialMagPacket':
        raw = tuple(raw) if type(raw) is tuple and type(raw[0]) is int else tuple(
            int(v) for v in raw)
        if calibrated:
            g = (raw[0] * GYRO_SCALE, raw[1] * GYRO_SCALE, raw[2] * GYRO_SCALE)
            a = (raw[3] * ACCEL_SCALE, raw[4] * ACCEL_SCALE, raw[5] * ACCEL_SCALE)
            m = (raw[6] * MAG_SCALE, raw[7] * MAG_SCALE, raw[8] * MAG_SCALE)
            sat = (raw[6] in CAL_SATURATED, raw[7] in CAL_SATURATED, raw[8] in CAL_SATURATED)
        else:
            g, a, m = (scaling or RawScaling()).to_si(raw)
            sat = (raw[6] == RAW_MAG_SATURATED, raw[7] == RAW_MAG_SATURATED,
                   raw[8] == RAW_MAG_SATURATED)
        return cls(number, calibrated, raw, g, a, m, sat)

    @classmethod
    def from_si(cls, gyro: Sequence[float], accel: Sequence[float], mag: Sequence[float],
                number: int = 0) -> 'InertialMagPacket':
        """Quantise SI values into a calibrated (0x09) packet, as the device would send them."""
        raw = ([_clip_s16(v / GYRO_SCALE) for v in gyro]
               + [_clip_s16(v / ACCEL_SCALE) for v in accel]
               + [_clip_s16(v / MAG_SCALE) for v in mag])
        return cls.from_raw(number, raw, calibrated=True)

    @property
    def gyro_device(self) -> Vec3:
        """deg/s (calibrated packets only)."""
        return tuple(v / (1 << Q_GYRO) for v in self.raw[0:3])

    @property
    def accel_device(self) -> Vec3:
        """g (calibrated packets only)."""
        return tuple(v / (1 << Q_ACCEL) for v in self.raw[3:6])

    @property
    def mag_device(self) -> Vec3:
        """gauss (calibrated packets only)."""
        return tuple(v / (1 << Q_MAG) for v in self.raw[6:9])

    def payload(self):
        return _pack_s16(self.raw)


def _quat_multiply(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


_H = math.sqrt(0.5)
_NWU_TO_WORLD = {'NWU': (1.0, 0.0, 0.0, 0.0),
                 'ENU': (_H, 0.0, 0.0, _H),        # +90 deg about z
                 'NED': (0.0, 1.0, 0.0, 0.0)}      # 180 deg about x


@dataclass(frozen=True)
class QuaternionPacket(Packet):
    """The device's on-board AHRS output (A10): four Q15 elements, element 0 scalar.

    `quaternion`: the normalised device quaternion (Earth frame relative to sensor, as x-io
    defines it). `ros_orientation`: (w, x, y, z) rotating sensor vectors into ENU, i.e. the
    conjugate rotated from x-io's NWU Earth frame to ENU. NaN if all elements are zero.
    """

    raw: Tuple[int, int, int, int] = (32767, 0, 0, 0)
    kind: ClassVar[str] = 'quaternion'
    header: ClassVar[int] = H_QUATERNION

    @property
    def quaternion(self) -> Tuple[float, float, float, float]:
        q = [v / (1 << Q_QUATERNION) for v in self.raw]
        norm = math.sqrt(sum(v * v for v in q))
        if norm == 0.0:
            return (math.nan,) * 4
        return tuple(v / norm for v in q)

    def world_orientation(self, world: str = 'ENU') -> Tuple[float, float, float, float]:
        """Sensor->world rotation (w, x, y, z) for world frame 'ENU', 'NWU' or 'NED'."""
        q0, q1, q2, q3 = self.quaternion
        return _quat_multiply(_NWU_TO_WORLD[world], (q0, -q1, -q2, -q3))

    @property
    def ros_orientation(self) -> Tuple[float, float, float, float]:
        return self.world_orientation('ENU')

    @property
    def rotation_matrix(self) -> Tuple[Tuple[float, float, float], ...]:
        """x-io's rotation matrix (A10; there is no such packet, x-io derives it from the
        quaternion): rows R1, R2, R3; maps sensor vectors into x-io's Earth frame."""
        q0, q1, q2, q3 = self.quaternion
        return ((2 * q0 * q0 - 1 + 2 * q1 * q1, 2 * (q1 * q2 + q0 * q3), 2 * (q1 * q3 - q0 * q2)),
                (2 * (q1 * q2 - q0 * q3), 2 * q0 * q0 - 1 + 2 * q2 * q2, 2 * (q2 * q3 + q0 * q1)),
                (2 * (q1 * q3 + q0 * q2), 2 * (q2 * q3 - q0 * q1), 2 * q0 * q0 - 1 + 2 * q3 * q3))

    @property
    def euler_angles(self) -> Tuple[float, float, float]:
        """x-io's (roll, pitch, yaw) in radians (A10), derived from the quaternion."""
        q0, q1, q2, q3 = self.quaternion
        s = max(-1.0, min(1.0, 2 * (q1 * q3 + q0 * q2)))
        return (math.atan2(2 * (q2 * q3 - q0 * q1), 2 * q0 * q0 - 1 + 2 * q3 * q3),
                -math.asin(s),
                math.atan2(2 * (q1 * q2 - q0 * q3), 2 * q0 * q0 - 1 + 2 * q1 * q1))

    @classmethod
    def from_orientation(cls, ros_orientation: Sequence[float], number: int = 0,
                         world: str = 'ENU') -> 'QuaternionPacket':
        """Inverse of world_orientation: quantise a sensor->world quaternion into a packet."""
        rw, rx, ry, rz = _NWU_TO_WORLD[world]
        conj_nwu = _quat_multiply((rw, -rx, -ry, -rz), tuple(ros_orientation))
        norm = math.sqrt(sum(v * v for v in conj_nwu)) or 1.0
        w, x, y, z = (v / norm for v in conj_nwu)
        if w < 0:                                  # same rotation, keeps element 0 >= 0
            w, x, y, z = -w, -x, -y, -z
        return cls(number, tuple(_clip_s16(v * (1 << Q_QUATERNION)) for v in (w, -x, -y, -z)))

    def payload(self):
        return _pack_s16(self.raw)


@dataclass(frozen=True)
class DigitalIOPacket(Packet):
    """Bit n <-> AXn. direction: 1 = input, 0 = output."""

    direction: int = 0
    state: int = 0
    kind: ClassVar[str] = 'digital_io'
    header: ClassVar[int] = H_DIGITAL_IO

    @property
    def direction_bits(self) -> Tuple[int, ...]:
        return tuple((self.direction >> n) & 1 for n in range(8))

    @property
    def state_bits(self) -> Tuple[int, ...]:
        return tuple((self.state >> n) & 1 for n in range(8))

    def payload(self):
        return bytes((self.direction & 0xFF, self.state & 0xFF))


@dataclass(frozen=True)
class RawAnalogueInputPacket(Packet):
    """AX0..AX7 ADC values, 0-4095 <-> 0-3.3 V."""

    raw: Tuple[int, ...] = (0,) * 8
    kind: ClassVar[str] = 'raw_analogue_input'
    header: ClassVar[int] = H_RAW_ANALOGUE

    @property
    def voltages_nominal(self) -> Tuple[float, ...]:
        """V, from the nominal ADC range (calibration: registers 81-82)."""
        return tuple(v * 3.3 / 4095 for v in self.raw)

    def payload(self):
        return _pack_s16(self.raw)


@dataclass(frozen=True)
class CalAnalogueInputPacket(Packet):
    raw: Tuple[int, ...] = (0,) * 8      # Q12 V
    kind: ClassVar[str] = 'cal_analogue_input'
    header: ClassVar[int] = H_CAL_ANALOGUE

    @property
    def voltages(self) -> Tuple[float, ...]:
        return tuple(v / (1 << Q_ANALOGUE) for v in self.raw)

    def payload(self):
        return _pack_s16(self.raw)


@dataclass(frozen=True)
class PWMPacket(Packet):
    """Duty cycles (u16, 65535 ~ 100 %) for AX0, AX2, AX4, AX6."""

    duty: Tuple[int, int, int, int] = (0, 0, 0, 0)
    kind: ClassVar[str] = 'pwm'
    header: ClassVar[int] = H_PWM

    def payload(self):
        return _pack_u16(self.duty)


@dataclass(frozen=True)
class RawADXL345Packet(Packet):
    """ADXL345 A..D, X Y Z each, ADC values."""

    raw: Tuple[int, ...] = (0,) * 12
    kind: ClassVar[str] = 'raw_adxl345'
    header: ClassVar[int] = H_RAW_ADXL345

    def payload(self):
        return _pack_s16(self.raw)


@dataclass(frozen=True)
class CalADXL345Packet(Packet):
    raw: Tuple[int, ...] = (0,) * 12     # Q10 g
    kind: ClassVar[str] = 'cal_adxl345'
    header: ClassVar[int] = H_CAL_ADXL345

    @property
    def accel_device(self) -> Tuple[float, ...]:
        """g, A X Y Z, B X Y Z, C ..., D ..."""
        return tuple(v / (1 << Q_ADXL345) for v in self.raw)

    @property
    def accel(self) -> Tuple[float, ...]:
        """m/s^2, same order."""
        return tuple(v * STANDARD_GRAVITY / (1 << Q_ADXL345) for v in self.raw)

    def payload(self):
        return _pack_s16(self.raw)


AnyPacket = Union[ErrorPacket, CommandPacket, RegisterPacket, DateTimePacket,
                  RawBatteryThermPacket, CalBatteryThermPacket, InertialMagPacket,
                  QuaternionPacket, DigitalIOPacket, RawAnalogueInputPacket,
                  CalAnalogueInputPacket, PWMPacket, RawADXL345Packet, CalADXL345Packet]

# Decoded length N (header + payload + checksum) of every device->host header (A2/A6)
DEVICE_PACKET_LENGTHS = {
    H_ERROR: 4, H_COMMAND: 4, H_WRITE_REGISTER: 6, H_DATETIME: 8,
    H_RAW_BATT_THERM: 6, H_CAL_BATT_THERM: 6, H_RAW_INERTIAL_MAG: 20, H_CAL_INERTIAL_MAG: 20,
    H_QUATERNION: 10, H_DIGITAL_IO: 4, H_RAW_ANALOGUE: 18, H_CAL_ANALOGUE: 18, H_PWM: 10,
    H_RAW_ADXL345: 26, H_CAL_ADXL345: 26,
}

# Kind names for every header the decoder accepts (keys of stats.accepted)
HEADER_KINDS = {
    H_ERROR: 'error', H_COMMAND: 'command', H_WRITE_REGISTER: 'register',
    H_DATETIME: 'date_time', H_RAW_BATT_THERM: 'raw_battery_therm',
    H_CAL_BATT_THERM: 'cal_battery_therm', H_RAW_INERTIAL_MAG: 'raw_inertial_mag',
    H_CAL_INERTIAL_MAG: 'cal_inertial_mag', H_QUATERNION: 'quaternion',
    H_DIGITAL_IO: 'digital_io', H_RAW_ANALOGUE: 'raw_analogue_input',
    H_CAL_ANALOGUE: 'cal_analogue_input', H_PWM: 'pwm', H_RAW_ADXL345: 'raw_adxl345',
    H_CAL_ADXL345: 'cal_adxl345',
}


class ContentError(ValueError):
    """A well-framed packet whose content x-io's reader rejects (A4 step 7)."""


def parse_packet(data: bytes, number: int, scaling: Optional[RawScaling] = None) -> Packet:
    """Decoded packet bytes (length and checksum already verified) -> record.

    Raises ContentError for the content checks of A4 step 7 and KeyError for headers the
    device never sends.
    """
    h = data[0]
    p = data[1:-1]
    if h == H_CAL_INERTIAL_MAG or h == H_RAW_INERTIAL_MAG:
        return InertialMagPacket.from_raw(number, _s16_tuple(p, 9), h == H_CAL_INERTIAL_MAG,
                                          scaling)
    if h == H_QUATERNION:
        return QuaternionPacket(number, _s16_tuple(p, 4))
    if h == H_CAL_BATT_THERM:
        return CalBatteryThermPacket(number, *_s16_tuple(p, 2))
    if h == H_DATETIME:
        fields = tuple(_bcd_to_int(b) for b in p)
        year, month, day, hours, minutes, seconds = fields
        if not (year <= 99 and 1 <= month <= 12 and 1 <= day <= 31 and hours <= 23
                and minutes <= 59 and seconds <= 59):
            raise ContentError('date/time field out of range')
        return DateTimePacket(number, 2000 + year, month, day, hours, minutes, seconds,
                              tuple(p))
    if h == H_ERROR:
        code = (p[0] << 8) | p[1]
        if code > MAX_ERROR_CODE:
            raise ContentError(f'error code {code}')
        return ErrorPacket(number, code)
    if h == H_COMMAND:
        code = (p[0] << 8) | p[1]
        if code > MAX_COMMAND_CODE:
            raise ContentError(f'command code {code}')
        return CommandPacket(number, code)
    if h == H_WRITE_REGISTER:
        address, value = struct.unpack('>2H', p)
        if address > REGISTER_END_OF_LIST:
            raise ContentError(f'register address {address}')
        return RegisterPacket(number, address, value)
    if h == H_RAW_BATT_THERM:
        return RawBatteryThermPacket(number, *_s16_tuple(p, 2))
    if h == H_DIGITAL_IO:
        return DigitalIOPacket(number, p[0], p[1])
    if h == H_RAW_ANALOGUE:
        return RawAnalogueInputPacket(number, _s16_tuple(p, 8))
    if h == H_CAL_ANALOGUE:
        return CalAnalogueInputPacket(number, _s16_tuple(p, 8))
    if h == H_PWM:
        return PWMPacket(number, struct.unpack('>4H', p))
    if h == H_RAW_ADXL345:
        return RawADXL345Packet(number, _s16_tuple(p, 12))
    if h == H_CAL_ADXL345:
        return CalADXL345Packet(number, _s16_tuple(p, 12))
    raise KeyError(h)
