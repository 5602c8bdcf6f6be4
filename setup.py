"""ament_python package imu_position: installs with colcon, pip or `pip install -e .`."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'imu_position'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=[PACKAGE, PACKAGE + '.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml')),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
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
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'driver = imu_position.nodes.driver:main',
            'calibrator = imu_position.nodes.calibrator:main',
            'estimator = imu_position.nodes.estimator:main',
            'imu-position = imu_position.cli:main',
        ],
    },
)
