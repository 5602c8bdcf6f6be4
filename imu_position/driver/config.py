"""Every parameter of the driver node, once, as ROS-free ParameterSpecs.

The node (imu_position.nodes.driver) declares these with their descriptions and
ranges; config/driver.yaml mirrors the defaults (test/test_driver_config.py checks).
Serial defaults are what x-io's own software uses on the x-IMU's FTDI port:
115200 baud, 8N1, RTS/CTS (spec A1). Noise defaults come from the rest periods of
the real log test/data/ximu/straightLine.BIN (docs/sensor_model.md).
"""
from __future__ import annotations

import re
from typing import Optional

from imu_position.frames import frame_id_problem
from imu_position.parameters import (EXECUTOR_PARAMETER, ParameterError, ParameterSpec,
                                     executor_for)

SOURCES = ('serial', 'file', 'tcp', 'udp')
DEVICES = ('auto', 'ximu', 'ximu3')
AXES_CONVENTIONS = ('NWU', 'ENU', 'NED')        # the x-IMU3's ahrs_axes_convention 0, 1, 2
WORLD_FRAMES = ('enu', 'ned')
BAUD_RATES = (2400, 4800, 7200, 9600, 14400, 19200, 38400, 57600, 115200, 230400, 460800,
              921600)


def _positive_triple(value) -> Optional[str]:
    if len(value) != 3:
        return f'expected 3 values (X, Y, Z), got {len(value)}'
    if any(not isinstance(v, float) or not v > 0 for v in value):
        return f'every value must be a positive number, got {value!r}'
    return None


def _triple(value) -> Optional[str]:
    if len(value) != 3 or any(not isinstance(v, float) for v in value):
        return f'expected 3 numbers (X, Y, Z), got {value!r}'
    return None


_TOPIC = re.compile(r'^[~/]?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$')


def _optional_topic(value: str) -> Optional[str]:
    """A ROS topic name (relative, absolute or private), or empty."""
    if value == '' or (_TOPIC.match(value) and '__' not in value):
        return None
    return f'{value!r} is not a valid topic name'


def _frame_id(value: str) -> Optional[str]:
    return frame_id_problem(value)


DRIVER_PARAMETERS: tuple[ParameterSpec, ...] = (
    # --- where the bytes come from
    ParameterSpec('source', 'serial', 'byte source: serial (a live x-IMU or x-IMU3 on a USB or '
                  'serial port), tcp or udp (an x-IMU3 over Wi-Fi), or file (replay a .BIN, an '
                  'x-io *_CalInertialAndMag.csv, a rosbag2 bag, an x-IMU3 .ximu3 file or CSV '
                  'export folder)', choices=SOURCES, read_only=True),
    ParameterSpec('device', 'auto', 'ximu (the original x-IMU), ximu3, or auto: a file by its '
                  'content; tcp/udp are x-IMU3 only; on a serial port the first bytes decide '
                  '(an x-IMU3 answers a ping within a second; else the x-IMU driver runs)',
                  choices=DEVICES, read_only=True),
    ParameterSpec('port', '/dev/ttyUSB0', 'serial port of the x-IMU (a run-time change '
                  'reconnects)'),
    ParameterSpec('baudrate', 115200, 'serial baud rate (x-IMU USB: 115200)', choices=BAUD_RATES),
    ParameterSpec('rtscts', True, 'RTS/CTS hardware flow control (x-IMU USB: on)'),
    ParameterSpec('xonxoff', False, 'XON/XOFF software flow control (x-IMU: off)'),
    ParameterSpec('ximu3_rtscts', False, 'x-IMU3 on a serial port (and device auto): RTS/CTS '
                  "flow control (the x-IMU3's default: off; rtscts is the x-IMU's)"),
    ParameterSpec('host', '', "tcp: the x-IMU3's address (its TCP server); udp: where "
                  "commands go (empty: back to the sender of the data). A run-time change "
                  'reconnects'),
    ParameterSpec('tcp_port', 7000, "tcp: the x-IMU3's TCP port (factory setting 7000)",
                  min=1, max=65535),
    ParameterSpec('udp_port', 9000, 'udp: local port the x-IMU3 sends its data to (its '
                  '"UDP send port", factory setting 9000)', min=1, max=65535),
    ParameterSpec('udp_bind_address', '0.0.0.0', 'udp: local address to receive on '
                  '(0.0.0.0: every interface)'),
    ParameterSpec('udp_device_port', 8000, "udp: the x-IMU3's command port (its \"UDP receive "
                  'port", factory setting 8000); used when host is set', min=1, max=65535),
    ParameterSpec('query_device', True, 'on every (re)connect ask the device for its '
                  'inertial data-rate and sensitivity registers (register reads)'),
    ParameterSpec('log_file', '', 'log to replay when source is file', read_only=True),
    ParameterSpec('sample_rate', 256.0, 'inertial sample rate in Hz when the stream cannot '
                  'tell (a .BIN infers it from its date/time or register packets; CSV logs '
                  'and a serial stream without a register 69 answer use this)',
                  min=1.0, max=1000.0, read_only=True),
    # --- replay
    ParameterSpec('rate_factor', 1.0, 'replay speed: 1 real time, k k times faster, 0 as fast '
                  'as possible (see max_fast_rate)', min=0.0, max=1000.0),
    ParameterSpec('max_fast_rate', 0.0, 'replay with rate_factor 0: one sample per executor '
                  'cycle, at most this many per second (0 = no limit). A subscriber on the '
                  'same executor is served between two samples and never falls behind; one '
                  'in another process must keep up by itself, because a publisher cannot see '
                  'when it takes a message: limit the rate for those (docs/driver.md)',
                  min=0.0, max=1.0e6),
    ParameterSpec('samples_per_tick', 0, 'replay: samples sent per timer tick when due (the '
                  'timer ticks every samples_per_tick / 2 sample periods: room to catch up). '
                  '0: automatic: for the driver alone 2 in real time (a tick per sample '
                  'period) and 1 as fast as possible (one per executor cycle, which a '
                  'subscriber on the same executor needs); 2 * max(8, output_every) in the '
                  'one-process pipeline, which hands samples over in process (a tick per '
                  'published estimate: less CPU)', min=0, max=1000),
    ParameterSpec('loop', False, 'replay: start again at start_offset after the end; stamps '
                  'keep increasing'),
    ParameterSpec('start_offset', 0.0, 'replay: skip this many seconds of the log',
                  min=0.0, max=1.0e6, read_only=True),
    ParameterSpec('stop_offset', 0.0, 'replay: stop at this time of the log in s (0 = the end)',
                  min=0.0, max=1.0e6, read_only=True),
    ParameterSpec('wait_for_subscribers', 0, 'replay: wait until this many subscribers match '
                  'imu/data_raw before the first message (0 = start at once)', min=0, max=100,
                  read_only=True),
    ParameterSpec('wait_for_topic', '', 'replay: also wait (up to '
                  'wait_for_subscribers_timeout) until the ROS graph shows a subscription on this '
                  'topic, e.g. imu/calibrated/data_raw: the estimator at the end of a chain, which '
                  'subscribes only once its kernel is loaded. Empty = off', read_only=True,
                  check=_optional_topic),
    ParameterSpec('wait_for_subscribers_timeout', 10.0, 'replay: give up waiting for '
                  'subscribers after this many seconds and start anyway', min=0.0, max=3600.0,
                  read_only=True),
    ParameterSpec('pace_topic', '', 'replay: close the loop on a consumer. The replay runs '
                  'at most pace_window samples ahead of the newest output seen on this topic '
                  '(e.g. imu/data of the estimator, or imu/calibrated/data_raw), matched by '
                  'header stamp, so a slow subscriber in another process loses nothing at '
                  'rate_factor 0. Empty = off', read_only=True),
    ParameterSpec('pace_topic_type', 'sensor_msgs/msg/Imu', 'message type of pace_topic',
                  choices=('sensor_msgs/msg/Imu', 'geometry_msgs/msg/PoseStamped',
                           'nav_msgs/msg/Odometry'), read_only=True),
    ParameterSpec('pace_window', 25, 'replay: samples in flight ahead of the consumer (keep it '
                  "below the consumer's input queue depth)", min=1, max=100000),
    ParameterSpec('pace_timeout', 2.0, 'replay: with no progress on pace_topic for this long '
                  '(s), send one sample anyway (counted as pace_timeouts)', min=0.01, max=3600.0),
    ParameterSpec('flow_control', False, 'also wait (at most ack_timeout) every queue_depth '
                  'imu messages until reliable subscribers acknowledged them. Measured: this '
                  'does not stop a slow subscriber from losing messages (DDS acknowledges '
                  'receipt into the keep-last cache, not the take) and costs throughput, so it '
                  'is off; one sample per executor cycle is the flow control'),
    ParameterSpec('queue_depth', 10, 'publisher keep-last depth of the data topics (flow '
                  'control waits once per this many messages)', min=1, max=10000, read_only=True),
    ParameterSpec('ack_timeout', 1.0, 'longest wait (s) for acknowledgements in flow control',
                  min=0.001, max=60.0),
    ParameterSpec('shutdown_when_done', False, 'replay: shut the node down after the last '
                  'sample (when not looping)', read_only=True),
    # --- messages
    ParameterSpec('frame_id', 'imu_link', 'frame of imu/data_raw and imu/mag', check=_frame_id),
    ParameterSpec('orientation_frame_id', 'odom', 'frame of imu/device_orientation (the '
                  "device's own ENU earth frame)", check=_frame_id),
    ParameterSpec('world_frame', 'enu', 'world axes of imu/device_orientation: enu (REP 103) '
                  'or ned', choices=WORLD_FRAMES),
    ParameterSpec('ximu3_axes_convention', 'NWU', "x-IMU3: the device's Earth axes "
                  '(setting ahrs_axes_convention) when the stream does not tell; the driver '
                  'asks the device on connect and a logger file records it, and those win',
                  choices=AXES_CONVENTIONS),
    ParameterSpec('ximu3_mag_scale', 5.0e-5, 'x-IMU3: tesla per magnetometer unit. The '
                  'x-IMU3 reports arbitrary units: 1 a.u. is the field magnitude during its '
                  'magnetometer calibration, about 50 uT (x-IMU3 manual), hence 5e-5; set your '
                  'local field to get tesla right', min=1.0e-9, max=1.0),
    ParameterSpec('ximu3_max_plausible_accel', 247.1, 'x-IMU3: an acceleration component '
                  'beyond this (m/s^2; default 25.2 g, the +-24 g range plus 5 %) is a '
                  'corrupted message (binary messages have no checksum): counted '
                  '(implausible_samples), not published; 0 = no check', min=0.0, max=10000.0),
    ParameterSpec('publish_device_orientation', True, "publish the device's on-board AHRS "
                  'quaternion on imu/device_orientation when the stream carries it'),
    ParameterSpec('gyro_stddev', 0.0035, 'angular velocity noise (rad/s, 1 sigma) for the '
                  'covariance diagonal; 0 = unknown (all-zero covariance)', min=0.0, max=10.0),
    ParameterSpec('accel_stddev', 0.115, 'linear acceleration noise (m/s^2, 1 sigma) for the '
                  'covariance diagonal; 0 = unknown', min=0.0, max=100.0),
    ParameterSpec('mag_stddev', 4.0e-7, 'magnetic field noise (T, 1 sigma) for the covariance '
                  'diagonal; 0 = unknown', min=0.0, max=1.0e-2),
    # --- raw (0x08) packets: used until the stream's own register packets replace them
    ParameterSpec('gyro_sensitivity', [16.4, 16.4, 16.4], 'raw packets: gyroscope sensitivity '
                  'X, Y, Z in lsb per deg/s', check=_positive_triple, read_only=True),
    ParameterSpec('gyro_bias', [0.0, 0.0, 0.0], 'raw packets: gyroscope bias X, Y, Z in lsb',
                  check=_triple, read_only=True),
    ParameterSpec('accel_sensitivity', [512.0, 512.0, 512.0], 'raw packets: accelerometer '
                  'sensitivity X, Y, Z in lsb per g', check=_positive_triple, read_only=True),
    ParameterSpec('accel_bias', [0.0, 0.0, 0.0], 'raw packets: accelerometer bias X, Y, Z in lsb',
                  check=_triple, read_only=True),
    ParameterSpec('mag_sensitivity', [512.0, 512.0, 512.0], 'raw packets: magnetometer '
                  'sensitivity X, Y, Z in lsb per gauss', check=_positive_triple, read_only=True),
    ParameterSpec('mag_bias', [0.0, 0.0, 0.0], 'raw packets: magnetometer bias X, Y, Z in lsb',
                  check=_triple, read_only=True),
    # --- live clock and connection
    ParameterSpec('time_offset', 0.0, 'serial: added to every stamp (s); a negative value '
                  'compensates a known transport latency', min=-10.0, max=10.0),
    ParameterSpec('max_rate_error', 0.05, 'serial: the device clock may run this fraction '
                  'faster or slower than the nominal sample rate', min=0.0, max=0.5),
    ParameterSpec('max_clock_slew', 0.01, 'serial: stamps are steered toward the host clock by '
                  'at most this fraction of a sample period per sample', min=0.0, max=0.5),
    ParameterSpec('max_clock_lag', 0.5, 'serial: when stamps lag the host clock by more than '
                  'this (s; a pause, lost data) they step forward at once and a gap is counted',
                  min=0.01, max=60.0),
    ParameterSpec('reconnect_backoff_min', 0.5, 'serial: first wait (s) before reopening a '
                  'vanished port; doubles after every failure', min=0.001, max=3600.0),
    ParameterSpec('reconnect_backoff_max', 10.0, 'serial: longest wait (s) between reopen '
                  'attempts', min=0.001, max=3600.0),
    ParameterSpec('max_plausible_rate', 36.65, 'serial: a sample with an angular rate '
                  'component beyond this (rad/s; default 2100 deg/s, the +-2000 deg/s range plus '
                  '5 %) is a corrupted frame: counted (implausible_samples), not published; '
                  '0 = no check', min=0.0, max=1000.0),
    ParameterSpec('max_plausible_accel', 82.38, 'serial: likewise for an acceleration '
                  'component (m/s^2; default 8.4 g, the +-8 g range plus 5 %); 0 = no check',
                  min=0.0, max=10000.0),
    ParameterSpec('data_timeout', 2.0, 'serial: no valid packet for this long (s) counts as '
                  'a silent device in diagnostics', min=0.01, max=3600.0),
    ParameterSpec('diagnostics_period', 1.0, 'period of /diagnostics (s)', min=0.05, max=3600.0),
    EXECUTOR_PARAMETER,
)


def cross_check(values: dict) -> Optional[str]:
    if values['reconnect_backoff_max'] < values['reconnect_backoff_min']:
        return 'reconnect_backoff_max must not be below reconnect_backoff_min'
    if values['stop_offset'] and values['stop_offset'] <= values['start_offset']:
        return 'stop_offset must be 0 (the end) or above start_offset'
    if values['source'] == 'file' and not values['log_file']:
        return 'source is file but log_file is empty'
    if values['source'] == 'serial' and not values['port']:
        return 'source is serial but port is empty'
    if values['source'] == 'tcp' and not values['host']:
        return "source is tcp but host (the x-IMU3's address) is empty"
    if values['source'] in ('tcp', 'udp') and values['device'] == 'ximu':
        return f"source {values['source']} is for the x-IMU3 (the x-IMU has no network interface)"
    if values['source'] == 'udp' and not values['udp_bind_address']:
        return 'source is udp but udp_bind_address is empty'
    try:
        executor_kind(values)
    except ParameterError as exc:
        return str(exc)
    return None


def executor_kind(values: dict) -> str:
    """The executor a process with this driver spins with (its executor parameter)."""
    return executor_for(values['executor'], live_device=values['source'] != 'file')


def raw_scaling(values: dict):
    """The RawScaling the parameters describe (the stream's registers override it)."""
    from imu_position.protocol.packets import RawScaling
    return RawScaling(gyro_sensitivity=tuple(values['gyro_sensitivity']),
                      gyro_bias=tuple(values['gyro_bias']),
                      accel_sensitivity=tuple(values['accel_sensitivity']),
                      accel_bias=tuple(values['accel_bias']),
                      mag_sensitivity=tuple(values['mag_sensitivity']),
                      mag_bias=tuple(values['mag_bias']))
