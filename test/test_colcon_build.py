"""The package builds with colcon (ament_python) in a scratch workspace, and the install
tree is what `ros2 run` / `ros2 launch` need: executables under lib/imu_position and the
ament index marker, plus the shared config and launch files; the install warmed the
estimator's kernel, so a first start from the install tree does not compile it."""
import os
import shutil
import subprocess
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# what the package consists of (setup.py installs from these); the rest of the working tree
# (virtual environment, git data, other workspaces) stays out of the copy
PACKAGE_ITEMS = ('package.xml', 'setup.py', 'setup.cfg', 'resource', 'imu_position', 'config',
                 'launch', 'rviz', 'bags', 'README.md')


def _colcon():
    candidate = os.path.join(os.path.dirname(sys.executable), 'colcon')
    if os.path.exists(candidate):
        return candidate
    return shutil.which('colcon')


def test_colcon_build_installs_executables_and_ament_index(tmp_path):
    colcon = _colcon()
    if colcon is None:
        pytest.skip('colcon is not installed (pip install colcon-core colcon-ros '
                    'colcon-python-setup-py)')
    src = tmp_path / 'src' / 'imu_position'
    src.mkdir(parents=True)
    ignore = shutil.ignore_patterns('__pycache__', '*.pyc', '*.egg-info')
    for item in PACKAGE_ITEMS:
        path = os.path.join(REPO, item)
        if os.path.isdir(path):
            shutil.copytree(path, src / item, ignore=ignore)
        elif os.path.exists(path):
            shutil.copy2(path, src / item)
    env = dict(os.environ)
    env.pop('COLCON_PREFIX_PATH', None)
    result = subprocess.run(
        [colcon, '--log-base', str(tmp_path / 'log'), 'build', '--base-paths', str(tmp_path / 'src'),
         '--build-base', str(tmp_path / 'build'), '--install-base', str(tmp_path / 'install'),
         '--event-handlers', 'console_direct+'],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert 'Finished <<< imu_position' in result.stdout, result.stdout[-2000:]
    install = tmp_path / 'install' / 'imu_position'
    for exe in ('driver', 'calibrator', 'estimator', 'pipeline', 'imu-position'):
        path = install / 'lib' / 'imu_position' / exe
        assert path.is_file() and os.access(path, os.X_OK), exe
    share = install / 'share'
    assert (share / 'ament_index' / 'resource_index' / 'packages' / 'imu_position').is_file()
    assert (share / 'imu_position' / 'package.xml').is_file()
    assert (share / 'imu_position' / 'config' / 'driver.yaml').is_file()
    assert any(p.name.endswith('.launch.py') for p in (share / 'imu_position' / 'launch').iterdir())
    assert (share / 'imu_position' / 'rviz' / 'imu_position.rviz').is_file()
    assert (share / 'imu_position' / 'config' / 'pipeline.yaml').is_file()
    # the installed driver module is the package's own code, importable from the install tree
    site = list(install.glob('lib/python3*/site-packages/imu_position/nodes/driver.py'))
    assert site, 'imu_position package not installed into site-packages'
    site_packages = site[0].parents[2]
    build_log = result.stdout + result.stderr     # (console_direct+: the setup.py's output)
    assert f'warming the estimator kernel of {site_packages}' in build_log, build_log[-2000:]
    from imu_position.fusion.kernel import jit
    if not jit.JIT:
        return
    assert 'estimator kernel ready' in build_log, build_log[-2000:]
    # a process of the install tree (another path than this checkout) loads it, compiling nothing
    code = ('import logging, imu_position; logging.basicConfig(level=logging.INFO)\n'
            'from imu_position.fusion.kernel import jit, step\n'
            'from imu_position.fusion.pipeline import PositionPipeline\n'
            'PositionPipeline()\n'
            'print(imu_position.__file__, jit.cache_is_ready(), '
            'sum(step.update_one.stats.cache_misses.values()))')
    run = subprocess.run([sys.executable, '-c', code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=120, env=dict(env, PYTHONPATH=str(site_packages)))
    assert run.returncode == 0, run.stderr
    where, ready, misses = run.stdout.split()
    assert where.startswith(str(site_packages)) and ready == 'True' and misses == '0'
    assert 'compiling' not in run.stderr and 'loading the compiled estimator kernel' in run.stderr
