"""Domain exceptions of ftaic.

The command line catches :class:`FtaicError`, prints its one-line message and exits with
code 2; anything else is an internal error (exit code 1).
"""

from __future__ import annotations


class FtaicError(Exception):
    """Base class of every error that is the user's to fix."""


class ConfigError(FtaicError, ValueError):
    """A scenario, campaign or option is invalid.

    The message names the file, the field path, the value received and what is expected.
    """


class NotCalibratedError(FtaicError, RuntimeError):
    """A detector was used before its healthy residual moments were computed."""


class NumericalError(FtaicError, ArithmeticError):
    """A linear-algebra step failed; the message says which setting to change."""
