"""The error hierarchy. Every error the project raises on purpose derives from ShimmerliveError.

Each class carries the process exit code the command line uses for it (see docs/interfaces.md):
2 usage, 3 bad input, 4 device error, 5 an output could not be written, 130 interrupted
(143 terminated by SIGTERM). Messages are one line, name the problem
and, where there is one, the fix.
"""

from __future__ import annotations


class ShimmerliveError(Exception):
    """Base of all errors raised by shimmerlive on purpose."""

    exit_code: int = 1


class UsageError(ShimmerliveError):
    """The command line was used wrongly (bad flag combination, missing argument)."""

    exit_code = 2


class ConfigError(ShimmerliveError):
    """A settings or scenario file, or a settings value, is invalid."""

    exit_code = 3


class InputError(ShimmerliveError):
    """An input file is unreadable, corrupt, truncated beyond use or not what it claims."""

    exit_code = 3


class RecordingError(InputError):
    """A recording (.mcap) cannot be written or read."""


class OutputError(ShimmerliveError):
    """An output file cannot be created, written or finished (folder missing or read-only, disk
    full, another run writing it). What was written before stays readable."""

    exit_code = 5


class RecordingWriteError(RecordingError, OutputError):
    """A recording (.mcap) cannot be created or written (a full disk): an output's error (exit 5),
    caught where recordings' errors are. ``reason``: the system's words ("No space left on
    device") and the fix, for a caller that words its own message; ``cause``: the system's
    words alone."""

    exit_code = 5

    def __init__(self, message: str, reason: str = "", cause: str = "") -> None:
        super().__init__(message)
        self.reason = reason or message
        self.cause = cause or self.reason


class DeviceError(ShimmerliveError):
    """A Shimmer3 (or its port) is missing, silent, refuses a command or is lost for good."""

    exit_code = 4


class UnitLost(DeviceError):
    """A unit lost for good: its link could not be reopened (reconnection given up or off)."""


class ProtocolError(DeviceError):
    """Bytes from a device do not follow the Shimmer3 protocol."""


class DeviceTimeout(DeviceError):
    """A device did not answer (or stopped streaming) within the allowed time."""
