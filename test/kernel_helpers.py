"""Calling kernel functions from tests, on either engine: the compiled functions with numpy
records, or the same functions interpreted with Python records."""
import numpy as np

from imu_position.fusion.config import ESTIMATOR_PARAMETERS
from imu_position.fusion.kernel import jit
from imu_position.fusion.state import KernelState
from imu_position.parameters import validate

ENGINES = ('compiled', 'python') if jit.JIT else ('python',)


def kernel_fn(fn, engine: str):
    """A kernel function as `engine` runs it."""
    return fn if engine == 'compiled' else jit.interpreted(fn)


def state_record(engine: str, params: dict | None = None):
    """A zeroed kernel state with these parameters (validated): its record, whose attributes
    (filter, detector, levelling, ..., params) the kernel functions take."""
    st = KernelState(compiled=engine == 'compiled')
    st.set_parameters(st.packed_parameters(validate(ESTIMATOR_PARAMETERS, params or {})))
    return st.record


def ring(rows: int = 4096, cols: int = 8) -> np.ndarray:
    return np.zeros((rows, cols))
