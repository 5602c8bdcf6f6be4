"""Parameter faults, for every parameter of every node: each invalid value is refused with
a reason naming the parameter, at start-up (one ParameterError, which the console scripts
print as one line) and at run time (a failed SetParametersResult), and a change of several
parameters with one bad value applies none of them."""
import pytest
from rclpy.parameter import Parameter

from imu_position.calibration.config import CALIBRATOR_PARAMETERS
from imu_position.driver.config import DRIVER_PARAMETERS
from imu_position.fusion.config import ESTIMATOR_PARAMETERS
from imu_position.estimator.config import NODE_PARAMETERS
from imu_position.nodes.calibrator import CalibratorNode
from imu_position.nodes.driver import DriverNode
from imu_position.nodes.estimator import EstimatorNode
from imu_position.parameters import ParameterError
from imu_position.testing.faults import invalid_values

# node class, its specs, start-up values that keep it self-contained, one valid run-time change
NODES = {
    'driver': (DriverNode, DRIVER_PARAMETERS, {'port': 'loop://', 'query_device': False},
               ('gyro_stddev', 0.01)),
    'calibrator': (CalibratorNode, CALIBRATOR_PARAMETERS, {'calibration_file': ''},
                   ('min_coverage', 0.5)),
    'estimator': (EstimatorNode, tuple(ESTIMATOR_PARAMETERS) + tuple(NODE_PARAMETERS), {},
                  ('alpha', 0.9)),
}


def _make(ctx, name, extra=()):
    cls, _, base, _ = NODES[name]
    overrides = [Parameter(k, value=v) for k, v in base.items()] + list(extra)
    return cls(context=ctx, parameter_overrides=overrides)


def _cases(name):
    _, specs, _, _ = NODES[name]
    return [(s, v) for s in specs for v in invalid_values(s)]


@pytest.mark.parametrize('name', NODES)
def test_every_invalid_start_up_value_is_one_parameter_error(rclpy_context, name):
    cases = _cases(name)
    assert len(cases) >= 2 * len(NODES[name][1])        # every parameter is exercised
    accepted = []
    for spec, bad in cases:
        try:
            node = _make(rclpy_context, name, [Parameter(spec.name, value=bad)])
        except ParameterError as exc:
            message = str(exc)
            assert spec.name in message and '\n' not in message, message
            continue
        accepted.append((spec.name, bad))
        node.destroy_node()
    assert accepted == []


@pytest.mark.parametrize('name', NODES)
def test_every_invalid_run_time_value_is_refused_and_nothing_is_half_applied(
        rclpy_context, name):
    _, specs, _, (good_name, good_value) = NODES[name]
    node = _make(rclpy_context, name)
    try:
        before = {s.name: node.get_parameter(s.name).value for s in specs}
        assert before[good_name] != good_value
        applied = []
        for spec, bad in _cases(name):
            if spec.name == good_name:
                continue
            result = node.set_parameters_atomically(
                [Parameter(good_name, value=good_value), Parameter(spec.name, value=bad)])
            if result.successful:
                applied.append((spec.name, bad))
                node.set_parameters([Parameter(good_name, value=before[good_name])])
                continue
            assert result.reason, (spec.name, bad)
            after = {s.name: node.get_parameter(s.name).value for s in specs}
            assert after == before, f'{spec.name}={bad!r} half-applied'
        assert applied == []
        # the valid change alone is accepted (so the refusals above were about the bad value)
        assert node.set_parameters_atomically([Parameter(good_name, value=good_value)]).successful
        assert node.get_parameter(good_name).value == good_value
    finally:
        node.destroy_node()


@pytest.mark.parametrize('name', NODES)
def test_read_only_parameters_refuse_run_time_changes(rclpy_context, name):
    _, specs, _, _ = NODES[name]
    read_only = [s for s in specs if s.read_only]
    node = _make(rclpy_context, name)
    try:
        for spec in read_only:
            before = node.get_parameter(spec.name).value
            result = node.set_parameters([Parameter(spec.name, value=spec.default)])[0]
            assert not result.successful and result.reason, spec.name
            assert node.get_parameter(spec.name).value == before
    finally:
        node.destroy_node()


def test_inconsistent_sets_are_refused_as_a_whole(rclpy_context):
    driver = _make(rclpy_context, 'driver')
    estimator = _make(rclpy_context, 'estimator')
    try:
        # each value is in range; together they contradict the cross checks
        result = driver.set_parameters_atomically(
            [Parameter('reconnect_backoff_min', value=20.0), Parameter('gyro_stddev', value=0.01)])
        assert not result.successful and 'reconnect_backoff' in result.reason
        assert driver.get_parameter('reconnect_backoff_min').value == 0.5
        assert driver.get_parameter('gyro_stddev').value == 0.0035
        result = estimator.set_parameters_atomically(
            [Parameter('zupt', value=False), Parameter('alpha', value=0.9)])
        assert not result.successful and 'zupt' in result.reason
        assert estimator.get_parameter('zupt').value is True
        assert estimator.get_parameter('alpha').value != 0.9
    finally:
        driver.destroy_node()
        estimator.destroy_node()


@pytest.mark.parametrize('script, argument', [
    ('estimator', 'alpha:=5.0'), ('driver', 'queue_depth:=0'),
    ('calibrator', 'min_points:=abc')])
def test_console_script_prints_one_line_for_a_bad_start_up_value(script, argument, tmp_path):
    import os
    import subprocess
    import sys
    exe = os.path.join(os.path.dirname(sys.executable), script)
    proc = subprocess.run([exe, '--ros-args', '-p', argument, '-p', 'calibration_file:=""'
                           if script == 'calibrator' else 'use_sim_time:=false'],
                          capture_output=True, text=True, timeout=60, cwd=tmp_path)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and lines[0].startswith(f'{script}: error: '), proc.stderr
    assert argument.split(':=')[0] in lines[0]


# ---------------------------------------------------------------------------- issue 22: 5, 6, 7, 13
SCRIPTS = ('estimator', 'driver', 'calibrator', 'pipeline')
# start-up values that keep each script self-contained (no device, no calibration file)
SELF_CONTAINED = {'estimator': [], 'driver': ['-p', 'port:=loop://', '-p', 'query_device:=false'],
                  'calibrator': ['-p', 'calibration_file:=""'],
                  'pipeline': ['-p', 'port:=loop://', '-p', 'query_device:=false',
                               '-p', 'calibration_file:=""']}


def _script(name):
    import os
    import sys
    return os.path.join(os.path.dirname(sys.executable), name)


def _start(name, args, tmp_path):
    import subprocess
    return subprocess.Popen([_script(name), '--ros-args'] + args + SELF_CONTAINED[name],
                            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)


def _one_error_line(proc, name, timeout=60):
    """Exit 2, one line: a hang (rcl parsing a huge file, a FIFO) fails as a timeout."""
    import subprocess
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert proc.returncode == 2, err
    assert len(lines) == 1 and lines[0].startswith(f'{name}: error: '), err
    return lines[0]


def _params_file(tmp_path, kind):
    path = tmp_path / f'{kind}.yaml'
    if kind == 'list':
        path.write_text('- estimator\n- alpha: 0.5\n')
    elif kind == 'scalar':
        path.write_text('42\n')
    elif kind == 'outside_ros__parameters':
        path.write_text('estimator:\n  alpha: 0.5\n')
    elif kind == 'malformed':
        path.write_text('estimator:\n  ros__parameters: [1, 2\n')
    elif kind == 'duplicate':
        path.write_text('/**:\n  ros__parameters:\n    alpha: 0.5\n    alpha: 0.9\n')
    elif kind == 'fifo':
        import os
        os.mkfifo(path)
    return path


@pytest.mark.parametrize('name', SCRIPTS)
@pytest.mark.parametrize('kind, needle', [
    ('list', 'a YAML list, not a mapping of node names'),
    ('scalar', 'a YAML int'),
    ('outside_ros__parameters', 'outside ros__parameters'),
    ('malformed', 'not valid YAML: line 3'),
    ('duplicate', "duplicate key 'alpha'"),
    ('missing', 'no such file'),
    ('fifo', 'is a pipe or FIFO, not a regular file')])
def test_a_bad_params_file_is_one_line_before_rcl_reads_it(tmp_path, name, kind, needle):
    """A list or a missing file was a 22-line RCLError traceback (item 6), a FIFO a hang at
    start (item 7); a duplicate key silently kept the last value."""
    path = _params_file(tmp_path, kind)
    line = _one_error_line(_start(name, ['--params-file', str(path)], tmp_path), name)
    assert f'--params-file {path}' in line and needle in line, line


def _huge_params_file(path, keys=1_850_000):
    with open(path, 'w') as f:
        f.write('estimator:\n  ros__parameters:\n')
        for i in range(0, keys, 1000):
            f.write(''.join(f'    key_{j}: {j}.0\n' for j in range(i, min(i + 1000, keys))))


def test_a_50_mb_params_file_is_refused_at_once_not_parsed_for_minutes(tmp_path):
    """1.85 M keys (48 MB) kept rcl busy for 12+ minutes, deaf to SIGINT and SIGTERM
    (item 5). Refused by its size before rclpy.init; the timeout bounds the wait only."""
    path = tmp_path / 'huge.yaml'
    _huge_params_file(path)
    line = _one_error_line(_start('estimator', ['--params-file', str(path)], tmp_path),
                           'estimator')
    assert 'far too large for a parameter file' in line and 'huge.yaml' in line


def test_the_largest_params_file_allowed_still_stops_on_sigterm(tmp_path):
    """Just under the 1 MiB bound (about 40 000 names, each unknown to the node): the node
    starts, says which names it ignores, and stops on SIGTERM (exit 0)."""
    import signal
    from imu_position.safe_yaml import MAX_FILE_BYTES
    path = tmp_path / 'large.yaml'
    _huge_params_file(path, keys=40_000)
    assert 0.8 * MAX_FILE_BYTES < path.stat().st_size < MAX_FILE_BYTES
    proc = _start('estimator', ['--params-file', str(path)], tmp_path)
    lines = _read_until(proc, 'ignoring unknown parameters')
    proc.send_signal(signal.SIGTERM)
    _, rest = proc.communicate(timeout=60)
    assert proc.returncode == 0, lines + rest.splitlines()
    warning = next(ln for ln in lines if 'ignoring unknown parameters' in ln)
    assert 'key_0, key_1' in warning and '(40000 names)' in warning


def _read_until(proc, needle, timeout=60):
    """stderr lines of a running script until one holds `needle` (bounded)."""
    import threading
    lines, found = [], threading.Event()

    def read():
        for line in proc.stderr:
            lines.append(line.rstrip('\n'))
            if needle in line:
                found.set()
                return
    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    if not found.wait(timeout):
        proc.kill()
        proc.communicate()
        raise AssertionError(f'no line with {needle!r} in {timeout} s: {lines}')
    return lines


@pytest.mark.parametrize('name', ['estimator', 'pipeline'])
def test_unknown_parameter_names_are_warned_about_known_ones_are_not(tmp_path, name):
    """`estimator --ros-args -p no_such_param:=3` started without a word (item 13), as did a
    typo in a params file. A wildcard section may hold other nodes' names (a shared file):
    only names no node of the package declares are warned about there."""
    import signal
    path = tmp_path / 'params.yaml'
    path.write_text('estimator:\n  ros__parameters:\n    alpha: 0.5\n    alpah: 0.5\n'
                    '/**:\n  ros__parameters:\n    log_file: ""\n    use_sim_time: false\n'
                    '    tipo: 1\n'
                    'driver:\n  ros__parameters:\n    frame_id: imu_link\n')
    proc = _start(name, ['--params-file', str(path), '-p', 'no_such_param:=3',
                         '-p', 'qos_overrides./imu/data_raw.subscription.depth:=100'], tmp_path)
    lines = _read_until(proc, 'given with -p')
    proc.send_signal(signal.SIGINT)
    _, rest = proc.communicate(timeout=60)
    assert proc.returncode == 0, lines + rest.splitlines()
    warnings = [ln for ln in lines + rest.splitlines() if 'ignoring unknown parameters' in ln]
    assert len(warnings) == 2, warnings
    assert warnings[0].endswith(f'ignoring unknown parameters in {path}: alpah, tipo '
                                '(no node here declares them: a typo?)')
    assert 'given with -p: no_such_param (' in warnings[1]


@pytest.mark.parametrize('name', SCRIPTS)
def test_the_shipped_parameter_files_give_no_warning(tmp_path, name):
    import glob
    import os
    from imu_position.ros_arguments import check_ros_arguments, package_parameter_names
    from imu_position.nodes.estimator import PARAMETER_NAMES
    from imu_position.estimator.pipeline import PIPELINE_PARAMETERS
    nodes = {'estimator': PARAMETER_NAMES['estimator'],
             'driver': [s.name for s in DRIVER_PARAMETERS],
             'calibrator': [s.name for s in CALIBRATOR_PARAMETERS],
             'pipeline': [s.name for s in PIPELINE_PARAMETERS]}
    here = os.path.join(os.path.dirname(__file__), '..', 'config')
    files = sorted(glob.glob(os.path.join(here, '*.yaml')) +
                   glob.glob(os.path.join(here, 'profiles', '*.yaml')))
    assert len(files) >= 9
    if name != 'pipeline':            # a node's own files (the pipeline takes all of them)
        files = [f for f in files if os.path.basename(f).startswith(name)
                 or (name == 'estimator' and 'profiles' in f)]
    mine = nodes if name == 'pipeline' else {name: nodes[name]}
    for path in files:
        assert check_ros_arguments(['x', '--ros-args', '--params-file', path], mine,
                                   package_parameter_names()) == [], path
    # another node's file, or a node name with a typo: nothing in it applies, and it says so
    other = os.path.join(here, 'pipeline.yaml' if name != 'pipeline' else 'driver.yaml')
    if name != 'pipeline':
        warnings = check_ros_arguments(['x', '--ros-args', '--params-file', other], mine,
                                       package_parameter_names())
        assert len(warnings) == 1 and warnings[0].startswith(f'nothing in {other} applies')


def test_an_absurd_accel_matrix_stops_the_calibrator_in_one_line(tmp_path):
    """Issue 22 item 3, in the node: accel_matrix 1000 x identity (every sample 9800 m/s^2 at
    rest) at start-up, from -p or a calibration file."""
    from imu_position.calibration import save_calibration
    from imu_position.calibration.model import Calibration
    import numpy as np
    thousand = '[1000.0,0.0,0.0,0.0,1000.0,0.0,0.0,0.0,1000.0]'
    proc = _start('calibrator', ['-p', f'accel_matrix:={thousand}'], tmp_path)
    assert 'accel_matrix' in _one_error_line(proc, 'calibrator')
    path = save_calibration(str(tmp_path / 'cal.yaml'), Calibration(accel_matrix=1000 * np.eye(3)))
    import subprocess
    proc = subprocess.Popen([_script('calibrator'), '--ros-args', '-p',
                             f'calibration_file:={path}'], cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    line = _one_error_line(proc, 'calibrator')
    assert 'accel_matrix' in line and 'not 9.8' in line
