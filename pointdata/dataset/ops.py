"""Whole-dataset operations: list sessions, remove sessions, export a selection, merge datasets.

Every writer stages its work and publishes it the way ingest does (:class:`StagedWrite`), so a
failure leaves the dataset (or the new output folder) as it was. A sub-dataset written by
:func:`export_dataset` or :func:`merge_datasets` is a complete dataset: it validates on its own.
Files are hard-linked where the filesystem allows (pointdata replaces stored files by renames,
never edits them in place, so the copies stay independent); ``copy=True`` always copies.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field, replace
from pathlib import Path

import pandas as pd

from ..errors import DatasetError
from ..query import select
from .reader import read_samples, sets
from .schema import IMAGES_DIR, DatasetInfo, SessionRecord
from .lock import locks_dataset
from .writer import StagedWrite, now_iso

MASKS_DIR = "masks"  # pointdata.curation.masks.common.MASKS_DIR
SYNC_DIR = "sync"  # pointdata.ingest.SYNC_DIR: DATASET/sync/<session>.parquet
SPLITS_DIR = "splits"


def list_sessions(dataset: str | Path) -> pd.DataFrame:
    """One row per session: kind (recording / images), participant, environment, samples and S/H/P
    counts, the source it came from and when it was added."""
    root = Path(dataset)
    info = DatasetInfo.load(root)
    df = read_samples(root)
    m = pd.concat([df[["session"]], sets(df)], axis=1)
    counts = m.groupby("session").agg(samples=("S", "size"), S=("S", "sum"), H=("H", "sum"), P=("P", "sum"))
    rows = []
    for name in sorted(set(info.sessions) | set(counts.index)):
        meta = info.sessions.get(name) or SessionRecord(name=name)
        c = counts.loc[name] if name in counts.index else None
        rows.append({
            "session": name,
            "kind": meta.kind,
            "participant": meta.participant,
            "environment": meta.environment,
            "samples": int(c["samples"]) if c is not None else 0,
            "S": int(c["S"]) if c is not None else 0,
            "H": int(c["H"]) if c is not None else 0,
            "P": int(c["P"]) if c is not None else 0,
            "source": meta.source_path or "",
            "added": meta.added_at,
        })
    return pd.DataFrame(rows, columns=["session", "kind", "participant", "environment", "samples", "S", "H", "P",
                                       "source", "added"])


@dataclass
class RemoveReport:
    dataset: Path
    sessions: list[str]
    samples: int = 0
    masks: int = 0
    pointing: int = 0
    splits_out_of_date: list[str] = field(default_factory=list)

    def summary(self) -> str:
        lines = [f"removed {', '.join(self.sessions)} from {self.dataset}: {self.samples} samples "
                 f"({self.masks} masks, {self.pointing} pointing labels) with their images"]
        if self.splits_out_of_date:
            lines.append(f"  splits that held them are now out of date: {', '.join(self.splits_out_of_date)} "
                         "(`pointdata split DATASET --name NAME` with the same arguments drops the removed samples)")
        return "\n".join(lines)


def _unknown_sessions(info: DatasetInfo, names: list[str], root: Path) -> None:
    from ..query import nearest

    for n in names:
        if n not in info.sessions:
            near = nearest(n, sorted(info.sessions))
            raise DatasetError(f"no session {n!r}" + (f" (nearest: {', '.join(near)})" if near else
                               f" (sessions: {', '.join(sorted(info.sessions)[:10])})"), path=root)


@locks_dataset("remove", unless="dry_run")
def remove_sessions(dataset: str | Path, sessions: list[str], *, dry_run: bool = False) -> RemoveReport:
    """Remove whole sessions: their rows, images, masks, H labels, tags and sync evidence. Splits
    that held them are reported out of date (``pointdata split check`` lists the missing samples)."""
    root = Path(dataset)
    names = list(dict.fromkeys(sessions))
    if not names:
        raise DatasetError("no session given (--session NAME)", path=root)
    info = DatasetInfo.load(root)
    _unknown_sessions(info, names, root)
    df = read_samples(root)
    gone = df["session"].isin(names)
    rep = RemoveReport(root, names, int(gone.sum()), int(df.loc[gone, "mask"].notna().sum()),
                       int(df.loc[gone, "pointing"].notna().sum()))
    ids = set(df.loc[gone, "sample_id"].astype(str))
    split_dir = root / SPLITS_DIR
    if split_dir.is_dir():
        for p in sorted(split_dir.glob("*.parquet")):
            try:
                held = pd.read_parquet(p, columns=["sample_id"])["sample_id"].astype(str)
            except Exception:  # a damaged split: `split check` reports it
                continue
            if held.isin(ids).any():
                rep.splits_out_of_date.append(p.stem)
    if dry_run:
        return rep
    with StagedWrite(root, command="remove") as staged:
        for n in names:
            del info.sessions[n]
        staged.commit(df[~gone].reset_index(drop=True), info, names)  # moves images/<session> out, then deletes
    for n in names:  # auxiliary files, once the dataset itself no longer refers to them
        shutil.rmtree(root / MASKS_DIR / n, ignore_errors=True)
        (root / SYNC_DIR / f"{n}.parquet").unlink(missing_ok=True)
    return rep


# ---------------------------------------------------------------------------------------------- export / merge


def _place(src: Path, dst: Path, copy: bool) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    if not copy:
        try:
            os.link(src, dst)
            return
        except OSError:
            pass  # another filesystem, or links not allowed: copy
    shutil.copy2(src, dst)


def _copy_files(root: Path, rows: pd.DataFrame, stage: Path, copy: bool) -> None:
    for col in ("image", "mask"):
        for rel in rows[col].dropna().astype(str):
            src = root / rel
            if not src.is_file():
                raise DatasetError(f"{col} file missing (run pointdata validate)", path=src)
            _place(src, stage / rel, copy)
    for s in sorted(set(rows["session"].astype(str))):
        ev = root / SYNC_DIR / f"{s}.parquet"
        if ev.is_file():
            _place(ev, stage / SYNC_DIR / ev.name, copy)


@dataclass
class ExportReport:
    out: Path
    samples: int
    sessions: list[str]
    sources: list[str]

    def summary(self) -> str:
        return (f"wrote {self.out}: {self.samples} samples of {len(self.sessions)} session{'s' if len(self.sessions) != 1 else ''} "
                f"({', '.join(self.sessions[:8])}{', ...' if len(self.sessions) > 8 else ''}) from "
                f"{', '.join(self.sources)}; splits are not copied (make them in the new dataset)")


def _new_info(like: DatasetInfo) -> DatasetInfo:
    return DatasetInfo(image_height=like.image_height, image_width=like.image_width, created_at=now_iso())


def _refuse_existing(out: Path) -> None:
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise DatasetError("exists and is not empty: give a new folder for the output dataset", path=out)


def export_dataset(dataset: str | Path, out: str | Path, *, where: str | None = None, copy: bool = False) -> ExportReport:
    """Write the samples matching ``where`` (all when None) as a new dataset at ``out``, with their
    images, masks, labels, tags and the pointdata.json entries of their sessions."""
    root, out = Path(dataset), Path(out)
    info = DatasetInfo.load(root)
    _refuse_existing(out)
    df = select(read_samples(root), where, require=True).reset_index(drop=True)
    names = sorted(set(df["session"].astype(str)))
    new = _new_info(info)
    for n in names:
        part = int((df["session"] == n).sum())
        new.sessions[n] = replace(info.sessions.get(n) or SessionRecord(name=n), exported_from={
            "dataset": str(root.resolve()), "where": where, "samples": part, "at": now_iso()})
    with StagedWrite(out, command="export") as staged:
        _copy_files(root, df, staged.stage, copy)
        staged.commit(df, new, names)
    return ExportReport(out, len(df), names, [str(root)])


def merge_datasets(datasets: list[str | Path], out: str | Path, *, copy: bool = False) -> ExportReport:
    """Write the union of ``datasets`` as a new dataset at ``out``. Refused when two of them hold a
    session of the same name, or the same recording (content fingerprint) under two names, or when
    their stored image sizes differ."""
    roots = [Path(d) for d in datasets]
    out = Path(out)
    if len(roots) < 2:
        raise DatasetError("merge needs at least two datasets")
    infos = [DatasetInfo.load(r) for r in roots]
    _refuse_existing(out)
    sizes = {(i.image_height, i.image_width) for i in infos}
    if len(sizes) > 1:
        raise DatasetError("stored image sizes differ: " + ", ".join(f"{r} {i.image_height}x{i.image_width}"
                                                                     for r, i in zip(roots, infos)), path=out)
    owner: dict[str, Path] = {}
    prints: dict[str, tuple[Path, str]] = {}
    for r, info in zip(roots, infos):
        for n, meta in info.sessions.items():
            if n in owner:
                raise DatasetError(f"both {owner[n]} and {r} hold a session {n!r}; remove it from one of them "
                                   "(`pointdata remove DATASET --session NAME`) or re-ingest it under another name",
                                   path=out)
            owner[n] = r
            fp = meta.source_fingerprint
            if fp:
                if fp in prints:
                    pr, pn = prints[fp]
                    raise DatasetError(f"{pr} session {pn!r} and {r} session {n!r} are the same recording (same size "
                                       "and sha256 of the first MiB); remove one of them first", path=out)
                prints[fp] = (r, n)
    frames = [read_samples(r) for r in roots]
    merged = pd.concat(frames, ignore_index=True)
    new = _new_info(infos[0])
    for r, info in zip(roots, infos):
        for n, meta in info.sessions.items():
            new.sessions[n] = replace(meta, merged_from=str(r.resolve()))
    names = sorted(new.sessions)
    with StagedWrite(out, command="merge") as staged:
        for r, df in zip(roots, frames):
            _copy_files(r, df, staged.stage, copy)
        staged.commit(merged, new, names)
    return ExportReport(out, len(merged), names, [str(r) for r in roots])
