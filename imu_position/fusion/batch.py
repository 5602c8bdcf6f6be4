"""run_batch: a whole log through the estimator, for `imu-position process` and the benchmarks.

'live' is PositionPipeline's per-sample chain over the log's samples, row for row the numbers
update() returns (the rows of rejected samples repeat the previous estimate); corrected=True
returns the corrected history instead of what was live at each sample. 'paper' is the
paper's offline chain (paper.py).
"""
from __future__ import annotations

from typing import Callable, Optional

import numpy as np

from imu_position.data import ImuLog
from imu_position.fusion.pipeline import PositionPipeline
from imu_position.fusion.results import BatchResult
from imu_position.parameters import ParameterError


def run_batch(log: ImuLog, params: Optional[dict] = None, mode: str = 'live',
              corrected: bool = False, progress: Optional[Callable[[int, int], None]] = None
              ) -> BatchResult:
    """Process a whole log (see the module docstring)."""
    if mode == 'paper':
        from imu_position.fusion.paper import run_paper
        return run_paper(log, params, progress=progress)
    if mode != 'live':
        raise ParameterError(f"mode must be 'live' or 'paper', got {mode!r}")
    n = len(log)
    pipe = PositionPipeline(params, history_limit=n + 1 if corrected else 0)
    t_out = np.asarray(log.t, float).copy()
    arr = pipe.run_rows(log.t, log.gyro, log.accel, log.mag, progress)
    pos = arr[:, 0:3]
    if corrected:
        th, ph = pipe.corrected_history()
        # one history row per accepted sample, in time order: map them back by stamp
        idx = np.searchsorted(t_out, th)
        ok = idx < len(t_out)
        pos = pos.copy()
        pos[idx[ok]] = ph[ok]
    stats = pipe.stats
    return BatchResult(t=t_out, position=pos, orientation=arr[:, 3:7], velocity=arr[:, 7:10],
                       stationary=arr[:, 13] != 0.0, linear_acceleration=arr[:, 10:13],
                       mode='live', stats=stats, corrections=stats['corrections'],
                       field_offset=pipe.field_offset,
                       field_offset_reason=pipe.field_offset_reason)
