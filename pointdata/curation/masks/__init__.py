"""Arm masks (dataset S): import from annotation tools, export for correction.

    from pointdata.curation.masks import import_masks, export_masks
    rep = import_masks("ds", "annotations.xml", fmt="cvat-xml")
    print(rep.summary())
    export_masks("ds", "to_fix.json", fmt="coco", where="S and mask_instances == 0")

One module per format (coco, cvat, labelstudio, png); matching, merging, checks and the report in
``common``. See docs/curation-masks.md.
"""

from __future__ import annotations

import tempfile
import zipfile
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from ...dataset.reader import read_samples
from ...query import select
from .common import (
    EXPORT_FORMATS,
    FORMATS,
    Decoded,
    ImageAnnotation,
    ImportReport,
    Issue,
    MaskError,
    MaskImportReport,
    export_names,
    import_annotations,
    mask_path,
    instances_path,
    original_size,
    read_instances,
    resize_nearest,
    resolve_shapes,
)

__all__ = [
    "EXPORT_FORMATS",
    "FORMATS",
    "Decoded",
    "ExportReport",
    "ImageAnnotation",
    "ImportReport",
    "Issue",
    "MaskError",
    "MaskImportReport",
    "export_masks",
    "import_masks",
    "instances_path",
    "mask_path",
    "read_annotations",
    "read_instances",
]

Reader = Callable[..., "tuple[list[ImageAnnotation], list[Issue]]"]


def _reader(fmt: str) -> Reader:
    if fmt == "coco":
        from .coco import read_coco
        return read_coco
    if fmt == "cvat-xml":
        from .cvat import read_cvat_xml
        return read_cvat_xml
    if fmt == "cvat-png":
        from .cvat import read_cvat_png
        return read_cvat_png
    if fmt == "labelstudio":
        from .labelstudio import read_labelstudio
        return read_labelstudio
    if fmt == "png":
        from .png import read_png_folder
        return read_png_folder
    raise MaskError(f"unknown mask format {fmt!r}: use one of {', '.join(FORMATS)}")


def _locate(src: Path, fmt: str) -> Path:
    """A folder given for a file format: the one annotation file inside (CVAT and COCO exports are zips' contents)."""
    if not src.exists():
        raise MaskError("no such file or folder", path=src)
    if fmt in ("cvat-png", "png") or src.is_file():
        return src
    patterns = {"coco": ["annotations/*.json", "*.json"], "cvat-xml": ["annotations.xml", "*.xml"], "labelstudio": ["*.json"]}[fmt]
    for pat in patterns:
        hits = sorted(src.glob(pat))
        if len(hits) == 1:
            return hits[0]
        if len(hits) > 1:
            raise MaskError(f"several {pat} files in the folder; give one", path=src)
    raise MaskError(f"no {fmt} annotation file in the folder", path=src)


def read_annotations(src: str | Path, fmt: str, *, labels: list[str] | None = None, empty_ok: bool = False) -> Decoded:
    """Decode an annotation export without touching a dataset: per-image arm instances and the issues found.

    Returns a ``Decoded`` (``annotations``, ``issues``, ``warnings``, ``non_area``); it unpacks as
    ``annotations, issues = read_annotations(...)``. Arm labels are ``labels``, or every label that
    has an area shape in the file (see ``common.resolve_shapes`` for the rules and the errors).

    ``src`` may be the export's zip file (as CVAT and Label Studio download it): it is unpacked
    in a temporary folder and issues name ``EXPORT.zip!member``.
    """
    src = Path(src)
    reader = _reader(fmt)
    lab = frozenset(labels) if labels else None

    def decode(path: Path, shown: str) -> Decoded:
        anns, issues = reader(path, labels=lab)
        warnings, non_area = resolve_shapes(anns, issues, lab, file=shown, label_free=fmt == "png", empty_ok=empty_ok)
        return Decoded(anns, issues, warnings, non_area)

    if src.is_file() and zipfile.is_zipfile(src):
        with tempfile.TemporaryDirectory(prefix="pointdata-masks-") as tmp:
            try:
                with zipfile.ZipFile(src) as z:
                    for member in z.namelist():  # refuse paths that escape the folder
                        if member.startswith("/") or ".." in Path(member).parts:
                            raise MaskError("zip member has an unsafe path", path=src, item=member)
                    z.extractall(tmp)
            except zipfile.BadZipFile as err:
                raise MaskError(f"damaged zip: {err}", path=src) from err
            inner = _locate(Path(tmp), fmt)
            shown = str(inner).replace(tmp + "/", f"{src}!").replace(tmp, str(src))
            out = decode(inner, shown)
            for x in [*out.annotations, *out.issues]:
                x.file = x.file.replace(tmp + "/", f"{src}!").replace(tmp, str(src))
            return out
    path = _locate(src, fmt)
    return decode(path, str(path))


def import_masks(dataset: str | Path, src: str | Path, *, fmt: str, labels: list[str] | None = None,
                 strict: bool = False, save_report: bool = True, empty_ok: bool = False) -> MaskImportReport:
    """Import arm masks from an annotation export into ``dataset``.

    ``labels``: the annotation labels that are arms (default: every label drawn as an area somewhere
    in the file; for cvat-png every label but ``background``). Masks are matched to samples by
    original file name (or sample_id), merged per image, resized (nearest) to the stored size and
    written as ``masks/<session>/<frame>.png`` (two or more instances: also kept, see
    ``common.instances_path``). Shapes that are not areas (boxes, points, tags...) are ignored and
    counted. Bad input is listed in the report (saved as ``DATASET/reports/masks-import-<time>.json``)
    and skipped; ``strict=True`` raises MaskError instead and writes nothing. A file with no area
    shape of the arm labels at all raises MaskError, unless ``empty_ok`` (the file confirms that
    none of its images shows an arm: every listed image becomes a "no arm" mask).
    """
    dec = read_annotations(src, fmt, labels=labels, empty_ok=empty_ok)
    return import_annotations(dataset, dec.annotations, dec.issues, source=str(src), fmt=fmt, strict=strict,
                              save=save_report, warnings=dec.warnings, non_area=dec.non_area)


class ExportReport:
    """What ``export_masks`` wrote: ``exported`` images, ``skipped`` selected samples without a mask,
    ``stale_instances`` samples whose instance file no longer merges to the mask (exported as one instance)."""

    def __init__(self, out: Path, fmt: str, exported: int, skipped: int, stale_instances: int = 0):
        self.out, self.fmt, self.exported, self.skipped = out, fmt, exported, skipped
        self.stale_instances = stale_instances

    def summary(self) -> str:
        s = f"{self.fmt} {self.out}: {self.exported} masks exported at the original image size"
        s += f" ({self.skipped} selected samples have no mask and were left out)" if self.skipped else ""
        if self.stale_instances:
            s += (f"; {self.stale_instances} masks differ from their instance file (edited after import?) and "
                  "were exported as one instance")
        return s


def export_masks(dataset: str | Path, out: str | Path, *, fmt: str, where: str | None = None,
                 label: str = "arm", with_images: bool = False) -> ExportReport:
    """Write the masks of the samples selected by ``where`` (pointdata.query syntax) as ``fmt``.

    Masks are resized (pixel-centre nearest) to each sample's original image size and named as
    ``masks import`` matches them back (``original_name``, see ``common.export_names``), so
    ``export -> edit in the tool -> import`` round-trips. COCO: one compressed-RLE annotation per
    instance; CVAT for images 1.1: one ``<mask>`` per instance (the instances kept at import, else
    the mask as one). Images without arm pixels are listed with no annotation, which imports back
    as an all-zero mask.

    ``with_images``: also write each image under ``<OUT folder>/images/<name>`` for upload to the
    tool: the original file when ``original_path`` still exists, otherwise (ingested frames, moved
    originals) the stored image resized to the original size, which is what the mask refers to.
    """
    if fmt not in EXPORT_FORMATS:
        raise MaskError(f"cannot export {fmt!r}: use one of {', '.join(EXPORT_FORMATS)}")
    root, out = Path(dataset), Path(out)
    samples = select(read_samples(root), where, require=True)
    names = export_names(samples)
    has = samples["mask"].notna()
    items: list[tuple[str, np.ndarray | list[np.ndarray]]] = []
    stale = 0
    for idx in samples.index[has]:
        row = samples.loc[idx]
        p = root / str(row["mask"])
        m = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        if m is None:
            raise MaskError("mask file missing or unreadable", path=p, item=str(row["sample_id"]))
        w, h = original_size(row)
        inst = read_instances(root, str(row["mask"]), item=str(row["sample_id"]))
        if inst is not None and np.array_equal(inst.any(axis=0), m > 0):
            items.append((str(names[idx]), [resize_nearest(i, w, h) for i in inst]))
        else:  # one instance, or an instance file that no longer matches the mask (edited by hand): the mask
            stale += int(inst is not None)
            items.append((str(names[idx]), resize_nearest(m > 0, w, h)))
        if with_images:
            _export_image(root, row, w, h, (out if out.is_dir() else out.parent) / "images" / str(names[idx]))
    if out.is_dir():
        out = out / ("annotations.json" if fmt == "coco" else "annotations.xml")
    out.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "coco":
        from .coco import write_coco
        write_coco(out, items, category=label)
    else:
        from .cvat import write_cvat_xml
        write_cvat_xml(out, items, label=label)
    return ExportReport(out, fmt, len(items), int((~has).sum()), stale)


def _export_image(root: Path, row, width: int, height: int, dst: Path) -> None:
    import shutil

    dst.parent.mkdir(parents=True, exist_ok=True)
    orig = row.get("original_path")
    if isinstance(orig, str) and Path(orig).is_file():
        shutil.copy2(orig, dst)
        return
    img = cv2.imread(str(root / str(row["image"])), cv2.IMREAD_COLOR)
    if img is None:
        raise MaskError("stored image missing or unreadable", path=root / str(row["image"]), item=str(row["sample_id"]))
    img = cv2.resize(img, (width, height), interpolation=cv2.INTER_LINEAR)
    if not cv2.imwrite(str(dst if dst.suffix.lower() in (".jpg", ".jpeg", ".png") else dst.with_suffix(".jpg")), img):
        raise MaskError("cannot write image", path=dst)
