"""Exceptions for expected, user-facing failures (bad file, bad parameter, bad data)."""


class InputError(ValueError):
    """Bad input from a user or a file. The message is one clear line, shown as is."""


# What a command exits with when its reader closed the pipe (`... | head`), as a Unix tool
# killed by SIGPIPE does (128 + 13).
CLOSED_PIPE_EXIT = 141


def closed_stdout() -> int:
    """After a BrokenPipeError on stdout: point stdout at /dev/null (so that the interpreter's
    flush at exit does not fail again and print a traceback) and return CLOSED_PIPE_EXIT."""
    import os
    import sys
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):       # no stdout descriptor at all: nothing to flush
        pass
    return CLOSED_PIPE_EXIT
