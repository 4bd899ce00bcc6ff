"""Error types. Every message names the file and, where there is one, the item.

The CLI prints ``str(err)`` on one line and exits non-zero; the library raises.
"""

from __future__ import annotations

from pathlib import Path


class PointdataError(Exception):
    """Base class: a problem with user input that pointdata can explain in one line."""

    def __init__(self, message: str, *, path: str | Path | None = None, item: str | None = None):
        self.path = str(path) if path is not None else None
        self.item = item
        self.detail = message
        where = ""
        if self.path:
            where = f"{self.path}"
            if item:
                where += f" [{item}]"
            where += ": "
        elif item:
            where = f"[{item}]: "
        super().__init__(f"{where}{message}")


class StrictImportError(PointdataError):
    """``strict``: some items of an import could not be imported, so nothing was written.

    The one exit-code rule of the import commands (docs/exit-codes.md): items reported -> exit 0
    with a warning; ``--strict`` -> this error, exit 3 (EXIT_PROBLEMS), nothing written.
    """

    exit_code = 3


class SessionError(PointdataError):
    """session.toml is missing, malformed, or names something that is not there."""


class SourceError(PointdataError):
    """A recording cannot be read: corrupt file, missing topic, unknown encoding, bad pose."""


class DamagedRecordingError(SourceError):
    """A recording that is damaged (cut short, corrupt) and whose source can still read the part before the damage.

    Raised by the source (the MCAP reader). ``salvage(dst)``, set by the source (None where nothing can be
    kept), writes that readable start as a well-formed recording at ``dst`` and returns where it stopped:
    ``{"messages", "last_log_time_ns", "stopped_at_byte", "size_bytes", "reason"}``. ``format`` names the
    file format for messages ("MCAP").
    """

    def __init__(self, message: str, *, path: str | Path | None = None, item: str | None = None,
                 salvage=None, format: str = "recording"):
        super().__init__(message, path=path, item=item)
        self.salvage = salvage  # Callable[[Path], dict] | None; picklable (a worker process may raise this)
        self.format = format


class DatasetError(PointdataError):
    """A dataset folder is not a pointdata dataset, or cannot be written safely."""


class SyncError(PointdataError):
    """Time alignment cannot be done as asked."""
