"""Label Studio JSON export: brush masks (``brushlabels``, RLE) and polygons (``polygonlabels``, percent).

Format (labelstud.io "Export annotations" JSON; label-studio-converter ``brush.py``): a list of tasks
``{"id", "data": {"image": URL}, "annotations": [{"id", "result": [...], "was_cancelled"}]}``. Results:

- ``{"type": "brushlabels", "original_width": W, "original_height": H,
  "value": {"format": "rle", "rle": [bytes...], "brushlabels": ["arm"]}}``: ``rle`` is the
  thi.ng rle-pack bitstream of the **RGBA** image flattened row-major (``H*W*4`` values); the mask is
  the alpha channel (> 0 = painted). Bitstream: 32 bits value count, 5 bits word size - 1, four
  4-bit run-length field sizes - 1, then chunks ``flag(1) size-index(2) length-1(size)``: flag 1 =
  one word repeated ``length`` times, flag 0 = ``length`` literal words. Big-endian bit order.
- ``{"type": "polygonlabels", "original_width": W, "original_height": H,
  "value": {"points": [[x%, y%], ...], "polygonlabels": ["arm"]}}``: vertices in percent of the
  image width and height.

Images uploaded to Label Studio are renamed ``<8 hex>-<name>`` under ``/data/upload/<project>/``;
that prefix is removed so tasks match the original file names. A task with several (non-cancelled)
annotations is a duplicate; a task with none is "not annotated" (not the same as "no arm": an
annotation with an empty result is).
"""

from __future__ import annotations

import json
import re
from pathlib import Path, PurePosixPath

import numpy as np

from ..matching import label_studio_names
from .common import (ImageAnnotation, Issue, MaskError, RLEError, Shape, ShapeError, polygon_problem,
                     rasterize_polygon)



def brush_decode(rle: list[int] | bytes) -> np.ndarray:
    """rle-pack bytes -> 1-D uint8 values (label-studio-converter ``decode_rle``). ValueError if damaged."""
    data = bytes(bytearray(int(v) for v in rle)) if not isinstance(rle, bytes) else rle
    bits = np.unpackbits(np.frombuffer(data, np.uint8))
    s = (bits + 48).tobytes().decode("ascii")
    pos = 0

    def read(n: int) -> int:
        nonlocal pos
        if pos + n > len(s):
            raise RLEError("brush RLE bitstream ends early")
        v = int(s[pos:pos + n], 2)
        pos += n
        return v

    num = read(32)
    word = read(5) + 1
    sizes = [read(4) + 1 for _ in range(4)]
    if word > 8:
        raise RLEError(f"brush RLE word size {word} bits; Label Studio writes 8")
    out = np.zeros(num, np.uint8)
    i = 0
    while i < num:
        flag = read(1)
        j = i + 1 + read(sizes[read(2)])
        if j > num:
            raise RLEError(f"brush RLE run ends at value {j}, past the {num} values declared")
        if flag:
            out[i:j] = read(word)
        else:
            for k in range(i, j):
                out[k] = read(word)
        i = j
    return out


def brush_encode(values: np.ndarray) -> list[int]:
    """1-D uint8 values -> rle-pack bytes (word size 8, run fields 3, 4, 8, 16 bits), as Label Studio writes."""
    v = np.asarray(values, np.uint8).ravel()
    parts = [f"{len(v):032b}", f"{8 - 1:05b}", "".join(f"{x - 1:04b}" for x in (3, 4, 8, 16))]
    if len(v):
        change = np.flatnonzero(v[1:] != v[:-1]) + 1
        starts = np.concatenate([[0], change])
        lengths = np.diff(np.concatenate([starts, [len(v)]]))
        for st, n in zip(starts.tolist(), lengths.tolist()):
            val = f"{int(v[st]):08b}"
            while n > 0:
                run = min(n, 1 << 16)
                if run == 1:
                    parts.append("0" + "00" + "000" + val)
                else:
                    for idx, width in enumerate((3, 4, 8, 16)):
                        if run <= 1 << width:
                            parts.append("1" + f"{idx:02b}" + f"{run - 1:0{width}b}" + val)
                            break
                n -= run
    bitstr = "".join(parts)
    bitstr += "0" * (8 - len(bitstr) % 8)  # 1 to 8 zero bits, as label-studio-converter pads
    return [int(bitstr[k:k + 8], 2) for k in range(0, len(bitstr), 8)]


def mask_to_brush(mask: np.ndarray) -> list[int]:
    """``(height, width)`` bool -> Label Studio brush ``rle`` (RGBA, 255 in every channel where painted)."""
    return brush_encode(np.repeat(np.asarray(mask, bool).ravel().astype(np.uint8) * 255, 4))


def task_image_names(task: dict) -> tuple[str, ...]:
    """The names to match a task's image by, best first (:func:`pointdata.curation.matching.label_studio_names`)."""
    return label_studio_names(task)


def task_image_name(task: dict) -> str | None:
    """The original file name of a task's image (see ``task_image_names``), or None."""
    names = task_image_names(task)
    return names[0] if names else None


AREA_TYPES = ("brushlabels", "brush", "magicwand", "polygonlabels", "polygon", "ellipselabels", "ellipse")


def _labels_of(value: dict) -> tuple[str, ...]:
    """The labels a result's value carries (``brushlabels``, ``labels``, ``rectanglelabels``, ``choices``...)."""
    for k, v in value.items():
        if (k.endswith("labels") or k in ("choices", "taxonomy")) and isinstance(v, list) and v:
            return tuple(str(x) if not isinstance(x, list) else "/".join(map(str, x)) for x in v)
    return ()


def _decode_area(typ: str, r: dict, val: dict) -> np.ndarray:
    """One area result -> ``(h, w)`` bool, or 1-D ``h*w`` bool when the result gives no size (brush only)."""
    if typ.startswith("ellipse"):
        raise ShapeError("ellipse areas are not supported: draw arms with the brush or polygons")
    w = r.get("original_width")
    h = r.get("original_height")
    brush = "rle" in val or typ in ("brushlabels", "brush", "magicwand")
    if brush:
        rle = val.get("rle", r.get("rle"))
        if rle is None:
            raise RLEError("brush result has no RLE")
        flat = brush_decode(rle)
        if w is None or h is None:
            if flat.size % 4:
                raise RLEError(f"brush RLE holds {flat.size} values, not a multiple of 4 (RGBA)")
            return flat.reshape(-1, 4)[:, 3] > 0
        w, h = int(w), int(h)
        if flat.size != w * h * 4:
            raise RLEError(f"brush RLE holds {flat.size} values, not width*height*4 = {w * h * 4}")
        return flat.reshape(h, w, 4)[:, :, 3] > 0
    if w is None or h is None:
        raise ShapeError("result lacks original_width/original_height")
    w, h = int(w), int(h)
    pts = val.get("points") or []
    xy = [float(v) for p in pts for v in (p[0] * w / 100.0, p[1] * h / 100.0)]
    why = polygon_problem(xy, w, h)
    if why:
        raise why
    return rasterize_polygon(xy, w, h)


def _add_shapes(a: ImageAnnotation, ann: dict, issues: list[Issue]) -> None:
    """The results of one annotation -> shapes of ``a`` (a ``labels`` result gives its label to the
    area result of the same id)."""
    results = [r for r in ann.get("result") or [] if isinstance(r, dict) and r.get("type") != "relation"]
    groups: dict[object, list[tuple[int, dict]]] = {}
    for j, r in enumerate(results):
        groups.setdefault(r.get("id", f"#{j}"), []).append((j, r))
    for group in groups.values():
        area = [(j, r) for j, r in group if str(r.get("type", "")).lower() in AREA_TYPES]
        if not area:  # a lone Labels result that holds the area itself
            area = [(j, r) for j, r in group if str(r.get("type", "")).lower() == "labels"
                    and ("rle" in (r.get("value") or {}) or "points" in (r.get("value") or {}))]
        labs: tuple[str, ...] = ()
        for _, r in group:
            labs = labs or _labels_of(r.get("value") or {})
        if not area:
            j, r = group[0]
            a.shapes.append(Shape(labs, str(r.get("type", "?")), f"{a.item} result #{j}"))
            continue
        for j, r in area:
            typ = str(r.get("type", "")).lower()
            val = r.get("value") or {}
            ritem = f"{a.item} result #{j} ({typ})"
            a.shapes.append(Shape(labs, typ, ritem, lambda typ=typ, r=r, val=val: _decode_area(typ, r, val)))
            if r.get("original_width") is None or r.get("original_height") is None:
                continue
            try:
                size = (int(r["original_width"]), int(r["original_height"]))
            except (TypeError, ValueError):
                continue  # decoding says why
            if a.size is not None and a.size != size and not a.failed:
                issues.append(Issue("size-mismatch", a.file, ritem,
                                    f"results disagree on the image size ({a.size} vs {size}); image not imported"))
                a.failed = True
            a.size = size


def read_labelstudio(path: str | Path, *, labels: frozenset[str] | None = None) -> tuple[list[ImageAnnotation], list[Issue]]:
    """Decode a Label Studio JSON export (a list of tasks, or one task) into per-image shapes.

    Areas: ``brushlabels`` / ``polygonlabels``, and ``brush`` / ``magicwand`` / ``polygon`` whose
    label is in the sibling ``labels`` result of the same id (a ``<Labels>`` control beside a
    ``<Brush>``, ``<MagicWand>`` or ``<Polygon>`` tool). Everything else (``rectanglelabels``,
    ``keypointlabels``, ``choices``...) is a non-area shape, counted.
    """
    path = Path(path)
    f = str(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise MaskError(f"not a readable Label Studio JSON: {err}", path=path) from err
    if isinstance(doc, dict):
        doc = [doc]
    if not isinstance(doc, list):
        raise MaskError("not a Label Studio JSON export (expected a list of tasks)", path=path)
    out: list[ImageAnnotation] = []
    issues: list[Issue] = []
    for k, task in enumerate(doc):
        tid = task.get("id", k) if isinstance(task, dict) else k
        item = f"task id={tid}"
        names = task_image_names(task) if isinstance(task, dict) else ()
        if not names:
            issues.append(Issue("bad-annotation", f, item, "task has no image URL in 'data' (nor a file_upload name)"))
            continue
        name = names[0]
        item = f"{item} {name!r}"
        anns = [a for a in task.get("annotations") or [] if isinstance(a, dict) and not a.get("was_cancelled")]
        if not anns:
            issues.append(Issue("not-annotated", f, item, "task has no annotation (not imported; an empty annotation would mean no arm)"))
            continue
        if len(anns) > 1:
            ids = ", ".join(str(x.get("id")) for x in anns)
            issues.append(Issue("duplicate", f, item, f"{len(anns)} annotations for one image (ids {ids}); none imported"))
            a = ImageAnnotation(name, f, item, None, failed=True)  # kept (not imported) so its labels count
            for x in anns:
                _add_shapes(a, x, issues)
            out.append(a)
            continue
        a = ImageAnnotation(name, f, f"{item} annotation id={anns[0].get('id')}", None, alt_names=names[1:])
        _add_shapes(a, anns[0], issues)
        out.append(a)
    return out, issues
