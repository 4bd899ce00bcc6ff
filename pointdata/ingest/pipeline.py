"""The whole ingest, in order: check the sessions against the dataset, open every recording first (a
damaged MCAP salvaged with ``on_error="skip"``), then under the writer lock stage the images (in this
process or in worker processes), merge with the rows already there and commit once."""

from __future__ import annotations

import os
import shutil
import tempfile
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Iterable

import pandas as pd

from ..dataset.lock import writer_lock
from ..dataset.reader import read_samples
from ..dataset.schema import DEFAULT_SIZE_HW, DatasetInfo, SessionRecord
from ..dataset.writer import StagedWrite, now_iso
from ..errors import DamagedRecordingError, PointdataError
from ..session import Session, load_session
from ..sources import open_recording
from ..sync import write_evidence
from .frames import ErrorPolicy
from .identity import (carried_over, carry_previous_annotations, check_duplicate_recordings, check_same_sessions,
                       source_fingerprint)
from .parallel import run_parallel
from .report import IngestReport, SessionReport
from .session import ingest_session

SYNC_DIR = "sync"  # DATASET/sync/<session>.parquet: the evidence of an estimated shift


def ingest(
    sessions: Iterable[str | Path | Session],
    out: str | Path,
    *,
    size_hw: tuple[int, int] = DEFAULT_SIZE_HW,
    jpeg_quality: int = 95,
    workers: int | None = None,
    on_error: ErrorPolicy = "raise",
    progress: bool = True,
    jobs: int | None = 1,
    allow_duplicate: bool = False,
    sync_window: tuple[float, float] | None = None,
) -> IngestReport:
    """Ingest session folders into the dataset at ``out`` (created if absent).

    Re-ingesting a session replaces its rows (same sample ids; masks and pointing labels already
    set on those ids are kept). ``on_error="skip"`` stores the frames it can and lists the others
    in pointdata.json; the default raises, leaving the dataset untouched. ``jobs``: sessions
    ingested at once in worker processes (None: the core count; 1: in this process). Sessions
    with "auto" sync values are estimated first; the estimate goes to pointdata.json
    (``sessions[name]["sync_estimate"]``) and its evidence to ``DATASET/sync/<session>.parquet``.
    A truncated MCAP is an error by default; with ``on_error="skip"`` it is read up to the damage
    (:func:`pointdata.sources.mcap.salvage_mcap`), with a warning, and marked ``damaged_recording`` in
    pointdata.json.
    A recording the dataset already holds under another session name (same size and sha256 of its first MiB)
    is refused unless ``allow_duplicate``.
    ``sync_window``: ``(start, end)`` seconds from each session's first frame: the "auto" estimate uses only
    those frames (where the sync gesture of docs/sync.md is).
    """
    loaded = [s if isinstance(s, Session) else load_session(s) for s in sessions]
    names = _check_request(loaded, size_hw)
    out = Path(out)
    existing_info = DatasetInfo.load(out) if (out / "pointdata.json").is_file() else None
    if existing_info is not None:
        check_same_sessions(existing_info, loaded, out)
    if not allow_duplicate:
        check_duplicate_recordings(existing_info, loaded, out)

    salvage_dirs: list[Path] = []
    try:
        counts, damaged = _open_all(loaded, on_error, salvage_dirs)
        return _ingest_loaded(loaded, out, size_hw, jpeg_quality, workers, on_error, progress, jobs, counts, names,
                              damaged, sync_window)
    finally:
        for tmp in salvage_dirs:
            shutil.rmtree(tmp, ignore_errors=True)


def _check_request(loaded: list[Session], size_hw: tuple[int, int]) -> list[str]:
    """The session names, refused when there are none or one is given twice; the size must be positive."""
    if not loaded:
        raise PointdataError("no sessions given")
    names = [s.name for s in loaded]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise PointdataError(f"session name {dup[0]!r} given twice (set `session = \"...\"` in session.toml)")
    h, w = size_hw
    if h <= 0 or w <= 0:
        raise PointdataError(f"image size must be positive, got {h}x{w}")
    return names


def _open_all(loaded: list[Session], on_error: ErrorPolicy, salvage_dirs: list[Path]
              ) -> tuple[list[int], dict[str, dict]]:
    """Open every recording before any work (fail fast on a bad one): the frame count of each (0 when
    unknown) and, with ``on_error="skip"``, the damaged ones salvaged (``loaded[i]`` then points at the
    salvaged copy, in a folder appended to ``salvage_dirs``): session name -> where the damage begins."""
    counts: list[int] = []
    damaged: dict[str, dict] = {}
    for i, s in enumerate(loaded):
        try:
            rec = open_recording(s)
        except DamagedRecordingError as err:
            if on_error != "skip" or err.salvage is None:
                raise
            loaded[i], rec, damaged[s.name] = _salvage(s, err, salvage_dirs)
        counts.append(rec.frame_count() or 0)
        rec.close()
    return counts, damaged


def _salvage(s: Session, err: DamagedRecordingError, salvage_dirs: list[Path]):
    """(the session pointed at the salvaged copy, its open recording, where the damage begins); ``err``
    again when nothing before the damage can be kept or read."""
    tmp = Path(tempfile.mkdtemp(prefix=f".salvage-{s.name}-"))
    salvage_dirs.append(tmp)
    copy = tmp / f"salvaged{s.source_path.suffix}"
    where = err.salvage(copy)
    if where["messages"] == 0:
        raise err  # corrupt from the start: nothing to keep
    s = replace(s, directory=tmp, source=replace(s.source, path=copy.name))
    try:
        rec = open_recording(s)
    except PointdataError:
        raise err from None
    where["source_path"] = str(err.path)
    warnings.warn(f"{err.path}: damaged {err.format} read up to byte {where['stopped_at_byte']} of "
                  f"{where['size_bytes']} ({where['messages']} messages, last log time "
                  f"{where['last_log_time_ns']} ns): {where['reason']}", stacklevel=4)
    return s, rec, where


def _ingest_loaded(loaded, out, size_hw, jpeg_quality, workers, on_error, progress, jobs, counts, names,
                   damaged, sync_window=None) -> IngestReport:
    h, w = size_hw
    cores = len(os.sched_getaffinity(0)) or 1
    workers = workers or min(8, cores + 1)
    jobs = max(1, min(jobs or cores, len(loaded)))
    with writer_lock(out, "ingest"), StagedWrite(out) as staged:
        info = DatasetInfo.load(out) if staged.existing else DatasetInfo(image_height=h, image_width=w)
        if staged.existing:  # again, under the lock: another writer may have added sessions meanwhile
            check_same_sessions(info, loaded, out)
        if (info.image_height, info.image_width) != (h, w):
            raise PointdataError(
                f"dataset stores {info.image_height}x{info.image_width} images; ingest was asked for {h}x{w}", path=out
            )
        results = _stage_sessions(loaded, staged.stage, size_hw, jpeg_quality, on_error, workers, jobs, counts,
                                  progress, sync_window)
        reports = [rep for _, rep in results]
        samples = _merge(pd.concat([df for df, _ in results], ignore_index=True), staged.existing, out, info, names,
                         reports)
        for s, rep in zip(loaded, reports):
            info.sessions[s.name] = _session_entry(s, rep, damaged.get(s.name))
        if not staged.existing:  # renamed into place with the rest
            for rep in reports:
                if rep.evidence is not None:
                    write_evidence(staged.stage / SYNC_DIR / f"{rep.session}.parquet", rep.evidence)
        staged.commit(samples, info, names)
        if staged.existing:  # evidence is auxiliary: written once the dataset itself is committed
            _replace_evidence(out, reports)
    return IngestReport(out, reports, len(samples))


def _stage_sessions(loaded, stage, size_hw, jpeg_quality, on_error, workers, jobs, counts, progress, sync_window
                    ) -> list[tuple[pd.DataFrame, SessionReport]]:
    """Every session's images into ``stage`` (``jobs`` worker processes, or this one), under one progress bar."""
    from tqdm.auto import tqdm

    with tqdm(total=sum(counts) or None, unit="frame", desc="ingest", disable=None if progress else True) as bar:
        if jobs > 1:
            return run_parallel(loaded, stage, size_hw, jpeg_quality, on_error, workers, jobs, bar, sync_window)
        results = []
        with ThreadPoolExecutor(max_workers=workers) as pool:
            for s in loaded:
                bar.set_postfix_str(s.name)
                results.append(ingest_session(s, stage, pool, size_hw, jpeg_quality, on_error, bar.update,
                                              4 * workers, sync_window))
        return results


def _merge(new: pd.DataFrame, existing: bool, out: Path, info: DatasetInfo, names: list[str],
           reports: list[SessionReport]) -> pd.DataFrame:
    """The dataset's samples after this ingest: the re-ingested sessions' rows replaced (keeping their
    annotations, told in each report's ``carried``), the other sessions' rows as they were."""
    if not existing:
        return new
    old = read_samples(out)
    new = carry_previous_annotations(new, old, info, names)
    for rep in reports:
        if rep.session in info.sessions:
            rep.carried = carried_over(new, old, info, rep.session)
    return pd.concat([old[~old["session"].isin(names)], new], ignore_index=True)


def _session_entry(s: Session, rep: SessionReport, damaged: dict | None) -> SessionRecord:
    """pointdata.json ``sessions[name]`` for one ingested session; a salvaged one names its original file
    (and is marked ``damaged_recording``), not the temporary copy that was read."""
    rec = SessionRecord.from_dict(s.to_dict())  # name, participant, environment, tags, directory, settings
    rec.kind, rec.sync, rec.sync_estimate = "recording", rep.sync, rep.sync_estimate
    rec.source_path, rec.source_fingerprint = str(s.source_path), source_fingerprint(s.source_path)
    rec.added_at, rec.frames, rec.labelled = now_iso(), rep.frames, rep.labelled
    rec.unlabelled_by_reason, rec.skipped_frames = rep.issues, rep.skipped
    if damaged is not None:
        rec.damaged_recording = damaged
        rec.source_path = damaged["source_path"]
        rec.source_fingerprint = source_fingerprint(Path(damaged["source_path"]))
        rec.directory = str(Path(damaged["source_path"]).parent)
        rep.damaged = damaged
    return rec


def _replace_evidence(out: Path, reports: list[SessionReport]) -> None:
    """DATASET/sync/<session>.parquet for the re-ingested sessions: new evidence written, evidence that no
    longer applies (the session now has explicit sync values) removed."""
    for rep in reports:
        path = out / SYNC_DIR / f"{rep.session}.parquet"
        if rep.evidence is not None:
            write_evidence(path, rep.evidence)
        elif path.exists():
            path.unlink()
