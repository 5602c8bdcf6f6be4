"""x-IMU register map (spec A8, firmware >= 6) and error/command code names (A7)."""
from __future__ import annotations

from typing import Dict, Optional, Tuple


def _expand(base: str, suffixes: str) -> list:
    return [base.replace('#', s) for s in suffixes]


def _build_register_table() -> Tuple[Dict[int, str], Dict[int, int]]:
    """address -> identifier, address -> Q (fraction bits) for fixed-point registers."""
    entries = []   # (identifier, Q or None) in address order 0..111
    add = lambda names, q=None: entries.extend((n, q) for n in names)  # noqa: E731
    add(['FirmwareVersionMajorNum', 'FirmwareVersionMinorNum', 'DeviceID', 'ButtonMode'])
    add(['BatterySensitivity'], 5)
    add(['BatteryBias'], 8)
    add(['ThermometerSensitivity'], 6)
    add(['ThermometerBias'], 0)
    add(['GyroscopeFullScale'])
    add(_expand('GyroscopeSensitivity#', 'XYZ'), 7)
    add(_expand('GyroscopeSampledPlus200dps#', 'XYZ'), 0)
    add(_expand('GyroscopeSampledMinus200dps#', 'XYZ'), 0)
    add(_expand('GyroscopeBiasAt25degC#', 'XYZ'), 3)
    add(_expand('GyroscopeBiasTempSensitivity#', 'XYZ'), 11)
    add(['GyroscopeSample1Temp'], 8)
    add(_expand('GyroscopeSample1Bias#', 'XYZ'), 3)
    add(['GyroscopeSample2Temp'], 8)
    add(_expand('GyroscopeSample2Bias#', 'XYZ'), 3)
    add(['AccelerometerFullScale'])
    add(_expand('AccelerometerSensitivity#', 'XYZ'), 4)
    add(_expand('AccelerometerBias#', 'XYZ'), 8)
    add(_expand('AccelerometerSampledPlus1g#', 'XYZ'), 4)
    add(_expand('AccelerometerSampledMinus1g#', 'XYZ'), 4)
    add(['MagnetometerFullScale'])
    add(_expand('MagnetometerSensitivity#', 'XYZ'), 4)
    add(_expand('MagnetometerBias#', 'XYZ'), 8)
    add(_expand('MagnetometerHardIronBias#', 'XYZ'), 11)
    add(['AlgorithmMode'])
    add(['AlgorithmKp'], 11)
    add(['AlgorithmKi'], 15)
    add(['AlgorithmInitKp'], 11)
    add(['AlgorithmInitPeriod'], 11)
    add(['AlgorithmMinValidMag'], 11)
    add(['AlgorithmMaxValidMag'], 11)
    add(_expand('AlgorithmTareQuat#', '0123'), 15)
    add(['SensorDataMode', 'DateTimeDataRate', 'BatteryAndThermometerDataRate',
         'InertialAndMagneticDataRate', 'QuaternionDataRate', 'SDcardNewFileName'])
    add(['BatteryShutdownVoltage'], 12)
    add(['SleepTimer', 'MotionTrigWakeUp', 'BluetoothPower', 'AuxiliaryPortMode',
         'DigitalIOdirection', 'DigitalIOdataRate', 'AnalogueInputDataMode',
         'AnalogueInputDataRate'])
    add(['AnalogueInputSensitivity'], 4)
    add(['AnalogueInputBias'], 8)
    add(['PWMoutputFrequency', 'ADXL345busDataMode', 'ADXL345busDataRate'])
    for unit in 'ABCD':
        add(_expand(f'ADXL345{unit}sensitivity#', 'XYZ'), 6)
        add(_expand(f'ADXL345{unit}bias#', 'XYZ'), 8)
    add(['UARTbaudRate', 'UARThardwareFlowControl'])
    assert len(entries) == 112, len(entries)
    names = {addr: name for addr, (name, _) in enumerate(entries)}
    qs = {addr: q for addr, (_, q) in enumerate(entries) if q is not None}
    return names, qs


REGISTER_NAMES, REGISTER_Q = _build_register_table()
REGISTER_END_OF_LIST = 112          # accepted by x-io's reader although not a real register
REGISTER_NAMES[REGISTER_END_OF_LIST] = 'NumRegisters'
REGISTER_ADDRESS = {name: addr for addr, name in REGISTER_NAMES.items()}

# Registers the decoder uses to interpret the stream.
REG_FIRMWARE_MAJOR = 0
REG_SENSOR_DATA_MODE = 66
REG_DATE_TIME_RATE = 67
REG_INERTIAL_RATE = 69
REG_QUATERNION_RATE = 70


def register_fixed_point(address: int, value: int) -> Optional[float]:
    """The fixed-point meaning of a register value (u16 reinterpreted as s16 / 2^Q), or None."""
    q = REGISTER_Q.get(address)
    if q is None:
        return None
    signed = value - 0x10000 if value & 0x8000 else value
    return signed / (1 << q)


def rate_code_to_hz(code: int) -> float:
    """Rate registers: 0 = disabled, k = 1..10 -> 2^(k-1) Hz (A8). Returns 0.0 for disabled/unknown."""
    if 1 <= code <= 10:
        return float(1 << (code - 1))
    return 0.0


# Firmware >= 6 names (A7). Older firmware numbers differ, so callers should keep the code.
ERROR_MESSAGES = (
    'No error', 'Factory reset failed', 'Low battery', 'USB receive buffer overrun',
    'USB transmit buffer overrun', 'Bluetooth receive buffer overrun',
    'Bluetooth transmit buffer overrun', 'SD card write buffer overrun',
    'Too few bytes in packet', 'Too many bytes in packet', 'Invalid checksum',
    'Unknown header', 'Invalid number of bytes for packet header',
    'Invalid register address', 'Register is read-only', 'Invalid register value',
    'Invalid command', 'Gyroscope axis not at 200 dps', 'Gyroscope not stationary',
    'Accelerometer axis not at 1 g', 'Magnetometer saturation',
    'Incorrect auxiliary port mode', 'UART receive buffer overrun',
    'UART transmit buffer overrun',
)
COMMAND_MESSAGES = (
    'Null command', 'Factory reset', 'Reset', 'Sleep', 'Reset sleep timer',
    'Sample gyroscope axis at 200 dps', 'Calculate gyroscope sensitivity',
    'Sample gyroscope bias temperature 1', 'Sample gyroscope bias temperature 2',
    'Calculate gyroscope bias parameters', 'Sample accelerometer axis at 1 g',
    'Calculate accelerometer bias and sensitivity', 'Measure magnetometer bias and sensitivity',
    'Algorithm initialise', 'Algorithm tare', 'Algorithm clear tare',
    'Algorithm initialise then tare',
)
MAX_ERROR_CODE = len(ERROR_MESSAGES) - 1       # 23: x-io's reader rejects larger codes
MAX_COMMAND_CODE = len(COMMAND_MESSAGES) - 1   # 16
