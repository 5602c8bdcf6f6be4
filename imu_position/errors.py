"""Exceptions for expected, user-facing failures (bad file, bad parameter, bad data)."""


class InputError(ValueError):
    """Bad input from a user or a file. The message is one clear line, shown as is."""
