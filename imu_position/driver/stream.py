"""From decoded x-IMU packet records to the samples the driver publishes. ROS-free.

LiveStream consumes the records of one connection in stream order and yields
events: an InertialSample per inertial packet (index = inertial packets seen in this
connection, the basis of its stamp), a DeviceOrientation per quaternion packet
(attached to the inertial sample before it: both come from the same on-board
scheduler tick), a DeviceError per error packet (counted by code) and the device's
sample rate when a register 69 answer arrives.

Magnetometer: the x-IMU repeats its last (slower) magnetometer reading in every
inertial packet, so a reading is new only when its counts differ from the previous
packet's (the same rule as imu_position.io.logs). Saturated readings are never
passed on as valid; they are counted.

Plausibility: the 8-bit additive checksum lets some corrupted frames through (two bit
flips that cancel). A sample whose angular rate or acceleration lies beyond what the
sensor can measure (its full-scale range plus a margin) cannot be real; it is marked
implausible and counted, and the driver does not publish it. Corruptions that stay in
range cannot be told from data and pass.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import List, Optional, Tuple, Union

from imu_position.protocol.packets import (ErrorPacket, InertialMagPacket, QuaternionPacket,
                                           RegisterPacket)
from imu_position.protocol.registers import REG_INERTIAL_RATE, rate_code_to_hz

Vec3 = Tuple[float, float, float]


@dataclass(frozen=True)
class InertialSample:
    index: int                     # 0-based in this connection / replay pass
    gyro: Vec3                     # rad/s, sensor frame
    accel: Vec3                    # m/s^2
    mag: Optional[Vec3]            # T, only when a new, unsaturated reading arrived
    mag_saturated: bool = False
    number: int = -1               # x-io packet number (stream order)
    plausible: bool = True         # False: beyond the sensor's range (a corrupted frame)


@dataclass(frozen=True)
class DeviceOrientation:
    after_index: int               # the inertial sample it belongs to (-1: none yet)
    orientation: Tuple[float, float, float, float]   # (w, x, y, z), sensor -> ENU


@dataclass(frozen=True)
class DeviceError:
    code: int                      # numeric; its name depends on the firmware (spec A7)
    message: str                   # the firmware >= 6 name
    first: bool                    # the first packet with this code in this stream


@dataclass(frozen=True)
class DeviceRate:
    rate: float                    # Hz, from register 69


Event = Union[InertialSample, DeviceOrientation, DeviceRate, DeviceError]


class LiveStream:
    def __init__(self, max_rate: float = 0.0, max_accel: float = 0.0):
        """max_rate (rad/s) and max_accel (m/s^2): the largest plausible |component|; 0 = no check."""
        self.max_rate = float(max_rate)
        self.max_accel = float(max_accel)
        # mag_new, mag_repeated, mag_saturated, orientation_invalid, implausible_samples
        self.counts = Counter()
        self.device_errors = Counter()  # error packets sent by the device, by code (all time)
        self.index = 0
        self._previous_mag: Optional[tuple] = None

    def restart(self) -> None:
        """A new connection: indices start again; the next magnetometer reading counts as new."""
        self.index = 0
        self._previous_mag = None

    def process(self, records) -> List[Event]:
        out: List[Event] = []
        for r in records:
            kind = type(r)
            if kind is InertialMagPacket:
                out.append(self._inertial(r))
            elif kind is QuaternionPacket:
                q = r.ros_orientation
                if any(v != v for v in q):          # NaN: an all-zero quaternion
                    self.counts['orientation_invalid'] += 1
                else:
                    out.append(DeviceOrientation(self.index - 1, q))
            elif kind is ErrorPacket:
                # e.g. a buffer overrun on the device: the only in-band sign of lost samples
                self.device_errors[r.code] += 1
                out.append(DeviceError(r.code, r.message, self.device_errors[r.code] == 1))
            elif kind is RegisterPacket and r.address == REG_INERTIAL_RATE:
                rate = rate_code_to_hz(r.value)
                if rate > 0:
                    out.append(DeviceRate(rate))
        return out

    def _inertial(self, r: InertialMagPacket) -> InertialSample:
        raw_mag = r.raw[6:9]
        mag = None
        saturated = r.any_mag_saturated
        if raw_mag == self._previous_mag:
            self.counts['mag_repeated'] += 1        # the same reading again: not a new sample
        elif saturated:
            self.counts['mag_saturated'] += 1       # a new reading, but not a valid field
        else:
            self.counts['mag_new'] += 1
            mag = r.mag
        self._previous_mag = raw_mag
        plausible = self._plausible(r.gyro, r.accel)
        if not plausible:
            self.counts['implausible_samples'] += 1
        sample = InertialSample(self.index, r.gyro, r.accel, mag, saturated, r.number, plausible)
        self.index += 1
        return sample

    def _plausible(self, gyro: Vec3, accel: Vec3) -> bool:
        if self.max_rate > 0 and max(abs(v) for v in gyro) > self.max_rate:
            return False
        if self.max_accel > 0 and max(abs(v) for v in accel) > self.max_accel:
            return False
        return True
