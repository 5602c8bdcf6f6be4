"""The kernel's state of one pipeline: a record of named per-concern records, allocated for
the engine that runs it, and the parameters packed from their specs.

Compiled: a one-element numpy structured array (numba reads its fields at fixed offsets).
Interpreted: plain Python objects with the same attribute names (numpy's own record
attribute access costs microseconds), in a one-element list, so the kernel's `state[0]` is
the same code for both. Each concern's fields are declared next to its functions in the
kernel; the parameters record is ESTIMATOR_PARAMETERS (config.py) itself: a field per
parameter, a string parameter as the index of its value in the spec's choices.
"""
from __future__ import annotations

import numpy as np

from imu_position.fusion.config import ESTIMATOR_PARAMETERS
from imu_position.fusion.kernel import (buffers, highpass, integration, levelling, lowpass,
                                        orientation, rejection, rest, rest_bias,
                                        stationary, step)


def _field_type(spec):
    if spec.choices is not None and spec.kind is str:
        return np.int64
    return {bool: np.bool_, int: np.int64, float: np.float64}[spec.kind]


PARAMETERS = np.dtype([(s.name, _field_type(s)) for s in ESTIMATOR_PARAMETERS], align=True)
CONCERNS = (
    ('params', PARAMETERS),
    ('filter', orientation.FILTER_FIELDS),
    ('detector', stationary.DETECTOR_FIELDS),
    ('levelling', levelling.LEVELLING_FIELDS),
    ('lowpass', lowpass.LOWPASS_FIELDS),
    ('highpass', highpass.HIGHPASS_FIELDS),
    ('gate', rejection.GATE_FIELDS),
    ('motion', integration.MOTION_FIELDS),
    ('pulse', integration.PULSE_FIELDS),
    ('rest', rest.REST_FIELDS),
    ('align', rest.ALIGN_FIELDS),
    ('bias', rest.BIAS_FIELDS),
    ('rest_bias', rest_bias.REST_BIAS_FIELDS),
    ('thresholds', rest.THRESHOLD_FIELDS),
    ('input', step.INPUT_FIELDS),
    ('stats', step.STATS_FIELDS),
    ('out', step.OUT_FIELDS),
    ('buffers', buffers.BUFFERS_FIELDS),
)
STATE = np.dtype([(name, np.dtype(fields, align=True)) for name, fields in CONCERNS], align=True)


def packed_value(spec, value):
    """A parameter's value as its record field holds it."""
    if spec.choices is not None and spec.kind is str:
        return list(spec.choices).index(value)
    return value


_CLASSES: dict = {}


def _record_class(dtype: np.dtype) -> type:
    cls = _CLASSES.get(dtype)
    if cls is None:
        cls = _CLASSES[dtype] = type('Record', (), {'__slots__': dtype.names})
    return cls


def python_record(dtype: np.dtype):
    """An interpreted record of `dtype`, zeroed: nested records, numpy arrays for array fields,
    Python scalars."""
    rec = _record_class(dtype)()
    for name in dtype.names:
        sub = dtype.fields[name][0]
        if sub.names:
            value = python_record(sub)
        elif sub.shape:
            value = np.zeros(sub.shape, sub.base)
        else:
            value = sub.type(0).item()
        setattr(rec, name, value)
    return rec


def single_record(concern: str, compiled: bool):
    """One concern's record alone, as an entry point takes it (`[0]` is the record)."""
    dtype = STATE.fields[concern][0]
    return np.zeros(1, dtype) if compiled else [python_record(dtype)]


class KernelState:
    """One pipeline's state. `arg`: what the kernel's entry points take (`arg[0]` is the
    record); `record`: attribute access to the same fields from Python (the rare reads and
    writes of the pipeline; slow on the compiled layout, so the hot ones keep views)."""

    def __init__(self, compiled: bool):
        self.compiled = compiled
        if compiled:
            self.arg = np.zeros(1, STATE)
            self.record = self.arg.view(np.recarray)[0]
        else:
            self.record = python_record(STATE)
            self.arg = [self.record]

    def packed_parameters(self, values: dict):
        """The parameters record of `values` (the validated set), as an entry point takes it
        (`[0]` is the record)."""
        packed = [packed_value(spec, values[spec.name]) for spec in ESTIMATOR_PARAMETERS]
        if self.compiled:
            return np.array([tuple(packed)], PARAMETERS)
        rec = python_record(PARAMETERS)
        for name, value in zip(PARAMETERS.names, packed):
            setattr(rec, name, value)
        return [rec]

    def set_parameters(self, packed) -> None:
        if self.compiled:
            self.arg['params'] = packed
        else:
            self.record.params = packed[0]

    def parameters(self):
        """The current parameters record, packed (a copy)."""
        if self.compiled:
            return self.arg['params'].copy()
        return [self.record.params]
