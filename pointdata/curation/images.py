"""``add-images``: image collections without MoCap (S and H) become samples of a dataset.

One collection = one session (``--session``, default the folder or manifest name). Each image is
stored at the dataset's size as ``images/<session>/<frame_index:06d>.jpg`` (resized without
keeping the aspect ratio, exactly as ``ingest`` does for recordings; its masks are resized the same
way). Recorded per sample: ``original_name`` (path relative to the folder, or as written in the
manifest), ``original_path`` (absolute), ``original_width`` / ``original_height`` (as decoded, EXIF
orientation applied) — also in ``source_width`` / ``source_height``.

Still images have no pointing label, camera stamp or intrinsics: ``label_ok`` false with
``label_issue = "no mocap (still image)"``, and ``t_ns``, ``exposure_t_ns``, ``fx``, ``fy``,
``cx``, ``cy`` null (the schema allows it; nominal intrinsics would be made-up numbers).

Stable ids: re-adding a collection replaces its session; an image already there (the same
picture: same sha256 of the file, ``original_sha256``) keeps its ``frame_index`` and so its
``sample_id``, mask and pointing label; new images get new indices after the largest; images no
longer in the folder are removed. A different collection (another folder, no picture in common)
under a taken session name is refused.
"""

from __future__ import annotations

import csv
import os
import shutil
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from ..dataset.annotations import ANNOTATION_COLUMNS, carry_annotations
from ..dataset.reader import read_samples
from ..dataset.schema import (COLUMNS, DEFAULT_SIZE_HW, TOOL_COLUMNS, DatasetInfo, SessionRecord, image_path, sample_id,
                              samples_frame)
from ..dataset.lock import writer_lock
from ..dataset.writer import StagedWrite, now_iso
from ..errors import PointdataError, StrictImportError
from .reports import save_report

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")
NO_MOCAP = "no mocap (still image)"


class ImagesError(PointdataError):
    """A folder or manifest cannot be added (missing, empty, malformed, unreadable images in strict mode)."""


class _StrictImagesError(ImagesError, StrictImportError):
    """add-images --strict found unreadable images: nothing written (exit 3)."""


@dataclass(frozen=True)
class ImageEntry:
    """One image to add. ``name``: stable key within the session (relative path, POSIX)."""

    path: Path
    name: str
    session: str
    participant: str
    environment: str
    tags: tuple[str, ...] = ()


@dataclass
class AddImagesReport:
    dataset: str
    sessions: dict[str, dict] = field(default_factory=dict)  # session -> {added, kept, removed}
    skipped: list[dict] = field(default_factory=list)  # {file, item, reason}
    total_samples: int = 0
    report_path: str | None = None

    def summary(self) -> str:
        lines = [f"{s}: {v['images']} images ({v['new']} new, {v['kept']} kept their ids, {v['removed']} removed)"
                 for s, v in self.sessions.items()]
        if self.skipped:
            lines.append(f"{len(self.skipped)} images skipped (not readable): first: {self.skipped[0]['file']}: {self.skipped[0]['reason']}")
        lines.append(f"dataset {self.dataset}: {self.total_samples} samples")
        if self.report_path:
            lines.append(f"report: {self.report_path}")
        return "\n".join(lines)


def _tags(text: str | None) -> tuple[str, ...]:
    if not text:
        return ()
    parts = [t.strip() for t in text.replace(";", ",").split(",")]
    return tuple(dict.fromkeys(t for t in parts if t))


def scan_folder(folder: str | Path, *, participant: str, environment: str, tags: tuple[str, ...] = (),
                session: str | None = None) -> list[ImageEntry]:
    """Every image under ``folder`` (recursively, sorted), as entries of one session."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ImagesError("no such folder", path=folder)
    name = session or folder.resolve().name
    files = sorted(p for p in folder.rglob("*") if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
                   and not any(part.startswith(".") for part in p.relative_to(folder).parts))
    if not files:
        raise ImagesError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in the folder", path=folder)
    return [ImageEntry(p, p.relative_to(folder).as_posix(), name, participant, environment, tuple(tags)) for p in files]


def read_manifest(path: str | Path, *, participant: str | None = None, environment: str | None = None,
                  tags: tuple[str, ...] = (), session: str | None = None) -> list[ImageEntry]:
    """A CSV with a ``path`` column (relative to the CSV's folder, or absolute) and optional
    ``participant``, ``environment``, ``tags`` (comma-separated) and ``session`` columns; the
    options fill empty cells. Tags from the options and the row are both kept."""
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise ImagesError(f"cannot read manifest: {err}", path=path) from err
    if not rows or "path" not in rows[0]:
        raise ImagesError("manifest needs a header with a 'path' column (and optional participant, environment, tags, session)", path=path)
    out = []
    for n, r in enumerate(rows, start=2):
        rel = (r.get("path") or "").strip()
        item = f"line {n}"
        if not rel:
            raise ImagesError("empty path", path=path, item=item)
        p = Path(rel) if Path(rel).is_absolute() else path.parent / rel
        part = (r.get("participant") or "").strip() or participant
        env = (r.get("environment") or "").strip() or environment
        if not part or not env:
            raise ImagesError("no participant / environment (give the column or --participant / --environment)", path=path, item=item)
        name = rel.replace("\\", "/") if not Path(rel).is_absolute() else Path(rel).name
        sess = (r.get("session") or "").strip() or session or path.stem
        out.append(ImageEntry(p, name, sess, part, env, tuple(dict.fromkeys(tags + _tags(r.get("tags"))))))
    return out


def _store(entry: ImageEntry, dst: Path, size_hw: tuple[int, int], quality: int) -> tuple[int, int] | str:
    """Read, resize, JPEG-encode one image; (width, height) of the original, or why it failed."""
    data = np.fromfile(str(entry.path), np.uint8) if entry.path.is_file() else None
    if data is None:
        return "file missing"
    img = cv2.imdecode(data, cv2.IMREAD_COLOR)
    if img is None:
        return "not a readable image"
    h0, w0 = img.shape[:2]
    h, w = size_hw
    if (w0, h0) != (w, h):
        img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA if w < w0 else cv2.INTER_LINEAR)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        return "JPEG encoding failed"
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_bytes(buf.tobytes())
    return w0, h0


def _collection_root(e: ImageEntry) -> Path:
    """The folder a collection was added from: the entry's path without its relative name."""
    p = e.path.resolve()
    depth = len(Path(e.name).parts) if not Path(e.name).is_absolute() else 1
    return p.parents[depth - 1] if depth <= len(p.parents) else p.parent


def file_sha256(path: Path) -> str | None:
    """sha256 (hex) of a file's bytes, or None when it cannot be read."""
    import hashlib

    try:
        with open(path, "rb") as f:
            return hashlib.file_digest(f, "sha256").hexdigest()
    except OSError:
        return None


def _hash_all(entries: list[ImageEntry], workers: int | None) -> dict[tuple[str, str], str | None]:
    with ThreadPoolExecutor(max_workers=workers or 4) as pool:  # hashlib releases the GIL
        digests = list(pool.map(lambda e: file_sha256(e.path), entries))
    return {(e.session, e.name): d for e, d in zip(entries, digests)}


def _match_by_content(entries: list[ImageEntry], hashes: dict, prev: pd.DataFrame | None, info: DatasetInfo,
                      sessions: list[str], out: Path) -> dict[tuple[str, str], int]:
    """(session, name) -> the frame index of the same picture already in the session.

    A picture is the same when its file has the same sha256 (so a renamed file keeps its id, and a
    file replaced by another picture under the same name does not). Rows written before hashes were
    recorded are matched by name, only when the collection comes from the same folder. A session
    name already taken by a *different* collection (another folder, no picture in common) is refused.
    """
    index: dict[tuple[str, str], int] = {}
    if prev is None or not len(prev):
        return index
    for s in sessions:
        mine = [e for e in entries if e.session == s]
        rows = prev[prev["session"] == s]
        if not len(rows):
            continue
        old_src = info.sessions[s].source_path if s in info.sessions else None
        new_src = str(_collection_root(mine[0]))
        same_place = old_src is None or old_src == new_src
        old_hash = rows["original_sha256"] if "original_sha256" in rows else pd.Series(None, index=rows.index)
        by_hash: dict[str, list[int]] = {}
        for h, i in zip(old_hash, rows["frame_index"]):
            if isinstance(h, str):
                by_hash.setdefault(h, []).append(int(i))
        legacy = {n: int(i) for n, i, h in zip(rows["original_name"], rows["frame_index"], old_hash)
                  if not isinstance(h, str)} if same_place else {}
        used: set[int] = set()
        # exact (name and content) first, then content alone (renamed files), then legacy names
        by_name_hash = {(n, h): int(i) for n, i, h in zip(rows["original_name"], rows["frame_index"], old_hash)
                        if isinstance(h, str)}
        for e in mine:
            i = by_name_hash.get((e.name, hashes[(s, e.name)]))
            if i is not None and i not in used:
                index[(s, e.name)] = i
                used.add(i)
        for e in mine:
            if (s, e.name) in index:
                continue
            h = hashes[(s, e.name)]
            free = [i for i in by_hash.get(h, []) if i not in used] if h else []
            if free:
                index[(s, e.name)] = free[0]
            elif e.name in legacy and legacy[e.name] not in used:
                index[(s, e.name)] = legacy[e.name]
            else:
                continue
            used.add(index[(s, e.name)])
        if not used and not same_place:
            raise ImagesError(
                f"the dataset already holds a session {s!r} ({len(rows)} images from {old_src}); {new_src} is a "
                f"different collection (no image in common), so it would replace them: add it under another name "
                f"with --session NAME (e.g. --session {s}-{mine[0].participant})", path=out)
    return index



def _check_entries(entries: list[ImageEntry]) -> None:
    if not entries:
        raise ImagesError("no images given")
    keys = [(e.session, e.name) for e in entries]
    if len(set(keys)) != len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise ImagesError(f"image {dup[1]!r} given twice for session {dup[0]!r}")


def _open_target(staged: StagedWrite, out: Path, size_hw: tuple[int, int] | None,
                 sessions: list[str]) -> tuple[DatasetInfo, pd.DataFrame | None]:
    """The dataset's pointdata.json and samples (a new one when absent); refuses another stored size and
    sessions that hold recorded frames."""
    if staged.existing:
        info, old = DatasetInfo.load(out), read_samples(out)
    else:
        h, w = size_hw or DEFAULT_SIZE_HW
        info, old = DatasetInfo(image_height=h, image_width=w), None
    size = (info.image_height, info.image_width)
    if size_hw is not None and tuple(size_hw) != size:
        raise ImagesError(f"dataset stores {size[0]}x{size[1]} images; asked for {size_hw[0]}x{size_hw[1]}", path=out)
    if old is not None:
        clash = old[old["session"].isin(sessions) & old.get("original_name", pd.Series(None, index=old.index)).isna()]
        if len(clash):
            raise ImagesError(f"session {clash['session'].iloc[0]!r} holds recorded (MoCap) frames; give another --session", path=out)
    return info, old


def _assign_indices(entries: list[ImageEntry], index: dict[tuple[str, str], int], prev: pd.DataFrame | None,
                    info: DatasetInfo, sessions: list[str]) -> dict[str, int]:
    """Give the images not matched to a stored one new frame indices (in ``index``); returns each
    session's next free index. An index is never reused: a removed image's id must not pass to a new one."""
    nxt = {s: max([i + 1 for (ss, _), i in index.items() if ss == s]
                  + ([int(i) + 1 for i in prev.loc[prev["session"] == s, "frame_index"]] if prev is not None else [])
                  + [int(info.sessions[s].next_frame_index or 0) if s in info.sessions else 0]) for s in sessions}
    for e in entries:
        if (e.session, e.name) not in index:
            index[(e.session, e.name)] = nxt[e.session]
            nxt[e.session] += 1
    return nxt


def _keep_unreadable(jobs: list[tuple[ImageEntry, int]], results: list, prev: pd.DataFrame | None, out: Path,
                     stage: Path, report: AddImagesReport) -> tuple[list[tuple[ImageEntry, int, tuple[int, int]]], list]:
    """Split the stored images from the unreadable ones (listed in ``report.skipped``). An unreadable
    image that was stored before keeps its old copy and row (the index of ``prev`` returned)."""
    rows, kept_old = [], []
    prev_by_name = ({(s, n): i for s, n, i in zip(prev["session"], prev["original_name"], prev.index)}
                    if prev is not None and len(prev) else {})
    assigned = {(e.session, fi) for (e, fi), res in zip(jobs, results) if not isinstance(res, str)}
    for (e, fi), res in zip(jobs, results):
        if not isinstance(res, str):
            rows.append((e, fi, res))
            continue
        item = {"file": str(e.path), "item": e.name, "session": e.session, "reason": res}
        at = prev_by_name.get((e.session, e.name))
        if at is not None and (e.session, int(prev.at[at, "frame_index"])) not in assigned:
            row = prev.loc[at]
            dst = stage / row["image"]
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(out / row["image"], dst)
            kept_old.append(at)
            item["reason"] += "; the copy stored before (and its annotations) kept"
        report.skipped.append(item)
    return rows, kept_old


def _image_rows(rows: list[tuple[ImageEntry, int, tuple[int, int]]], size: tuple[int, int],
                hashes: dict[tuple[str, str], str | None]) -> pd.DataFrame:
    """Samples of stored still images: no MoCap, so no label, stamps or intrinsics."""
    n, (h, w) = len(rows), size
    src_w = np.array([r[0] for _, _, r in rows], np.int32)
    src_h = np.array([r[1] for _, _, r in rows], np.int32)
    return samples_frame(n, {
        "sample_id": [sample_id(e.session, fi) for e, fi, _ in rows],
        "session": [e.session for e, _, _ in rows],
        "participant": [e.participant for e, _, _ in rows],
        "environment": [e.environment for e, _, _ in rows],
        "tags": [list(e.tags) for e, _, _ in rows],
        "frame_index": np.array([fi for _, fi, _ in rows], np.int64),
        "image": [image_path(e.session, fi) for e, fi, _ in rows],
        "width": np.full(n, w, np.int32),
        "height": np.full(n, h, np.int32),
        "label_ok": np.zeros(n, bool),
        "label_issue": NO_MOCAP,
        "in_view": np.zeros(n, bool),
        "in_range": np.zeros(n, bool),
        "source_width": src_w,
        "source_height": src_h,
        "original_width": src_w.copy(),
        "original_height": src_h.copy(),
        "original_name": [e.name for e, _, _ in rows],
        "original_path": [str(e.path.resolve()) for e, _, _ in rows],
        "original_sha256": [hashes[(e.session, e.name)] for e, _, _ in rows],
    })


def _record_sessions(info: DatasetInfo, entries: list[ImageEntry], samples: pd.DataFrame, prev: pd.DataFrame | None,
                     nxt: dict[str, int], sessions: list[str], report: AddImagesReport) -> None:
    """Each collection's counts in ``report`` and its record in pointdata.json."""
    for s in sessions:
        mine = samples[samples["session"] == s]
        kept = int(prev["sample_id"].isin(mine["sample_id"]).sum()) if prev is not None and len(prev) else 0
        before = int((prev["session"] == s).sum()) if prev is not None and len(prev) else 0
        report.sessions[s] = {"images": len(mine), "new": len(mine) - kept, "kept": kept, "removed": before - kept}
        first = next(e for e in entries if e.session == s)
        info.sessions[s] = SessionRecord(
            name=s, kind="images", participant=first.participant, environment=first.environment,
            tags=sorted({t for e in entries if e.session == s for t in e.tags}),
            source_path=str(_collection_root(first)), added_at=now_iso(), frames=len(mine),
            next_frame_index=nxt[s], labelled=0, skipped_images=[k for k in report.skipped if k["session"] == s])


def add_images(entries: list[ImageEntry], dataset: str | Path, *, size_hw: tuple[int, int] | None = None,
               jpeg_quality: int = 95, strict: bool = False, workers: int | None = None,
               save: bool = True) -> AddImagesReport:
    """Add image entries (from ``scan_folder`` / ``read_manifest``) to ``dataset`` (created if absent).

    Unreadable images are skipped and listed (``strict``: raise, nothing written). The dataset is
    written through StagedWrite: a failure leaves it as it was.
    """
    _check_entries(entries)
    out = Path(dataset)
    report = AddImagesReport(str(out))
    sessions = list(dict.fromkeys(e.session for e in entries))
    with writer_lock(out, "add-images"), StagedWrite(out) as staged:
        info, old = _open_target(staged, out, size_hw, sessions)
        size = (info.image_height, info.image_width)
        workers = workers or min(4, len(os.sched_getaffinity(0)) + 1)
        # stable frame indices, matched by content (sha256 of the file), never by file name alone
        hashes = _hash_all(entries, workers)
        prev = old[old["session"].isin(sessions)] if old is not None else None
        index = _match_by_content(entries, hashes, prev, info, sessions, out)
        nxt = _assign_indices(entries, index, prev, info, sessions)
        jobs = [(e, index[(e.session, e.name)]) for e in entries]
        with ThreadPoolExecutor(max_workers=workers) as pool:
            results = list(pool.map(lambda j: _store(j[0], staged.stage / image_path(j[0].session, j[1]), size, jpeg_quality), jobs))
        rows, kept_old = _keep_unreadable(jobs, results, prev, out, staged.stage, report)
        if report.skipped and strict:
            s = report.skipped[0]
            raise _StrictImagesError(f"{len(report.skipped)} images not readable (strict; nothing written); first: "
                                     f"{s['reason']}", path=s["file"])
        if not rows and not kept_old:
            raise ImagesError("none of the images could be read", path=str(entries[0].path.parent))
        new = _image_rows(rows, size, hashes)
        if old is not None:
            carried = old[old["session"].isin(sessions)].set_index("sample_id")
            # same picture (matched by content above) = same id: what users added to it follows it
            carried = carried.loc[carried.index.isin(new["sample_id"])]
            # annotations and tags added later (`tags add`) survive; tags given here follow this command
            new = carry_annotations(new, carried, [*ANNOTATION_COLUMNS, *TOOL_COLUMNS, *(c for c in old.columns if c not in COLUMNS)],
                                    {x: set(info.sessions[x].tags if x in info.sessions else ()) for x in sessions})
            samples = pd.concat([old[~old["session"].isin(sessions)], new, prev.loc[kept_old]], ignore_index=True)
        else:
            samples = new
        _record_sessions(info, entries, samples, prev, nxt, sessions, report)
        staged.commit(samples, info, sessions)
    report.total_samples = len(samples)
    if save:
        report.report_path = str(save_report(out, "add-images", asdict(report)))
    return report
