"""Output files that cannot clobber an input or leave a half-written file behind.

* check_output_file / check_output_dir: refuse an output before any work starts: the same
  file as an input (also through a symlink or a hard link), inside an input bag, a missing
  or unwritable folder, a directory where a file is wanted, two outputs on one file.
* AtomicFile / OutputSet: write into a temporary file beside the target, fsync it, and
  rename it over the target only when everything succeeded (os.replace is atomic on one
  file system), so a failed or interrupted run leaves the previous file, or nothing.
  A symlinked target is written through to the file it points at. A new file gets the
  permissions any new file gets (0666 less the umask), an existing one keeps its mode.
* make_output_dir: create the one directory an option names (never its parents), and
  remove it again if the run fails.
"""
from __future__ import annotations

import errno
import io
import os
import secrets
import shutil
from typing import Dict, Iterable, List, Optional, Sequence

from imu_position.errors import InputError

NEW_FILE_MODE = 0o666         # the kernel applies the umask, as for any new file


def same_file(a: str, b: str) -> bool:
    """True when a and b name one file (symlinks and hard links included)."""
    try:
        return os.path.samefile(a, b)
    except OSError:            # one does not exist (yet): compare where they resolve to
        return os.path.realpath(a) == os.path.realpath(b)


def _inside(path: str, directory: str) -> bool:
    path, directory = os.path.realpath(path), os.path.realpath(directory)
    return os.path.commonpath([path, directory]) == directory


def _describe(option: str, path: str) -> str:
    return f'{option} {path}' if option else path


def check_not_an_input(path: str, inputs: Iterable[str], option: str = '') -> None:
    """Refuse an output that is one of the inputs, or an existing file of an input directory."""
    for source in inputs:
        if not source or not os.path.lexists(source):
            continue             # nothing there to protect; the reader says it is missing
        if os.path.isdir(source):
            if _inside(path, source):     # a bag folder is read as a whole
                raise InputError(f'{_describe(option, path)}: is inside the input folder '
                                 f'{source}; choose another output')
            if os.path.exists(path) and same_file(path, source):
                raise InputError(f'{_describe(option, path)}: is the input {source}; choose '
                                 'another output')
        elif same_file(path, source):
            raise InputError(f'{_describe(option, path)}: is the input {source}; it would be '
                             'overwritten; choose another output')


# Raw recordings and bags by name; CSV exports and recordings under other names by content.
LOG_EXTENSIONS = ('.bin', '.ximu3', '.mcap', '.db3')


def log_like(path: str) -> Optional[str]:
    """What an existing file is when it is a log that no output may replace without --force
    (a raw recording, a bag or a file of one, an x-io or x-IMU3 CSV export); else None."""
    target = os.path.realpath(path)
    if not os.path.isfile(target):
        return None
    name = os.path.basename(target)
    folder = os.path.dirname(target)
    if name.lower().endswith(LOG_EXTENSIONS):
        return f'a log ({os.path.splitext(name)[1]})'
    if os.path.isfile(os.path.join(folder, 'metadata.yaml')):
        return f'a file of the rosbag2 bag {folder}'
    try:
        with open(target, 'rb') as f:
            head = f.read(8192)
    except OSError:
        return None
    text = head[:64].lstrip(b'\xef\xbb\xbf').lower()
    if head.startswith(b'\x89MCAP'):
        return 'an MCAP bag'
    if text.startswith(b'packet number'):
        return 'an x-io CSV export'
    if text.startswith(b'timestamp (us)'):
        return 'an x-IMU3 CSV export'
    from imu_position.protocol.detect import detect_device
    if len(head) >= 64 and detect_device(head) is not None:
        return 'an x-IMU recording'
    return None


def _check_folder(folder: str, what: str) -> None:
    if not os.path.isdir(folder):
        if os.path.exists(folder):
            raise InputError(f'{what}: {folder} is not a directory')
        raise InputError(f'{what}: directory {folder} does not exist')
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f'{what}: cannot write in directory {folder} (permission denied)')


def check_output_file(path: str, inputs: Iterable[str] = (), option: str = '-o',
                      overwrite: bool = True, force: bool = False) -> str:
    """Check an output file before any work; returns the path. InputError says why not.
    An existing log (log_like) is replaced only with `force` (--force)."""
    if not path:
        raise InputError(f'{option}: empty path')
    what = _describe(option, path)
    check_not_an_input(path, inputs, option)
    if os.path.isdir(path):
        raise InputError(f'{what}: is a directory; give a file name')
    target = os.path.realpath(path)
    _check_folder(os.path.dirname(target), what)
    if os.path.exists(target):
        if not overwrite:
            raise InputError(f'{what}: exists already (use --force to overwrite)')
        if not os.path.isfile(target):
            raise InputError(f'{what}: exists and is not a regular file')
        if not os.access(target, os.W_OK):
            raise InputError(f'{what}: the existing file is read-only')
        kind = None if force else log_like(target)
        if kind:
            raise InputError(f'{what}: exists and is {kind}; it would be overwritten (use '
                             '--force to overwrite it)')
    return path


def check_output_dir(path: str, inputs: Iterable[str] = (), option: str = '-o') -> str:
    """Check an output directory (which may not exist yet: its parent must) before any work."""
    if not path:
        raise InputError(f'{option}: empty path')
    what = _describe(option, path)
    for source in inputs:
        if source and os.path.exists(source) and os.path.isdir(source) and same_file(path, source):
            raise InputError(f'{what}: is the input {source}; choose another output')
    if os.path.exists(path):
        if not os.path.isdir(path):
            raise InputError(f'{what}: exists and is not a directory')
        _check_folder(path, what)
    else:
        parent = os.path.dirname(os.path.abspath(path))
        _check_folder(parent, what)
    return path


def check_bag_output(path: str, inputs: Iterable[str] = (), force: bool = False,
                     option: str = '-o') -> str:
    """A bag output (a .mcap file, else a bag folder) before any work: never an input, nor
    a folder holding one (--force replaces the whole folder)."""
    if path.endswith('.mcap'):
        return check_output_file(path, inputs, option, overwrite=force, force=force)
    check_output_dir(path, inputs, option)
    if os.path.exists(path):
        if not force:
            raise InputError(f'{option} {path}: exists already; choose another output or --force')
        for source in inputs:
            if source and os.path.exists(source) and _inside(source, path):
                raise InputError(f'{option} {path}: holds the input {source}, and --force '
                                 'would replace the whole folder; choose another output')
    return path


def check_distinct(outputs: Dict[str, str]) -> None:
    """Refuse two outputs on one file (e.g. -o out.png --plot out.png)."""
    items = [(option, path) for option, path in outputs.items() if path]
    for i, (option_a, a) in enumerate(items):
        for option_b, b in items[i + 1:]:
            if same_file(a, b):
                raise InputError(f'{option_a} and {option_b} name the same file {a}')


def make_output_dir(path: str) -> bool:
    """Create `path` (not its parents) unless it exists; True when this call created it."""
    try:
        os.mkdir(path)
        return True
    except FileExistsError:
        if not os.path.isdir(path):
            raise InputError(f'{path}: exists and is not a directory') from None
        return False
    except FileNotFoundError:
        raise InputError(f'{path}: directory {os.path.dirname(os.path.abspath(path))} '
                         'does not exist') from None


def remove_if_empty(path: str) -> None:
    try:
        os.rmdir(path)
    except OSError:
        pass


def fsync_directory(path: str) -> None:
    """Make a rename in `path` durable (ignored where directories cannot be fsynced)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _open_temp_beside(target: str):
    """(fd, path) of a new, exclusive temporary file in the target's directory."""
    directory, name = os.path.split(target)
    for _ in range(100):
        tmp = os.path.join(directory, f'.{name[:200]}.{secrets.token_hex(4)}.tmp')
        try:
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, NEW_FILE_MODE), tmp
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, 'no free temporary file name', directory)


class AtomicFile:
    """One output file written atomically. Use as a context manager (commits when the block
    succeeds, discards on any exception), or call commit() / discard() yourself.

    `file` is the open file object (text with `encoding`/`newline`, or binary).
    """

    def __init__(self, path: str, binary: bool = False, encoding: str = 'utf-8',
                 newline: Optional[str] = None):
        self.path = os.fspath(path)
        self.target = os.path.realpath(self.path)      # through a symlink to its target
        try:
            existing_mode = os.stat(self.target).st_mode & 0o7777
        except FileNotFoundError:
            existing_mode = None
        except (OSError, ValueError) as exc:        # ValueError: a NUL in the path
            raise InputError(f'cannot write {self.path}: '
                             f'{getattr(exc, "strerror", None) or exc}') from None
        try:
            fd, self.tmp = _open_temp_beside(self.target)
        except FileNotFoundError:
            raise InputError(f'cannot write {self.path}: directory '
                             f'{os.path.dirname(self.target)} does not exist') from None
        except OSError as exc:
            raise InputError(f'cannot write {self.path}: {exc.strerror or exc}') from None
        try:
            if existing_mode is not None:
                os.fchmod(fd, existing_mode)
            raw = os.fdopen(fd, 'wb')
        except BaseException:
            os.close(fd)
            os.unlink(self.tmp)
            raise
        self.file = raw if binary else io.TextIOWrapper(raw, encoding=encoding, newline=newline)
        self.done = False

    def _flush(self) -> None:
        self.file.flush()
        os.fsync(self.file.fileno())
        self.file.close()

    def commit(self) -> str:
        """fsync and rename over the target; returns the path written."""
        if self.done:
            return self.path
        try:
            self._flush()
            os.replace(self.tmp, self.target)
        except BaseException:
            self.discard()
            raise
        self.done = True
        fsync_directory(os.path.dirname(self.target))
        return self.path

    def discard(self) -> None:
        if self.done:
            return
        self.done = True
        try:
            self.file.close()
        except Exception:  # noqa: BLE001 - already failing; the temporary file goes anyway
            pass
        try:
            os.unlink(self.tmp)
        except FileNotFoundError:
            pass

    def __enter__(self):
        return self.file

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.commit()
        else:
            self.discard()
        return False


class OutputSet:
    """Several output files committed together at the end of a run (or none of them).

        with OutputSet() as outputs:
            f = outputs.open('out.csv')            # an AtomicFile's file object
            ...
        # all renamed into place here; after an exception, every temporary file is removed
    """

    def __init__(self):
        self.files: List[AtomicFile] = []
        self.created_dirs: List[str] = []

    def open(self, path: str, binary: bool = False, encoding: str = 'utf-8',
             newline: Optional[str] = None):
        out = AtomicFile(path, binary=binary, encoding=encoding, newline=newline)
        self.files.append(out)
        return out.file

    def paths(self) -> List[str]:
        return [f.path for f in self.files]

    def commit(self) -> List[str]:
        try:
            for f in self.files:          # everything on disk first, then the renames
                if not f.done:
                    f._flush()
        except BaseException:
            self.discard()
            raise
        for f in self.files:
            if not f.done:
                os.replace(f.tmp, f.target)
                f.done = True
        for directory in {os.path.dirname(f.target) for f in self.files}:
            fsync_directory(directory)
        return self.paths()

    def discard(self) -> None:
        for f in self.files:
            f.discard()
        for d in reversed(self.created_dirs):
            remove_if_empty(d)

    def __enter__(self) -> 'OutputSet':
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.commit()
        else:
            self.discard()
        return False


def replace_tree(new_dir: str, target: str) -> None:
    """Move a finished directory `new_dir` onto `target`, replacing what is there (a
    directory or a file) only once the new one is complete."""
    old = None
    if os.path.lexists(target):
        old = f'{target}.{secrets.token_hex(4)}.old'
        os.rename(target, old)
    try:
        os.rename(new_dir, target)
    except BaseException:
        if old is not None:
            os.rename(old, target)
        raise
    if old is not None:
        if os.path.isdir(old) and not os.path.islink(old):
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.unlink(old)
    fsync_directory(os.path.dirname(os.path.abspath(target)))


def savefig_atomic(fig, path: str, outputs: Optional[OutputSet] = None, **kwargs) -> None:
    """fig.savefig into an atomic file (its format from the extension)."""
    fmt = os.path.splitext(path)[1].lstrip('.').lower() or None
    if outputs is not None:
        fig.savefig(outputs.open(path, binary=True), format=fmt, **kwargs)
        return
    with AtomicFile(path, binary=True) as f:
        fig.savefig(f, format=fmt, **kwargs)


def supported_image_types() -> Sequence[str]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    return sorted(FigureCanvasAgg(Figure()).get_supported_filetypes())


def check_plot_path(path: str, inputs: Iterable[str] = (), option: str = '--plot',
                    force: bool = False) -> str:
    """A plot output: a supported image type and a writable place, before any work."""
    ext = os.path.splitext(path)[1].lstrip('.').lower()
    supported = supported_image_types()
    if ext not in supported:
        raise InputError(f'{option} {path}: unsupported image type {ext or "(none)"!r}; use '
                         'one of ' + ', '.join(supported))
    return check_output_file(path, inputs, option, force=force)
