"""Frame ids (header.frame_id, TF frames): the rule every parameter and option checks.

tf2 refuses a frame id with a leading slash, and tools that take frame names on a command
line or in a URDF cannot express spaces or control characters. So a frame id here is what
a ROS name allows: tokens of letters, digits and underscores joined by single slashes,
no leading or trailing slash, at most MAX_FRAME_ID_LENGTH characters.
"""
from __future__ import annotations

import re
from typing import Optional

MAX_FRAME_ID_LENGTH = 256
_TOKEN = re.compile(r'[A-Za-z0-9_]+\Z')


def frame_id_problem(value: str, allow_empty: bool = False) -> Optional[str]:
    """Why `value` is not a usable frame id, or None when it is."""
    if not isinstance(value, str):
        return f'a frame id must be a string, got {type(value).__name__}'
    if not value:
        return None if allow_empty else 'a frame id must not be empty'
    if len(value) > MAX_FRAME_ID_LENGTH:
        return (f'a frame id of {len(value)} characters is too long '
                f'(at most {MAX_FRAME_ID_LENGTH})')
    if value.startswith('/'):
        return 'a frame id must not start with "/" (tf2 rejects it)'
    if any(ch.isspace() for ch in value):
        return 'a frame id must not contain spaces or other whitespace'
    if value.endswith('/') or '//' in value:
        return 'a frame id must not end with "/" or contain "//"'
    for token in value.split('/'):
        if not _TOKEN.match(token):
            bad = next(ch for ch in token if not (ch.isascii() and (ch.isalnum() or ch == '_')))
            return (f'a frame id may hold only letters, digits, "_" and "/" '
                    f'(like a ROS name), not {bad!r}')
    return None


class FrameIdCheck:
    """frame_id_problem for a stream of header frame ids: one check per distinct id in a
    row (a stream repeats its frame id), so it costs a string compare per message."""

    def __init__(self):
        self._last: Optional[str] = None
        self._last_problem: Optional[str] = None

    def problem(self, frame_id: str) -> Optional[str]:
        if frame_id != self._last:
            self._last = frame_id
            self._last_problem = frame_id_problem(frame_id)
        return self._last_problem
