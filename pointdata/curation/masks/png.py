"""A folder of binary mask images, matched to samples by file name.

``FOLDER/<name>.png`` is the mask of the image whose original file is ``<name>.<any extension>``
(sub-folders kept: ``park/img_01.png`` matches ``park/img_01.jpg``). Values 0/255 or 0/1
(8- or 16-bit, grey or equal-channel RGB); an all-zero mask means "no arm". The count of arm
instances is unknown (1 when any pixel is set, 0 when none).
"""

from __future__ import annotations

from pathlib import Path

from .common import ImageAnnotation, Issue, MaskError, Shape, read_mask_png

SUFFIXES = (".png", ".bmp", ".tif", ".tiff")


def read_png_folder(folder: str | Path, *, labels: frozenset[str] | None = None) -> tuple[list[ImageAnnotation], list[Issue]]:
    folder = Path(folder)
    if not folder.is_dir():
        raise MaskError("not a folder of mask images", path=folder)
    out: list[ImageAnnotation] = []
    issues: list[Issue] = []
    files = sorted(p for p in folder.rglob("*") if p.is_file() and p.suffix.lower() in SUFFIXES)
    if not files:
        raise MaskError(f"no mask images ({', '.join(SUFFIXES)}) in the folder", path=folder)
    for p in files:
        rel = p.relative_to(folder).as_posix()
        m = read_mask_png(p)
        if isinstance(m, str):
            issues.append(Issue("unreadable" if "readable" in m else "bad-values", str(p), rel, m))
            continue
        a = ImageAnnotation(rel, str(p), rel, (m.shape[1], m.shape[0]), class_mask=True)
        if m.any():
            a.shapes.append(Shape((), "mask", rel, lambda m=m: m))
        out.append(a)
    return out, issues
