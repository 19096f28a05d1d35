"""The exception hierarchy of :mod:`egomod`.

Every error the package raises on bad input is an :class:`EgoModError`, so a caller (and the
CLI) can catch the package's own errors without catching programming mistakes. The specific
classes also derive from the builtin they refine (``ValueError``, ``FileNotFoundError``), so
code written against the builtins keeps working.
"""

from __future__ import annotations


class EgoModError(Exception):
    """Base class of every error raised by :mod:`egomod` on bad input or bad files."""


class InvalidArgumentError(EgoModError, ValueError):
    """An argument has a wrong value, shape or type (the message names it)."""


class GridError(InvalidArgumentError):
    """A :class:`~egomod.grid.GridSpec` is ill-formed or two grids do not match."""


class ModFormatError(EgoModError, ValueError):
    """A Map-of-Dynamics file is truncated, of another version or lacks an array."""


class TrajectoryFormatError(EgoModError, ValueError):
    """A trajectory file cannot be parsed (wrong column count, bad header, bad number)."""


class MapFormatError(EgoModError, ValueError):
    """An occupancy map (nav2 YAML + image), a places file or a site file is invalid."""


class ImportFormatError(EgoModError, ValueError):
    """An external MoD file (CLiFF-map XML, intensity XML, histogram CSV) is invalid, or does
    not register with the map it is imported onto."""


class ConfigError(EgoModError, ValueError):
    """A configuration file has an unknown key, a missing key or a bad value."""


class DatasetError(EgoModError):
    """A dataset directory is missing its manifest, or a shard is missing or corrupt."""


class CheckpointError(EgoModError):
    """A checkpoint is truncated, of another version or for another site's grid."""


class LockedError(EgoModError):
    """An output folder is being written by another process (it holds the folder's lock)."""


class WriteError(EgoModError, OSError):
    """A file cannot be written; the message and ``filename`` name the destination.

    Also an :class:`OSError` (``errno``, ``strerror``, ``filename``), so callers that catch
    OS errors keep working; ``str()`` is the one-line message, not OSError's ``[Errno n]``.
    """

    def __init__(self, message: str, errno: int | None, strerror: str | None, filename: str):
        super().__init__(errno, strerror, filename)
        self.message = message

    def __str__(self) -> str:
        return self.message

    def __reduce__(self):  # OSError pickles its args only; the message is needed too
        return (type(self), (self.message, self.errno, self.strerror, self.filename))
