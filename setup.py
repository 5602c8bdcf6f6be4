"""ament_python package imu_position: installs with colcon, pip or `pip install -e .`."""
import os
import subprocess
import sys
from glob import glob

from setuptools import find_packages, setup
from setuptools.command.develop import develop
from setuptools.command.install import install

PACKAGE = 'imu_position'
# Loads the estimator's numba kernel from its cache, or compiles it into the cache (it says
# so first); the cache is keyed by the kernel sources, so this serves every copy of them.
WARM_UP = ('import logging; logging.basicConfig(level=logging.INFO, format="%(message)s")\n'
           'from imu_position.fusion.kernel import jit\n'
           'if jit.JIT:\n'
           '    from imu_position.fusion.pipeline import PositionPipeline; PositionPipeline()\n'
           'else:\n'
           '    print("numba is not importable: the estimator will run interpreted")')


def warm_up_kernel(lib_dir: str) -> None:
    """The first start of a node from this install must not compile (minutes, in its first
    message callback): warm the kernel of the copy in lib_dir now."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        p for p in (lib_dir, os.environ.get('PYTHONPATH')) if p))
    print(f'warming the estimator kernel of {lib_dir}', flush=True)
    if subprocess.run([sys.executable, '-c', WARM_UP], env=env, cwd=lib_dir).returncode:
        print('warning: the estimator kernel did not load; the first start will compile it',
              flush=True)


class InstallAndWarm(install):
    def run(self):
        super().run()
        warm_up_kernel(os.path.abspath(self.install_lib))


class DevelopAndWarm(develop):
    def run(self):
        super().run()
        warm_up_kernel(os.path.dirname(os.path.abspath(__file__)))

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=[PACKAGE, PACKAGE + '.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml')),
        ('share/' + PACKAGE + '/config/profiles', glob('config/profiles/*.yaml')),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
        ('share/' + PACKAGE + '/rviz', glob('rviz/*.rviz')),
        ('share/' + PACKAGE + '/bags', glob('bags/*.md')),
    ] + [
        ('share/' + PACKAGE + '/' + d, glob(d + '/*'))
        for d in sorted(p.rstrip('/') for p in glob('bags/*/'))
    ],
    install_requires=['setuptools', 'numpy', 'scipy', 'pyyaml'],
    zip_safe=True,
    maintainer='imu_position developers',
    maintainer_email='imu_position@example.com',
    description='x-IMU driver, calibration and position estimation for ROS 2 Jazzy',
    license='Apache-2.0',
    cmdclass={'install': InstallAndWarm, 'develop': DevelopAndWarm},
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'driver = imu_position.nodes.entry:driver',
            'calibrator = imu_position.nodes.entry:calibrator',
            'estimator = imu_position.nodes.entry:estimator',
            'pipeline = imu_position.nodes.entry:pipeline',
            'imu-position = imu_position.cli:main',
        ],
    },
)
