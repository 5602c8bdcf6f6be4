"""Glue between ROS-free ParameterSpecs and rclpy parameters.

declare_parameters() declares every spec with a description and range, reads
the start-up values, validates them as a set, and installs a callback that
validates each run-time change as a whole before anything is applied.

Types: every parameter is statically typed, as its default (a double stays a double, so
`ros2 param describe` keeps saying so). An integer given for a double, or integers in a list
of doubles, mean the same to a user: they are converted before rclpy's type check, at
start-up (--params-file, -p, launch) and at run time (a pre-set callback, so the parameter
services and set_parameters() behave alike). A value of another kind is refused with a
reason that names the parameter. Arrays set at run time arrive from rclpy as
array.array; ParameterSpec.coerce takes any sequence.
"""
from __future__ import annotations

from typing import Callable, Iterable, Optional

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter

from imu_position.parameters import (ParameterError, ParameterSpec, as_declared_type,
                                     short_repr, validate)


def _descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    desc = ParameterDescriptor()
    desc.description = spec.description
    extra = spec.range_text()
    if extra:
        desc.additional_constraints = extra
    desc.read_only = spec.read_only
    kind = spec.kind
    if kind is float:
        # Statically a double: integers are converted before they get here (_convert).
        if spec.min is not None or spec.max is not None:
            lo = float(spec.min) if spec.min is not None else -1e308
            hi = float(spec.max) if spec.max is not None else 1e308
            desc.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    elif kind is int and (spec.min is not None or spec.max is not None) and spec.choices is None:
        lo = int(spec.min) if spec.min is not None else -(2 ** 31)
        hi = int(spec.max) if spec.max is not None else 2 ** 31 - 1
        desc.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=0)]
    return desc


def _convert(spec: ParameterSpec, parameter: Parameter) -> Parameter:
    """The parameter in the spec's declared type when a lossless conversion applies
    (an integer for a double, integers for a list of doubles), else unchanged."""
    value = as_declared_type(spec, parameter.value)
    if value is None:
        return parameter
    return Parameter(parameter.name, value=value)


def _type_refusal(spec: ParameterSpec, parameter: Parameter) -> str:
    try:
        spec.coerce(parameter.value)
    except ParameterError as exc:
        return str(exc)
    return (f'{spec.name}: expected a {Parameter.Type.from_parameter_value(spec.default).name}'
            f' value, got {parameter.type_.name}')


def _startup_error(node: Node, spec: ParameterSpec, exc: Exception) -> ParameterError:
    given = getattr(node, '_parameter_overrides', {}).get(spec.name)
    if given is not None:
        try:
            spec.coerce(given.value)
        except ParameterError as ours:
            return ours
    return ParameterError(f'{spec.name}: {exc}')


def declare_parameters(node: Node, specs: Iterable[ParameterSpec],
                       on_change: Optional[Callable[[dict, dict], None]] = None,
                       cross_check: Optional[Callable[[dict], Optional[str]]] = None,
                       preset: Optional[tuple[str, Callable[[object], dict]]] = None) -> dict:
    """Declare, validate and return the start-up parameter set of `node`.

    on_change(new_values, changed) is called after a run-time change was validated
    as a whole; if it raises ParameterError the change is refused and nothing changes.
    preset = (name, defaults_for): parameter `name` is declared first, and the others
    default to defaults_for(its value) where that names them (a motion profile; the user's
    own values still win). Raises ParameterError at start-up when a given value is invalid.
    """
    specs = list(specs)
    by_name = {s.name: s for s in specs}
    # Start-up values (rclpy keeps them in _parameter_overrides; there is no public setter):
    # `alpha: 1` in a YAML file or `-p alpha:=1` is the double 1.0.
    overrides = getattr(node, '_parameter_overrides', None)
    if isinstance(overrides, dict):
        for name, given in list(overrides.items()):
            if name in by_name:
                overrides[name] = _convert(by_name[name], given)
    defaults: dict = {}
    if preset is not None:
        first, defaults_for = preset
        specs.sort(key=lambda s: s.name != first)
    for spec in specs:
        default = defaults.get(spec.name, spec.default)
        try:
            node.declare_parameter(spec.name, default, _descriptor(spec))
        except ParameterException as exc:
            # A start-up value (--params-file, -p) that rclpy itself refuses (out of the
            # declared range, wrong type): the same one-line ParameterError as ours.
            raise _startup_error(node, spec, exc) from None
        if preset is not None and spec.name == first:
            defaults = defaults_for(spec.coerce(node.get_parameter(first).value))
    given = {s.name: node.get_parameter(s.name).value for s in specs}
    current = validate(specs, given, cross_check=cross_check)
    state = {'values': current}

    refusals: dict = {}

    def callback(params) -> SetParametersResult:
        refused = [refusals[p.name] for p in params if p.name in refusals]
        refusals.clear()
        if refused:
            node.get_logger().warning(f'parameter change rejected: {refused[0]}')
            return SetParametersResult(successful=False, reason=refused[0])
        changes = {}
        for p in params:
            if p.name not in by_name:
                continue  # e.g. use_sim_time, handled by rclpy
            spec = by_name[p.name]
            if spec.read_only:
                return SetParametersResult(successful=False,
                                           reason=f'{p.name} can only be set at start-up')
            changes[p.name] = p.value
        if not changes:
            return SetParametersResult(successful=True)
        try:
            new = validate(specs, changes, base=state['values'], cross_check=cross_check)
            if on_change is not None:
                on_change(new, changes)
        except ParameterError as exc:
            node.get_logger().warning(f'parameter change rejected: {exc}')
            return SetParametersResult(successful=False, reason=str(exc))
        state['values'] = new
        node.get_logger().info('parameters changed: ' + ', '.join(
            f'{k}={short_repr(new[k])}' for k in changes))
        return SetParametersResult(successful=True)

    # A value of the wrong kind (a string for a double) would be refused by rclpy's static type
    # check with a reason that does not name the parameter: it is replaced by a stand-in of the
    # right type (the current value) and refused by the callback above with our reason.
    declared = {s.name: Parameter.Type.from_parameter_value(s.default) for s in specs}

    def convert_types(params):
        refusals.clear()
        out = []
        for p in params:
            spec = by_name.get(p.name)
            if spec is not None:
                p = _convert(spec, p)
                if p.type_ not in (declared[p.name], Parameter.Type.NOT_SET):
                    refusals[p.name] = _type_refusal(spec, p)
                    p = Parameter(p.name, declared[p.name], node.get_parameter(p.name).value)
            out.append(p)
        return out

    node.add_pre_set_parameters_callback(convert_types)
    node.add_on_set_parameters_callback(callback)
    return current
