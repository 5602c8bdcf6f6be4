"""Run a launch file of this package the way `ros2 launch` starts it, where launch and
launch_ros are not installable (no ROS apt repository here; no PyPI wheels for Jazzy).

A stand-in for the part of their API the launch files use is put in sys.modules (only when the
real modules are missing), the file's generate_launch_description() is called, the launch
arguments are resolved (defaults, choices) and every OpaqueFunction is performed. What comes
out is the list of processes launch_ros would start, each as the command line it would run:

    <executable> --ros-args -r __node:=NAME --params-file FILE ... -r FROM:=TO

with each parameter file named as given, and each dict of parameters written to a YAML file
of its own (launch_ros writes `/**` or the node's name; values given as substitutions are read
as YAML, ParameterValue with value_type converted), in the order of `parameters=[...]`.
`on_exit` actions are kept, so a test can do what launch does with Shutdown: stop the others.
Event handlers and timers are kept, not run.
"""
from __future__ import annotations

import importlib.util
import logging
import os
import sys
import tempfile
import types
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

import yaml


class _NoAliases(yaml.SafeDumper):
    """rcl's parameter parser refuses YAML aliases."""

    def ignore_aliases(self, data):
        return True


class Context:
    def __init__(self, arguments: Dict[str, str]):
        self.given = dict(arguments)
        self.launch_configurations: Dict[str, str] = {}


def perform(value, context) -> Any:
    """A substitution (or a list of them, joined as launch joins them) as text."""
    if isinstance(value, (list, tuple)):
        return ''.join(str(perform(v, context)) for v in value)
    if hasattr(value, 'perform'):
        return value.perform(context)
    return value


class LaunchConfiguration:
    def __init__(self, name, default=None):
        self.name = name

    def perform(self, context):
        return context.launch_configurations[self.name]


class PathJoinSubstitution:
    def __init__(self, parts):
        self.parts = parts

    def perform(self, context):
        return os.path.join(*[str(perform(p, context)) for p in self.parts])


class FindPackageShare:
    share = None                    # set by describe(): the package's share directory

    def __init__(self, package):
        self.package = package

    def perform(self, context):
        return FindPackageShare.share


class ExecutableInPackage:
    bin_dir = None                  # set by describe(): where the executables are

    def __init__(self, executable, package):
        self.executable = executable

    def perform(self, context):
        return os.path.join(ExecutableInPackage.bin_dir, self.executable)


class ParameterValue:
    def __init__(self, value, value_type=None):
        self.value, self.value_type = value, value_type

    def perform(self, context):
        text = perform(self.value, context)
        if self.value_type is bool:
            return str(text).strip().lower() in ('true', '1', 'yes', 'on')
        return self.value_type(text) if self.value_type else _yaml_value(text)


def _yaml_value(text):
    """launch_ros reads a substituted parameter value as YAML (a scalar), else keeps the text."""
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return text
    return value if isinstance(value, (bool, int, float, str)) else text


class _Condition:
    def __init__(self, predicate):
        self.predicate = predicate

    def holds(self, context) -> bool:
        text = str(perform(self.predicate, context)).strip().lower()
        return (text in ('true', '1')) is self.expected


class IfCondition(_Condition):
    expected = True


class UnlessCondition(_Condition):
    expected = False


class _Action:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class DeclareLaunchArgument(_Action):
    pass


class OpaqueFunction(_Action):
    pass


class Shutdown(_Action):
    pass


class LogInfo(_Action):
    pass


class RegisterEventHandler(_Action):
    pass


class TimerAction(_Action):
    pass


class OnProcessIO(_Action):
    pass


class ExecuteProcess(_Action):
    pass


class Node(_Action):
    pass


class LaunchDescription:
    def __init__(self, entities):
        self.entities = list(entities)


def _install():
    """The stand-in modules, where the real ones are missing."""
    if 'launch_ros' in sys.modules or importlib.util.find_spec('launch_ros') is not None:
        return                          # installed already (the real one, or this stand-in)
    names = {
        'launch': {'LaunchDescription': LaunchDescription},
        'launch.actions': {c.__name__: c for c in (
            DeclareLaunchArgument, OpaqueFunction, Shutdown, LogInfo, RegisterEventHandler,
            TimerAction, ExecuteProcess)},
        'launch.substitutions': {'LaunchConfiguration': LaunchConfiguration,
                                 'PathJoinSubstitution': PathJoinSubstitution},
        'launch.conditions': {'IfCondition': IfCondition, 'UnlessCondition': UnlessCondition},
        'launch.event_handlers': {'OnProcessIO': OnProcessIO},
        'launch.logging': {'get_logger': lambda name=None: logging.getLogger(name or 'launch')},
        'launch_ros': {},
        'launch_ros.actions': {'Node': Node},
        'launch_ros.parameter_descriptions': {'ParameterValue': ParameterValue},
        'launch_ros.substitutions': {'FindPackageShare': FindPackageShare,
                                     'ExecutableInPackage': ExecutableInPackage},
    }
    for name, members in names.items():
        module = types.ModuleType(name)
        module.__dict__.update(members)
        sys.modules[name] = module
    for name in names:
        parent, _, child = name.rpartition('.')
        if parent:
            setattr(sys.modules[parent], child, sys.modules[name])


@dataclass
class Process:
    """A process the launch starts: its command line and what happens when it exits."""
    name: str
    argv: List[str]
    on_exit: list = field(default_factory=list)

    @property
    def shuts_down_on_exit(self) -> bool:
        return any(isinstance(a, Shutdown) for a in self.on_exit)


@dataclass
class Description:
    processes: List[Process]
    arguments: Dict[str, str]
    handlers: list                      # RegisterEventHandler / TimerAction, not run
    parameters: Dict[str, dict]         # process name -> parameters merged in order


def describe(path: str, arguments: Optional[Dict[str, str]] = None, share: str = '',
             bin_dir: str = '', workdir: Optional[str] = None) -> Description:
    """The processes `ros2 launch PACKAGE FILE name:=value ...` would start."""
    _install()
    FindPackageShare.share = share
    ExecutableInPackage.bin_dir = bin_dir
    spec = importlib.util.spec_from_file_location('launch_file_' + os.path.basename(path)
                                                  .replace('.', '_'), path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    context = Context(arguments or {})
    workdir = workdir or tempfile.mkdtemp(prefix='launch_params_')
    out = Description([], {}, [], {})
    unknown = set(context.given)

    def run(entities):
        for entity in entities:
            if isinstance(entity, DeclareLaunchArgument):
                name = entity.args[0]
                unknown.discard(name)
                value = context.given.get(name)
                if value is None:
                    value = perform(entity.kwargs['default_value'], context)
                choices = entity.kwargs.get('choices')
                if choices is not None and value not in choices:
                    raise ValueError(f'{name}:={value} is not one of {choices}')
                context.launch_configurations[name] = value
                out.arguments[name] = value
            elif isinstance(entity, OpaqueFunction):
                run(entity.kwargs.get('function', entity.args[0] if entity.args else None)(
                    context) or [])
            elif isinstance(entity, (Node, ExecuteProcess)):
                condition = entity.kwargs.get('condition')
                if condition is None or condition.holds(context):
                    out.processes.append(_process(entity, context, workdir, out))
            elif isinstance(entity, (RegisterEventHandler, TimerAction)):
                out.handlers.append(entity)
            elif isinstance(entity, LogInfo):
                logging.getLogger('launch').info(perform(entity.kwargs.get('msg'), context))
            else:
                raise TypeError(f'the stand-in does not know {type(entity).__name__}')

    run(module.generate_launch_description().entities)
    if unknown:
        raise ValueError(f'not launch arguments of {path}: {sorted(unknown)}')
    return out


def _process(entity, context, workdir, out) -> Process:
    kwargs = entity.kwargs
    on_exit = []
    for action in kwargs.get('on_exit') or []:      # an OpaqueFunction: what it returns now
        on_exit += (action.kwargs.get('function', action.args[0] if action.args else None)(
            context) or []) if isinstance(action, OpaqueFunction) else [action]
    if isinstance(entity, ExecuteProcess):
        argv = [str(perform(part, context)) for part in kwargs['cmd']]
        return Process(os.path.basename(argv[0]), argv, on_exit)
    executable = kwargs['executable']
    name = kwargs.get('name')
    argv = [os.path.join(ExecutableInPackage.bin_dir, executable), '--ros-args']
    if name:
        argv += ['-r', f'__node:={name}']
    merged = {}
    for element in kwargs.get('parameters') or []:
        if isinstance(element, dict):
            values = {}
            for key, value in element.items():
                if isinstance(value, ParameterValue):
                    values[key] = value.perform(context)
                elif hasattr(value, 'perform') or isinstance(value, (list, tuple)):
                    values[key] = _yaml_value(perform(value, context))
                else:
                    values[key] = value
            merged.update(values)
            file = os.path.join(workdir, f'{name or executable}_{len(os.listdir(workdir))}.yaml')
            with open(file, 'w') as f:
                yaml.dump({f'/{name}' if name else '/**': {'ros__parameters': values}}, f,
                          Dumper=_NoAliases)
            argv += ['--params-file', file]
        else:
            file = str(perform(element, context))
            with open(file) as f:
                for key, section in (yaml.safe_load(f) or {}).items():
                    if key in (name, f'/{name}', '/**', '**') or name is None:
                        merged.update((section or {}).get('ros__parameters', {}))
            argv += ['--params-file', file]
    for source, target in kwargs.get('remappings') or []:
        argv += ['-r', f'{perform(source, context)}:={perform(target, context)}']
    out.parameters[name or executable] = merged
    return Process(name or executable, argv, on_exit)
