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
from imu_position.testing.tumbling import FIELD_ENU, tumbling_log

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
    from imu_position.bag.conversions import write_log_bag
    from imu_position.cli import main
    log, _ = tumbling_log(mag_offset=OFFSET)
    write_log_bag(log, tmp_path / 'iron.mcap')
    params = tmp_path / 'p.yaml'
    params.write_text('estimator:\n  ros__parameters:\n    use_magnetometer: true\n')
    assert main(['process', str(tmp_path / 'iron.mcap'), '-o', str(tmp_path / 'o.csv'),
                 '--no-progress', '--params', str(params)]) == 0
    assert 'warning: the magnetometer is not calibrated' in capsys.readouterr().err
    assert main(['process', str(tmp_path / 'iron.mcap'), '-o', str(tmp_path / 'o.csv'),
                 '--no-progress']) == 0               # 6D: the magnetometer is not used
    assert 'not calibrated' not in capsys.readouterr().err


def test_on_broad_no_trial_as_recorded_is_said_and_a_hard_iron_is_on_every_turning_one():
    """The 12 trials, 9D: none as recorded (the phone of 26 and the magnets of 28 and 32
    included); with 20 µT of hard iron added, each trial that turns and is not disturbed (01,
    04, 06, 08, 21, 24, 26) is said, the offset found within 2 µT (26: 4.5); the translations
    (no turn) and the magnets (no sphere) cannot show it."""
    logging.disable(logging.WARNING)
    try:
        said, accepted = {}, {}
        for path in broad.trial_paths():
            trial = broad.load_trial(path)
            for name, t in (('recorded', trial), ('iron', trial.perturbed(mag_offset=OFFSET))):
                log = t.log
                pipe = PositionPipeline({'use_magnetometer': True}, history_limit=0)
                pipe.run_rows(log.t, log.gyro, log.accel, log.mag)
                said[(trial.name[:2], name)] = pipe.field_offset
                if name == 'recorded':          # and VQF took a field on every one
                    accepted[trial.name[:2]] = 'field_accepted_s' in pipe.stats
    finally:
        logging.disable(logging.NOTSET)
    assert not [k for k, v in said.items() if k[1] == 'recorded' and v is not None]
    assert len(accepted) == 12 and all(accepted.values()), accepted
    turning = {'01', '04', '06', '08', '21', '24', '26'}
    for number in turning:
        found = said[(number, 'iron')]
        assert found is not None, number
        # 26's phone is a hard iron of its own, 3.9 µT: below the 10 % that is reported
        assert np.linalg.norm(found.centre - OFFSET) < (4.5e-6 if number == '26' else 2e-6), \
            number
