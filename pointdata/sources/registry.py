"""The recording formats pointdata reads: each module of this package registers its own.

A format is one :class:`SourceFormat`: the ``[source] kind`` name of session.toml, its config
dataclass and the loader that reads and checks its ``[source]`` keys, the reader class that opens
it as a :class:`~pointdata.sources.base.Recording`, its ``probe`` and the file suffixes that probe
takes, and (for containers of named topics) a reader of any pose or image topic by name, which the
calibration tools use. A module calls :func:`register` at import; :func:`formats` imports every
module of the package first (``pkgutil`` over the package: the list is the folder itself), so
adding a format is adding one module.

From a notebook or a plugin package, ``register(SourceFormat(...))`` adds a format at run time.
"""

from __future__ import annotations

import importlib
import pkgutil
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

if TYPE_CHECKING:
    from ..session import Table
    from .base import ProbeReport, Recording
    from .topics import TopicReader


@dataclass(frozen=True)
class SourceFormat:
    """One recording format (see module docstring). Formats that are not a session kind of their own
    (``video``: only probed; the video of a MoCap take is read by that take's kind) leave ``config``,
    ``load_config`` and ``open`` None."""

    kind: str
    config: type | None = None  # the frozen [source] config dataclass (has ``kind``, ``path``, ``toml_items()``)
    load_config: Callable[[Table], Any] | None = None  # the [source] table -> config, every key checked
    open: Callable[..., Recording] | None = None  # (path, config, *, directory) -> Recording
    probe: Callable[[Path], ProbeReport] | None = None
    suffixes: tuple[str, ...] = ()  # file suffixes (lower case, with the dot) ``probe`` reads
    topics: Callable[[Path], TopicReader] | None = None  # path -> reader of any topic by name

    @property
    def is_session_kind(self) -> bool:
        return self.load_config is not None and self.open is not None


_FORMATS: dict[str, SourceFormat] = {}
_discovered = False


def register(fmt: SourceFormat) -> SourceFormat:
    """Add (or replace) the format ``fmt.kind``; returns it."""
    if not fmt.kind or fmt.kind != fmt.kind.strip():
        raise ValueError(f"source kind must be a non-empty name, got {fmt.kind!r}")
    if (fmt.load_config is None) != (fmt.open is None) or (fmt.config is None) != (fmt.open is None):
        raise ValueError(f"source kind {fmt.kind!r}: give config, load_config and open together (or none of them)")
    _FORMATS[fmt.kind] = fmt
    return fmt


def unregister(kind: str) -> None:
    """Remove a format added with :func:`register` (a no-op for an unknown kind)."""
    _FORMATS.pop(kind, None)


def _discover() -> None:
    global _discovered
    if _discovered:
        return
    from .. import sources

    for info in pkgutil.iter_modules(sources.__path__):
        importlib.import_module(f"{sources.__name__}.{info.name}")
    _discovered = True


def formats() -> list[SourceFormat]:
    """Every registered format, by kind name."""
    _discover()
    return [_FORMATS[k] for k in sorted(_FORMATS)]


def source_format(kind: str) -> SourceFormat | None:
    """The format registered as ``kind``, or None."""
    _discover()
    return _FORMATS.get(kind)


def session_kinds() -> list[str]:
    """The ``[source] kind`` values session.toml accepts."""
    return [f.kind for f in formats() if f.is_session_kind]


def format_for_suffix(suffix: str) -> SourceFormat | None:
    """The format whose probe reads files ending in ``suffix`` (".mcap"), or None."""
    suffix = suffix.lower()
    return next((f for f in formats() if suffix in f.suffixes and f.probe is not None), None)


def probe_suffixes() -> list[str]:
    """Every file suffix a probe reads, format by format."""
    return [s for f in formats() if f.probe is not None for s in f.suffixes]


def topic_suffixes() -> list[str]:
    """File suffixes of the formats whose topics are read by name (``open_topics``)."""
    return [s for f in formats() if f.topics is not None for s in f.suffixes]
