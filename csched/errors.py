"""One exception hierarchy for csched: catch `CschedError` to handle anything the toolchain raises."""

from __future__ import annotations


class CschedError(Exception):
    """Root of every error csched raises on purpose; its message is meant for the user."""


class ConfigError(CschedError):
    """A parameter, flag or option is invalid; the message says which and what is allowed."""


class InputError(CschedError):
    """Data handed to csched (states, an initial-condition file, a frame) is malformed."""


class PolicyFileError(CschedError):
    """A policy file is missing, unreadable, foreign or inconsistent; the message names the file."""

    def __init__(self, path: object, reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


class OperationError(CschedError):
    """Something failed while running (a build, a bus, a subprocess)."""


class DiskFullError(OperationError):
    """A write failed because the file system is full (ENOSPC) or the user's quota is spent."""

    def __init__(self, path: object) -> None:
        self.path = str(path)
        super().__init__(
            f"{self.path}: the disk is full (no space left on device); free some space or "
            "write somewhere else"
        )


class DeadlineError(OperationError):
    """A timing budget was exceeded where that is fatal (not where a fallback applies)."""
