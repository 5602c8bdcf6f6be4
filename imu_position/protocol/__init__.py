"""x-IMU (original) and x-IMU3 byte protocols and x-io's CSV export format. ROS-free.

Original x-IMU (spec Part A):
  framing   7-bit packing, checksum
  packets   typed records in SI units, RawScaling, parse_packet
  decoder   streaming XimuDecoder with rejection statistics
  encoder   encode_packet(record), host->device requests
  registers register map, error/command code names
"""
from imu_position.protocol.decoder import (  # noqa: F401
    REJECTION_REASONS, DecoderStats, XimuDecoder, decode_bytes)
from imu_position.protocol.encoder import (  # noqa: F401
    command, digital_output, encode_packet, encode_packets, pwm_output, read_datetime,
    read_register, write_datetime, write_register)
from imu_position.protocol.framing import (  # noqa: F401
    checksum, decode_frame, encode_frame, with_checksum)
from imu_position.protocol.packets import (  # noqa: F401
    CalADXL345Packet, CalAnalogueInputPacket, CalBatteryThermPacket, CommandPacket,
    DateTimePacket, DigitalIOPacket, ErrorPacket, InertialMagPacket, Packet, PWMPacket,
    QuaternionPacket, RawADXL345Packet, RawAnalogueInputPacket, RawBatteryThermPacket,
    RawScaling, RegisterPacket)
