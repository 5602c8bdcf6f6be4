"""Which engine runs the kernel (parameter `engine`), its entry points, and the warm-up.

'compiled': numba; 'python': the same functions interpreted (kernel/jit.py); 'auto': compiled
when numba imports with JIT on. The first compiled pipeline of a process compiles the entry
points, or loads them from the cache, before its first sample (a node would stall in its
first callback); a start that must compile says so first, with the time it should take.
"""
from __future__ import annotations

import logging
import time

import numpy as np

from imu_position.fusion.config import ESTIMATOR_PARAMETERS
from imu_position.fusion.kernel import jit
from imu_position.parameters import ParameterError, validate

LOG = logging.getLogger('imu_position.fusion')
ENGINES = ('compiled', 'python')
_ENGINE_SPEC = next(s for s in ESTIMATOR_PARAMETERS if s.name == 'engine')
_LOGGED: set = set()


def _jit_off_reason() -> str:
    return 'numba does not import' if jit.numba is None else 'NUMBA_DISABLE_JIT is set'


def resolve_engine(requested: str = 'auto') -> str:
    """The engine a pipeline with engine=`requested` runs on, 'compiled' or 'python' (logged
    once per process)."""
    requested = _ENGINE_SPEC.coerce(requested)
    if requested == 'python':
        return 'python'
    if not jit.JIT:
        if requested == 'compiled':
            raise ParameterError(f"engine 'compiled' needs numba with its JIT on "
                                 f"({_jit_off_reason()}); use engine 'auto' or 'python'")
        if 'python' not in _LOGGED:
            _LOGGED.add('python')
            LOG.info('estimator engine: python (interpreted: %s)', _jit_off_reason())
        return 'python'
    if 'compiled' not in _LOGGED:
        _LOGGED.add('compiled')
        LOG.info('estimator engine: compiled (numba %s)', jit.numba.__version__)
    return 'compiled'


class Kernel:
    """The kernel's entry points for one engine (compiled functions or interpreted twins)."""

    def __init__(self, engine: str):
        from imu_position.fusion.kernel import frames, orientation, quaternion, rest_bias
        from imu_position.fusion.kernel import stationary, step
        self.engine = engine
        entry = (lambda fn: fn) if engine == 'compiled' else jit.interpreted
        self.configure = entry(step.configure)
        self.start_state = entry(step.start_state)
        self.update_one = entry(step.update_one)
        self.run_rows = entry(step.run_rows)
        self.rows_to_frame = entry(frames.rows_to_frame)
        self.orientations_to_frame = entry(frames.orientations_to_frame)
        self.run_filter = entry(orientation.run_filter)
        self.detect = entry(stationary.detect)
        self.initial_attitude = entry(quaternion.initial_attitude)
        self.rotate_rows = entry(quaternion.rotate_rows)
        self.prepare_one = entry(rest_bias.prepare_one)
        self.prepare_rows = entry(rest_bias.prepare_rows)
        self.fuse_rest = entry(rest_bias.fuse_entry)
        self.remember_beyond = entry(rest_bias.remember_beyond)

    def to_frame(self, frame: int, rows: np.ndarray) -> np.ndarray:
        """(K, 3) ENU rows in the world frame `frame` (a code), a new array."""
        rows = np.ascontiguousarray(rows, dtype=float)
        out = np.empty_like(rows)
        self.rows_to_frame(frame, rows, out)
        return out


_KERNELS: dict = {}
_WARM = [False]


def kernel(engine: str) -> Kernel:
    k = _KERNELS.get(engine)
    if k is None:
        k = _KERNELS[engine] = Kernel(engine)
    if engine == 'compiled' and not _WARM[0]:
        _WARM[0] = True
        warm_up(k)
    return k


def warm_up(k: Kernel) -> float:
    """Compile every compiled entry point, or load it from the cache, on a scratch state.
    Returns the seconds it took."""
    from imu_position.fusion import state as kstate
    from imu_position.fusion.kernel import buffers
    ready = jit.cache_is_ready()
    if ready:
        LOG.info('loading the compiled estimator kernel from its cache (%s)', jit.cache_dir())
    else:
        LOG.warning("compiling the estimator's kernel (numba; once per kernel version, here about "
                    '%.0f s) into %s', jit.expected_compile_seconds(), jit.cache_dir())
    t0 = time.perf_counter()
    st = kstate.KernelState(compiled=True)
    params = validate(ESTIMATOR_PARAMETERS, {})
    packed = st.packed_parameters(params)
    st.set_parameters(packed)
    k.configure(st.arg, packed, True)
    k.start_state(st.arg)
    B = allocate_buffers(st.record.buffers, buffers.INITIAL_ROWS, history_max=16)
    k.update_one(st.arg, B, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 9.8, 0, 0.0, 0.0, 0.0)
    one = np.zeros((1, 3))
    k.run_rows(st.arg, B, np.zeros(1), one, one, one, np.zeros((0, 4)), 0, 1, np.zeros((1, 14)))
    k.to_frame(0, one)
    k.orientations_to_frame(0, np.zeros((1, 4)), np.zeros((1, 4)))
    k.initial_attitude(0.0, 0.0, 9.8, False, 0.0, 0.0, 0.0)
    k.rotate_rows(np.zeros((1, 4)), one, np.zeros((1, 3)))
    k.prepare_one(st.arg, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 9.8, False, False, 0.0, 0.0, 0.0)
    k.fuse_rest(np.zeros(3), 1.0, np.zeros(3), np.ones(3), 1.0, 1.0, True, 1.0, False)
    k.remember_beyond(st.record.rest_bias, np.zeros(3))
    k.prepare_rows(st.arg, np.zeros(1), one, one, np.zeros(1, np.bool_), np.zeros(1, np.bool_),
                   one, 0, 1, np.zeros(1, np.int64), np.zeros((1, 3)), np.zeros((1, 3)),
                   np.zeros(1), np.zeros(1, np.bool_), np.zeros(1), np.zeros(1))
    filt, det, bufs = (kstate.single_record(name, True) for name in ('filter', 'detector',
                                                                      'buffers'))
    k.run_filter(filt, packed, np.zeros(1), one, one, one, False, 0, 1, np.zeros((1, 4)))
    k.detect(det, packed, bufs, np.zeros((1, buffers.COLUMNS[buffers.WINDOW])), np.zeros(1), one, one, np.zeros(1, np.bool_))
    seconds = time.perf_counter() - t0
    jit.mark_ready(seconds, compiled=not ready)
    LOG.info('compiled estimator kernel ready in %.1f s', seconds)
    return seconds


def allocate_buffers(b, capacities, history_max: int) -> np.ndarray:
    """A buffer array B with these row capacities (buffers.py ids), its offsets into the
    BUFFERS record b (heads and counts are the caller's)."""
    from imu_position.fusion.kernel import buffers
    off = 0
    for k, cap in enumerate(capacities):
        b.offset[k] = off
        b.capacity[k] = cap
        off += cap
    b.history_max = history_max
    return np.zeros((off, buffers.WIDTH))
