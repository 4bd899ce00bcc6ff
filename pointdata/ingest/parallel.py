"""Sessions ingested in parallel worker processes (``jobs > 1``): each worker stores its session's images
into the shared staging folder and sends its rows back; progress comes through a queue to one bar here."""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pandas as pd

from ..session import Session
from .frames import ErrorPolicy
from .report import SessionReport
from .session import ingest_session

_QUEUE = None  # the progress queue of this worker process (set by _init_worker)


def _init_worker(queue) -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops the workers
    exit_with_parent()
    global _QUEUE
    _QUEUE = queue


def exit_with_parent() -> None:
    """A worker whose ingest process died (kill -9) stops too, instead of writing on into a staging
    folder that the next writer removes."""
    import threading
    import time

    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, daemon=True, name="pointdata-parent-watch").start()


def session_job(session: Session, stage: Path, size_hw: tuple[int, int], quality: int, on_error: ErrorPolicy,
                workers: int, sync_window: tuple[float, float] | None = None) -> tuple[pd.DataFrame, SessionReport]:
    """One session in a worker process; progress goes to the parent through the queue."""
    q = _QUEUE
    pending = [0]

    def tick(n: int) -> None:
        pending[0] += n
        if pending[0] >= 32 and q is not None:
            q.put(pending[0])
            pending[0] = 0

    with ThreadPoolExecutor(max_workers=workers) as pool:
        out = ingest_session(session, stage, pool, size_hw, quality, on_error, tick, 4 * workers, sync_window)
    if pending[0] and q is not None:
        q.put(pending[0])
    return out


def run_parallel(loaded: list[Session], stage: Path, size_hw, quality, on_error, workers: int, jobs: int, bar,
                 sync_window=None) -> list[tuple[pd.DataFrame, SessionReport]]:
    """Sessions across ``jobs`` processes (spawned: no forked threads), one progress bar here; results in
    the order of ``loaded``. The first error stops the others."""
    import multiprocessing as mp
    import queue as queue_mod
    from concurrent.futures import ProcessPoolExecutor, wait

    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    per = max(1, workers // jobs)
    ex = ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_init_worker, initargs=(q,))
    try:
        futs = [ex.submit(session_job, s, stage, size_hw, quality, on_error, per, sync_window) for s in loaded]
        todo = set(futs)
        while todo:
            done, todo = wait(todo, timeout=0.2)
            while True:
                try:
                    bar.update(q.get_nowait())
                except queue_mod.Empty:
                    break
            for f in done:
                f.result()  # raise the first error now
        return [f.result() for f in futs]
    except BaseException:
        for proc in list(getattr(ex, "_processes", {}).values()):  # stop work on a crash or Ctrl-C
            proc.terminate()
        ex.shutdown(wait=True, cancel_futures=True)
        raise
    finally:
        ex.shutdown(wait=True)
