"""The README's commands run as written (issue 21 item 1), so that the README cannot rot.

Every ```bash block of README.md is taken. A block whose first line is '# needs a ROS 2 Jazzy
install' names `ros2 launch`, `ros2 run`, `ros2 bag` and colcon commands, which need what PyPI
cannot install here: each is checked instead (the launch file is described with its arguments
by test/launch_stand_in.py, which refuses an unknown argument or a value outside its choices;
an executable is a console script and each -p a parameter it declares; each path exists).
Every other block runs in bash, as a user runs it after the quick start, from a copy of the
repository root (its inputs linked, a fresh out/), with the venv on PATH as the README says;
the quick-start block itself is the demo's and CI's (test/test_demo.py, .ci/run).
"""
import os
import re
import shlex
import subprocess
import sys

import pytest

import launch_stand_in

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN_DIR = os.path.dirname(sys.executable)
ROS_MARK = '# needs a ROS 2 Jazzy install'
QUICK_START = {'./scripts/demo.sh', './scripts/test.sh'}


def bash_blocks():
    with open(os.path.join(REPO, 'README.md'), encoding='utf-8') as f:
        text = f.read()
    return re.findall(r'^```bash\n(.*?)^```', text, re.M | re.S)


def commands(block):
    """The block's command lines, without comments."""
    out = []
    for line in block.splitlines():
        line = line.split('  #')[0].strip() if not line.lstrip().startswith('#') else ''
        if line:
            out.append(line)
    return out


def ros_blocks():
    return [b for b in bash_blocks() if b.startswith(ROS_MARK)]


def runnable_blocks():
    blocks = [b for b in bash_blocks() if not b.startswith(ROS_MARK)]
    return [b for b in blocks if {c.split()[0] for c in commands(b)} - QUICK_START]


def test_the_readme_has_both_kinds_of_block():
    assert any(set(commands(b)) == QUICK_START for b in bash_blocks())   # the quick start
    assert len(ros_blocks()) >= 2 and len(runnable_blocks()) >= 2


@pytest.fixture(scope='module')
def user_root(tmp_path_factory):
    """A copy of the repository root as a user has it after the quick start: the inputs and the
    venv linked, no out/ yet."""
    root = tmp_path_factory.mktemp('clone')
    for name in ('bags', 'test', 'config', 'launch', 'scripts', 'docs', '.venv'):
        os.symlink(os.path.join(REPO, name), root / name)
    return root


@pytest.mark.parametrize('index', range(len(runnable_blocks())))
def test_each_readme_command_runs_as_written(user_root, index):
    block = runnable_blocks()[index]
    script = 'set -euo pipefail\n' + '\n'.join(commands(block)) + '\n'
    env = {k: v for k, v in os.environ.items() if k != 'VIRTUAL_ENV'}
    env['PATH'] = '/usr/bin:/bin'              # nothing of the venv until the block puts it there
    if 'source .venv/bin/activate' not in block:
        script = 'source .venv/bin/activate && source scripts/ros-env.sh\n' + script
    done = subprocess.run(['bash', '-c', script], cwd=user_root, env=env, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, f'{block}\nstdout:\n{done.stdout}\nstderr:\n{done.stderr}'
    assert 'Traceback' not in done.stderr


def test_the_venv_line_puts_imu_position_on_path(user_root):
    line = next(c for b in runnable_blocks() for c in commands(b) if '.venv/bin/activate' in c)
    done = subprocess.run(['bash', '-c', f'{line} && command -v imu-position && '
                           'echo "$ROS_AUTOMATIC_DISCOVERY_RANGE"'], cwd=user_root,
                          env={'PATH': '/usr/bin:/bin', 'HOME': os.environ.get('HOME', '/')},
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split()[-1] == 'LOCALHOST'


def _console_scripts():
    with open(os.path.join(REPO, 'setup.py'), encoding='utf-8') as f:
        return set(re.findall(r"'([\w-]+) = imu_position", f.read()))


def _node_parameters(executable):
    from imu_position.calibration.config import CALIBRATOR_PARAMETERS
    from imu_position.driver.config import DRIVER_PARAMETERS
    from imu_position.fusion.config import ESTIMATOR_PARAMETERS
    from imu_position.estimator.config import NODE_PARAMETERS
    from imu_position.estimator.pipeline import PIPELINE_PARAMETERS
    specs = {'driver': DRIVER_PARAMETERS, 'calibrator': CALIBRATOR_PARAMETERS,
             'estimator': tuple(ESTIMATOR_PARAMETERS) + tuple(NODE_PARAMETERS)}
    specs['pipeline'] = (tuple(PIPELINE_PARAMETERS) + tuple(specs['driver'])
                         + tuple(specs['calibrator']) + tuple(specs['estimator']))
    return {s.name for s in specs[executable]}


def test_each_ros_command_names_what_exists():
    seen = set()
    for block in ros_blocks():
        for line in commands(block):
            for command in line.split('&&'):
                words = shlex.split(command)
                if words[:2] == ['ros2', 'launch']:
                    assert words[2] == 'imu_position', line
                    arguments = dict(w.split(':=', 1) for w in words[4:])
                    launch_stand_in.describe(os.path.join(REPO, 'launch', words[3]), arguments,
                                             share=REPO, bin_dir=BIN_DIR)
                    for value in arguments.values():
                        if value.startswith(('bags/', 'config/')):
                            assert os.path.exists(os.path.join(REPO, value)), line
                elif words[:2] == ['ros2', 'run']:
                    assert words[2] == 'imu_position' and words[3] in _console_scripts(), line
                    names = _node_parameters(words[3])
                    for i, word in enumerate(words):
                        if word == '-p':
                            assert words[i + 1].split(':=')[0] in names, line
                        if word == '--params-file':
                            local = words[i + 1].replace('src/imu_position/', '')
                            assert os.path.isfile(os.path.join(REPO, local)), line
                elif words[:3] == ['ros2', 'bag', 'play']:
                    assert os.path.isfile(os.path.join(REPO, words[3], 'metadata.yaml')), line
                seen.add(tuple(words[:2]))
    assert {('ros2', 'launch'), ('ros2', 'run'), ('ros2', 'bag')} <= seen


def test_docs_state_the_default_motion_model_the_specs_have():
    """Issue 21 item 6: docs/accuracy.md said the default motion_model was cruise."""
    from imu_position.fusion.config import ESTIMATOR_PARAMETERS
    default = next(s.default for s in ESTIMATOR_PARAMETERS if s.name == 'motion_model')
    with open(os.path.join(REPO, 'docs', 'accuracy.md'), encoding='utf-8') as f:
        text = f.read()
    claims = re.findall(r'default motion_model(?: is| =) (\w+)', text)
    claims += re.findall(r'Motion model: default \((\w+)\)', text)
    assert claims and set(claims) == {default}, claims
