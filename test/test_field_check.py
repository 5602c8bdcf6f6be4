"""The live hard-iron check (calibration/field_check.py): a magnetometer in use whose readings
lie on a sphere off zero is said to be uncalibrated, in /diagnostics' reasons and by
`imu-position process`; a calibrated one, a disturbed one and one that never turns are not."""
import logging

import numpy as np
import pytest

from imu_position import broad
from imu_position.calibration.field_check import OFFSET_PREFIX, FieldCheck
from imu_position.estimator import health
from imu_position.fusion.pipeline import PositionPipeline
from imu_position.testing.tumbling import FIELD_ENU, drifting_field, tumbling_log
from process_helpers import process_stderr

OFFSET = np.array([15e-6, -10e-6, 8e-6])        # T: a hard iron, 20 µT


def _said(pipe):
    return [r for r in health.assess(pipe)[1] if r.startswith(OFFSET_PREFIX)]


@pytest.mark.parametrize('offset, found', [(OFFSET, True), (OFFSET / 4, True),
                                           ((0.0, 0.0, 0.0), False)])
def test_an_offset_sphere_is_found_and_a_centred_one_is_not(offset, found):
    log, _ = tumbling_log(mag_offset=offset)
    check = FieldCheck()
    check.add(log.mag)
    if not found:
        assert check.offset is None
        return
    assert check.offset is not None
    np.testing.assert_allclose(check.offset.centre, offset, atol=0.3e-6)
    assert check.offset.radius == pytest.approx(np.linalg.norm(FIELD_ENU), rel=0.01)


def test_an_offset_larger_than_the_field_is_found_about_its_own_centre():
    """A magnet attached to the sensor can move the sphere beyond zero (BROAD trial 32: 58 µT
    on a 44 µT field): the readings' directions from zero then stay within a cone, which never
    fills the cells a fit needs. The cells move to a robust fit's centre and fill about it; the
    readings of an earlier sphere (a calibrated minute before the magnet) are left out."""
    field = np.linalg.norm(FIELD_ENU)
    big = np.array([0.3, -0.5, 1.2]) * 1.5 * field / np.linalg.norm([0.3, -0.5, 1.2])
    log, _ = tumbling_log(seconds=60.0, mag_offset=big)
    d = log.mag[np.isfinite(log.mag).all(axis=1)]
    d = d / np.linalg.norm(d, axis=1)[:, None]
    assert (d @ (big / np.linalg.norm(big))).min() > 0.7     # a cone of 45° about the offset
    check = FieldCheck()
    check.add(log.mag)
    assert check.offset is not None and check.offset.hard_iron
    np.testing.assert_allclose(check.offset.centre, big, atol=0.5e-6)
    assert check.offset.radius == pytest.approx(field, rel=0.01)
    before, _ = tumbling_log(seconds=30.0, seed=1)              # calibrated, then the magnet
    later = FieldCheck()
    later.add(np.vstack([before.mag, log.mag]))
    np.testing.assert_allclose(later.offset.centre, big, atol=0.5e-6)


@pytest.mark.parametrize('amplitude, seed', [(15e-6, 0), (15e-6, 2), (60e-6, 3)])
def test_a_disturbance_that_drifts_with_the_sensors_place_is_not_taken_for_a_hard_iron(
        amplitude, seed):
    """A calibrated sensor carried through a field that changes with its place (a disturbance
    of the given amplitude, drifting over a minute, from 30 s on): over a tenth of the cells
    the readings lie on a sphere for a while, so a robust fit there finds an offset (tried:
    taken off, the heading went 6.9 -> 11.7° RMS, 6.1 -> 24.4°, 14.7 -> 33.1°). Only sound
    fits are taken off, and nothing is here."""
    log, _ = tumbling_log(seconds=120.0, seed=seed)
    log.mag += drifting_field(log.t, amplitude, seed)
    assert not [fit for _, fit in FieldCheck().add(log.mag) if fit.hard_iron]
    pipe = PositionPipeline({'use_magnetometer': True}, history_limit=0)
    pipe.run_rows(log.t, log.gyro, log.accel, log.mag)
    assert pipe.hard_iron_removed_t is None


def test_an_offset_still_taken_off_after_the_readings_left_its_sphere_is_said_so():
    """A magnet (1.5 times the field) on a sensor with 20 µT of hard iron of its own, removed
    at 40 s: the readings leave the magnet's sphere, whose offset stays taken off until a fit
    shows where they lie now. Meanwhile /diagnostics says that, not that they lie on it; once
    the next sound fit finds the 20 µT, it says that one."""
    field = np.linalg.norm(FIELD_ENU)
    big = np.array([0.3, -0.5, 1.2]) * 1.5 * field / np.linalg.norm([0.3, -0.5, 1.2])
    log, _ = tumbling_log(seconds=90.0, mag_offset=OFFSET)
    log.mag[log.t < 40.0] += big
    pipe = PositionPipeline({'use_magnetometer': True}, history_limit=0)
    early = log.t < 50.0
    pipe.run_rows(log.t[early], log.gyro[early], log.accel[early], log.mag[early])
    assert pipe._field_check.departures == 1 and pipe.field_offset is None
    np.testing.assert_allclose(pipe._attitude.hard_iron, OFFSET + big, atol=1e-6)
    [said] = _said(pipe)
    assert 'its readings lay on a sphere centred' in said
    assert 'the readings have left that sphere since, and it stays taken off' in said
    late = ~early
    pipe.run_rows(log.t[late], log.gyro[late], log.accel[late], log.mag[late])
    np.testing.assert_allclose(pipe._attitude.hard_iron, OFFSET, atol=0.5e-6)
    [said] = _said(pipe)
    assert 'its readings lie on a sphere centred 19.7 uT' in said and 'left' not in said


def test_each_sound_fit_is_returned_with_the_row_of_the_reading_that_completed_it():
    """Rows index what add() was given, NaN rows (no reading) included, however it is cut."""
    from imu_position.calibration.field_check import REFIT
    log, _ = tumbling_log(mag_offset=OFFSET)          # a reading every 4th row
    readings = np.flatnonzero(np.isfinite(log.mag).all(axis=1))
    whole = FieldCheck().add(log.mag)
    fits = list(readings[REFIT - 1::REFIT])          # the first has too few directions
    assert len(whole) >= 2 and [row for row, _ in whole] == fits[len(fits) - len(whole):]
    cut, check = [], FieldCheck()
    for a in range(0, len(log), 333):
        cut += [(a + row, offset) for row, offset in check.add(log.mag[a:a + 333])]
    assert [row for row, _ in cut] == [row for row, _ in whole]
    np.testing.assert_array_equal(cut[-1][1].centre, whole[-1][1].centre)
    assert all(offset.hard_iron for _, offset in whole)
    centred, _ = tumbling_log()
    fits = FieldCheck().add(centred.mag)        # sound, and nothing to take off
    assert fits and not any(offset.hard_iron for _, offset in fits)


def _heading_errors(q, truth):
    """deg: the heading of each estimate against the truth's (both sensor -> ENU)."""
    def yaw(qs):
        w, x, y, z = qs.T
        return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.degrees(np.abs(np.angle(np.exp(1j * (yaw(q) - yaw(truth))))))


def test_a_hard_iron_is_taken_off_the_heading_from_the_reading_after_its_fit_and_said(caplog):
    """9D with 20 µT of hard iron: once the check has fitted it, the readings VQF gets lose it
    from the next one on, a sample at a time as in blocks; the heading that followed the
    offset field comes back to the truth, and the warning says it is taken off. Off: only said."""
    log, truth = tumbling_log(seconds=40.0, mag_offset=OFFSET)
    params = {'use_magnetometer': True}
    with caplog.at_level(logging.WARNING, logger='imu_position'):
        blocks = PositionPipeline(params)
        q_blocks = np.vstack([blocks.run_rows(log.t[a:a + 700], log.gyro[a:a + 700],
                                              log.accel[a:a + 700], log.mag[a:a + 700])[:, 3:7]
                              for a in range(0, len(log), 700)])
    assert sum('taken off the readings the heading uses from t=' in r.getMessage()
               for r in caplog.records) == 1          # logged once, when it begins
    one = PositionPipeline(params)
    q_one = np.array([one.update(s).orientation for s in log.samples()])
    np.testing.assert_allclose(q_one, q_blocks, atol=1e-12)
    first_fit = FieldCheck().add(log.mag)[0][0]
    assert blocks.hard_iron_removed_t == one.hard_iron_removed_t == log.t[first_fit]
    np.testing.assert_allclose(blocks.field_fit.centre, OFFSET, atol=0.3e-6)
    kept = PositionPipeline({**params, 'mag_hard_iron_correction': False})
    q_kept = kept.run_rows(log.t, log.gyro, log.accel, log.mag)[:, 3:7]
    assert kept.hard_iron_removed_t is None
    last = log.t > log.t[-1] - 10.0
    assert np.sqrt(np.mean(_heading_errors(q_blocks, truth)[last] ** 2)) < 2.0
    assert np.sqrt(np.mean(_heading_errors(q_kept, truth)[last] ** 2)) > 10.0
    [said] = _said(blocks)
    assert f'taken off the readings the heading uses since t={log.t[first_fit]:.1f} s' in said
    assert 'calibrate it' in said
    [said_kept] = _said(kept)
    assert 'taken off' not in said_kept and 'calibrate it' in said_kept


def test_a_calibration_applied_while_running_withdraws_the_offset_taken_off(caplog):
    """The calibrator node's ~/fit_and_save applies a calibration at once: the readings the
    estimator gets lose the hard iron it was taking off. They leave the fitted sphere, the check
    starts over on the readings as they now are, finds them centred, and nothing is taken off
    any more: the heading is right again, and the warning goes. Their magnitude alone is the
    field's once more, so that is judged on a tenth of the cells (PROVISIONAL: withdrawn at
    46.9 s, where the sound fit comes at 54.7 s), and logged, and VQF keeps the field it took
    (it was learnt on the readings with the offset off): the heading is never more than 3° RMS
    off in any 5 s (measured 1.7°; 7.3° when the withdrawal waited for a sound fit and VQF
    started its field over)."""
    log, truth = tumbling_log(seconds=75.0, mag_offset=OFFSET)
    switch = log.t >= 30.0                      # calibrated from 30 s on
    log.mag[switch] -= OFFSET
    with caplog.at_level(logging.INFO, logger='imu_position'):
        pipe = PositionPipeline({'use_magnetometer': True})
        q = np.vstack([pipe.run_rows(log.t[a:a + 700], log.gyro[a:a + 700],
                                     log.accel[a:a + 700], log.mag[a:a + 700])[:, 3:7]
                       for a in range(0, len(log), 700)])
    [withdrawn] = [m for m in (r.getMessage() for r in caplog.records)
                   if 'no longer taken off' in m]
    assert 'the hard iron of 19.7 uT is no longer taken off, from t=' in withdrawn
    one = PositionPipeline({'use_magnetometer': True})         # a sample at a time: the same
    np.testing.assert_allclose([one.update(s).orientation for s in log.samples()], q,
                               atol=1e-12)
    assert pipe.hard_iron_removed_t is not None and pipe.hard_iron_removed_t < 30.0
    assert pipe._field_check.departures == one._field_check.departures == 1
    assert pipe.field_fit is not None and not pipe.field_fit.hard_iron
    assert pipe._attitude.hard_iron == (0.0, 0.0, 0.0)
    assert pipe._attitude.field_accepted_t < 30.0
    last = log.t > log.t[-1] - 10.0
    assert np.sqrt(np.mean(_heading_errors(q, truth)[last] ** 2)) < 2.0
    errors = _heading_errors(q, truth)
    for a in np.arange(30.0, log.t[-1] - 5.0, 5.0):
        window = (log.t >= a) & (log.t < a + 5.0)
        assert np.sqrt(np.mean(errors[window] ** 2)) < 3.0, a
    assert not _said(pipe)


def test_a_calibration_that_leaves_an_offset_below_the_reported_one_withdraws_it_too():
    """Calibrated upstream 30 s in, but 4.3 µT (9 % of the field, below the 10 % that is said
    and taken off) left: the sphere the check then fits is sound and small, so nothing is taken
    off any more (the 20 µT taken off before would now be wrong by 16 µT), and nothing said."""
    log, _ = tumbling_log(seconds=75.0, mag_offset=OFFSET)
    left = np.array([0.0, 0.0, 4.3e-6])
    log.mag[log.t >= 30.0] += left - OFFSET
    pipe = PositionPipeline({'use_magnetometer': True})
    pipe.run_rows(log.t, log.gyro, log.accel, log.mag)
    assert pipe.hard_iron_removed_t is not None and pipe._field_check.departures == 1
    assert pipe.field_fit is not None and not pipe.field_fit.hard_iron
    np.testing.assert_allclose(pipe.field_fit.centre, left, atol=0.5e-6)
    assert pipe._attitude.hard_iron == (0.0, 0.0, 0.0) and not _said(pipe)


def test_a_few_corrupt_readings_do_not_make_the_readings_leave_their_sphere():
    """A spike of 1e30 T after the fit, or 24 of them (fewer than half of any window of 64
    binned readings): the cells are kept and the offset stays taken off; 100 in a row is a
    change, and the cells start over."""
    log, _ = tumbling_log(seconds=40.0, mag_offset=OFFSET)
    readings = np.flatnonzero(np.isfinite(log.mag).all(axis=1))
    for spikes, departed in ((1, 0), (24, 0), (100, 1)):
        mag = log.mag.copy()
        mag[readings[-500:-500 + 4 * spikes:4]] = 1e30      # binned ones
        pipe = PositionPipeline({'use_magnetometer': True})
        pipe.run_rows(log.t, log.gyro, log.accel, mag)
        assert pipe._field_check.departures == departed, spikes
        assert pipe._attitude.hard_iron != (0.0, 0.0, 0.0)   # kept until a fit says otherwise


def test_a_sensor_that_never_turns_cannot_show_an_offset_and_is_not_said_to():
    """At one attitude a hard iron reads as another field direction: nothing to see."""
    log, _ = tumbling_log(mag_offset=OFFSET, turning=False)
    pipe = PositionPipeline({'use_magnetometer': True})
    pipe.run_rows(log.t, log.gyro, log.accel, log.mag)
    assert pipe.field_offset is None and not _said(pipe)


def test_the_pipeline_says_it_a_sample_at_a_time_and_in_blocks_and_only_with_the_magnetometer():
    log, _ = tumbling_log(mag_offset=OFFSET)
    blocks = PositionPipeline({'use_magnetometer': True})
    for a in range(0, len(log), 500):
        blocks.run_rows(log.t[a:a + 500], log.gyro[a:a + 500], log.accel[a:a + 500],
                        log.mag[a:a + 500])
    one = PositionPipeline({'use_magnetometer': True})
    for s in log.samples():
        one.update(s)
    np.testing.assert_array_equal(blocks.field_offset.centre, one.field_offset.centre)
    np.testing.assert_allclose(one.field_offset.centre, OFFSET, atol=0.3e-6)
    for pipe in (blocks, one):
        [said] = _said(pipe)
        size = np.linalg.norm(pipe.field_offset.centre) * 1e6
        assert f'centred {size:.1f} uT off zero' in said and 'calibrate it' in said
    six = PositionPipeline()
    six.run_rows(log.t, log.gyro, log.accel, log.mag)
    assert six.field_offset is None and not _said(six)


def test_process_warns_at_the_end_of_a_run(tmp_path, capsys):
    log, _ = tumbling_log(mag_offset=OFFSET)
    assert 'warning: the magnetometer is not calibrated' in process_stderr(log, tmp_path, capsys)
    err = process_stderr(log, tmp_path, capsys, use_magnetometer=False)   # 6D: not used
    assert 'not calibrated' not in err and 'could not be checked' not in err


@pytest.mark.parametrize('turning, said', [(True, 'was checked on its readings'),
                                           (False, 'could not be checked')])
def test_process_says_whether_the_calibration_could_be_checked(tmp_path, capsys, turning, said):
    """9D with a calibrated magnetometer: a run that turned says it was checked; one that never
    turned (a vehicle turning about one axis is no better) says it could not be, and why."""
    log, _ = tumbling_log(turning=turning)
    err = process_stderr(log, tmp_path, capsys)
    assert said in err and 'not calibrated' not in err
    if not turning:
        assert 'covered 0 % of the field\'s directions, 30 % needed' in err


def test_on_broad_only_the_attached_magnet_is_said_and_a_hard_iron_is_on_every_turning_one():
    """The 12 trials, 9D. As recorded only trial 32 is said: its magnet, attached for a minute
    (35-97 s), is a hard iron of 58 µT on the 44 µT field, found at 61-65 s and taken off
    while it is there, and no longer once it is removed (9D 4.33°; 7.47° before it was found,
    VQF 7.67°; from 100 s to the end, the final rest included, 0.9° RMS, where keeping the
    magnet's offset gave 4.8°: VQF rejected the field for 60 s, then took a wrong one; VQF
    alone 4.0°); the phone of 26
    and the stationary magnet of 28 are not. With 20 µT of hard iron added, each trial that
    turns and is not disturbed (01, 04, 06, 08, 21, 24, 26) is said, the offset found within
    2 µT (26: 4.5); the translations (no turn) and 28's magnet (no sphere) cannot show it.
    Where it is found it is taken off (28's too, found before its magnet; 32's with its magnet
    at first, alone once the magnet is gone): from 30 s after that the 9D error is within 1°
    of the trial's as recorded (measured: -1.0 to +0.6°; 14-52° when it is not taken off)."""
    logging.disable(logging.WARNING)
    try:
        said, accepted, removed, q, taken_off_at_end = {}, {}, {}, {}, set()
        trials = [broad.load_trial(path) for path in broad.trial_paths()]
        for trial in trials:
            for name, t in (('recorded', trial), ('iron', trial.perturbed(mag_offset=OFFSET))):
                log = t.log
                pipe = PositionPipeline({'use_magnetometer': True}, history_limit=0)
                key = (trial.name[:2], name)
                q[key] = pipe.run_rows(log.t, log.gyro, log.accel, log.mag)[:, 3:7]
                said[key] = pipe.field_offset
                removed[key] = pipe.hard_iron_removed_t
                if any(pipe._attitude.hard_iron):
                    taken_off_at_end.add(key)
                if name == 'recorded':          # and VQF took a field on every one
                    accepted[trial.name[:2]] = 'field_accepted_s' in pipe.stats
    finally:
        logging.disable(logging.NOTSET)
    # the magnet of 32 is said while it is attached and withdrawn once it is removed
    assert not [k for k, v in said.items() if k[1] == 'recorded' and v is not None]
    assert [k for k, v in removed.items() if k[1] == 'recorded' and v is not None] == \
        [('32', 'recorded')]
    assert 55.0 < removed[('32', 'recorded')] < 75.0
    assert ('32', 'recorded') not in taken_off_at_end
    magnet = [t for t in trials if t.name.startswith('32')][0]
    assert broad.errors(q[('32', 'recorded')], magnet)['total_rmse_deg'] < 4.5
    after = broad.BroadTrial(magnet.name, magnet.log, magnet.quat, magnet.position,
                             magnet.log.t > 100.0)
    assert broad.errors(q[('32', 'recorded')], after)['total_rmse_deg'] < 1.5
    assert len(accepted) == 12 and all(accepted.values()), accepted
    taken_off = {k[0] for k, v in removed.items() if k[1] == 'iron' and v is not None}
    assert taken_off == {'01', '04', '06', '08', '21', '24', '26', '28', '32'}
    for trial in trials:
        number = trial.name[:2]
        if number not in taken_off:
            continue
        late = broad.BroadTrial(trial.name, trial.log, trial.quat, trial.position,
                                trial.movement & (trial.log.t > removed[(number, 'iron')] + 30))
        iron, recorded = (broad.errors(q[(number, k)], late)['total_rmse_deg']
                          for k in ('iron', 'recorded'))
        assert iron < recorded + 1.0, (number, iron, recorded)
    turning = {'01', '04', '06', '08', '21', '24', '26'}
    for number in turning:
        found = said[(number, 'iron')]
        assert found is not None, number
        # 26's phone is a hard iron of its own, 3.9 µT: below the 10 % that is reported
        assert np.linalg.norm(found.centre - OFFSET) < (4.5e-6 if number == '26' else 2e-6), \
            number
