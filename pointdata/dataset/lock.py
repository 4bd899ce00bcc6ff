"""One writer at a time per dataset: :func:`writer_lock`.

Every command that writes a dataset (ingest, add-images, masks import, labels import / set, tags,
crops, split, ...) holds the dataset's writer lock from the moment it reads what it will change
until its last write::

    from pointdata.dataset.lock import writer_lock

    with writer_lock(dataset_root, "tags add"):
        df = read_samples(dataset_root)
        ...
        write_samples(...)

A second writer does not wait: it fails at once with :class:`DatasetLockedError`, whose one-line
message names the holder's command, pid, host and start time. Readers (``read_samples``,
``validate``, ``stats``, ``inspect``, training) never take the lock and never block: writers publish
by atomic renames, so a reader sees the dataset before or after a write, never half of it.

The lock is the file ``<parent>/.<dataset name>.lock`` beside the dataset folder (so it also guards
a dataset that does not exist yet, and never appears inside one), held with ``flock(2)``: the
kernel releases it when the holder dies, even by ``kill -9``. The file records the holder (JSON:
command, pid, host, started_at, argv) for the message, and is removed on release. A lock file left
by a killed writer is stale and taken over by the next writer: its flock is free, or (a child
process inheriting it) its pid is dead on this host. The lock is re-entrant within one process
(a command that calls another writing function of the library keeps its lock).
"""

from __future__ import annotations

import errno
import fcntl
import functools
import inspect
import json
import os
import socket
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator

from ..errors import PointdataError

__all__ = ["DatasetLockedError", "lock_path", "read_holder", "writer_lock", "locks_dataset"]


class DatasetLockedError(PointdataError):
    """Another writer holds the dataset's writer lock."""


_held: dict[str, list] = {}  # lock file -> [fd, depth] for locks this process holds (re-entrancy)
_guard = threading.Lock()


def lock_path(dataset_root: str | Path) -> Path:
    """The lock file of a dataset: ``<parent>/.<name>.lock`` (the folder need not exist)."""
    root = Path(os.path.abspath(dataset_root))
    if root.exists():
        root = root.resolve()  # one lock whatever path (symlink, relative) names the dataset
    return root.parent / f".{root.name}.lock"


def read_holder(path: str | Path) -> dict | None:
    """The holder recorded in a lock file (command, pid, host, started_at), or None."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        return data if isinstance(data, dict) else None
    except (OSError, ValueError):
        return None


def pid_alive(pid: int) -> bool:
    """Whether a process with this pid exists on this host (one we may not signal counts as alive)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _describe(holder: dict | None) -> str:
    if not holder:
        return "another process (no holder recorded yet)"
    return (f"`pointdata {holder.get('command', '?')}` (pid {holder.get('pid', '?')} on {holder.get('host', '?')}, "
            f"since {holder.get('started_at', '?')})")


def _try_lock(path: Path) -> int | None:
    """Open and flock ``path`` without waiting; the fd, or None when someone holds it."""
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            os.close(fd)
            if err.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                return None
            raise
        try:  # the file may have been removed (released) or replaced between open and flock: retry
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)


@contextmanager
def writer_lock(dataset_root: Path, command: str) -> Iterator[Path]:
    """Hold the writer lock of ``dataset_root`` for the ``with`` block; yields the lock file's path.

    ``command``: what the holder is doing, as a user would type it after ``pointdata``
    (``"ingest"``, ``"labels set"``); it appears in the message another writer gets.
    Raises :class:`DatasetLockedError` at once when another writer holds it.
    """
    path = lock_path(dataset_root)
    key = str(path)
    with _guard:
        if key in _held:
            _held[key][1] += 1
            reentered = True
        else:
            reentered = False
    if reentered:
        try:
            yield path
        finally:
            with _guard:
                _held[key][1] -= 1
        return

    path.parent.mkdir(parents=True, exist_ok=True)
    fd = _try_lock(path)
    if fd is None:
        holder = read_holder(path)
        pid = holder.get("pid") if holder else None
        if (holder and holder.get("host") == socket.gethostname() and isinstance(pid, int)
                and pid != os.getpid() and not pid_alive(pid)):
            # held by an orphan (a child of a dead writer kept the file open): the writer is gone
            try:
                os.unlink(path)
            except FileNotFoundError:
                pass
            fd = _try_lock(path)
        if fd is None:
            raise DatasetLockedError(
                f"being written by {_describe(read_holder(path))}; readers are not blocked, writers are one at a "
                f"time: run this again when it has finished (a writer that was killed frees the lock)",
                path=Path(dataset_root))
    previous = read_holder(path)  # a stale record left by a killed writer: taken over
    info = {"command": command, "pid": os.getpid(), "host": socket.gethostname(),
            "started_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "argv": sys.argv}
    if previous and previous.get("pid") != os.getpid():
        info["took_over_from"] = previous
    data = json.dumps(info).encode()
    os.ftruncate(fd, 0)
    os.pwrite(fd, data, 0)
    with _guard:
        _held[key] = [fd, 1]
    try:
        yield path
    finally:
        with _guard:
            del _held[key]
        try:
            os.unlink(path)  # while still holding it: a waiting opener retries on the new file
        except FileNotFoundError:
            pass
        os.close(fd)


def locks_dataset(command: str, *, param: str = "dataset", unless: str | None = None) -> Callable:
    """Decorator: run the function under ``writer_lock(<its param argument>, command)``.

    ``unless``: a boolean parameter (e.g. ``"dry_run"``) that, when true, makes the call a reader.
    """

    def deco(fn: Callable) -> Callable:
        sig = inspect.signature(fn)

        @functools.wraps(fn)
        def wrapper(*args, **kwargs):
            bound = sig.bind(*args, **kwargs)
            bound.apply_defaults()
            if unless is not None and bound.arguments.get(unless):
                return fn(*args, **kwargs)
            with writer_lock(Path(bound.arguments[param]), command):
                return fn(*args, **kwargs)

        return wrapper

    return deco
