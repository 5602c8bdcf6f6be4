# Parameters of the x-IMU driver node (imu_position/driver/config.py holds the
# specs; test/test_driver_core.py checks that this file mirrors every default).
# Replay a log instead of a device: source: "file", log_file: "<path>".
driver:
  ros__parameters:
    # byte source: serial (a live x-IMU or x-IMU3 on a USB or serial port), tcp or udp (an
    # x-IMU3 over Wi-Fi), or file (replay a .BIN, an x-io *_CalInertialAndMag.csv, a rosbag2
    # bag, an x-IMU3 .ximu3 file or CSV export folder) (one of serial, file, tcp, udp)
    # [start-up only]
    source: "serial"
    # ximu (the original x-IMU), ximu3, or auto: a file by its content; tcp/udp are x-IMU3
    # only; on a serial port the first bytes decide (an x-IMU3 answers a ping within a second;
    # else the x-IMU driver runs) (one of auto, ximu, ximu3) [start-up only]
    device: "auto"
    # serial port of the x-IMU (a run-time change reconnects)
    port: "/dev/ttyUSB0"
    # serial baud rate (x-IMU USB: 115200) (one of 2400, 4800, 7200, 9600, 14400, 19200, 38400,
    # 57600, 115200, 230400, 460800, 921600)
    baudrate: 115200
    # RTS/CTS hardware flow control (x-IMU USB: on)
    rtscts: true
    # XON/XOFF software flow control (x-IMU: off)
    xonxoff: false
    # x-IMU3 on a serial port (and device auto): RTS/CTS flow control (the x-IMU3's default:
    # off; rtscts is the x-IMU's)
    ximu3_rtscts: false
    # tcp: the x-IMU3's address (its TCP server); udp: where commands go (empty: back to the
    # sender of the data). A run-time change reconnects
    host: ""
    # tcp: the x-IMU3's TCP port (factory setting 7000) ([1, 65535])
    tcp_port: 7000
    # udp: local port the x-IMU3 sends its data to (its "UDP send port", factory setting 9000)
    # ([1, 65535])
    udp_port: 9000
    # udp: local address to receive on (0.0.0.0: every interface)
    udp_bind_address: "0.0.0.0"
    # udp: the x-IMU3's command port (its "UDP receive port", factory setting 8000); used when
    # host is set ([1, 65535])
    udp_device_port: 8000
    # on every (re)connect ask the device for its inertial data-rate and sensitivity registers
    # (register reads)
    query_device: true
    # log to replay when source is file [start-up only]
    log_file: ""
    # inertial sample rate in Hz when the stream cannot tell (a .BIN infers it from its
    # date/time or register packets; CSV logs and a serial stream without a register 69 answer
    # use this) ([1, 1000]) [start-up only]
    sample_rate: 256.0
    # replay speed: 1 real time, k k times faster, 0 as fast as possible (see max_fast_rate)
    # ([0, 1000])
    rate_factor: 1.0
    # replay with rate_factor 0: one sample per executor cycle, at most this many per second (0
    # = no limit). A subscriber on the same executor is served between two samples and never
    # falls behind; one in another process must keep up by itself, because a publisher cannot
    # see when it takes a message: limit the rate for those (docs/driver.md) ([0, 1e+06])
    max_fast_rate: 0.0
    # replay: samples sent per timer tick when due (the timer ticks every samples_per_tick /
    # 2 sample periods: room to catch up). 0: automatic: for the driver alone 2 in real time
    # (a tick per sample period) and 1 as fast as possible (one per executor cycle, which a
    # subscriber on the same executor needs); 2 * max(8, output_every) in the one-process
    # pipeline, which hands samples over in process (a tick per published estimate: less
    # CPU) ([0, 1000])
    samples_per_tick: 0
    # replay: start again at start_offset after the end; stamps keep increasing
    loop: false
    # replay: skip this many seconds of the log ([0, 1e+06]) [start-up only]
    start_offset: 0.0
    # replay: stop at this time of the log in s (0 = the end) ([0, 1e+06]) [start-up only]
    stop_offset: 0.0
    # replay: wait until this many subscribers match imu/data_raw before the first message (0 =
    # start at once) ([0, 100]) [start-up only]
    wait_for_subscribers: 0
    # replay: also wait (up to wait_for_subscribers_timeout) until the ROS graph shows a
    # subscription on this topic, e.g. imu/calibrated/data_raw: the estimator at the end of a
    # chain, which subscribes only once its kernel is loaded. Empty = off [start-up only]
    wait_for_topic: ''
    # replay: give up waiting for subscribers after this many seconds and start anyway ([0,
    # 3600]) [start-up only]
    wait_for_subscribers_timeout: 10.0
    # replay: close the loop on a consumer. The replay runs at most pace_window samples ahead
    # of the newest output seen on this topic (e.g. imu/data of the estimator, or
    # imu/calibrated/data_raw), matched by header stamp, so a slow subscriber in another process
    # loses nothing at rate_factor 0. Empty = off [start-up only]
    pace_topic: ''
    # message type of pace_topic (one of sensor_msgs/msg/Imu, geometry_msgs/msg/PoseStamped,
    # nav_msgs/msg/Odometry) [start-up only]
    pace_topic_type: sensor_msgs/msg/Imu
    # replay: samples in flight ahead of the consumer (keep it below the consumer's input queue
    # depth) ([1, 100000])
    pace_window: 25
    # replay: with no progress on pace_topic for this long (s), send one sample anyway (counted
    # as pace_timeouts) ([0.01, 3600])
    pace_timeout: 2.0
    # also wait (at most ack_timeout) every queue_depth imu messages until reliable subscribers
    # acknowledged them. Measured: this does not stop a slow subscriber from losing messages
    # (DDS acknowledges receipt into the keep-last cache, not the take) and costs throughput, so
    # it is off; one sample per executor cycle is the flow control
    flow_control: false
    # publisher keep-last depth of the data topics (flow control waits once per this many
    # messages) ([1, 10000]) [start-up only]
    queue_depth: 10
    # longest wait (s) for acknowledgements in flow control ([0.001, 60])
    ack_timeout: 1.0
    # replay: shut the node down after the last sample (when not looping) [start-up only]
    shutdown_when_done: false
    # frame of imu/data_raw and imu/mag
    frame_id: "imu_link"
    # frame of imu/device_orientation (the device's own ENU earth frame)
    orientation_frame_id: "odom"
    # world axes of imu/device_orientation: enu (REP 103) or ned (one of enu, ned)
    world_frame: "enu"
    # x-IMU3: the device's Earth axes (setting ahrs_axes_convention) when the stream does not
    # tell; the driver asks the device on connect and a logger file records it, and those win
    # (one of NWU, ENU, NED)
    ximu3_axes_convention: "NWU"
    # x-IMU3: tesla per magnetometer unit. The x-IMU3 reports arbitrary units: 1 a.u. is the
    # field magnitude during its magnetometer calibration, about 50 uT (x-IMU3 manual), hence
    # 5e-5; set your local field to get tesla right ([1e-09, 1])
    ximu3_mag_scale: 5.0e-05
    # x-IMU3: an acceleration component beyond this (m/s^2; default 25.2 g, the +-24 g range
    # plus 5 %) is a corrupted message (binary messages have no checksum): counted
    # (implausible_samples), not published; 0 = no check ([0, 10000])
    ximu3_max_plausible_accel: 247.1
    # publish the device's on-board AHRS quaternion on imu/device_orientation when the stream
    # carries it
    publish_device_orientation: true
    # angular velocity noise (rad/s, 1 sigma) for the covariance diagonal; 0 = unknown (all-zero
    # covariance) ([0, 10])
    gyro_stddev: 0.0035
    # linear acceleration noise (m/s^2, 1 sigma) for the covariance diagonal; 0 = unknown ([0,
    # 100])
    accel_stddev: 0.115
    # magnetic field noise (T, 1 sigma) for the covariance diagonal; 0 = unknown ([0, 0.01])
    mag_stddev: 4.0e-07
    # raw packets: gyroscope sensitivity X, Y, Z in lsb per deg/s [start-up only]
    gyro_sensitivity: [16.4, 16.4, 16.4]
    # raw packets: gyroscope bias X, Y, Z in lsb [start-up only]
    gyro_bias: [0.0, 0.0, 0.0]
    # raw packets: accelerometer sensitivity X, Y, Z in lsb per g [start-up only]
    accel_sensitivity: [512.0, 512.0, 512.0]
    # raw packets: accelerometer bias X, Y, Z in lsb [start-up only]
    accel_bias: [0.0, 0.0, 0.0]
    # raw packets: magnetometer sensitivity X, Y, Z in lsb per gauss [start-up only]
    mag_sensitivity: [512.0, 512.0, 512.0]
    # raw packets: magnetometer bias X, Y, Z in lsb [start-up only]
    mag_bias: [0.0, 0.0, 0.0]
    # serial: added to every stamp (s); a negative value compensates a known transport latency
    # ([-10, 10])
    time_offset: 0.0
    # serial: the device clock may run this fraction faster or slower than the nominal sample
    # rate ([0, 0.5])
    max_rate_error: 0.05
    # serial: stamps are steered toward the host clock by at most this fraction of a sample
    # period per sample ([0, 0.5])
    max_clock_slew: 0.01
    # serial: when stamps lag the host clock by more than this (s; a pause, lost data) they step
    # forward at once and a gap is counted ([0.01, 60])
    max_clock_lag: 0.5
    # serial: first wait (s) before reopening a vanished port; doubles after every failure
    # ([0.001, 3600])
    reconnect_backoff_min: 0.5
    # serial: longest wait (s) between reopen attempts ([0.001, 3600])
    reconnect_backoff_max: 10.0
    # serial: a sample with an angular rate component beyond this (rad/s; default 2100 deg/s,
    # the +-2000 deg/s range plus 5 %) is a corrupted frame: counted (implausible_samples), not
    # published; 0 = no check ([0, 1000])
    max_plausible_rate: 36.65
    # serial: likewise for an acceleration component (m/s^2; default 8.4 g, the +-8 g range
    # plus 5 %); 0 = no check ([0, 10000])
    max_plausible_accel: 82.38
    # serial: no valid packet for this long (s) counts as a silent device in diagnostics ([0.01,
    # 3600])
    data_timeout: 2.0
    # period of /diagnostics (s) ([0.05, 3600])
    diagnostics_period: 1.0
    # executor of the console script: auto (events, or single_threaded in a process that
    # drives a live device: rclpy 7.1.6's EventsExecutor has no guard conditions), events
    # (a third to a half of the CPU per message of single_threaded) or single_threaded
    # (start-up only)
    executor: "auto"
