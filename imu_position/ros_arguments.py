"""A console script's ROS arguments, checked before rclpy.init. ROS-free.

rcl parses `--ros-args --params-file FILE` itself, in C, inside rclpy.init: a 50 MB file
(1.85 M keys) kept it at full CPU for over 12 minutes, deaf to SIGINT and SIGTERM (no Python
code runs to take the signal); a YAML list or a missing file ended in a 22-line RCLError
traceback; a FIFO blocked the open. So every params file is read here first, as
`process --params` reads one: a regular file (imu_position.io.files), at most
safe_yaml.MAX_FILE_BYTES, strict YAML (safe_yaml: rcl refuses aliases as well, and keeps the
last of two equal keys silently), and shaped as node names over `ros__parameters` mappings.

Parameter names no node takes were ignored without a word (rclpy drops an override nobody
declares): names from a node's own section, or from `-p`, that the node does not declare are
warned about; from a wildcard section (`/**`) only names that no node of this package
declares, since such a section serves several nodes.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

from imu_position.errors import InputError
from imu_position.parameters import short_repr

# rclpy's own parameters, declared on every node
ROS_OWN_PARAMETERS = frozenset({'use_sim_time', 'start_type_description_service'})
_FLAGS = frozenset({'--enable-rosout-logs', '--disable-rosout-logs', '--enable-stdout-logs',
                    '--disable-stdout-logs', '--enable-external-lib-logs',
                    '--disable-external-lib-logs'})
WILDCARDS = ('*', '**')


class RosArgumentError(InputError):
    """A ROS argument that rcl would refuse with a traceback, or hang on; one line."""


@dataclass
class RosArguments:
    params_files: List[str] = field(default_factory=list)
    params: List[Tuple[Optional[str], str]] = field(default_factory=list)   # (node or None, name)
    node_name: Optional[str] = None          # a `-r __node:=NAME` remap


def parse_ros_arguments(argv: Sequence[str]) -> RosArguments:
    """The params files, `-p` names and node-name remap of every --ros-args section."""
    out = RosArguments()
    inside = False
    args = list(argv)
    i = 0
    while i < len(args):
        arg = args[i]
        i += 1
        if arg == '--ros-args':
            inside = True
            continue
        if not inside:
            continue
        if arg == '--':
            inside = False
            continue
        if arg in _FLAGS:
            continue
        if arg in ('--params-file', '-p', '--param', '-r', '--remap', '-e', '--enclave',
                   '--log-level', '--log-file-name', '--log-config-file'):
            if i >= len(args):
                raise RosArgumentError(f'{arg} needs a value')
            value = args[i]
            i += 1
            if arg == '--params-file':
                out.params_files.append(value)
            elif arg in ('-p', '--param'):
                if ':=' not in value:
                    raise RosArgumentError(f'{arg} {short_repr(value, 60)}: not NAME:=VALUE')
                rule = value.split(':=', 1)[0]
                node, _, name = rule.rpartition(':')
                out.params.append((node or None, name))
            elif arg in ('-r', '--remap'):
                rule, _, target = value.partition(':=')
                node, _, what = rule.rpartition(':')
                if what == '__node' and not node:
                    out.node_name = target
    return out


SHAPE = '(a params file is NODE: ros__parameters: NAME: VALUE)'


def _sections(doc, path: str, where: Tuple[str, ...] = ()):
    """(node path, ros__parameters) of every node section; RosArgumentError for a shape rcl
    refuses (a list or a scalar where node names or ros__parameters belong)."""
    if not isinstance(doc, dict):
        if not where:
            raise RosArgumentError(f'--params-file {path}: a YAML {type(doc).__name__}, not a '
                                   f'mapping of node names {SHAPE}')
        raise RosArgumentError(f'--params-file {path}: {"/".join(where)!r} is a value outside '
                               f'ros__parameters {SHAPE}')
    for key, value in doc.items():
        if key == 'ros__parameters':
            if not isinstance(value, dict):
                raise RosArgumentError(f'--params-file {path}: ros__parameters of '
                                       f'{"/".join(where)!r} is not a mapping {SHAPE}')
            yield where, value
        else:
            yield from _sections(value, path, where + (str(key),))


def _node_of(where: Tuple[str, ...]) -> str:
    """The last name of a section's path: '/ns/estimator' and ('ns', 'estimator') alike."""
    parts = [p for key in where for p in key.split('/') if p]
    return parts[-1] if parts else ''


def _flat(params: dict, prefix: str = '') -> Iterable[str]:
    """Parameter names of a ros__parameters mapping (nested mappings: dotted names)."""
    for key, value in params.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            yield from _flat(value, name + '.')
        else:
            yield name


def _known(name: str, names: frozenset) -> bool:
    return name in names or name in ROS_OWN_PARAMETERS or name.startswith('qos_overrides.')


def check_ros_arguments(argv: Sequence[str], nodes: Dict[str, Iterable[str]],
                        package_names: Iterable[str] = ()) -> List[str]:
    """Check the ROS arguments of a process holding `nodes` (node name -> the parameter names
    it declares) before rclpy reads them. Raises RosArgumentError (one line) for a params
    file rcl would choke on; returns warning lines for unknown parameter names.
    package_names: every parameter name any node of the package declares."""
    from imu_position.io.files import check_input_file
    from imu_position.safe_yaml import load_yaml_file
    parsed = parse_ros_arguments(argv)
    declared = {name: frozenset(names) for name, names in nodes.items()}
    if parsed.node_name is not None and len(declared) == 1:
        (only,) = declared.values()
        declared = {parsed.node_name: only}
    every = frozenset(package_names).union(*declared.values())
    unknown: Dict[str, List[str]] = {}
    nothing: List[str] = []

    def note(source: str, name: str) -> None:
        unknown.setdefault(source, [])
        if name not in unknown[source]:
            unknown[source].append(name)

    for path in parsed.params_files:
        try:
            check_input_file(path)
            doc = load_yaml_file(path, 'parameter file')
        except FileNotFoundError:
            raise RosArgumentError(f'--params-file {path}: no such file') from None
        except InputError as exc:
            raise RosArgumentError(f'--params-file {exc}') from None
        applies = False
        for where, params in _sections(doc, path) if doc is not None else ():
            node = _node_of(where)
            if node in WILDCARDS:
                names = every
            elif node in declared:
                names = declared[node]
            else:
                continue                           # another node's section
            applies = True
            for name in _flat(params):
                if not _known(name, names):
                    note(path, name)
        if not applies:                            # a typo'd node name, another node's file
            nothing.append(path)
    for node, name in parsed.params:
        if node is None:
            names = frozenset().union(*declared.values())
        elif node in declared:
            names = declared[node]
        else:
            continue
        if not _known(name, names):
            note('-p', name)
    warnings = [f'nothing in {path} applies here: no section for '
                + ', '.join(sorted(declared)) + ' nor /** (a typo in a node name?)'
                for path in nothing]
    for source, names in unknown.items():
        text = ', '.join(names)
        if len(text) > 200:
            text = text[:200] + f'... ({len(names)} names)'
        where = 'given with -p' if source == '-p' else f'in {source}'
        warnings.append(f'ignoring unknown parameters {where}: {text} (no node here declares '
                        'them: a typo?)')
    return warnings


def package_parameter_names() -> frozenset:
    """Every parameter name a node of this package declares (driver, calibrator, estimator,
    the one-process pipeline)."""
    from imu_position.calibration.config import CALIBRATOR_PARAMETERS
    from imu_position.driver.config import DRIVER_PARAMETERS
    from imu_position.fusion.config import ESTIMATOR_PARAMETERS
    from imu_position.estimator.config import NODE_PARAMETERS
    from imu_position.estimator.pipeline import PIPELINE_PARAMETERS
    return frozenset(s.name for specs in (CALIBRATOR_PARAMETERS, DRIVER_PARAMETERS,
                                          ESTIMATOR_PARAMETERS, NODE_PARAMETERS,
                                          PIPELINE_PARAMETERS) for s in specs)
