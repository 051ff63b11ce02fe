"""Errors that reach the user as one line: what was wrong (file, key, frame) and what was expected."""


class VfishError(Exception):
    """Base of every error the command line prints as one line (exit status 2) instead of a traceback."""


class CommandError(VfishError):
    """A command cannot do what was asked (bad argument, missing file)."""
