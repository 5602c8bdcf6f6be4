"""Input files a user names, checked before they are opened: one clear line for anything that
is not a readable regular file.

A pipe (`process <(cat log.BIN)`), a FIFO or a character device (/dev/urandom) has no size
and may never end; opening a FIFO blocks until a writer comes. A symlink loop or a broken
link is not "no such file". Every reader of a user's file goes through here:

    check_input_file(path)               -> os.stat_result (a regular file, or a directory
                                            with allow_directory); InputError says why not
    read_input_file(path, limit=None)    -> its bytes; never blocks on a FIFO put in its place
"""
from __future__ import annotations

import errno
import os
import stat
from typing import Optional

from imu_position.errors import InputError


def kind_of(mode: int) -> str:
    """What a file of st_mode `mode` is, in words."""
    if stat.S_ISFIFO(mode):
        return 'a pipe or FIFO'
    if stat.S_ISCHR(mode):
        return 'a character device'
    if stat.S_ISBLK(mode):
        return 'a block device'
    if stat.S_ISSOCK(mode):
        return 'a socket'
    if stat.S_ISDIR(mode):
        return 'a directory'
    return 'not a regular file'


def _stat_error(path: str, exc: OSError) -> InputError:
    if exc.errno == errno.ENOENT:
        if os.path.islink(path):
            return InputError(f'{path}: is a broken symbolic link (to {os.readlink(path)!r})')
        return InputError(f'{path}: no such file')
    if exc.errno == errno.ELOOP:
        return InputError(f'{path}: is a symbolic link loop')
    if exc.errno == errno.EACCES:
        return InputError(f'{path}: permission denied')
    return InputError(f'{path}: cannot open ({exc.strerror or exc})')


def check_input_file(path: str, allow_directory: bool = False) -> os.stat_result:
    """The stat of `path`, when it is a regular file (or a directory, if allowed)."""
    try:
        st = os.stat(path)
    except OSError as exc:
        raise _stat_error(path, exc) from None
    except ValueError:                          # a NUL in the path
        raise InputError(f'{path!r}: not a valid path') from None
    if stat.S_ISREG(st.st_mode) or (allow_directory and stat.S_ISDIR(st.st_mode)):
        return st
    if stat.S_ISDIR(st.st_mode):
        raise InputError(f'{path}: is a directory, not a file')
    raise InputError(f'{path}: is {kind_of(st.st_mode)}, not a regular file; save the data '
                     'to a file first')


def read_input_file(path: str, limit: Optional[int] = None, what: str = 'file') -> bytes:
    """The bytes of a regular file. Opened without blocking (a FIFO put in the file's place
    after the check cannot hang the open) and checked again on the open descriptor; more
    than `limit` bytes is refused."""
    check_input_file(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, 'O_NONBLOCK', 0))
    except OSError as exc:
        raise _stat_error(path, exc) from None
    with os.fdopen(fd, 'rb') as f:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise InputError(f'{path}: is {kind_of(st.st_mode)}, not a regular file')
        if limit is not None and st.st_size > limit:
            raise InputError(f'{path}: {st.st_size} bytes is far too large for a {what} '
                             f'(limit {limit} bytes)')
        try:
            data = f.read() if limit is None else f.read(limit + 1)
        except OSError as exc:
            raise InputError(f'{path}: cannot read ({exc.strerror or exc})') from None
    if limit is not None and len(data) > limit:      # it grew since the check
        raise InputError(f'{path}: too large for a {what} (limit {limit} bytes)')
    return data
