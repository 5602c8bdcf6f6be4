"""The ROS-free pieces of issue 13: the strict YAML reader, atomic outputs and the frame id
rule. The command-line rows are in test_faults_input.py, the node rows in
test_faults_nodes_input.py."""
from __future__ import annotations

import os
import stat
import time

import pytest

from imu_position.calibration import CalibrationError, load_calibration
from imu_position.errors import InputError
from imu_position.frames import MAX_FRAME_ID_LENGTH, FrameIdCheck, frame_id_problem
from imu_position.io.outputs import (AtomicFile, OutputSet, check_output_file,
                                     make_output_dir)
from imu_position.parameters import ParameterError, load_ros_parameters_yaml
from imu_position.safe_yaml import MAX_FILE_BYTES, YamlFileError, load_yaml_file, parse_yaml
from imu_position.testing.faults import alias_bomb


# ---------------------------------------------------------------------------- YAML
def test_an_alias_bomb_is_refused_at_once_with_the_line(tmp_path):
    path = tmp_path / 'bomb.yaml'
    path.write_text(alias_bomb())
    start = time.monotonic()
    with pytest.raises(ParameterError) as info:
        load_ros_parameters_yaml(str(path), 'estimator')
    assert time.monotonic() - start < 2.0
    message = str(info.value)
    assert str(path) in message and 'line 1' in message and 'anchor' in message
    assert '\n' not in message and len(message) < 300


def test_an_alias_alone_is_refused_too():
    with pytest.raises(YamlFileError, match=r'f.yaml: line 1, column 4: YAML alias \*x'):
        parse_yaml('a: *x\n', 'f.yaml')


def test_a_duplicate_key_names_both_lines(tmp_path):
    path = tmp_path / 'dup.yaml'
    path.write_text('estimator:\n  ros__parameters:\n    alpha: 0.5\n    beta: 1.0\n'
                    '    alpha: 0.9\n')
    with pytest.raises(ParameterError, match=r"line 5, column 5: duplicate key 'alpha' "
                                             r'\(first at line 3\)'):
        load_ros_parameters_yaml(str(path), 'estimator')


def test_a_duplicate_node_section_is_refused(tmp_path):
    path = tmp_path / 'dup.yaml'
    path.write_text('estimator:\n  ros__parameters:\n    alpha: 0.5\n'
                    'estimator:\n  ros__parameters:\n    alpha: 0.9\n')
    with pytest.raises(ParameterError, match="line 4.*duplicate key 'estimator'"):
        load_ros_parameters_yaml(str(path), 'estimator')


def test_merge_keys_are_refused():
    with pytest.raises(YamlFileError, match='merge keys'):
        parse_yaml('a:\n  <<: {b: 1}\n', 'f.yaml')


def test_deep_nesting_is_refused_not_a_recursion_error():
    with pytest.raises(YamlFileError, match='nested more than'):
        parse_yaml('[' * 100_000, 'deep.yaml')


def test_plain_yaml_still_loads(tmp_path):
    path = tmp_path / 'ok.yaml'
    path.write_text('/**:\n  ros__parameters:\n    alpha: 0.1\nestimator:\n  ros__parameters:\n'
                    '    alpha: 0.5\n    list: [1.0, 2.0]\n    text: "a: b"\n')
    assert load_ros_parameters_yaml(str(path), 'estimator') == {
        'alpha': 0.5, 'list': [1.0, 2.0], 'text': 'a: b'}


def test_an_oversized_file_is_refused_before_it_is_read(tmp_path):
    path = tmp_path / 'huge.yaml'
    path.write_bytes(b'# padding\n' * (MAX_FILE_BYTES // 10 + 1))
    with pytest.raises(YamlFileError, match='too large'):
        load_yaml_file(str(path))


def test_a_calibration_file_with_an_alias_or_a_duplicate_key_is_refused(tmp_path):
    path = tmp_path / 'cal.yaml'
    path.write_text('calibrator:\n  ros__parameters:\n    gyro_bias: &b [0.0, 0.0, 0.0]\n'
                    '    accel_bias: *b\n')
    with pytest.raises(CalibrationError, match=r'cal.yaml: line 3.*anchor &b'):
        load_calibration(str(path))
    path.write_text('calibrator:\n  ros__parameters:\n    gyro_bias: [0.0, 0.0, 0.0]\n'
                    '    gyro_bias: [0.1, 0.0, 0.0]\n')
    with pytest.raises(CalibrationError, match="line 4.*duplicate key 'gyro_bias'"):
        load_calibration(str(path))


def test_a_missing_calibration_file_is_still_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_calibration(str(tmp_path / 'none.yaml'))


# ---------------------------------------------------------------------------- outputs
def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_a_new_file_gets_the_umask_mode(tmp_path):
    old = os.umask(0o027)
    try:
        with AtomicFile(str(tmp_path / 'new.txt')) as f:
            f.write('x')
    finally:
        os.umask(old)
    assert _mode(tmp_path / 'new.txt') == 0o640


def test_an_existing_file_keeps_its_mode(tmp_path):
    path = tmp_path / 'kept.txt'
    path.write_text('old')
    os.chmod(path, 0o604)
    with AtomicFile(str(path)) as f:
        f.write('new')
    assert path.read_text() == 'new' and _mode(path) == 0o604


def test_a_symlink_is_written_through_to_its_target(tmp_path):
    target = tmp_path / 'real.txt'
    target.write_text('old')
    link = tmp_path / 'link.txt'
    link.symlink_to(target)
    with AtomicFile(str(link)) as f:
        f.write('new')
    assert link.is_symlink() and target.read_text() == 'new'


def test_a_failed_write_leaves_the_old_file_and_no_temporary_file(tmp_path):
    path = tmp_path / 'keep.txt'
    path.write_text('old')
    with pytest.raises(RuntimeError):
        with AtomicFile(str(path)) as f:
            f.write('half')
            raise RuntimeError('disk on fire')
    assert path.read_text() == 'old' and os.listdir(tmp_path) == ['keep.txt']


def test_the_data_is_fsynced_before_the_rename(tmp_path, monkeypatch):
    calls = []
    real_fsync, real_replace = os.fsync, os.replace
    # spies that call through: the real fsync and rename still run
    monkeypatch.setattr(os, 'fsync', lambda fd: (calls.append('fsync'), real_fsync(fd))[1])
    monkeypatch.setattr(os, 'replace', lambda a, b: (calls.append('replace'),
                                                     real_replace(a, b))[1])
    with AtomicFile(str(tmp_path / 'f.txt')) as f:
        f.write('data')
    assert calls[:2] == ['fsync', 'replace'] and calls.count('fsync') >= 2   # file, then folder


def test_an_output_set_commits_all_or_nothing(tmp_path):
    with pytest.raises(ValueError):
        with OutputSet() as outputs:
            outputs.open(str(tmp_path / 'a.csv')).write('a')
            outputs.open(str(tmp_path / 'b.png'), binary=True).write(b'b')
            raise ValueError('plot failed')
    assert os.listdir(tmp_path) == []
    with OutputSet() as outputs:
        outputs.open(str(tmp_path / 'a.csv')).write('a')
        outputs.open(str(tmp_path / 'b.png'), binary=True).write(b'b')
    assert sorted(os.listdir(tmp_path)) == ['a.csv', 'b.png']


def test_output_checks_refuse_inputs_links_and_missing_folders(tmp_path):
    log = tmp_path / 'log.BIN'
    log.write_bytes(b'\x00')
    with pytest.raises(InputError, match='is the input'):
        check_output_file(str(log), [str(log)])
    (tmp_path / 'alias.BIN').symlink_to(log)
    with pytest.raises(InputError, match='is the input'):
        check_output_file(str(tmp_path / 'alias.BIN'), [str(log)])
    os.link(log, tmp_path / 'hard.BIN')
    with pytest.raises(InputError, match='is the input'):
        check_output_file(str(tmp_path / 'hard.BIN'), [str(log)])
    with pytest.raises(InputError, match='does not exist'):
        check_output_file(str(tmp_path / 'no' / 'out.csv'))
    with pytest.raises(InputError, match='is a directory'):
        check_output_file(str(tmp_path))
    assert not (tmp_path / 'no').exists()


def test_make_output_dir_creates_one_level_only(tmp_path):
    assert make_output_dir(str(tmp_path / 'one'))
    assert not make_output_dir(str(tmp_path / 'one'))
    with pytest.raises(InputError, match='does not exist'):
        make_output_dir(str(tmp_path / 'a' / 'b'))
    assert not (tmp_path / 'a').exists()


# ---------------------------------------------------------------------------- frame ids
@pytest.mark.parametrize('frame', ['imu_link', 'odom', 'robot1/imu_link', 'a', '2d_lidar',
                                   'x' * MAX_FRAME_ID_LENGTH])
def test_valid_frame_ids(frame):
    assert frame_id_problem(frame) is None


@pytest.mark.parametrize('frame, needle', [
    ('', 'empty'), ('/imu_link', 'start with "/"'), ('imu link', 'spaces'),
    (' imu_link', 'spaces'), ('imu_link\n', 'spaces'), ('x' * 100_000, 'too long'),
    ('imu_link/', 'end with'), ('a//b', '//'), ('imu-link', "'-'"), ('imu.link', "'.'"),
    ('imu_ünk', "'ü'"), ('imu\x00link', 'letters, digits')])
def test_invalid_frame_ids_say_why(frame, needle):
    problem = frame_id_problem(frame)
    assert problem is not None and needle in problem and len(problem) < 120


def test_frame_id_check_remembers_the_last_verdict():
    check = FrameIdCheck()
    assert check.problem('imu_link') is None
    assert 'spaces' in check.problem('imu link')
    assert 'spaces' in check.problem('imu link')
    assert check.problem('imu_link') is None
