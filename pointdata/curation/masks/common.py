"""What every mask format shares: records, polygon rasterisation, matching, merging, reports, writing.

Conventions (docs/CONVENTIONS.md, "Images"):
- A mask array is ``(height, width)`` ``bool`` (True = arm) at the size of the image it was drawn on;
  stored masks are single-channel PNG at the stored size, 0 = background, 255 = arm.
- Pixel ``(row r, column c)`` covers ``[c, c+1) x [r, r+1)`` in the tools' continuous coordinates
  (x right, y down, origin at the top-left corner of the top-left pixel), as in COCO and CVAT.
- Several arm instances in one image are merged (logical or) into one mask; the number merged is
  kept in ``mask_instances``, and when there are two or more the instances themselves are kept in
  ``masks/<session>/<frame_index:06d>.instances.npz`` (see ``instances_path``). An image listed in an
  annotation file with no arm instance is a label: an all-zero mask with ``mask_instances = 0``.
- Shapes that are not areas (boxes, points, polylines, tags, Label Studio rectangles and
  keypoints) say nothing about which pixels are arm: they are ignored and counted (``non_area``).
- Resizing is nearest-neighbour by pixel centre (``cv2.INTER_NEAREST_EXACT``), so a mask exported at
  the original size and imported again gives the same stored mask whenever the original is at least
  as large as the stored image.
"""

from __future__ import annotations

import os
import shutil
import warnings
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

import cv2
import numpy as np
import pandas as pd

from ...dataset.reader import read_samples
from ...dataset.schema import DatasetInfo
from ...dataset.lock import locks_dataset
from ...dataset.writer import StagedWrite, now_iso
from ...errors import PointdataError, StrictImportError
from ..matching import SampleMatcher, export_names  # noqa: F401  (export_names: part of this module's API)
from ..reports import REPORTS_DIR, ImportReport, Issue, kinds_text, save_report  # noqa: F401  (re-exported)

MASKS_DIR = "masks"
POLYGON_TOLERANCE_PX = 0.5  # vertices this far outside the image are accepted (tools clamp to the border)
FORMATS = ("coco", "cvat-xml", "cvat-png", "labelstudio", "png")
EXPORT_FORMATS = ("coco", "cvat-xml")
INSTANCES_SUFFIX = ".instances.npz"


class MaskError(PointdataError):
    """A mask file or annotation cannot be read or imported (strict mode), or an export cannot be written."""


def mask_path(session: str, frame_index: int) -> str:
    """Relative path of a stored mask: ``masks/<session>/<frame_index:06d>.png``."""
    return f"{MASKS_DIR}/{session}/{frame_index:06d}.png"


def instances_path(mask: str) -> str:
    """The per-instance file beside a stored mask: ``masks/<session>/<frame_index:06d>.instances.npz``.

    Written when an image has two or more arm instances (an instance format: COCO, CVAT XML, Label
    Studio): ``np.load(path)["instances"]`` is an ``(N, height, width)`` bool array at the stored
    size, in the order of the annotation file; their logical or is the mask PNG.
    """
    return mask.removesuffix(".png") + INSTANCES_SUFFIX


def read_instances(root: Path, mask: str, *, item: str | None = None) -> np.ndarray | None:
    """The stored instances of a sample (``(N, h, w)`` bool), or None when it has no instance file.

    MaskError (naming the file and ``item``) when the file is not such an array: damaged, pickled,
    no ``instances`` member, or not three-dimensional.
    """
    p = Path(root) / instances_path(mask)
    if not p.is_file():
        return None
    try:
        with np.load(p, allow_pickle=False) as z:
            inst = np.asarray(z["instances"])
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as err:
        raise MaskError(f"instance file unreadable ({type(err).__name__}: {err}); delete it to use the mask as "
                        "one instance", path=p, item=item) from err
    if inst.ndim != 3 or inst.dtype.kind not in "bui":
        raise MaskError(f"instance file holds a {inst.dtype} array of shape {inst.shape}, not (N, height, width) "
                        "bool; delete it to use the mask as one instance", path=p, item=item)
    return inst.astype(bool)


@dataclass
class Shape:
    """One shape of an annotation file, before the arm labels are chosen.

    ``kind`` is the tool's name for it (``polygon``, ``mask``, ``box``, ``polyline``, ``points``,
    ``tag``, ``brushlabels``, ``rectanglelabels`` ...). ``decode`` is set for area shapes only: it
    returns the ``(height, width)`` bool mask at the image's size (raising ValueError with the
    reason when the shape is bad), or a 1-D bool array of ``height*width`` pixels (row-major) when
    the file does not say the image size (old Label Studio brush results): the import shapes it
    with the matched sample's original size.
    """

    labels: tuple[str, ...]  # () for label-less formats (a folder of PNG masks)
    kind: str
    item: str
    decode: Callable[[], np.ndarray] | None = None

    @property
    def area(self) -> bool:
        return self.decode is not None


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
    ignored: int = 0  # area shapes with labels that are not arm labels
    shapes: list[Shape] = field(default_factory=list)  # decoded into ``instances`` by ``resolve_shapes``
    alt_names: tuple[str, ...] = ()  # tried in order when ``name`` matches no sample
    subset: str | None = None  # CVAT project subset: the sample must be under a folder (or session) of that name
    class_mask: bool = False  # class-mask formats: the arm labels' pixels form one instance
    non_area: dict[str, int] = field(default_factory=dict)  # shapes that are not areas, by kind


@dataclass
class Decoded:
    """What ``read_annotations`` gives: per-image annotations, the issues found, file-level warnings
    and the count of non-area shapes by kind. Unpacks as ``annotations, issues = ...``."""

    annotations: list[ImageAnnotation]
    issues: list[Issue]
    warnings: list[str] = field(default_factory=list)
    non_area: dict[str, int] = field(default_factory=dict)

    def __iter__(self):
        return iter((self.annotations, self.issues))


AREA_WORDS = "polygons, masks, brush strokes"
MOSTLY_EMPTY = 0.5  # warn when more than this share of the listed images have no arm shape


class ShapeError(ValueError):
    """A shape that cannot be decoded into a mask. ``kind`` is its Issue kind (docs/curation-masks.md);
    the decoders raise the subclass that says what is wrong, so the kind never depends on the wording."""

    kind = "bad-annotation"


class OutsideImageError(ShapeError):
    """A polygon vertex more than POLYGON_TOLERANCE_PX outside the image, or a mask box past the border."""

    kind = "outside-image"


class RLEError(ShapeError):
    """Run-length counts that cannot be decoded (damaged string, wrong total, wrong size)."""

    kind = "bad-rle"


def issue_kind(err: BaseException) -> str:
    """The Issue kind of a decoding error: its ShapeError kind, else ``bad-annotation``."""
    return err.kind if isinstance(err, ShapeError) else "bad-annotation"


_kinds = kinds_text


def _label_shape_counts(anns: list[ImageAnnotation]) -> tuple[dict[str, int], dict[str, dict[str, int]]]:
    """Count the file's area shapes by label, and its other shapes by label and kind."""
    area_by_label: dict[str, int] = {}
    other_by_label: dict[str, dict[str, int]] = {}
    for a in anns:
        for sh in a.shapes:
            for lab in sh.labels:
                if sh.area:
                    area_by_label[lab] = area_by_label.get(lab, 0) + 1
                else:
                    d = other_by_label.setdefault(lab, {})
                    d[sh.kind] = d.get(sh.kind, 0) + 1
    return area_by_label, other_by_label


def _choose_labels(labels: frozenset[str] | None, area_by_label: dict[str, int],
                   other_by_label: dict[str, dict[str, int]], warnings: list[str], *, file: str) -> frozenset[str]:
    """The arm labels: the named ones (refused if only non-area, warned if absent), else every area label."""
    if labels is None:
        return frozenset(area_by_label)
    chosen = frozenset(labels)
    for lab in sorted(chosen):
        if not area_by_label.get(lab) and other_by_label.get(lab):
            raise MaskError(f"label {lab!r} has only {_kinds(other_by_label[lab])} (shapes that are not areas) "
                            f"and no {AREA_WORDS}: it cannot give masks", path=file)
    absent = sorted(lab for lab in chosen if lab not in area_by_label and lab not in other_by_label)
    if absent:
        warnings.append(f"label(s) {', '.join(map(repr, absent))} do not occur in the file")
    return chosen


def _shape_chooser(labels: frozenset[str] | None, chosen: frozenset[str], label_free: bool) -> Callable[[Shape], bool]:
    """A test of whether a shape belongs to the arm labels."""
    def is_chosen(sh: Shape) -> bool:  # an unlabelled shape (a png mask, a Label Studio brush with no label)
        if not sh.labels:                # is an arm unless labels were named
            return labels is None or label_free
        return any(lab in chosen for lab in sh.labels)
    return is_chosen


def _require_area_shapes(anns: list[ImageAnnotation], labels: frozenset[str] | None, chosen: frozenset[str],
                         other_by_label: dict[str, dict[str, int]], is_chosen: Callable[[Shape], bool], *,
                         file: str, label_free: bool, empty_ok: bool) -> None:
    """Raise MaskError when no image of the file has an area shape of the arm labels."""
    n_area = sum(1 for a in anns for sh in a.shapes if sh.area and is_chosen(sh))
    if not label_free and anns and not n_area and not empty_ok:
        found = {}
        for d in other_by_label.values():
            for k, v in d.items():
                found[k] = found.get(k, 0) + v
        what = f"found only {_kinds(found)}" if found else "found no shapes at all"
        which = f"of the label(s) {', '.join(map(repr, sorted(chosen)))} " if labels is not None else ""
        raise MaskError(f"no image has an area shape ({AREA_WORDS}) {which}({len(anns)} images listed, {what}): "
                        "not a segmentation export, or the wrong --label", path=file)


def _decode_image_shapes(a: ImageAnnotation, issues: list[Issue], chosen: frozenset[str],
                         is_chosen: Callable[[Shape], bool], non_area: dict[str, int]) -> None:
    """Decode one image's arm area shapes into ``a.instances``, counting non-area shapes; flag failures."""
    arm_other: list[Shape] = []
    got_area = False
    for sh in a.shapes:
        if not sh.area:
            a.non_area[sh.kind] = a.non_area.get(sh.kind, 0) + 1
            non_area[sh.kind] = non_area.get(sh.kind, 0) + 1
            if sh.labels and is_chosen(sh) and sh.kind not in ("tag", "choices"):
                arm_other.append(sh)
            continue
        if not is_chosen(sh):
            a.ignored += 1
            continue
        got_area = True
        if a.failed:
            continue
        try:
            a.instances.append(sh.decode())  # type: ignore[misc]
        except (ValueError, TypeError, IndexError, KeyError) as err:
            issues.append(Issue(issue_kind(err), a.file, sh.item, f"{err}; image not imported"))
            a.failed = True
    if arm_other and not got_area and not a.failed:
        labs = sorted({lab for sh in arm_other for lab in sh.labels if lab in chosen})
        issues.append(Issue("no-area", a.file, a.item,
                            f"the arm label(s) {', '.join(map(repr, labs))} are drawn here only as "
                            f"{_kinds({sh.kind: sum(1 for x in arm_other if x.kind == sh.kind) for sh in arm_other})}, "
                            f"which do not say which pixels are arm (draw a polygon or mask); image not imported"))
        a.failed = True
    if a.class_mask and len(a.instances) > 1:
        merged = a.instances[0].copy()
        for m in a.instances[1:]:
            merged |= m
        a.instances = [merged]
    a.shapes = []  # decoded: free the closures (they hold the file's data)


def _warn_mostly_empty(anns: list[ImageAnnotation], warnings: list[str]) -> None:
    """Warn when more than MOSTLY_EMPTY of the imported images have no arm shape."""
    listed = [a for a in anns if not a.failed]
    empty = sum(1 for a in listed if not a.instances)
    if listed and empty > MOSTLY_EMPTY * len(listed):
        warnings.append(f"{empty} of {len(listed)} listed images have no arm shape and are imported as 'no arm' "
                        "(all-zero masks): check the labels (--label) and that this is the segmentation export")


def resolve_shapes(anns: list[ImageAnnotation], issues: list[Issue], labels: frozenset[str] | None, *,
                   file: str, label_free: bool = False, empty_ok: bool = False) -> tuple[list[str], dict[str, int]]:
    """Choose the arm labels, decode their area shapes into ``instances``; return (warnings, non-area counts).

    Arm labels: ``labels``, or by default every label that has an area shape somewhere in the file
    ``empty_ok``: the user says the file confirms that none of its images shows an arm (e.g. a
    synthetic session in which the arm is never lifted): no error when it has no area shape at all.

    (a label drawn only as boxes, points or tags is a detection or classification label, not an
    arm). Rules (issue kinds in docs/curation-masks.md):

    - a named label that occurs only on non-area shapes: MaskError (it is not a segmentation label);
    - no area shape of the arm labels in the whole file: MaskError (a tags- or boxes-only export
      would otherwise become "no arm" labels for every image);
    - a non-area shape is ignored and counted by kind; but an image whose arm-label shapes are all
      non-area (only a box of "arm") is not imported (``no-area``): storing "no arm" would contradict it;
    - more than half of the listed images without an arm shape: a warning with the counts.

    ``label_free``: a folder of PNG masks (no labels, every mask is arm; no file-level checks but the
    warning).
    """
    area_by_label, other_by_label = _label_shape_counts(anns)
    warnings: list[str] = []
    chosen = _choose_labels(labels, area_by_label, other_by_label, warnings, file=file)
    is_chosen = _shape_chooser(labels, chosen, label_free)
    _require_area_shapes(anns, labels, chosen, other_by_label, is_chosen,
                         file=file, label_free=label_free, empty_ok=empty_ok)
    non_area: dict[str, int] = {}
    for a in anns:
        _decode_image_shapes(a, issues, chosen, is_chosen, non_area)
    _warn_mostly_empty(anns, warnings)
    return warnings, non_area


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


def polygon_problem(xy: list[float], width: int, height: int) -> ShapeError | None:
    """Why a polygon cannot be used (too few points, not numbers, outside the image), or None.

    The reason is the error to raise (``OutsideImageError`` when it lies outside the image)."""
    if len(xy) < 6 or len(xy) % 2:
        return ShapeError(f"polygon needs at least 3 (x, y) points, got {len(xy)} numbers")
    a = np.asarray(xy, float)
    if not np.isfinite(a).all():
        return ShapeError("polygon has non-finite coordinates")
    x, y = a[0::2], a[1::2]
    t = POLYGON_TOLERANCE_PX
    if x.min() < -t or y.min() < -t or x.max() > width + t or y.max() > height + t:
        return OutsideImageError(f"polygon outside the {width}x{height} image (x in [{x.min():.1f}, {x.max():.1f}], "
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


# ---------------------------------------------------------------------------------------------- report

@dataclass
class MaskImportReport(ImportReport):
    """What ``import_masks`` did. ``issues`` lists every annotation not imported and why."""

    empty: int = 0  # imported with no arm (all-zero mask)
    replaced: int = 0  # samples that had a mask before
    instances: int = 0
    ignored_labels: int = 0
    non_area: dict[str, int] = field(default_factory=dict)  # shapes that are not areas (ignored), by kind

    def summary(self, max_listed: int = 10) -> str:
        lines = [f"{self.format} {self.source}: {self.imported} masks imported ({self.empty} with no arm, "
                 f"{self.replaced} replaced, {self.instances} arm instances merged)"]
        if self.ignored_labels:
            lines.append(f"  {self.ignored_labels} instances with other labels ignored")
        if self.non_area:
            lines.append(f"  {sum(self.non_area.values())} shapes that are not areas ignored: {_kinds(self.non_area)}")
        lines += [f"  warning: {w}" for w in self.warnings]
        if self.issues:
            lines.append(f"  {len(self.issues)} not imported: " + ", ".join(f"{k}: {v}" for k, v in self.counts().items()))
            lines += [f"    {i}" for i in self.issues[:max_listed]]
            if len(self.issues) > max_listed:
                lines.append(f"    ... ({len(self.issues) - max_listed} more in the report)")
        if self.report_path:
            lines.append(f"  report: {self.report_path}")
        return "\n".join(lines)


# ---------------------------------------------------------------------------------------------- import

class _StrictMaskError(MaskError, StrictImportError):
    """masks import --strict found problems: nothing written (exit 3)."""


def _by_name(annotations: list[ImageAnnotation]) -> dict[str, list[ImageAnnotation]]:
    """Group the annotations by image name (backslashes read as slashes)."""
    by_name: dict[str, list[ImageAnnotation]] = {}
    for a in annotations:
        by_name.setdefault(a.name.replace("\\", "/"), []).append(a)
    return by_name


def _fits_sample(a: ImageAnnotation, row: pd.Series, report: MaskImportReport) -> bool:
    """Give size-less brush masks the sample's shape; False (with an Issue) when the sizes do not fit."""
    ow, oh = original_size(row)
    sw, sh = int(row["width"]), int(row["height"])
    if any(m.ndim == 1 for m in a.instances):  # the file gave no size (old Label Studio brush): the sample's
        n = {m.size for m in a.instances if m.ndim == 1}
        fit = next(((w, h) for w, h in ((ow, oh), (sw, sh)) if n == {w * h}), None)
        if fit is None:
            report.issues.append(Issue("size-mismatch", a.file, a.item,
                                       f"brush RLE of {', '.join(map(str, sorted(n)))} pixels (the export gives no "
                                       f"image size) is neither the original {ow}x{oh} nor the stored {sw}x{sh} "
                                       f"of sample {row['sample_id']}"))
            return False
        a.instances = [m.reshape(fit[1], fit[0]) if m.ndim == 1 else m for m in a.instances]
        a.size = a.size or fit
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
        return False
    return True


def _match_annotations(annotations: list[ImageAnnotation], samples: pd.DataFrame,
                       report: MaskImportReport) -> dict[int, ImageAnnotation]:
    """Match each annotation to one sample (sample index -> annotation); the rest become Issues."""
    matcher = SampleMatcher(samples)
    chosen: dict[int, ImageAnnotation] = {}
    for name, group in _by_name(annotations).items():
        if len(group) > 1:
            items = ", ".join(a.item for a in group)
            report.issues.append(Issue("duplicate", group[0].file, name, f"{len(group)} entries for one image ({items}); none imported"))
            continue
        a = group[0]
        if a.failed:
            continue  # its Issue is already listed
        m = matcher.match(name, subset=a.subset, alt_names=a.alt_names)
        idx = m.index
        if idx is None:
            kind = "ambiguous-match" if m.ambiguous else "no-match"
            report.issues.append(Issue(kind, a.file, a.item, f"{name!r} {m.reason}"))
            continue
        if idx in chosen:
            other = chosen.pop(idx)
            report.issues.append(Issue("duplicate", a.file, a.item,
                                       f"{name!r} and {other.name!r} ({other.item}) are the same sample "
                                       f"{samples.at[idx, 'sample_id']}; neither imported"))
            chosen[idx] = None  # type: ignore[assignment]  # keep the slot blocked
            continue
        if not _fits_sample(a, samples.loc[idx], report):
            continue
        chosen[idx] = a
    return {k: v for k, v in chosen.items() if v is not None}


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
    warnings: list[str] | None = None,
    non_area: dict[str, int] | None = None,
) -> MaskImportReport:
    """Match, check, merge, resize and store decoded annotations; set ``mask`` / ``mask_instances``.

    Bad items become Issues (the rest is imported); with ``strict`` any issue raises MaskError and
    nothing is written. The dataset is updated all-or-nothing: new mask files are staged, session
    mask folders swapped in, then samples.parquet replaced.
    """
    root = Path(dataset)
    info = DatasetInfo.load(root)
    samples = read_samples(root)
    report = MaskImportReport(str(root), source, fmt, issues=list(issues), warnings=list(warnings or []),
                              non_area=dict(non_area or {}))

    chosen = _match_annotations(annotations, samples, report)
    report.ignored_labels = sum(a.ignored for a in chosen.values())

    if report.issues and strict:
        raise _StrictMaskError(f"{len(report.issues)} problems (strict; nothing written): first: {report.issues[0]}",
                               path=source)

    if chosen:
        _store(root, info, samples, chosen, report)
    if save:
        report.save("masks-import")
    return report


def merge(instances: list[np.ndarray], size_wh: tuple[int, int]) -> np.ndarray:
    """Logical or of the instances, ``(height, width)`` bool (all False when there are none)."""
    w, h = size_wh
    out = np.zeros((h, w), bool)
    for m in instances:
        out |= m
    return out


def _store(root: Path, info: DatasetInfo, samples: pd.DataFrame, chosen: dict[int, ImageAnnotation],
           report: MaskImportReport) -> None:
    sessions = sorted({str(samples.at[i, "session"]) for i in chosen})
    # staged, then the session mask folders, table and info published in one journalled commit
    with StagedWrite(root, command="masks import") as staged:
        stage = staged.stage
        new_paths: dict[int, str] = {}
        counts: dict[int, int] = {}
        fresh: set[str] = set()  # re-imported masks: their old instance files must not be kept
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
            if len(a.instances) > 1:  # keep the instances (nearest resize commutes with the or: they merge to m)
                stack = np.stack([resize_nearest(i.astype(np.uint8), sw, sh) > 0 for i in a.instances])
                np.savez_compressed(stage / instances_path(rel), instances=stack)
            fresh.add(rel)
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
                    if f.name.endswith(INSTANCES_SUFFIX) and \
                            f"{MASKS_DIR}/{s}/{f.name.removesuffix(INSTANCES_SUFFIX)}.png" in fresh:
                        continue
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
        staged.commit(samples, info, replace=[f"{MASKS_DIR}/{s}" for s in sessions])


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

