"""Exceptions raised by grasptrace.

Every error a user can cause with bad input is a :class:`GrasptraceError`; the command line
prints its message (never a traceback) and exits with code 2.
"""

from __future__ import annotations


class GrasptraceError(Exception):
    """Base class of all errors grasptrace raises for bad input or an impossible request."""


class RecordingError(GrasptraceError):
    """A recording bundle (or one of its files) is malformed.

    Parameters
    ----------
    message : str
        What is wrong: the expected and the found value.
    file : str, optional
        The file, relative to the bundle or absolute.
    key : str, optional
        The TOML key or CSV column concerned.
    row : int, optional
        The 1-based line number in the file (the header is line 1).
    """

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        key: str | None = None,
        row: int | None = None,
    ) -> None:
        self.file = file
        self.key = key
        self.row = row
        self.detail = message
        where = []
        if file is not None:
            where.append(str(file))
        if row is not None:
            where.append(f"line {row}")
        if key is not None:
            where.append(f"'{key}'")
        prefix = ", ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class ConfigError(GrasptraceError):
    """An analysis parameter or configuration file is invalid."""


class OutputError(GrasptraceError):
    """An output cannot be written (target exists without --force, not writable, ...)."""


class ImportFormatError(RecordingError):
    """A foreign recording (marker export, BVH, keypoint array) cannot be imported."""
