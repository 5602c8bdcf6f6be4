"""Declarative, ROS-free parameter specifications.

Each node (and the offline command line) describes its parameters once, as a
tuple of ParameterSpec. The same specs drive:
  * ROS declaration with description and range (imu_position.nodes.ros_parameters),
  * validation at start-up and on every run-time change, all-or-nothing,
  * loading a `ros__parameters` YAML file for the offline command line,
  * the defaults mirrored in config/*.yaml (a test checks they agree).
"""
from __future__ import annotations

import math
import numbers
from collections.abc import Mapping as _MappingABC, Sequence as _SequenceABC
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Mapping, Optional, Sequence

from imu_position.errors import InputError


def short_repr(value: Any, limit: int = 80) -> str:
    """repr() cut to one short line: an error message must not echo a 100 kB value."""
    text = repr(value)
    return text if len(text) <= limit else f'{text[:limit]}... ({len(text)} characters)'


class ParameterError(InputError):
    """A parameter value was rejected; the message names the parameter and why."""


@dataclass(frozen=True)
class ParameterSpec:
    name: str
    default: Any
    description: str
    min: Optional[float] = None
    max: Optional[float] = None
    choices: Optional[Sequence[Any]] = None
    read_only: bool = False            # only settable at start-up
    # Extra check returning a reason string when the value is bad, else None.
    check: Optional[Callable[[Any], Optional[str]]] = None

    @property
    def kind(self) -> type:
        if isinstance(self.default, bool):
            return bool
        if isinstance(self.default, int):
            return int
        if isinstance(self.default, float):
            return float
        if isinstance(self.default, str):
            return str
        if isinstance(self.default, (list, tuple)):
            return list
        raise TypeError(f'unsupported default type for {self.name}')

    def coerce(self, value: Any) -> Any:
        """Return the value in this spec's type, or raise ParameterError with a reason."""
        kind = self.kind
        if kind is bool:
            if not isinstance(value, bool):
                raise ParameterError(f'{self.name}: expected true/false, got {short_repr(value)}')
            out = value
        elif kind is int:
            if not _is_integer(value):
                raise ParameterError(f'{self.name}: expected an integer, got {short_repr(value)}')
            out = int(value)
        elif kind is float:
            # Accept integers for doubles: `5` and `5.0` mean the same to a user.
            if not _is_number(value):
                raise ParameterError(f'{self.name}: expected a number, got {short_repr(value)}')
            out = float(value)
            if not math.isfinite(out):
                raise ParameterError(f'{self.name}: must be finite, got {short_repr(value)}')
        elif kind is str:
            if not isinstance(value, str):
                raise ParameterError(f'{self.name}: expected a string, got {short_repr(value)}')
            out = value
        else:
            # Any sequence that is not text: a list from YAML or the command line, a tuple, the
            # array.array('d') rclpy hands over for a double array set at run time, numpy.
            if not is_array_value(value):
                raise ParameterError(f'{self.name}: expected a list, got {short_repr(value)}')
            out = [float(v) if _is_number(v) else v for v in value]
        if self.choices is not None and out not in self.choices:
            raise ParameterError(f'{self.name}: {short_repr(out)} is not one of {list(self.choices)}')
        if kind in (int, float):
            if self.min is not None and out < self.min:
                raise ParameterError(f'{self.name}: {out} is below the minimum {self.min}')
            if self.max is not None and out > self.max:
                raise ParameterError(f'{self.name}: {out} is above the maximum {self.max}')
        if self.check is not None:
            reason = self.check(out)
            if reason:
                raise ParameterError(f'{self.name}: {reason}')
        return out

    def range_text(self) -> str:
        if self.choices is not None:
            return 'one of ' + ', '.join(str(c) for c in self.choices)
        if self.min is not None or self.max is not None:
            lo = '-inf' if self.min is None else f'{self.min:g}'
            hi = 'inf' if self.max is None else f'{self.max:g}'
            return f'[{lo}, {hi}]'
        return ''


# The console scripts' executor (driver, calibrator, estimator, pipeline: one spec, one meaning).
EXECUTOR_PARAMETER = ParameterSpec(
    'executor', 'auto',
    "rclpy executor the console script spins with: 'events' "
    '(rclpy.experimental.EventsExecutor), the classic single_threaded, or auto: events, except '
    'single_threaded in a process that drives a live device (the driver or the one-process '
    'pipeline with source serial, tcp or udp), whose reader thread wakes the executor by a '
    "guard condition, which rclpy 7.1.6's EventsExecutor does not support (events is refused "
    'there). events takes a third to a half of the CPU per message here, which decides whether '
    'a busy machine keeps up with 512 Hz (the calibrator at 512 Hz: 38 -> 12.5 % of a core; '
    "benchmarks/bench_estimator_node.py). In the one-process pipeline the estimator's spins "
    'all four nodes.',
    choices=('auto', 'events', 'single_threaded'), read_only=True)


def executor_for(choice: str, live_device: bool) -> str:
    """The executor an `executor` parameter (EXECUTOR_PARAMETER) asks for: events or
    single_threaded; ParameterError for events in a process that drives a live device."""
    if choice == 'auto':
        return 'single_threaded' if live_device else 'events'
    if choice == 'events' and live_device:
        raise ParameterError('executor events cannot serve a live device (rclpy 7.1.6: no '
                             'guard conditions); use auto or single_threaded')
    return choice


def _is_integer(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def is_array_value(value: Any) -> bool:
    """A list-like parameter value: list, tuple, array.array or a 1-D numpy array (not text,
    not a mapping)."""
    if isinstance(value, (str, bytes, bytearray, _MappingABC)):
        return False
    if isinstance(value, _SequenceABC):
        return True
    return getattr(value, 'ndim', None) == 1     # numpy, without importing it


def as_declared_type(spec: 'ParameterSpec', value: Any) -> Any:
    """`value` converted to the type `spec` is declared with, where that loses nothing and
    means the same to a user: an integer for a double, integers in a list of doubles. None
    when no conversion applies (the value is right already, or wrong in a way that
    coerce() explains)."""
    kind = spec.kind
    if kind is float and _is_integer(value):
        return float(value)
    if kind is list and is_array_value(value) and _float_list(spec) and len(value) and \
            all(_is_number(v) for v in value) and any(not isinstance(v, float) for v in value):
        return [float(v) for v in value]
    return None


def _float_list(spec: 'ParameterSpec') -> bool:
    default = spec.default
    return not default or all(isinstance(v, float) for v in default)


def defaults(specs: Iterable[ParameterSpec]) -> dict:
    return {s.name: s.default for s in specs}


def validate(specs: Iterable[ParameterSpec], values: Mapping[str, Any],
             base: Optional[Mapping[str, Any]] = None,
             cross_check: Optional[Callable[[dict], Optional[str]]] = None) -> dict:
    """Validate `values` on top of `base` (or the defaults) and return the full, typed set.

    Unknown names are rejected. Nothing is applied unless everything passes,
    which is what makes run-time changes all-or-nothing.
    """
    specs = list(specs)
    by_name = {s.name: s for s in specs}
    out = dict(base) if base is not None else defaults(specs)
    for name, value in values.items():
        spec = by_name.get(name)
        if spec is None:
            raise ParameterError(f'unknown parameter {name!r}')
        out[name] = spec.coerce(value)
    if cross_check is not None:
        reason = cross_check(out)
        if reason:
            raise ParameterError(reason)
    return out


def load_ros_parameters_yaml(path: str, node_name: str, require_section: bool = False) -> dict:
    """Read the `ros__parameters` of one node from a ROS 2 params file.

    Accepts the `/**` wildcard and the node's own name (with or without a leading slash
    or namespace), merged in that order (the node's own values win). Raises
    ParameterError with a clear reason on a malformed file, and with require_section
    when the file has neither section (another node's file would silently apply nothing).
    """
    from imu_position.safe_yaml import load_yaml_file
    try:
        doc = load_yaml_file(path, 'parameter file')
    except InputError as exc:
        raise ParameterError(str(exc)) from None
    except OSError as exc:
        raise ParameterError(f'cannot read parameter file {path}: {exc.strerror or exc}') from None
    if not isinstance(doc, dict):
        raise ParameterError(f'{path}: expected a mapping of node names to ros__parameters')
    merged: dict = {}
    found = False
    for key in ('/**', '**'):
        found = found or key in doc
        merged.update(_section(doc, key, path))
    for key, _ in doc.items():
        short = str(key).strip('/').split('/')[-1]
        if short == node_name:
            found = True
            merged.update(_section(doc, key, path))
    if require_section and not found:
        sections = ', '.join(short_repr(k, 30) for k in list(doc)[:5])
        raise ParameterError(f'{path}: no "{node_name}:" or "/**:" section (it has {sections}); '
                             f'nothing in it would apply')
    return merged


def _section(doc: dict, key: str, path: str) -> dict:
    if key not in doc:
        return {}
    sec = doc[key]
    if not isinstance(sec, dict) or not isinstance(sec.get('ros__parameters', {}), dict):
        raise ParameterError(f'{path}: section {short_repr(key)} must hold a ros__parameters mapping')
    return dict(sec.get('ros__parameters') or {})
