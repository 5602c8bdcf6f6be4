"""Test-wide setup. DDS must stay on loopback, on a domain of this run's own,
and must be configured before rclpy starts: this module runs at import time,
before any test imports rclpy, and subprocesses inherit the environment."""
import os
import sys
import tempfile

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 200))
os.environ['RMW_IMPLEMENTATION'] = 'rmw_fastrtps_cpp'
os.environ.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='imu_position_roslog_'))
os.environ.pop('ROS_LOCALHOST_ONLY', None)

import pytest  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)  # for ros_helpers
DATA_DIR = os.path.join(HERE, 'data')


@pytest.fixture(scope='session')
def data_dir():
    return DATA_DIR


@pytest.fixture
def rclpy_context():
    """A fresh rclpy context per test, shut down afterwards."""
    import rclpy
    from rclpy.context import Context
    ctx = Context()
    rclpy.init(context=ctx)
    yield ctx
    ctx.try_shutdown()


@pytest.fixture(scope='session', autouse=True)
def compiled_estimator_ready():
    """Compile the estimator's numba kernel, or load it from its cache (a second or two), once
    before any test: a cold compile takes minutes, which a test that starts a node as a
    subprocess and waits for it with a timeout must not pay."""
    from imu_position.fusion.kernel import jit
    if jit.JIT:
        from imu_position.fusion.pipeline import PositionPipeline
        PositionPipeline({'engine': 'compiled'})
