"""What the VQF engine does with the magnetometer is said (fusion/attitude.py field_state,
estimator/health.py): VQF takes a field only once it has held while the sensor turned faster
than 20 °/s, so a log of slow motion never has one, and its heading follows the field at half
rate; a field that changes is disturbed; readings no Earth field gives are never fed. The node's
/diagnostics and `imu-position process` say which, and when the field was accepted."""
import logging

import numpy as np
import pytest

from imu_position import quaternion as Q
from imu_position.data import ImuLog
from imu_position.estimator import health
from imu_position.fusion.attitude import (FIELD_DISTURBED, FIELD_NONE, FIELD_OK,
                                          FIELD_UNACCEPTED)
from imu_position.fusion.pipeline import PositionPipeline
from imu_position.testing.slow_turns import slow_hand_turn
from imu_position.testing.tumbling import tumbling_log
from process_helpers import process_stderr

NINE_D = {'use_magnetometer': True}


def _blocks_and_samples(log, params=NINE_D):
    blocks = PositionPipeline(params)
    for a in range(0, len(log), 700):
        b = a + 700
        blocks.run_rows(log.t[a:b], log.gyro[a:b], log.accel[a:b], log.mag[a:b])
    one = PositionPipeline(params)
    for s in log.samples():
        one.update(s)
    return blocks, one


def _field_reasons(pipe):
    return [r for r in health.assess(pipe)[1] if 'magnetometer' in r]


def test_a_turning_sensor_has_its_field_accepted_after_five_seconds_of_turning(caplog):
    log, _ = tumbling_log()                   # 2 s still, then turning at 90 deg/s
    with caplog.at_level(logging.INFO, logger='imu_position'):
        blocks, one = _blocks_and_samples(log)
    for pipe in (blocks, one):
        st = pipe.stats
        assert pipe.magnetometer_state == FIELD_OK
        # VQF's low-passed rate passes 20 deg/s within 0.3 s of the start of the turns
        assert 2.0 + 5.0 < st['field_accepted_s'] < 2.0 + 5.0 + 0.5
        assert st['mag_readings_disturbed'] == 0 and st['mag_readings_since_accepted'] > 0
        assert not _field_reasons(pipe)
    assert blocks.stats['field_accepted_s'] == one.stats['field_accepted_s']
    assert blocks.stats['mag_readings_fed'] == one.stats['mag_readings_fed'] == len(log) // 4
    assert sum('field was accepted at t=7.' in r.getMessage() for r in caplog.records) == 2


def test_slow_hand_held_turns_never_have_a_field_accepted_and_are_told_why():
    """27 s at 0.5-1.5 deg/s: VQF's rule keeps the field out (the heading follows it at half
    rate, 18 s); the reason names the rule and the remedy."""
    log, _ = slow_hand_turn(1.0, 0.5, 0, mag_every=2)
    logging.disable(logging.WARNING)
    try:
        blocks, one = _blocks_and_samples(log)
    finally:
        logging.disable(logging.NOTSET)
    for pipe in (blocks, one):
        assert pipe.magnetometer_state == FIELD_UNACCEPTED
        assert 'field_accepted_s' not in pipe.stats
        assert pipe.stats['mag_readings_fed'] == int(np.isfinite(log.mag[:, 0]).sum())
        [said] = _field_reasons(pipe)
        assert 'not accepted yet' in said and 'faster than 20 deg/s' in said
        assert 'time constant 18 s' in said and 'turn the sensor' in said
    # a longer vqf_tau_mag is quoted as it is
    pipe = PositionPipeline({**NINE_D, 'vqf_tau_mag': 12.0})
    logging.disable(logging.WARNING)
    try:
        pipe.run_rows(log.t, log.gyro, log.accel, log.mag)
    finally:
        logging.disable(logging.NOTSET)
    assert 'time constant 24 s' in _field_reasons(pipe)[0]


def test_a_field_that_changes_after_it_was_accepted_is_said_to_be_disturbed():
    """A magnet fixed in the world from 15 s on (30 µT east: norm +18 %, dip -16°) takes the
    field past VQF's 10 % and 10°; a new one needs 20 s of turning to be taken, and the log
    ends before."""
    log, truth = tumbling_log()
    mag = log.mag.copy()
    late = np.flatnonzero((log.t >= 15.0) & np.isfinite(mag[:, 0]))
    for i in late:
        mag[i] += Q.rotate_inverse(tuple(truth[i]), (30e-6, 0.0, 0.0))
    changed = ImuLog(log.t, log.gyro, log.accel, mag, log.sample_rate)
    blocks, one = _blocks_and_samples(changed)
    for pipe in (blocks, one):
        assert pipe.magnetometer_state == FIELD_DISTURBED
        st = pipe.stats
        assert st['field_accepted_s'] < 15.0
        # nearly every reading from 15 s on, none before
        assert 0.9 * len(late) < st['mag_readings_disturbed'] <= len(late)
        [said] = _field_reasons(pipe)
        assert 'disturbed field' in said and 'up to 60 s' in said


def test_readings_no_earth_field_gives_are_never_fed_and_are_said():
    log, _ = tumbling_log()
    saturated = ImuLog(log.t, log.gyro, log.accel, log.mag * 5.0, log.sample_rate)  # 240 µT
    logging.disable(logging.WARNING)
    try:
        pipe = PositionPipeline(NINE_D)
        pipe.run_rows(saturated.t, saturated.gyro, saturated.accel, saturated.mag)
    finally:
        logging.disable(logging.NOTSET)
    assert pipe.magnetometer_state == FIELD_NONE and 'mag_readings_fed' not in pipe.stats
    [said] = _field_reasons(pipe)
    assert 'no plausible reading' in said


@pytest.mark.parametrize('slow, expected', [
    (False, "the magnetometer's field was accepted at 7."),
    (True, "warning: the magnetometer's field is not accepted yet")])
def test_process_says_when_the_field_was_accepted_or_that_it_never_was(tmp_path, capsys, slow,
                                                                       expected):
    log = slow_hand_turn(1.0, 0.5, 0, mag_every=2)[0] if slow else tumbling_log()[0]
    err = process_stderr(log, tmp_path, capsys)
    assert expected in err
    if not slow:
        assert '0 of the ' in err and '(0 %) read disturbed' in err
    # 6D: nothing about the magnetometer
    assert "magnetometer's field" not in process_stderr(log, tmp_path, capsys, False)
