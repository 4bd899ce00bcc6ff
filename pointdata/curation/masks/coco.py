"""COCO JSON (instances): polygons, uncompressed RLE and compressed RLE, as pycocotools reads them.

Format (cocodataset.org "Data format", pycocotools ``mask.py`` / ``maskApi.c``):
``{"images": [{"id", "file_name", "width", "height"}], "annotations": [{"id", "image_id",
"category_id", "segmentation", "iscrowd"}], "categories": [{"id", "name"}]}``. ``segmentation`` is a
list of polygons ``[[x1, y1, x2, y2, ...], ...]`` or an RLE ``{"size": [height, width], "counts": ...}``
where counts are run lengths over the **column-major** (Fortran order) flattened mask, starting
with a run of zeros (possibly 0). Uncompressed RLE has a list of ints; compressed RLE a string in
pycocotools' 6-bits-per-character LEB128-like code with each count after the second stored as the
difference to the count two places before.

The codecs below are pure Python so that bad counts are reported instead of overrunning
pycocotools' C decoder; tests check them against pycocotools.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .common import (ImageAnnotation, Issue, MaskError, RLEError, Shape, ShapeError, polygon_problem,
                     rasterize_polygon)


def mask_to_rle(mask: np.ndarray) -> dict:
    """``(height, width)`` bool -> COCO compressed RLE ``{"size": [h, w], "counts": str}``, encoded by
    pycocotools (``mask.encode``), as COCO tools write it. Decoding untrusted files stays with the
    validating :func:`segmentation_to_mask`."""
    from pycocotools import mask as mask_utils

    m = np.asfortranarray(np.asarray(mask, bool).astype(np.uint8))
    rle = mask_utils.encode(m)
    return {"size": [int(m.shape[0]), int(m.shape[1])], "counts": rle["counts"].decode("ascii")}


def rle_decode(counts: list[int], height: int, width: int) -> np.ndarray:
    """Uncompressed COCO counts -> ``(height, width)`` bool. Raises ValueError on bad counts."""
    c = np.asarray(counts, dtype=np.int64)
    if c.ndim != 1 or (c < 0).any():
        raise RLEError("RLE counts must be non-negative integers")
    total = int(c.sum())
    if total != height * width:
        raise RLEError(f"RLE counts sum to {total}, not height*width = {height}*{width} = {height * width}")
    vals = (np.arange(len(c)) % 2).astype(bool)
    return np.repeat(vals, c).reshape(width, height).T.copy()


def string_to_counts(s: str | bytes) -> list[int]:
    """Compressed COCO string -> uncompressed counts (pycocotools ``rleFrString``). ValueError if damaged."""
    data = s.encode("ascii") if isinstance(s, str) else bytes(s)
    counts: list[int] = []
    p = 0
    while p < len(data):
        x, k, more = 0, 0, True
        while more:
            if p >= len(data):
                raise RLEError("compressed RLE string ends inside a count")
            c = data[p] - 48
            if not 0 <= c < 64:
                raise RLEError(f"compressed RLE string has an invalid character {chr(data[p])!r}")
            x |= (c & 0x1F) << (5 * k)
            more = bool(c & 0x20)
            p += 1
            k += 1
            if not more and (c & 0x10):
                x |= -1 << (5 * k)
        if len(counts) > 2:
            x += counts[-2]
        counts.append(x)
    return counts


def segmentation_to_mask(seg, width: int, height: int) -> np.ndarray:
    """One COCO ``segmentation`` -> ``(height, width)`` bool. Raises ValueError with the reason."""
    if isinstance(seg, list):
        if not seg:
            raise ShapeError("empty polygon list")
        if all(isinstance(v, (int, float)) for v in seg):
            seg = [seg]  # a single flat polygon (some writers omit the outer list)
        out = np.zeros((height, width), bool)
        for poly in seg:
            if not isinstance(poly, list) or not all(isinstance(v, (int, float)) for v in poly):
                raise ShapeError("polygon is not a list of numbers")
            why = polygon_problem(poly, width, height)
            if why:
                raise why
            out |= rasterize_polygon(poly, width, height)
        return out
    if isinstance(seg, dict) and "counts" in seg and "size" in seg:
        size = seg["size"]
        if not (isinstance(size, list) and len(size) == 2):
            raise RLEError(f"RLE size must be [height, width], got {size!r}")
        h, w = int(size[0]), int(size[1])
        if (h, w) != (height, width):
            raise RLEError(f"RLE size {h}x{w} (h x w) differs from the image's {height}x{width}")
        counts = seg["counts"]
        if isinstance(counts, (str, bytes)):
            counts = string_to_counts(counts)
        elif not isinstance(counts, list):
            raise RLEError("RLE counts must be a list or a string")
        return rle_decode(counts, h, w)
    raise ShapeError("segmentation is neither a polygon list nor an RLE {size, counts}")


def read_coco(path: str | Path, *, labels: frozenset[str] | None = None) -> tuple[list[ImageAnnotation], list[Issue]]:
    """Decode a COCO instances JSON into per-image shapes. Every listed image is an annotation (no
    annotations: no arm). An annotation without a segmentation (``[]`` or absent: a detection-only
    box, as CVAT and Datumaro write them) is a non-area ``bbox``. ``labels`` are chosen later
    (``common.resolve_shapes``)."""
    path = Path(path)
    f = str(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise MaskError(f"not a readable COCO JSON: {err}", path=path) from err
    if not isinstance(doc, dict) or not isinstance(doc.get("images"), list):
        raise MaskError("not a COCO JSON (no 'images' list)", path=path)
    cats = {c.get("id"): c.get("name") for c in doc.get("categories") or [] if isinstance(c, dict)}
    issues: list[Issue] = []
    images: dict = {}
    out: list[ImageAnnotation] = []
    for k, im in enumerate(doc["images"]):
        try:
            iid, name, w, h = im["id"], str(im["file_name"]), int(im["width"]), int(im["height"])
        except (KeyError, TypeError, ValueError):
            issues.append(Issue("bad-annotation", f, f"images[{k}]", "image needs id, file_name, width, height"))
            continue
        if iid in images:
            issues.append(Issue("duplicate", f, f"image id={iid}", f"image id {iid} listed twice ({images[iid].name!r}, "
                                                                   f"{name!r}); neither imported"))
            images[iid].failed = True
            continue
        a = ImageAnnotation(name, f, f"image id={iid} {name!r}", (w, h))
        images[iid] = a
        out.append(a)
    seen_ids: set = set()
    for k, ann in enumerate(doc.get("annotations") or []):
        aid = ann.get("id", f"#{k}") if isinstance(ann, dict) else f"#{k}"
        item = f"annotation id={aid}"
        if not isinstance(ann, dict) or ann.get("image_id") not in images:
            issues.append(Issue("no-match", f, item, f"image_id {ann.get('image_id') if isinstance(ann, dict) else None!r} is not in 'images'"))
            continue
        a = images[ann["image_id"]]
        if aid in seen_ids:
            issues.append(Issue("duplicate", f, item, f"annotation id {aid} used twice; image {a.name!r} not imported"))
            a.failed = True
            continue
        seen_ids.add(aid)
        cat = cats.get(ann.get("category_id"))
        labs = (str(cat),) if cat is not None else (f"category {ann.get('category_id')}",)
        seg = ann.get("segmentation")
        item = f"{item} (image {a.name!r})"
        if seg is None or seg == []:
            a.shapes.append(Shape(labs, "bbox", item))
            continue
        a.shapes.append(Shape(labs, "rle" if isinstance(seg, dict) else "polygon", item,
                              lambda seg=seg, size=a.size: segmentation_to_mask(seg, *size)))
    return out, issues


def write_coco(path: str | Path, items: list[tuple[str, np.ndarray | list[np.ndarray]]], *, category: str = "arm") -> None:
    """Write a COCO instances JSON: one image per ``(name, mask or instances)``, one compressed-RLE
    annotation (``iscrowd`` 0) per instance with any arm pixel; an image with none has no annotation."""
    images, anns = [], []
    for i, (name, inst) in enumerate(items, start=1):
        inst = instance_list(inst)
        h, w = inst[0].shape if inst else (0, 0)
        if not inst:
            raise ValueError(f"{name}: no mask given")
        images.append({"id": i, "file_name": name, "width": int(w), "height": int(h)})
        for m in inst:
            if not m.any():
                continue
            ys, xs = np.nonzero(m)
            bbox = [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)]
            anns.append({
                "id": len(anns) + 1, "image_id": i, "category_id": 1, "iscrowd": 0,
                "segmentation": mask_to_rle(m),
                "area": int(m.sum()), "bbox": bbox,
            })
    doc = {
        "info": {"description": "arm masks exported by pointdata"},
        "licenses": [],
        "images": images,
        "annotations": anns,
        "categories": [{"id": 1, "name": category, "supercategory": ""}],
    }
    Path(path).write_text(json.dumps(doc) + "\n", encoding="utf-8")


def instance_list(x: np.ndarray | list[np.ndarray]) -> list[np.ndarray]:
    """A merged ``(h, w)`` mask or an ``(N, h, w)`` stack / list of instances -> list of ``(h, w)`` bool."""
    if isinstance(x, np.ndarray) and x.ndim == 2:
        return [np.asarray(x, bool)]
    return [np.asarray(m, bool) for m in x]
