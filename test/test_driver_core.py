"""ROS-free parts of the driver: parameter specs and config/driver.yaml, the device clock
mapper (against synthetic ground truth), replay timing, backoff, live record handling and
the diagnostic counters."""
import math
import os

import numpy as np
import pytest

from imu_position.data import ImuLog
from imu_position.driver.backoff import ReconnectBackoff
from imu_position.driver.clock import DeviceClockMapper
from imu_position.driver.config import DRIVER_PARAMETERS, cross_check, executor_kind, raw_scaling
from imu_position.driver.replay import (ReplayClock, iterate, orientation_changes,
                                        samples_per_tick, schedule_lead, select_rows,
                                        tick_period)
from imu_position.estimator.pipeline import replay_samples_per_tick
from imu_position.driver.status import ERROR, OK, WARN, DriverStatus
from imu_position.driver.stream import (DeviceError, DeviceOrientation, DeviceRate,
                                       InertialSample, LiveStream)
from imu_position.parameters import ParameterError, load_ros_parameters_yaml, validate
from imu_position.protocol.decoder import XimuDecoder
from imu_position.protocol.encoder import encode_packets
from imu_position.protocol.packets import (ErrorPacket, InertialMagPacket, QuaternionPacket,
                                           RegisterPacket)

HERE = os.path.dirname(os.path.abspath(__file__))
YAML = os.path.join(HERE, '..', 'config', 'driver.yaml')


# ---------------------------------------------------------------- parameters
def test_yaml_mirrors_every_default():
    values = load_ros_parameters_yaml(YAML, 'driver')
    assert set(values) == {s.name for s in DRIVER_PARAMETERS}
    for spec in DRIVER_PARAMETERS:
        assert values[spec.name] == spec.default, spec.name
        assert type(values[spec.name]) is type(spec.default), spec.name


def test_specs_have_descriptions_and_sane_defaults():
    v = validate(DRIVER_PARAMETERS, {})
    for spec in DRIVER_PARAMETERS:
        assert len(spec.description) > 15, spec.name
        if spec.kind in (int, float) and spec.choices is None:
            assert spec.min is not None and spec.max is not None, spec.name
    assert v['frame_id'] == 'imu_link' and v['baudrate'] == 115200 and v['rtscts']
    assert not v['xonxoff'] and v['source'] == 'serial'
    assert cross_check(v) is None


@pytest.mark.parametrize('changes, needle', [
    ({'source': 'file'}, 'log_file is empty'),
    ({'port': ''}, 'port is empty'),
    ({'reconnect_backoff_min': 5.0, 'reconnect_backoff_max': 1.0}, 'reconnect_backoff_max'),
    ({'start_offset': 5.0, 'stop_offset': 2.0}, 'stop_offset'),
    ({'executor': 'events'}, 'cannot serve a live device'),
])
def test_cross_checks(changes, needle):
    with pytest.raises(ParameterError, match=needle):
        validate(DRIVER_PARAMETERS, changes, cross_check=cross_check)


def test_executor_auto_is_events_for_a_replay_and_single_threaded_for_a_live_device():
    """rclpy 7.1.6's EventsExecutor refuses guard conditions, which wake the executor for a
    live device's samples (test_driver_serial runs that path)."""
    def kind(**changes):
        return executor_kind(validate(DRIVER_PARAMETERS, changes, cross_check=cross_check))
    assert kind() == 'single_threaded'                        # source serial
    assert kind(source='file', log_file='x.BIN') == 'events'
    assert kind(source='file', log_file='x.BIN', executor='single_threaded') == 'single_threaded'
    assert kind(source='udp', executor='single_threaded') == 'single_threaded'


@pytest.mark.parametrize('changes, needle', [
    ({'accel_sensitivity': [512.0, 0.0, 512.0]}, 'positive'),
    ({'gyro_bias': [1.0, 2.0]}, '3 numbers'),
    ({'frame_id': ' imu'}, 'frame_id'),
    ({'baudrate': 12345}, 'not one of'),
    ({'rate_factor': -1.0}, 'below the minimum'),
])
def test_bad_values_name_the_parameter(changes, needle):
    with pytest.raises(ParameterError, match=needle):
        validate(DRIVER_PARAMETERS, changes)


def test_raw_scaling_from_parameters():
    v = validate(DRIVER_PARAMETERS, {'gyro_sensitivity': [10.0, 20.0, 40.0],
                                     'accel_bias': [1.0, 0.0, 0.0]})
    g, a, _ = raw_scaling(v).to_si([10, 20, 40, 513, 0, 0, 0, 0, 0])
    assert g == pytest.approx((math.radians(1.0),) * 3)
    assert a[0] == pytest.approx(9.80665)


# ---------------------------------------------------------------- device clock
def _arrivals(n, rate, chunk, latency, jitter, seed=0, t0=100.0):
    """True sample times and their (chunked, delayed) arrival times."""
    rng = np.random.default_rng(seed)
    true = t0 + np.arange(n) / rate
    arrival = np.empty(n)
    for start in range(0, n, chunk):
        end = min(n, start + chunk)
        # a chunk is sent after its last sample and arrives with a random delay >= latency
        arrival[start:end] = true[end - 1] + latency + rng.exponential(jitter)
    return true, arrival


def _run(mapper, arrival, chunk):
    stamps = []
    for start in range(0, len(arrival), chunk):
        end = min(len(arrival), start + chunk)
        stamps += mapper.stamps(start, end - start, arrival[start])
    return np.array(stamps)


@pytest.mark.parametrize('true_rate', [256.0, 256.0 * 1.003, 256.0 * 0.98])
def test_clock_mapper_follows_a_device_clock_that_is_off(true_rate):
    # 60 s; the device clock is 0.3 % fast or 2 % slow; USB chunks of 8 samples
    true, arrival = _arrivals(int(60 * true_rate), true_rate, 8, 0.002, 0.004)
    mapper = DeviceClockMapper(256.0, max_rate_error=0.05)
    stamps = _run(mapper, arrival, 8)
    steps = np.diff(stamps)
    assert np.all(steps > 0)                                      # monotonic
    nominal = 1 / 256
    assert steps.min() >= nominal * 0.5                           # never a jump back
    assert np.mean(np.abs(steps / nominal - 1) > 0.06) < 0.001     # almost always +-6 %
    assert mapper.rate == pytest.approx(true_rate, rel=5e-4)      # rate estimated
    offset = stamps - true                                        # vs the true sample time
    late = offset[len(offset) // 2:]
    assert late.max() - late.min() < 0.01     # no drift: the offset stays in a 10 ms band
    assert 0.0 < np.median(late) < 0.02       # just above the true time (the latency floor)
    assert np.all(stamps <= arrival + 2.5 / 256)   # never (beyond 2 periods) ahead of arrival
    assert mapper.gaps == 0


def test_clock_mapper_fixed_nominal_rate_does_not_drift_either():
    # without a rate estimate (not enough data per window) the slew still bounds the offset
    true, arrival = _arrivals(256 * 30, 256.0 * 1.005, 4, 0.001, 0.002)
    mapper = DeviceClockMapper(256.0, rate_window=1.0, min_rate_span=1e9)
    stamps = _run(mapper, arrival, 4)
    assert mapper.rate == 256.0
    assert np.all(np.diff(stamps) > 0)
    assert np.max(np.abs((stamps - true)[256 * 5:])) < 0.05


def test_clock_mapper_pause_is_a_forward_step_and_counted():
    rate = 256.0
    true, arrival = _arrivals(256 * 10, rate, 4, 0.002, 0.002)
    arrival[256 * 5:] += 2.0        # the device paused 2 s (a command), indices continue
    mapper = DeviceClockMapper(rate, max_lag=0.5)
    stamps = _run(mapper, arrival, 4)
    assert mapper.gaps == 1
    steps = np.diff(stamps)
    assert np.all(steps > 0)
    assert np.sum(steps > 1.0) == 1                 # exactly one step of about the pause
    assert abs(stamps[-1] - arrival[-1]) < 0.05     # and back on the host clock


def test_clock_mapper_restart_keeps_stamps_monotonic():
    mapper = DeviceClockMapper(256.0)
    first = _run(mapper, 10.0 + np.arange(512) / 256 + 0.001, 1)
    mapper.restart()
    # reconnect: the host clock went on 0.5 s, indices start at 0 again
    second = [mapper.stamp(i, first[-1] + 0.5 + i / 256) for i in range(256)]
    assert second[0] > first[-1]
    assert np.all(np.diff(second) > 0)


def test_clock_mapper_first_burst_is_spread_before_its_arrival():
    mapper = DeviceClockMapper(256.0)
    stamps = mapper.stamps(0, 20, 5.0)     # 20 samples read at once
    assert stamps[-1] <= 5.0 + 1e-9
    assert stamps[-1] - stamps[0] == pytest.approx(19 / 256)


# ---------------------------------------------------------------- replay timing
def _log(n=100, rate=100.0):
    mag = np.full((n, 3), np.nan)
    return ImuLog(t=np.arange(n) / rate, gyro=np.zeros((n, 3)), accel=np.zeros((n, 3)),
                  mag=mag, sample_rate=rate)


def test_select_rows_offsets():
    log = _log()
    assert select_rows(log, 0.0, 0.0) == range(0, 100)
    assert select_rows(log, 0.25, 0.5) == range(25, 50)
    assert len(select_rows(log, 2.0, 0.0)) == 0


def test_iterate_loops_with_continuing_counts_and_stops_when_loop_turns_off():
    state = {'loop': True}
    items = []
    for item in iterate(range(3, 6), True, lambda: state['loop']):
        items.append(item)
        if len(items) == 7:
            state['loop'] = False
    assert [i.row for i in items] == [3, 4, 5, 3, 4, 5, 3, 4, 5]
    assert [i.count for i in items] == list(range(9))
    assert [i.loop for i in items] == [0, 0, 0, 1, 1, 1, 2, 2, 2]
    assert [i.row for i in iterate(range(3, 6), False)] == [3, 4, 5]


def test_replay_clock_rate_change_and_late_rebase():
    clock = ReplayClock(256.0, 2.0, wall_start=10.0)
    assert clock.due(0) == 10.0 and clock.due(512) == pytest.approx(11.0)
    clock.set_rate_factor(1.0, count=512, now=12.0)   # no jump, no catch-up
    assert clock.due(512) == 12.0 and clock.due(768) == pytest.approx(13.0)
    assert clock.rebase_if_late(1000, now=20.0)
    assert clock.due(1000) == 20.0
    clock.set_rate_factor(0.0, count=1000, now=20.0)
    assert clock.due(2000) is None


def test_orientation_changes_marks_new_quaternions():
    q = np.array([[np.nan] * 4, [1, 0, 0, 0], [1, 0, 0, 0], [0, 1, 0, 0], [0, 1, 0, 0]], float)
    assert orientation_changes(q).tolist() == [False, True, False, True, False]
    assert orientation_changes(None).size == 0


# ---------------------------------------------------------------- backoff
def test_backoff_doubles_to_the_cap_and_resets():
    b = ReconnectBackoff(0.5, 4.0)
    assert [b.next_delay() for _ in range(6)] == [0.5, 1.0, 2.0, 4.0, 4.0, 4.0]
    b.reset()
    assert b.next_delay() == 0.5
    with pytest.raises(ValueError):
        ReconnectBackoff(2.0, 1.0)


# ---------------------------------------------------------------- live stream
def test_live_stream_new_mag_saturation_orientation_and_rate():
    records = XimuDecoder().feed(encode_packets([
        RegisterPacket(0, 69, 9),
        InertialMagPacket.from_raw(1, [1] * 6 + [100, 200, 300]),
        QuaternionPacket(2, (32767, 0, 0, 0)),
        InertialMagPacket.from_raw(3, [2] * 6 + [100, 200, 300]),      # repeated reading
        InertialMagPacket.from_raw(4, [3] * 6 + [101, 200, 300]),      # new
        InertialMagPacket.from_raw(5, [4] * 6 + [32767, 200, 300]),    # new but saturated
        InertialMagPacket.from_raw(6, [5] * 6 + [32767, 200, 300]),    # repeated saturated
        QuaternionPacket(7, (0, 0, 0, 0)),                              # invalid
        ErrorPacket(8, 3), ErrorPacket(9, 3),
    ]))
    stream = LiveStream()
    events = stream.process(records)
    assert isinstance(events[0], DeviceRate) and events[0].rate == 256.0
    samples = [e for e in events if isinstance(e, InertialSample)]
    assert [s.index for s in samples] == [0, 1, 2, 3, 4]
    assert [s.mag is not None for s in samples] == [True, False, True, False, False]
    assert samples[0].mag[0] == pytest.approx(100 / 2048 * 1e-4)        # tesla
    assert samples[3].mag_saturated and samples[0].gyro[0] == pytest.approx(math.radians(1 / 16))
    orientation = [e for e in events if isinstance(e, DeviceOrientation)]
    assert len(orientation) == 1 and orientation[0].after_index == 0
    assert stream.counts == {'mag_new': 2, 'mag_repeated': 2, 'mag_saturated': 1,
                             'orientation_invalid': 1}
    errors = [e for e in events if isinstance(e, DeviceError)]
    assert [(e.code, e.first) for e in errors] == [(3, True), (3, False)]
    assert stream.device_errors == {3: 2}
    stream.restart()
    again = stream.process(XimuDecoder().feed(encode_packets(
        [InertialMagPacket.from_raw(8, [1] * 6 + [101, 200, 300])])))
    assert again[0].index == 0 and again[0].mag is not None   # new connection: counts as new


def _defaults():
    return validate(DRIVER_PARAMETERS, {}, cross_check=cross_check)


def test_live_stream_marks_out_of_range_samples_implausible():
    v = _defaults()
    records = XimuDecoder().feed(encode_packets([
        InertialMagPacket.from_raw(1, [10, 20, 30, 100, 200, 512, 0, 0, 0]),
        InertialMagPacket.from_raw(2, [-32768, 20, 30, 100, 200, 512, 0, 0, 0]),  # -2048 deg/s
        InertialMagPacket.from_raw(3, [10, 20, 30, 100, 200, 32767, 0, 0, 0]),   # 64 g
        InertialMagPacket.from_raw(4, [10, 20, 30, 100, 200, 4096, 0, 0, 0]),    # 8 g: in range
    ]))
    stream = LiveStream(v['max_plausible_rate'], v['max_plausible_accel'])
    samples = stream.process(records)
    # calibrated packets carry at most 2048 deg/s (1/16 deg/s steps), inside 2100 deg/s: for
    # them the acceleration (up to 64 g in 1/512 g steps) is what the gate can catch
    assert [s.plausible for s in samples] == [True, True, False, True]
    assert [s.index for s in samples] == [0, 1, 2, 3]          # the slots stay: stamps hold
    assert stream.counts['implausible_samples'] == 1
    tighter = LiveStream(math.radians(2000.0), v['max_plausible_accel'])
    assert [s.plausible for s in tighter.process(records)] == [True, False, False, True]
    unchecked = LiveStream()                                    # 0 = no check
    assert all(s.plausible for s in unchecked.process(records))


def test_plausibility_gate_on_the_real_walk_with_bit_flips():
    """No real sample of the foot-mounted walk (heel strikes of several g) is rejected;
    every corrupted sample the checksum let through that lies beyond the sensor range is."""
    from imu_position.testing import faults
    with open(os.path.join(HERE, 'data', 'ximu', 'straightLine.BIN'), 'rb') as f:
        real = f.read()
    v = _defaults()
    originals = {raw for _, raw in faults.inertial_frames(real)}
    caught = passed_in_range = 0
    for seed in range(4):
        injected = faults.flip_bits(real, 1e-2, np.random.default_rng(100 + seed))
        stream = LiveStream(v['max_plausible_rate'], v['max_plausible_accel'])
        records = [r for r in XimuDecoder().feed(injected.data) if type(r) is InertialMagPacket]
        samples = stream.process(records)
        for r, sample in zip(records, samples):
            if tuple(r.raw) in originals:
                assert sample.plausible, r                     # never a good sample
            else:
                out_of_range = (max(abs(x) for x in r.gyro) > v['max_plausible_rate']
                                or max(abs(x) for x in r.accel) > v['max_plausible_accel'])
                assert sample.plausible is not out_of_range
                caught += out_of_range
                passed_in_range += not out_of_range
    assert caught > 0
    print(f'corrupted samples past the checksum: {caught} caught by the range gate, '
          f'{passed_in_range} in range and passed')


# ---------------------------------------------------------------- status
def test_status_report_levels_rates_and_totals_across_decoders():
    status = DriverStatus('/dev/ttyUSB0', expected_rate=256.0, data_timeout=1.0)
    assert status.report(0.0).level == OK          # starting
    d1 = XimuDecoder()
    status.attach_decoder(d1.stats)
    status.set_state('streaming')
    d1.feed(encode_packets([InertialMagPacket.from_raw(i, [0] * 9) for i in range(256)]))
    status.data_seen(1.0)
    status.report(1.0)
    d2 = XimuDecoder()                            # a reconnect: new decoder, totals kept
    status.attach_decoder(d2.stats)
    d2.feed(encode_packets([InertialMagPacket.from_raw(i, [0] * 9) for i in range(256)]))
    d2.feed(b'\x01\x02\x83')                        # one rejected frame
    status.count('reconnects')
    status.data_seen(2.0)
    report = status.report(2.0)
    values = dict(report.values)
    assert values['packets cal_inertial_mag'] == '512'
    assert values['rate cal_inertial_mag (Hz)'] == '256.0'
    assert values['rejected too_short'] == '1' and values['reconnects'] == '1'
    assert report.level == WARN and 'rejected' in report.message
    d2.feed(encode_packets([InertialMagPacket.from_raw(i, [0] * 9) for i in range(128)]))
    status.data_seen(2.5)
    assert status.report(2.5).level == OK          # 256 Hz again, nothing rejected
    assert status.report(4.0).level == ERROR      # silent for longer than data_timeout
    status.set_state('disconnected', 'port vanished')
    report = status.report(4.1)
    assert report.level == ERROR and 'port vanished' in report.message


def test_replay_tick_policy():
    """samples_per_tick 0 is automatic: the pipeline's choice if it made one, else 2 in real
    time and 1 as fast as possible; a tick comes every samples / 2 sample periods at the
    replay rate, or at max_fast_rate ticks a second as fast as possible."""
    assert samples_per_tick(3, 20, 1.0) == 3              # given: it wins
    assert samples_per_tick(0, 20, 1.0) == 20             # the pipeline's
    assert samples_per_tick(0, 0, 1.0) == 2
    assert samples_per_tick(0, 0, 0.0) == 1
    assert tick_period(2, 512.0, 1.0, 1000.0) == pytest.approx(1 / 512)
    assert tick_period(8, 512.0, 1.0, 1000.0) == pytest.approx(4 / 512)
    assert tick_period(8, 512.0, 2.0, 1000.0) == pytest.approx(2 / 512)
    assert tick_period(1, 512.0, 0.0, 1000.0) == pytest.approx(1e-3)
    assert tick_period(1, 512.0, 0.0, 0.0) == 0.0         # no limit: always ready
    assert schedule_lead(512.0, 1.0) == pytest.approx(0.5 / 512)
    assert schedule_lead(256.0, 4.0) == pytest.approx(0.5 / 1024)
    assert schedule_lead(512.0, 0.0) == 0.0


def test_one_process_replay_ticks_once_per_published_estimate():
    # every estimate: at least 8 samples due per tick; else one tick per kept estimate (the
    # tick sends up to 2 * output_every, at a period of output_every samples); capped at 1000
    assert replay_samples_per_tick(1) == 16
    assert replay_samples_per_tick(4) == 16
    assert replay_samples_per_tick(8) == 16
    assert replay_samples_per_tick(10) == 20
    assert replay_samples_per_tick(5000) == 1000
    n = replay_samples_per_tick(10)
    assert tick_period(n, 512.0, 1.0, 1000.0) == pytest.approx(10 / 512)
