"""Temporary files and folders that end up as the user's files get the modes the umask asks for.

``tempfile.mkdtemp`` makes folders 0700 and ``mkstemp`` files 0600, whatever the umask; a dataset,
split or session file published from them by a rename would keep those private modes.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def umask() -> int:
    """The process umask (read without changing it for long: set and restore at once)."""
    old = os.umask(0o022)
    os.umask(old)
    return old


def honour_umask(path: str | Path, *, folder: bool | None = None) -> None:
    """chmod ``path`` to 0777 (folder) or 0666 (file) minus the umask."""
    p = Path(path)
    is_dir = p.is_dir() if folder is None else folder
    os.chmod(p, (0o777 if is_dir else 0o666) & ~umask())


def mkdtemp(**kwargs) -> str:
    """``tempfile.mkdtemp`` with the umask's folder mode."""
    d = tempfile.mkdtemp(**kwargs)
    honour_umask(d, folder=True)
    return d


def mkstemp(**kwargs) -> tuple[int, str]:
    """``tempfile.mkstemp`` with the umask's file mode."""
    fd, name = tempfile.mkstemp(**kwargs)
    os.fchmod(fd, 0o666 & ~umask())
    return fd, name
