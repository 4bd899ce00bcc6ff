"""What every mask format shares: records, polygon rasterisation, matching, merging, reports, writing.

Conventions (CONVENTIONS.md, "Images"):
- A mask array is ``(height, width)`` ``bool`` (True = arm) at the size of the image it was drawn on;
  stored masks are single-channel PNG at the stored size, 0 = background, 255 = arm.
- Pixel ``(row r, column c)`` covers ``[c, c+1) x [r, r+1)`` in the tools' continuous coordinates
  (x right, y down, origin at the top-left corner of the top-left pixel), as in COCO and CVAT.
- Several arm instances in one image are merged (logical or) into one mask; the number merged is
  kept in ``mask_instances``. An image listed in an annotation file with no arm instance is a
  label: an all-zero mask with ``mask_instances = 0``.
- Resizing is nearest-neighbour by pixel centre (``cv2.INTER_NEAREST_EXACT``), so a mask exported at
  the original size and imported again gives the same stored mask whenever the original is at least
  as large as the stored image.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path, PurePosixPath
from typing import Iterable

import cv2
import numpy as np
import pandas as pd

from ...dataset.reader import read_samples
from ...dataset.schema import SAMPLES_FILE, DatasetInfo
from ...dataset.lock import locks_dataset
from ...dataset.writer import OWNER_FILE, now_iso, publish, remove_stale_staging, write_info, write_samples
from ...errors import PointdataError, StrictImportError

MASKS_DIR = "masks"
REPORTS_DIR = "reports"
POLYGON_TOLERANCE_PX = 0.5  # vertices this far outside the image are accepted (tools clamp to the border)
FORMATS = ("coco", "cvat-xml", "cvat-png", "labelstudio", "png")
EXPORT_FORMATS = ("coco", "cvat-xml")


class MaskError(PointdataError):
    """A mask file or annotation cannot be read or imported (strict mode), or an export cannot be written."""


def mask_path(session: str, frame_index: int) -> str:
    """Relative path of a stored mask: ``masks/<session>/<frame_index:06d>.png``."""
    return f"{MASKS_DIR}/{session}/{frame_index:06d}.png"


@dataclass
class Issue:
    """One piece of bad input, with the file and the item (image, annotation) it concerns."""

    kind: str  # no-match, ambiguous-match, unreadable, outside-image, bad-rle, duplicate, size-mismatch, bad-values, not-annotated, bad-annotation
    file: str
    item: str
    message: str

    def __str__(self) -> str:
        return f"{self.file} [{self.item}]: {self.kind}: {self.message}"


@dataclass
class ImageAnnotation:
    """The arm instances one annotation file gives for one image.

    ``name`` is the image name as the tool wrote it (matched against ``original_name``, then
    ``sample_id``). ``size`` is the ``(width, height)`` the annotation was drawn at, when the format
    says it. ``instances`` are ``(height, width)`` bool arrays. ``failed`` means one of its instances
    could not be decoded (an Issue says why): the image is not imported at all, so no partial mask is
    ever stored.
    """

    name: str
    file: str
    item: str
    size: tuple[int, int] | None
    instances: list[np.ndarray] = field(default_factory=list)
    failed: bool = False
    ignored: int = 0  # instances with labels that are not arm labels


def is_arm(label: str | None, labels: frozenset[str] | None) -> bool:
    """Whether an annotation label counts as arm: every label when ``labels`` is None."""
    return labels is None or (label is not None and label in labels)


def rasterize_polygon(xy: Iterable[float], width: int, height: int) -> np.ndarray:
    """Fill a polygon ``[x1, y1, x2, y2, ...]`` (pixel-corner coordinates) as COCO does.

    Uses pycocotools (``frPyObjects`` + ``decode``), the rasteriser COCO, CVAT (through Datumaro) and
    Label Studio's converter all use, so the pixels match theirs. Returns ``(height, width)`` bool.
    """
    from pycocotools import mask as mask_utils

    pts = [float(v) for v in xy]
    if len(pts) == 4:  # pycocotools treats 4 numbers as a box; a 2-vertex polygon has no area
        return np.zeros((height, width), bool)
    with warnings.catch_warnings():  # pycocotools 2.0.x warns about numpy 2's copy keyword
        warnings.simplefilter("ignore", DeprecationWarning)
        rle = mask_utils.frPyObjects([pts], height, width)
        return mask_utils.decode(rle)[:, :, 0].astype(bool)


def polygon_problem(xy: list[float], width: int, height: int) -> str | None:
    """Why a polygon cannot be used (too few points, not numbers, outside the image), or None."""
    if len(xy) < 6 or len(xy) % 2:
        return f"polygon needs at least 3 (x, y) points, got {len(xy)} numbers"
    a = np.asarray(xy, float)
    if not np.isfinite(a).all():
        return "polygon has non-finite coordinates"
    x, y = a[0::2], a[1::2]
    t = POLYGON_TOLERANCE_PX
    if x.min() < -t or y.min() < -t or x.max() > width + t or y.max() > height + t:
        return (f"polygon outside the {width}x{height} image (x in [{x.min():.1f}, {x.max():.1f}], "
                f"y in [{y.min():.1f}, {y.max():.1f}])")
    return None


def resize_nearest(mask: np.ndarray, width: int, height: int) -> np.ndarray:
    """Resize a 2-D mask to ``(height, width)`` by pixel-centre nearest neighbour."""
    if mask.shape == (height, width):
        return mask
    out = cv2.resize(mask.astype(np.uint8), (width, height), interpolation=cv2.INTER_NEAREST_EXACT)
    return out.astype(mask.dtype)


# ---------------------------------------------------------------------------------------------- matching

def original_size(row: pd.Series) -> tuple[int, int]:
    """(width, height) of the image a sample was made from: original_*, else source_*, else stored."""
    for wc, hc in (("original_width", "original_height"), ("source_width", "source_height")):
        w, h = row.get(wc), row.get(hc)
        if w is not None and h is not None and not pd.isna(w) and not pd.isna(h):
            return int(w), int(h)
    return int(row["width"]), int(row["height"])


def export_names(samples: pd.DataFrame) -> pd.Series:
    """The image name written for each sample by ``masks export`` and matched back by import.

    ``original_name`` when it is unique among ``samples``; ``<session>/<original_name>`` when two
    sessions hold the same name; the stored image path without ``images/`` for ingested (MoCap)
    samples, which have no original file.
    """
    orig = samples["original_name"] if "original_name" in samples else pd.Series(None, index=samples.index, dtype=object)
    stored = samples["image"].astype(str).str.replace(r"^images/", "", regex=True)
    names = orig.where(orig.notna(), stored).astype(str)
    dup = names.duplicated(keep=False) & orig.notna()
    return names.where(~dup, samples["session"].astype(str) + "/" + names)


class Matcher:
    """Image name (as an annotation tool wrote it) -> sample index, or why it matches none."""

    def __init__(self, samples: pd.DataFrame):
        self.by_key: dict[str, list[int]] = {}
        orig = samples["original_name"] if "original_name" in samples else pd.Series(None, index=samples.index, dtype=object)
        exp = export_names(samples)
        for idx, sid, name, en, img in zip(samples.index, samples["sample_id"], orig, exp, samples["image"]):
            keys = {str(sid), str(en), str(img), str(img).removeprefix("images/")}
            if name is not None and not pd.isna(name):
                keys |= {str(name), f"{samples.at[idx, 'session']}/{name}"}
            for k in keys:
                self.by_key.setdefault(k, []).append(idx)
        self.by_base: dict[str, list[int]] = {}
        self.by_stem: dict[str, list[int]] = {}
        for idx, name, en, sid in zip(samples.index, orig, exp, samples["sample_id"]):
            self.by_stem.setdefault(str(sid), []).append(idx)  # "<sample_id>.png" matches by its stem
            if name is not None and not pd.isna(name):
                self.by_base.setdefault(PurePosixPath(str(name)).name, []).append(idx)
            stem = PurePosixPath(str(en))
            self.by_stem.setdefault(str(stem.with_suffix("")), []).append(idx)
            self.by_stem.setdefault(stem.stem, []).append(idx)

    def match(self, name: str) -> tuple[int | None, str | None]:
        """(sample index, None) or (None, reason)."""
        name = name.replace("\\", "/")
        for key in (name, name.lstrip("./")):
            hits = sorted(set(self.by_key.get(key, [])))
            if len(hits) == 1:
                return hits[0], None
            if len(hits) > 1:
                return None, f"{len(hits)} samples have this name; give the full name <session>/<file>"
        hits = sorted(set(self.by_base.get(PurePosixPath(name).name, [])))
        if len(hits) == 1:
            return hits[0], None
        if len(hits) > 1:
            return None, f"{len(hits)} samples have the file name {PurePosixPath(name).name!r}"
        p = PurePosixPath(name)  # a mask file named like its image: img_001.png for img_001.jpg
        for key in (str(p.with_suffix("")) if p.suffix else name, p.stem):
            hits = sorted(set(self.by_stem.get(key, [])))
            if len(hits) == 1:
                return hits[0], None
            if len(hits) > 1:
                return None, f"{len(hits)} samples have the file stem {key!r}"
        return None, "matches no sample (by original file name or sample_id)"


# ---------------------------------------------------------------------------------------------- report

@dataclass
class ImportReport:
    """What ``import_masks`` did. ``issues`` lists every annotation not imported and why."""

    dataset: str
    source: str
    format: str
    imported: int = 0
    empty: int = 0  # imported with no arm (all-zero mask)
    replaced: int = 0  # samples that had a mask before
    instances: int = 0
    ignored_labels: int = 0
    issues: list[Issue] = field(default_factory=list)
    report_path: str | None = None
    created_at: str = field(default_factory=now_iso)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["issues_by_kind"] = self.counts()
        return d

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for i in self.issues:
            out[i.kind] = out.get(i.kind, 0) + 1
        return dict(sorted(out.items()))

    def summary(self, max_listed: int = 10) -> str:
        lines = [f"{self.format} {self.source}: {self.imported} masks imported ({self.empty} with no arm, "
                 f"{self.replaced} replaced, {self.instances} arm instances merged)"]
        if self.ignored_labels:
            lines.append(f"  {self.ignored_labels} instances with other labels ignored")
        if self.issues:
            lines.append(f"  {len(self.issues)} not imported: " + ", ".join(f"{k}: {v}" for k, v in self.counts().items()))
            lines += [f"    {i}" for i in self.issues[:max_listed]]
            if len(self.issues) > max_listed:
                lines.append(f"    ... ({len(self.issues) - max_listed} more in the report)")
        if self.report_path:
            lines.append(f"  report: {self.report_path}")
        return "\n".join(lines)


def save_report(dataset: Path, kind: str, payload: dict) -> Path:
    """Write ``DATASET/reports/<kind>-<UTC timestamp>.json`` (never overwriting) and return its path."""
    d = dataset / REPORTS_DIR
    d.mkdir(exist_ok=True)
    stamp = now_iso().replace(":", "").replace("-", "")
    path = d / f"{kind}-{stamp}.json"
    n = 1
    while path.exists():
        path = d / f"{kind}-{stamp}-{n}.json"
        n += 1
    path.write_text(json.dumps(payload, indent=2, default=str) + "\n", encoding="utf-8")
    return path


# ---------------------------------------------------------------------------------------------- import

class _StrictMaskError(MaskError, StrictImportError):
    """masks import --strict found problems: nothing written (exit 3)."""


@locks_dataset("masks import")
def import_annotations(
    dataset: str | Path,
    annotations: list[ImageAnnotation],
    issues: list[Issue],
    *,
    source: str,
    fmt: str,
    strict: bool = False,
    save: bool = True,
) -> ImportReport:
    """Match, check, merge, resize and store decoded annotations; set ``mask`` / ``mask_instances``.

    Bad items become Issues (the rest is imported); with ``strict`` any issue raises MaskError and
    nothing is written. The dataset is updated all-or-nothing: new mask files are staged, session
    mask folders swapped in, then samples.parquet replaced.
    """
    root = Path(dataset)
    info = DatasetInfo.load(root)
    samples = read_samples(root)
    report = ImportReport(str(root), source, fmt, issues=list(issues))

    by_name: dict[str, list[ImageAnnotation]] = {}
    for a in annotations:
        by_name.setdefault(a.name.replace("\\", "/"), []).append(a)
    matcher = Matcher(samples)
    chosen: dict[int, ImageAnnotation] = {}
    for name, group in by_name.items():
        if len(group) > 1:
            items = ", ".join(a.item for a in group)
            report.issues.append(Issue("duplicate", group[0].file, name, f"{len(group)} entries for one image ({items}); none imported"))
            continue
        a = group[0]
        if a.failed:
            continue  # its Issue is already listed
        idx, why = matcher.match(name)
        if idx is None:
            kind = "ambiguous-match" if "samples have" in (why or "") else "no-match"
            report.issues.append(Issue(kind, a.file, a.item, f"{name!r} {why}"))
            continue
        if idx in chosen:
            other = chosen.pop(idx)
            report.issues.append(Issue("duplicate", a.file, a.item,
                                       f"{name!r} and {other.name!r} ({other.item}) are the same sample "
                                       f"{samples.at[idx, 'sample_id']}; neither imported"))
            chosen[idx] = None  # type: ignore[assignment]  # keep the slot blocked
            continue
        row = samples.loc[idx]
        ow, oh = original_size(row)
        sw, sh = int(row["width"]), int(row["height"])
        sizes = {a.size} | {(m.shape[1], m.shape[0]) for m in a.instances}
        sizes.discard(None)
        bad = [s for s in sizes if s not in ((ow, oh), (sw, sh))]
        if bad or len(sizes) > 1:
            got = ", ".join(f"{w}x{h}" for w, h in sorted(sizes))
            hint = ("; width and height swapped: was the image shown without its EXIF orientation? "
                    "pointdata applies it" if (oh, ow) in sizes else "")
            report.issues.append(Issue("size-mismatch", a.file, a.item,
                                       f"annotation is {got} but sample {row['sample_id']} is {ow}x{oh} "
                                       f"(stored {sw}x{sh}){hint}"))
            continue
        chosen[idx] = a
    chosen = {k: v for k, v in chosen.items() if v is not None}
    report.ignored_labels = sum(a.ignored for a in chosen.values())

    if report.issues and strict:
        raise _StrictMaskError(f"{len(report.issues)} problems (strict; nothing written): first: {report.issues[0]}",
                               path=source)

    if chosen:
        _store(root, info, samples, chosen, report)
    if save:
        report.report_path = str(save_report(root, "masks-import", report.to_dict()))
    return report


def merge(instances: list[np.ndarray], size_wh: tuple[int, int]) -> np.ndarray:
    """Logical or of the instances, ``(height, width)`` bool (all False when there are none)."""
    w, h = size_wh
    out = np.zeros((h, w), bool)
    for m in instances:
        out |= m
    return out


def _store(root: Path, info: DatasetInfo, samples: pd.DataFrame, chosen: dict[int, ImageAnnotation],
           report: ImportReport) -> None:
    sessions = sorted({str(samples.at[i, "session"]) for i in chosen})
    remove_stale_staging(root, ".staging-")  # a killed writer's leftovers (finishing a commit it had begun)
    stage = Path(tempfile.mkdtemp(prefix=".staging-masks-", dir=root))
    (stage / OWNER_FILE).write_text(f"{os.getpid()}\n")
    published = False
    try:
        new_paths: dict[int, str] = {}
        counts: dict[int, int] = {}
        for idx, a in chosen.items():
            row = samples.loc[idx]
            sw, sh = int(row["width"]), int(row["height"])
            if a.size:
                size = a.size
            elif a.instances:
                size = (a.instances[0].shape[1], a.instances[0].shape[0])
            else:
                size = (sw, sh)
            m = merge(a.instances, size)
            m = resize_nearest(m.astype(np.uint8), sw, sh)
            rel = mask_path(str(row["session"]), int(row["frame_index"]))
            dst = stage / rel
            dst.parent.mkdir(parents=True, exist_ok=True)
            if not cv2.imwrite(str(dst), (m > 0).astype(np.uint8) * 255):
                raise MaskError("PNG encoding failed", path=rel)
            new_paths[idx] = rel
            counts[idx] = len(a.instances)
            report.imported += 1
            report.empty += int(not m.any())
            report.instances += len(a.instances)
            old = samples.at[idx, "mask"]
            report.replaced += int(old is not None and not pd.isna(old))
        for s in sessions:  # keep the session's other masks: hard links (copies where links fail)
            old_dir = root / MASKS_DIR / s
            if old_dir.is_dir():
                for f in old_dir.iterdir():
                    target = stage / MASKS_DIR / s / f.name
                    if not target.exists():
                        try:
                            os.link(f, target)
                        except OSError:
                            shutil.copy2(f, target)
        if "mask_instances" not in samples:
            samples["mask_instances"] = pd.array([None] * len(samples), dtype="Int32")
        samples["mask"] = samples["mask"].astype(object)
        samples["mask_instances"] = samples["mask_instances"].astype("Int32")
        for idx, rel in new_paths.items():
            samples.at[idx, "mask"] = rel
            samples.at[idx, "mask_instances"] = counts[idx]
        write_samples(stage / SAMPLES_FILE, samples)  # fail here (bad table) before touching anything
        write_info(stage, info)
        # commit (journalled: a writer killed half-way is finished by the next): session folders, table, info
        published = True
        publish(stage, root, [f"{MASKS_DIR}/{s}" for s in sessions] + [SAMPLES_FILE, "pointdata.json"])
    finally:
        if not published:
            shutil.rmtree(stage, ignore_errors=True)


def read_mask_png(path: Path) -> np.ndarray | str:
    """A mask image -> ``(height, width)`` bool, or why it is not a usable mask.

    Accepted: single-channel (or grey stored as RGB / RGBA with equal channels) 8-bit images whose
    values are within {0, 1} or {0, 255}, and 16-bit ones within {0, 65535}. Anything else (anti-aliased
    edges, colour label maps) is refused rather than thresholded silently.
    """
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        return "not a readable image"
    if img.ndim == 3:
        if img.shape[2] == 4:
            img = img[:, :, :3]
        if not (np.array_equal(img[:, :, 0], img[:, :, 1]) and np.array_equal(img[:, :, 0], img[:, :, 2])):
            return "colour image: use --format cvat-png (with labelmap.txt) for colour label maps"
        img = img[:, :, 0]
    vals = np.unique(img)
    if img.dtype == np.uint16 and set(vals.tolist()) <= {0, 65535}:
        return img > 0
    if not (set(vals.tolist()) <= {0, 1} or set(vals.tolist()) <= {0, 255}):
        shown = ", ".join(str(v) for v in vals[:6]) + (", ..." if len(vals) > 6 else "")
        return f"not a binary mask: values {shown} (expected 0/255 or 0/1)"
    return img > 0

