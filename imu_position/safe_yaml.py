"""A strict YAML reader for parameter and calibration files.

PyYAML's safe_load still expands aliases (a few hundred bytes of nested aliases expand to
billions of nodes: a "billion laughs" file hangs the reader) and silently keeps the last
of two equal keys (a typo'd copy of a parameter overrides the first one unseen). Neither
has a use in a ROS parameter file, so both are refused here, with the file and the line,
as is a file far larger than any parameter file.
"""
from __future__ import annotations

import os
from typing import Any

import yaml

from imu_position.errors import InputError

MAX_FILE_BYTES = 1 << 20     # a parameter or calibration file is a few kB
MAX_DEPTH = 64               # nesting; ROS parameter files nest 3 or 4 levels deep


class YamlFileError(InputError):
    """A file that is not strict, plain YAML; the message names the file and the line."""


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader without anchors, aliases, merge keys, duplicate keys or deep nesting."""

    _depth = 0

    def compose_node(self, parent, index):
        event = self.peek_event()
        if self._depth >= MAX_DEPTH:        # PyYAML's composer recurses: stop well before
            raise _Refused(event.start_mark, f'nested more than {MAX_DEPTH} levels deep')
        if isinstance(event, yaml.AliasEvent):
            raise _Refused(event.start_mark, f'YAML alias *{event.anchor} is not accepted '
                           '(write the value out)')
        anchor = getattr(event, 'anchor', None)
        if anchor is not None:
            raise _Refused(event.start_mark, f'YAML anchor &{anchor} is not accepted '
                           '(write the value out)')
        self._depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen = {}
            for key_node, _ in node.value:
                if key_node.tag == 'tag:yaml.org,2002:merge':
                    raise _Refused(key_node.start_mark, 'YAML merge keys (<<) are not accepted')
                key = self.construct_object(key_node, deep=True)
                try:
                    first = seen.get(key)
                except TypeError:          # an unhashable key: PyYAML reports it below
                    continue
                if first is not None:
                    raise _Refused(key_node.start_mark, f'duplicate key {_short(key)} '
                                   f'(first at line {first})')
                seen[key] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep=deep)


class _Refused(yaml.YAMLError):
    def __init__(self, mark, problem: str):
        super().__init__(problem)
        self.problem_mark = mark
        self.problem = problem


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + '...'


def load_yaml_file(path: str, what: str = 'YAML file') -> Any:
    """Parse a small YAML file strictly. Raises YamlFileError (one line, with the line number)
    for unreadable, oversized, non-UTF-8, malformed or refused content; FileNotFoundError
    passes through (callers decide whether a missing file is fine)."""
    from imu_position.io.files import read_input_file
    try:
        os.stat(path)
    except FileNotFoundError:
        raise
    except (OSError, ValueError):
        pass                        # a loop, no permission, a NUL: read_input_file says so
    try:
        data = read_input_file(path, MAX_FILE_BYTES, what)   # a FIFO: refused, never opened
    except InputError as exc:
        raise YamlFileError(str(exc)) from None
    try:
        text = data.decode('utf-8')
    except UnicodeDecodeError:
        raise YamlFileError(f'{path} is not a YAML text file (not UTF-8)') from None
    return parse_yaml(text, path)


def parse_yaml(text: str, where: str = '<text>') -> Any:
    """Parse YAML text strictly (see the module doc); errors name `where` and the line."""
    loader = _StrictLoader(text)
    try:
        return loader.get_single_data()
    except yaml.YAMLError as exc:
        # one line: PyYAML's own message spans several, with a source excerpt
        mark = getattr(exc, 'problem_mark', None)
        line = f': line {mark.line + 1}, column {mark.column + 1}' if mark is not None else ''
        problem = getattr(exc, 'problem', None) or str(exc).splitlines()[0] or type(exc).__name__
        if isinstance(exc, _Refused):
            raise YamlFileError(f'{where}{line}: {problem}') from None
        raise YamlFileError(f'{where} is not valid YAML{line}: {problem}') from None
    finally:
        loader.dispose()
