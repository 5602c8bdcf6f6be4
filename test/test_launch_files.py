"""The launch files: valid for `ros2 launch` on Jazzy, checked as far as this machine allows.

launch/launch_ros are not installable here, so the files are parsed (ast) and their
references checked against the package: executables, config files, sample bags,
declared arguments, the parameters they set, remappings and the play command line.
Where launch_ros is importable (a real Jazzy install) generate_launch_description()
is also called.
"""
import ast
import importlib.util
import os

import pytest

from imu_position.calibration.config import CALIBRATOR_PARAMETERS
from imu_position.cli import build_parser
from imu_position.driver.config import DRIVER_PARAMETERS

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LAUNCH_DIR = os.path.join(REPO, 'launch')
PIPELINE = os.path.join(LAUNCH_DIR, 'pipeline.launch.py')
REPLAY = os.path.join(LAUNCH_DIR, 'replay.launch.py')


def parse(path):
    with open(path, encoding='utf-8') as f:
        return ast.parse(f.read(), filename=path)


def calls(tree, name):
    """Every call of `name(...)` (a plain name or an attribute)."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            called = f.id if isinstance(f, ast.Name) else getattr(f, 'attr', None)
            if called == name:
                out.append(node)
    return out


def kwarg(call, name):
    for kw in call.keywords:
        if kw.arg == name:
            return kw.value
    return None


def const(node):
    return node.value if isinstance(node, ast.Constant) else None


def console_scripts():
    tree = parse(os.path.join(REPO, 'setup.py'))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and ' = ' in node.value:
            names.add(node.value.split(' = ')[0].strip())
    return names


def declared_arguments(tree):
    out = {}
    for call in calls(tree, 'DeclareLaunchArgument'):
        name = const(call.args[0])
        default = kwarg(call, 'default_value')
        out[name] = const(default) if default is not None else None
    return out


def used_configurations(tree):
    return {const(c.args[0]) for c in calls(tree, 'LaunchConfiguration')}


def node_calls(tree, package='PACKAGE'):
    """Node(...) calls of this package (package=PACKAGE), by executable."""
    return {const(kwarg(c, 'executable')): c for c in calls(tree, 'Node')
            if getattr(kwarg(c, 'package'), 'id', None) == package
            or const(kwarg(c, 'package')) == package}


def assigned_dict_keys(tree, name):
    """Keys of the dict literal assigned to `name`."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and any(getattr(t, 'id', None) == name
                                                for t in node.targets):
            return {const(k) for k in node.value.keys}
    return set()


def parameter_dict_keys(node_call):
    keys = set()
    params = kwarg(node_call, 'parameters')
    for element in getattr(params, 'elts', []):
        if isinstance(element, ast.Dict):
            keys |= {const(k) for k in element.keys}
    return keys


@pytest.mark.parametrize('path', [PIPELINE, REPLAY])
def test_parses_and_is_standard(path):
    tree = parse(path)
    funcs = [n.name for n in tree.body if isinstance(n, ast.FunctionDef)]
    assert 'generate_launch_description' in funcs
    imported = {a.module.split('.')[0] for a in ast.walk(tree) if isinstance(a, ast.ImportFrom)}
    imported |= {a.names[0].name.split('.')[0] for a in ast.walk(tree) if isinstance(a, ast.Import)}
    # nothing of our own; ament_index_python (rviz2 present?) comes with every ROS install
    assert imported <= {'launch', 'launch_ros', 'shutil', 'os', 'importlib', 'ament_index_python'}
    # every LaunchConfiguration refers to a declared argument
    assert used_configurations(tree) <= set(declared_arguments(tree))
    # installed by setup.py (glob launch/*.launch.py)
    with open(os.path.join(REPO, 'setup.py'), encoding='utf-8') as f:
        assert "glob('launch/*.launch.py')" in f.read()


@pytest.mark.parametrize('path', [PIPELINE, REPLAY])
def test_referenced_executables_and_files_exist(path):
    tree = parse(path)
    scripts = console_scripts()
    for exe in node_calls(tree):
        assert exe in scripts, f'{exe} is not a console script of setup.py'
    for call in calls(tree, 'ExecutableInPackage'):
        assert const(call.args[0]) in scripts
    # config/<name>.yaml and bags/<name> named in PathJoinSubstitution([..., 'config', name])
    for call in calls(tree, 'PathJoinSubstitution'):
        parts = [const(e) for e in call.args[0].elts[1:]]
        if None in parts:
            continue
        assert os.path.exists(os.path.join(REPO, *parts)), parts
    for call in calls(tree, '_config'):
        assert os.path.isfile(os.path.join(REPO, 'config', const(call.args[0])))


def test_pipeline_arguments_parameters_and_remappings():
    tree = parse(PIPELINE)
    args = declared_arguments(tree)
    for name in ('source', 'port', 'baudrate', 'log_file', 'rate_factor', 'calibration_file',
                 'driver_params', 'calibrator_params', 'estimator_params', 'device', 'host',
                 'tcp_port', 'udp_port'):
        assert name in args
    nodes = node_calls(tree)
    assert set(nodes) == {'driver', 'calibrator', 'estimator', 'pipeline'}
    driver_specs = {s.name: s for s in DRIVER_PARAMETERS}
    set_by_launch = parameter_dict_keys(nodes['driver']) | assigned_dict_keys(tree, 'driver_values')
    assert {'source', 'log_file', 'loop', 'wait_for_subscribers', 'wait_for_topic',
            'wait_for_subscribers_timeout', 'pace_topic'} <= set_by_launch
    assert set_by_launch <= set(driver_specs)
    # the launch defaults are the driver's own defaults
    for name in ('source', 'port', 'log_file', 'device', 'host'):
        assert args[name] == driver_specs[name].default
    for name in ('tcp_port', 'udp_port'):       # x-IMU3 Wi-Fi
        assert int(args[name]) == driver_specs[name].default
    device_choices = [const(e) for e in kwarg(
        [c for c in calls(tree, 'DeclareLaunchArgument') if const(c.args[0]) == 'device'][0],
        'choices').elts]
    assert device_choices == list(driver_specs['device'].choices)
    assert float(args['rate_factor']) == driver_specs['rate_factor'].default
    assert int(args['baudrate']) == driver_specs['baudrate'].default
    source_choices = [const(e) for e in kwarg(
        [c for c in calls(tree, 'DeclareLaunchArgument') if const(c.args[0]) == 'source'][0],
        'choices').elts]
    assert sorted(source_choices) == sorted(driver_specs['source'].choices)
    calibrator_specs = {s.name: s for s in CALIBRATOR_PARAMETERS}
    assert parameter_dict_keys(nodes['calibrator']) <= set(calibrator_specs)
    assert args['calibration_file'] == calibrator_specs['calibration_file'].default
    # the estimator listens to what the calibrator publishes
    remaps = {(const(t.elts[0]), const(t.elts[1]))
              for t in kwarg(nodes['estimator'], 'remappings').elts}
    assert remaps == {('imu/data_raw', 'imu/calibrated/data_raw'),
                      ('imu/mag', 'imu/calibrated/mag')}
    with open(os.path.join(REPO, 'imu_position', 'nodes', 'calibrator.py'), encoding='utf-8') as f:
        calibrator_source = f.read()
    for _, topic in remaps:
        assert f"'{topic}'" in calibrator_source


def test_pipeline_replay_waits_loops_paces_profiles_and_runs_in_one_process():
    tree = parse(PIPELINE)
    args = declared_arguments(tree)
    driver_specs = {s.name: s for s in DRIVER_PARAMETERS}
    assert args['loop'] == 'false' and driver_specs['loop'].default is False
    assert args['pace_topic'] == driver_specs['pace_topic'].default == ''
    assert int(args['wait_for_subscribers']) == 1          # the calibrator on imu/data_raw
    # readiness is DDS matching link by link (test/test_launch_chain.py), not a graph wait
    assert args['wait_for_topic'] == '' and float(args['wait_timeout']) >= 60
    assert args['shutdown_when_done'] == 'true'
    calibrator_keys = {s.name for s in CALIBRATOR_PARAMETERS}
    assert {'wait_for_subscribers', 'wait_for_subscribers_timeout'} <= calibrator_keys
    assert args['single_process'] == 'false' and args['profile'] == '' and args['rviz'] == 'false'
    nodes = node_calls(tree)
    # the one process takes the three nodes' parameter files and the pipeline's own
    elements = kwarg(nodes['pipeline'], 'parameters').elts
    files = [getattr(e, 'args', [None])[0] for e in elements if isinstance(e, ast.Call)]
    assert [const(f) for f in files if isinstance(f, ast.Constant)] == [
        'driver_params', 'calibrator_params', 'estimator_params', 'pipeline.yaml']
    # the profile before the estimator's file, as for the estimator of three processes
    keys = [const(e.keys[0]) if isinstance(e, ast.Dict) else const(e.args[0])
            for e in elements[:4]]
    assert keys == ['driver_params', 'calibrator_params', 'motion_profile', 'estimator_params']
    assert kwarg(nodes['pipeline'], 'name') is None     # the nodes keep their own names


@pytest.mark.parametrize('path', [PIPELINE, REPLAY])
def test_rviz_is_optional_and_its_config_is_installed(path):
    tree = parse(path)
    assert declared_arguments(tree)['rviz'] == 'false'
    rviz_nodes = node_calls(tree, package='rviz2')
    assert set(rviz_nodes) == {'rviz2'}
    source = open(path, encoding='utf-8').read()
    # one WARNING line when rviz2 is missing: test/test_launch_chain.py runs it
    assert "get_package_prefix('rviz2')" in source and '.warning(' in source
    assert "'rviz', 'imu_position.rviz'" in source
    with open(os.path.join(REPO, 'setup.py'), encoding='utf-8') as f:
        assert "glob('rviz/*.rviz')" in f.read()


def test_rviz_config_shows_pose_paths_orientation_and_tf():
    import yaml
    with open(os.path.join(REPO, 'rviz', 'imu_position.rviz'), encoding='utf-8') as f:
        config = yaml.safe_load(f)
    manager = config['Visualization Manager']
    assert manager['Global Options']['Fixed Frame'] == 'odom'
    displays = {d['Class']: d for d in manager['Displays']}
    topics = {d['Class']: d.get('Topic', {}).get('Value') for d in manager['Displays']}
    assert topics['rviz_default_plugins/Pose'] == '/pose'
    assert topics['rviz_default_plugins/Path'] == '/path'            # the corrected history
    assert topics['rviz_default_plugins/Odometry'] == '/odom'        # the live trail
    assert topics['rviz_imu_plugin/Imu'] == '/imu/data'
    assert 'rviz_default_plugins/TF' in displays
    # the path is latched: the display must ask for transient local to get it on start
    assert displays['rviz_default_plugins/Path']['Topic']['Durability Policy'] == 'Transient Local'


def _ros2_bag_available_function():
    tree = parse(REPLAY)
    func = [n for n in tree.body if isinstance(n, ast.FunctionDef)
            and n.name == 'ros2_bag_available'][0]
    namespace = {}
    exec('import importlib.util\nimport shutil\n' + ast.unparse(func), namespace)
    return namespace['ros2_bag_available']


def test_replay_uses_ros2_bag_only_when_the_bag_verb_exists(tmp_path, monkeypatch):
    available = _ros2_bag_available_function()
    # a `ros2` command without ros2bag/rosbag2_py (ros2cli alone): not enough
    fake = tmp_path / 'ros2'
    fake.write_text('#!/bin/sh\nexit 0\n')
    fake.chmod(0o755)
    monkeypatch.setenv('PATH', str(tmp_path) + os.pathsep + os.environ.get('PATH', ''))
    have_modules = all(importlib.util.find_spec(m) is not None for m in ('ros2bag', 'rosbag2_py'))
    assert available() is have_modules
    monkeypatch.setenv('PATH', str(tmp_path / 'nothing'))
    assert available() is False
    tree = parse(REPLAY)
    default = [c for c in calls(tree, 'DeclareLaunchArgument')
               if const(c.args[0]) == 'use_ros2_bag'][0]
    assert 'ros2_bag_available' in ast.unparse(kwarg(default, 'default_value'))


def test_replay_player_command_is_accepted_by_imu_position_play():
    tree = parse(REPLAY)
    args = declared_arguments(tree)
    assert {'bag', 'rate', 'use_ros2_bag', 'estimator_params', 'player_wait_timeout'} <= set(args)
    processes = calls(tree, 'ExecuteProcess')
    assert len(processes) == 2
    conditions = {kwarg(p, 'condition').func.id for p in processes}
    assert conditions == {'IfCondition', 'UnlessCondition'}    # exactly one player runs
    ours = [p for p in processes if isinstance(kwarg(p, 'cmd').elts[0], ast.Call)][0]
    sample = {'bag': os.path.join(REPO, 'bags', 'paper_bench'), 'rate': '1.0', 'wait': '120.0'}
    argv = []
    for element in kwarg(ours, 'cmd').elts[1:]:
        argv.append(const(element) if isinstance(element, ast.Constant)
                    else sample[element.id])
    parsed = build_parser('play').parse_args(argv)
    assert parsed.command == 'play' and parsed.topics == ['/imu/data_raw', '/imu/mag']
    ros2 = [p for p in processes if p is not ours][0]
    assert [const(e) for e in kwarg(ros2, 'cmd').elts[:3]] == ['ros2', 'bag', 'play']


class _ProcessIO:
    """What OnProcessIO hands its callbacks: the text of a process's output, as bytes."""

    def __init__(self, text: str):
        self.text = text.encode()


def test_ros2_bag_play_starts_once_when_the_estimator_is_ready():
    tree = parse(REPLAY)
    func = [n for n in tree.body if isinstance(n, ast.FunctionDef)
            and n.name == 'start_once_when_ready'][0]
    ready = [n for n in tree.body if isinstance(n, ast.Assign)
             and getattr(n.targets[0], 'id', None) == 'READY_LINE'][0]
    namespace = {}
    exec(ast.unparse(ready) + '\n' + ast.unparse(func), namespace)
    # the line the estimator really logs once its subscriptions exist
    with open(os.path.join(REPO, 'imu_position', 'nodes', 'estimator.py'), encoding='utf-8') as f:
        assert f'"{namespace["READY_LINE"]} ' in f.read().replace("f\"", '"')
    player = object()
    start = namespace['start_once_when_ready'](player)
    assert start(_ProcessIO('[INFO] [estimator]: loading the compiled estimator kernel')) is None
    assert start(_ProcessIO("[INFO] [estimator]: estimating in world frame 'odom' (...)")) == [player]
    assert start(_ProcessIO("[INFO] [estimator]: estimating in world frame 'odom'")) is None
    assert start() is None                      # the timeout after the start: nothing more
    late = namespace['start_once_when_ready'](player)
    assert late() == [player] and late(_ProcessIO('estimating in world frame')) is None
    # wired: both output streams of the estimator, and the timeout, reach the same callback;
    # the ros2 bag player is started by them only (not listed in the description itself)
    assert len(calls(tree, 'OnProcessIO')) == 1
    io = calls(tree, 'OnProcessIO')[0]
    assert {ast.unparse(kwarg(io, k)) for k in ('on_stdout', 'on_stderr')} == {'start_ros2_bag'}
    assert ast.unparse(kwarg(io, 'target_action')) == 'estimator'
    description = calls(tree, 'LaunchDescription')[0]
    assert 'ros2_bag' not in {getattr(e, 'id', None) for e in ast.walk(description)}


@pytest.mark.skipif(importlib.util.find_spec('launch_ros') is None,
                    reason='launch_ros is not installable here (no ROS apt repository); '
                           'the ast checks above stand in for it')
@pytest.mark.parametrize('path', [PIPELINE, REPLAY])
def test_generate_launch_description(path):
    from launch import LaunchDescription
    spec = importlib.util.spec_from_file_location('launch_file', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert isinstance(module.generate_launch_description(), LaunchDescription)


@pytest.mark.parametrize('path', [PIPELINE, REPLAY])
def test_profile_argument_reaches_the_estimator_before_its_params_file(path):
    """profile:=NAME is the estimator's motion_profile; the default params file sets none of the
    keys a profile presets (else the preset would never apply)."""
    from imu_position.fusion.profiles import PROFILES, profile_values
    from imu_position.parameters import load_ros_parameters_yaml
    tree = parse(path)
    [profile] = [c for c in calls(tree, 'DeclareLaunchArgument') if const(c.args[0]) == 'profile']
    assert const(kwarg(profile, 'default_value')) == ''
    choices = [const(e) for e in kwarg(profile, 'choices').elts]
    assert set(choices) == {''} | set(PROFILES)
    [estimator] = [c for c in calls(tree, 'Node') if const(kwarg(c, 'executable')) == 'estimator']
    first = kwarg(estimator, 'parameters').elts[0]
    assert isinstance(first, ast.Dict) and const(first.keys[0]) == 'motion_profile'
    default = load_ros_parameters_yaml(os.path.join(REPO, 'config', 'estimator_launch.yaml'),
                                       'estimator')
    for name in PROFILES:
        assert not set(profile_values(name)) & set(default), name
