"""Bad input to the nodes (issue 13), with real rclpy nodes and real service calls (the
parameter services that `ros2 param set` uses, the calibrator's Trigger services):

* estimator: one Imu stamp far ahead or at 1970 is one time jump, not millions of missed
  samples; frame ids are checked at start-up (exit 2), at run time (refused with a
  reason) and in incoming messages (not used as the TF child);
* driver: its frame ids follow the same rule;
* calibrator: calibration_file is read-only at run time; fit_and_save writes through a
  symlink, keeps an existing file's mode (a new one gets the umask's), creates no folder,
  fsyncs, and says so clearly when every reading was NaN.
"""
from __future__ import annotations

import os
import stat
import subprocess
import sys

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import MagneticField
from std_srvs.srv import Trigger

from ros_helpers import Spinner, wait_for
from test_faults_messages import N, STAMP0_NS, _ns, bench, estimator_rig, imu_message  # noqa: F401
from test_calibrator_node import Bench

from imu_position.calibration import save_calibration
from imu_position.calibration import synthetic as sim
from imu_position.calibration.model import Calibration
from imu_position.frames import MAX_FRAME_ID_LENGTH
from imu_position.nodes.calibrator import CalibratorNode
from imu_position.nodes.driver import DriverNode
from imu_position.nodes.estimator import EstimatorNode

BAD_FRAMES = ['x' * 100_000, 'imu link', '/imu_link', '/odom frame', 'x' * (MAX_FRAME_ID_LENGTH + 1)]


def set_remotely(ctx, node_name, params, timeout=10.0):
    """Set parameters through the node's set_parameters service; the per-parameter results."""
    peer = Node('param_setter', context=ctx)
    try:
        client = AsyncParameterClient(peer, node_name)
        with Spinner(ctx, peer):
            assert client.wait_for_services(timeout_sec=timeout)
            future = client.set_parameters(params)
            assert wait_for(future.done, timeout=timeout)
        return future.result().results
    finally:
        peer.destroy_node()


# ---------------------------------------------------------------------------- estimator stamps
@pytest.mark.parametrize('bad_stamp', ['plus_1e6_s', 'at_1970'])
def test_one_wild_stamp_is_one_time_jump_not_millions_of_missed_samples(rclpy_context, bench,
                                                                         bad_stamp):
    log, _moving, _clean = bench
    at = N // 2
    with estimator_rig(rclpy_context, diagnostics_period=3600.0) as rig:
        for i in range(N):
            ns = _ns(i, log)
            if i == at:
                ns = ns + 10**15 if bad_stamp == 'plus_1e6_s' else 1_000_000_000   # 1970
            rig.send(imu_message(ns, log.gyro[i], log.accel[i]))
        rig.settle()
        rig.wait_outputs(N)
        counters = rig.node.counters
        assert counters['time_jumps'] == 1                   # counted once
        assert counters['input_samples_missed'] == 0         # was 5e8 / 8.7e11
        assert counters['estimates'] == N                    # every sample still estimated
        assert np.isfinite(rig.node._last_estimate.position).all()
        status = rig.node.diagnostics_status()
        values = {kv.key: kv.value for kv in status.values}
        assert values['time_jumps'] == '1' and values['input_samples_missed'] == '0'
        assert status.level == status.WARN and 'time_jumps' in status.message


def test_max_stamp_jump_is_a_parameter_set_at_run_time(rclpy_context, bench):
    log, _moving, _clean = bench
    with estimator_rig(rclpy_context) as rig:
        results = set_remotely(rclpy_context, '/estimator', [Parameter('max_stamp_jump', value=0.5)])
        assert results[0].successful
        assert rig.node.get_parameter('max_stamp_jump').value == 0.5
        for i in range(N):          # a 2 s gap: above the new limit, so a jump
            ns = _ns(i, log) + (2_000_000_000 if i >= N // 2 else 0)
            rig.send(imu_message(ns, log.gyro[i], log.accel[i]))
        rig.settle()
        assert rig.node.counters['time_jumps'] == 1
        assert rig.node.counters['input_samples_missed'] == 0
        bad = set_remotely(rclpy_context, '/estimator', [Parameter('max_stamp_jump', value=0.0)])
        assert not bad[0].successful and 'max_stamp_jump' in bad[0].reason


# ---------------------------------------------------------------------------- frame ids
@pytest.mark.parametrize('name', ['world_frame_id', 'child_frame_id'])
def test_estimator_refuses_a_bad_frame_id_at_run_time(rclpy_context, name):
    node = EstimatorNode(context=rclpy_context)
    try:
        with Spinner(rclpy_context, node):
            before = node.get_parameter(name).value
            for bad in BAD_FRAMES:
                result = set_remotely(rclpy_context, '/estimator', [Parameter(name, value=bad)])[0]
                assert not result.successful and name in result.reason, bad[:20]
                assert len(result.reason) < 300              # no 100 kB echo
                assert node.get_parameter(name).value == before
            ok = set_remotely(rclpy_context, '/estimator', [Parameter(name, value='robot1/imu')])
            assert ok[0].successful
    finally:
        node.destroy_node()


@pytest.mark.parametrize('script, name', [('estimator', 'world_frame_id'),
                                          ('estimator', 'child_frame_id'),
                                          ('driver', 'frame_id'),
                                          ('driver', 'orientation_frame_id')])
@pytest.mark.parametrize('bad', ['x' * 100_000, '/imu link'], ids=['100kB', 'slash_space'])
def test_console_script_exits_2_on_a_bad_frame_id(script, name, bad, tmp_path):
    exe = os.path.join(os.path.dirname(sys.executable), script)
    extra = ['-p', 'port:=loop://', '-p', 'query_device:=false'] if script == 'driver' else []
    proc = subprocess.run([exe, '--ros-args', '-p', f'{name}:={bad}'] + extra,
                          capture_output=True, text=True, timeout=60, cwd=tmp_path)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, proc.stderr[-500:]
    assert len(lines) == 1 and lines[0].startswith(f'{script}: error: ') and name in lines[0]
    assert len(lines[0]) < 400


def test_driver_refuses_a_bad_frame_id_at_run_time(rclpy_context):
    driver = DriverNode(context=rclpy_context, parameter_overrides=[
        Parameter('port', value='loop://'), Parameter('query_device', value=False)])
    try:
        with Spinner(rclpy_context, driver):
            for bad in BAD_FRAMES:
                result = set_remotely(rclpy_context, '/driver', [Parameter('frame_id', value=bad)])
                assert not result[0].successful and 'frame_id' in result[0].reason
            assert driver.get_parameter('frame_id').value == 'imu_link'
    finally:
        driver.destroy_node()


def test_a_bad_incoming_frame_id_is_not_used_as_the_child_frame(rclpy_context, bench):
    log, _moving, _clean = bench
    with estimator_rig(rclpy_context, diagnostics_period=3600.0) as rig:
        for i in range(200):
            msg = imu_message(_ns(i, log), log.gyro[i], log.accel[i])
            if i >= 100:
                msg.header.frame_id = 'bad frame/' + 'x' * 300
            rig.send(msg)
        rig.settle()
        c = rig.node.counters                                 # the samples are still used
        assert wait_for(lambda: c['estimates'] + c['not_estimated'] == 200)
        assert c['estimates'] > 150
        assert rig.node._child_frame() == 'imu_link'          # the last valid one
        assert c['input_frame_ids_refused'] == 100


# ---------------------------------------------------------------------------- calibrator files
def _calibrator(ctx, path, **extra):
    params = {'calibration_file': str(path), 'min_points': 50, 'min_coverage': 0.2, **extra}
    return CalibratorNode(context=ctx, parameter_overrides=[Parameter(k, value=v)
                                                            for k, v in params.items()])


def _collect_and_fit(ctx, node, readings=None):
    """start_collection and fit_and_save through the node's services; readings (T, (N, 3))
    go in through the node's own subscription callback in between."""
    if readings is None:
        log, _ = sim.calibration_session(np.random.default_rng(3), rate=50.0, mag_every=1,
                                         tumble=16.0, rest=1.0, six_faces=False)
        readings = log.mag[np.isfinite(log.mag).all(axis=1)]
    bench = Bench(ctx, node)
    try:
        with Spinner(ctx, node, bench.node):
            assert all(c.wait_for_service(timeout_sec=10.0) for c in bench.clients.values())
            assert bench.call('start_collection').success
            msg = MagneticField()
            for m in readings:
                msg.magnetic_field.x, msg.magnetic_field.y, msg.magnetic_field.z = map(float, m)
                node._on_mag(msg)
            return bench.call('fit_and_save')
    finally:
        bench.node.destroy_node()


def test_calibration_file_cannot_be_changed_at_run_time(rclpy_context, tmp_path):
    unrelated = tmp_path / 'unrelated.txt'
    unrelated.write_text('precious')
    node = _calibrator(rclpy_context, tmp_path / 'cal.yaml')
    try:
        with Spinner(rclpy_context, node):
            result = set_remotely(rclpy_context, '/calibrator',
                                  [Parameter('calibration_file', value=str(unrelated))])[0]
        assert not result.successful and 'read-only' in result.reason
        assert node.get_parameter('calibration_file').value == str(tmp_path / 'cal.yaml')
        reply = _collect_and_fit(rclpy_context, node)
        assert reply.success, reply.message
        assert unrelated.read_text() == 'precious'
        assert (tmp_path / 'cal.yaml').exists()
    finally:
        node.destroy_node()


def test_fit_and_save_keeps_the_mode_writes_through_a_symlink_and_fsyncs(
        rclpy_context, tmp_path, monkeypatch):
    target = tmp_path / 'real' / 'calibration.yaml'
    target.parent.mkdir()
    save_calibration(str(target), Calibration())               # an earlier (identity) one
    os.chmod(target, 0o644)
    link = tmp_path / 'calibration.yaml'
    link.symlink_to(target)
    synced = []
    real_fsync = os.fsync
    monkeypatch.setattr(os, 'fsync', lambda fd: (synced.append(fd), real_fsync(fd))[1])
    node = _calibrator(rclpy_context, link)
    try:
        reply = _collect_and_fit(rclpy_context, node)
        assert reply.success, reply.message
    finally:
        node.destroy_node()
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert 'mag_offset' in target.read_text()
    assert stat.S_IMODE(os.stat(target).st_mode) == 0o644          # was 0600 before
    assert synced                                                  # the data reached the disk
    assert sorted(os.listdir(target.parent)) == ['calibration.yaml']   # no temporary file


def test_a_new_calibration_file_gets_the_umask_mode(rclpy_context, tmp_path):
    path = tmp_path / 'new.yaml'
    node = _calibrator(rclpy_context, path)
    old = os.umask(0o002)
    try:
        reply = _collect_and_fit(rclpy_context, node)
    finally:
        os.umask(old)
        node.destroy_node()
    assert reply.success, reply.message
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o664


def _fit_refused(ctx, node, *needles):
    """A collection and ~/fit_and_save that must fail saying each of `needles`, leaving the
    calibration as it was (identity); the node is destroyed."""
    try:
        reply = _collect_and_fit(ctx, node)
        assert not reply.success
        assert all(n in reply.message for n in needles), reply.message
        assert node.calibration.is_identity()
    finally:
        node.destroy_node()


def test_fit_and_save_creates_no_folder(rclpy_context, tmp_path):
    path = tmp_path / 'no' / 'such' / 'calibration.yaml'
    _fit_refused(rclpy_context, _calibrator(rclpy_context, path), 'does not exist',
                 'calibration unchanged')
    assert os.listdir(tmp_path) == []


def test_nan_only_readings_get_a_message_that_says_so(rclpy_context, tmp_path):
    node = _calibrator(rclpy_context, tmp_path / 'cal.yaml')
    try:
        reply = _collect_and_fit(rclpy_context, node, readings=np.full((300, 3), np.nan))
        assert not reply.success
        assert 'all 300 readings' in reply.message and 'NaN' in reply.message
        assert 'start_collection first' not in reply.message
        values = {kv.key: kv.value for kv in node.diagnostics_status().values}
        assert values['collection_mag_nonfinite'] == '300'
    finally:
        node.destroy_node()
    assert os.listdir(tmp_path) == []


def test_fit_and_save_never_overwrites_a_log_put_where_the_calibration_goes(rclpy_context,
                                                                          tmp_path):
    """Issue 22 item 9, in the node: a .BIN (or a bag file, a CSV export) at calibration_file
    by the time of ~/fit_and_save is not replaced by a YAML file."""
    path = tmp_path / 'calibration.BIN'
    node = _calibrator(rclpy_context, path)            # nothing there at start-up
    here = os.path.dirname(os.path.abspath(__file__))
    log = open(os.path.join(here, 'data', 'ximu', 'straightLine.BIN'), 'rb').read()
    path.write_bytes(log)
    _fit_refused(rclpy_context, node, 'is a log (.BIN)', 'not overwritten')
    assert path.read_bytes() == log and os.listdir(tmp_path) == ['calibration.BIN']


# ---------------------------------------------------------------------------- issue 22: 11, 12
def test_a_stamp_with_nanosec_of_1e9_or_more_is_dropped_and_counted_not_taken_as_later(
        rclpy_context, bench):
    """nanosec >= 1e9 was read as seconds ahead: 1017 missed samples counted and a re-align.
    Now the message is dropped and counted (invalid_stamps), as is such an imu/mag message;
    the others are estimated exactly as without those samples."""
    from imu_position.data import ImuLog
    from imu_position.fusion.batch import run_batch
    log, moving, _clean = bench
    bad = [int(i) for i in moving[::150][:4]]
    with estimator_rig(rclpy_context, diagnostics_period=3600.0) as rig:
        for i in range(N):
            msg = imu_message(_ns(i, log), log.gyro[i], log.accel[i])
            if i in bad:                      # up to uint32's maximum
                msg.header.stamp.nanosec = (msg.header.stamp.nanosec + 1_000_000_000,
                                            1_000_000_000, 2_999_999_999,
                                            2 ** 32 - 1)[bad.index(i)]
            rig.send(msg)
        mag = MagneticField()
        mag.header.stamp.sec, mag.header.stamp.nanosec = 1_700_000_000, 2_500_000_000
        rig.mag_pub.publish(mag)
        rig.settle()
        assert wait_for(lambda: rig.node.counters['mag_messages'] == 1)
        c = rig.node.counters
        assert c['invalid_stamps'] == len(bad) and c['mag_invalid_stamps'] == 1
        # each dropped sample is a hole in the stream, one missed sample (was 1017 missed)
        assert c['input_samples_missed'] == len(bad) and c['time_jumps'] == 0
        assert rig.node._pipeline.stats['realigns'] == 0
        assert c['estimates'] == N - len(bad)
        status = rig.node.diagnostics_status()
        assert status.level == status.WARN and 'invalid_stamps' in status.message
        keep = np.setdiff1d(np.arange(N), bad)
        without = run_batch(ImuLog(t=log.t[keep], gyro=log.gyro[keep], accel=log.accel[keep],
                                   mag=np.full((len(keep), 3), np.nan),
                                   sample_rate=log.sample_rate), mode='live')
        np.testing.assert_allclose(rig.node._last_estimate.position, without.position[-1],
                                   atol=1e-9)


def test_a_bag_stamp_with_nanosec_of_1e9_or_more_is_dropped_and_counted(tmp_path, bench):
    """The bag reader took such a stamp as a second later, too (a sibling of item 11)."""
    import dataclasses
    from imu_position.bag import conversions
    from imu_position.bag.reader import read_imu_bag
    from imu_position.bag.writer import BagWriter
    log, _moving, _clean = bench
    path = tmp_path / 'bad_stamp.mcap'
    with BagWriter(str(path)) as bag:
        for i in range(200):
            msg = conversions.imu_message(_ns(i, log), log.gyro[i], log.accel[i])
            if i == 100:
                stamp = dataclasses.replace(msg.header.stamp,
                                            nanosec=msg.header.stamp.nanosec + 1_000_000_000)
                msg = dataclasses.replace(msg, header=dataclasses.replace(msg.header,
                                                                          stamp=stamp))
            bag.write('/imu/data_raw', _ns(i, log), msg)
    read = read_imu_bag(str(path))
    assert len(read) == 199 and read.meta['invalid_stamps'] == 1
    np.testing.assert_allclose(read.t[99:101], log.t[[99, 101]] - log.t[0], atol=1e-9)


def test_a_steady_slower_stream_is_its_rate_not_losses(rclpy_context, bench):
    """2 s of stamps at 512 Hz, then a real 256 Hz stream: was 256 missed samples a second for
    about 4 s and a WARN. The period follows within RATE_CHANGE_STEPS steps and nothing is
    counted; a real loss after the change is still counted."""
    from imu_position.estimator.stream import RATE_CHANGE_STEPS
    log, _moving, _clean = bench
    fast = list(range(1024))                                  # 2 s at 512 Hz
    slow = list(range(1024, 1024 + 2048, 2))                  # 4 s at 256 Hz
    lost = set(slow[600:603])                                 # 3 samples lost upstream
    rows = fast + [i for i in slow if i not in lost]
    with estimator_rig(rclpy_context, diagnostics_period=3600.0) as rig:
        rig.node.diagnostics_status()                          # the reference report
        for i in rows:
            rig.send(imu_message(_ns(i, log), log.gyro[i], log.accel[i]))
        rig.settle()
        c = rig.node.counters
        assert c['input_rate_changes'] == 1
        assert c['input_samples_missed'] == len(lost)         # was about 1000
        assert c['estimates'] == len(rows)
        values = {kv.key: kv.value for kv in rig.node.diagnostics_status().values}
        assert values['input_samples_missed'] == str(len(lost))
    assert RATE_CHANGE_STEPS <= 16


def test_the_calibrator_collects_no_reading_with_an_invalid_stamp(rclpy_context, tmp_path,
                                                                 bench):
    """A stamp with nanosec >= 1e9 would enter the collection as a time a second or more
    ahead (the fit's sample rate comes from the stamps): counted, not collected, and the
    message still passed on as is (the estimator drops it)."""
    log, _moving, _clean = bench
    node = _calibrator(rclpy_context, tmp_path / 'cal.yaml')
    b = Bench(rclpy_context, node)
    try:
        with Spinner(rclpy_context, node, b.node):
            assert all(c.wait_for_service(timeout_sec=10.0) for c in b.clients.values())
            assert b.call('start_collection').success
            for i in range(100):
                msg = imu_message(_ns(i, log), log.gyro[i], log.accel[i])
                if i % 25 == 3:
                    msg.header.stamp.nanosec = 1_000_000_000 + i
                node._on_imu(msg)
            assert node.invalid_stamps == 4
            assert len(node._collection.inertial) == 96
            stamps = node._collection.inertial.array()[:, 0]
            assert np.all(np.diff(stamps) > 0) and stamps[-1] - stamps[0] < 0.2
            values = {kv.key: kv.value for kv in node.diagnostics_status().values}
            assert values['invalid_stamps'] == '4'
    finally:
        b.node.destroy_node()
        node.destroy_node()
