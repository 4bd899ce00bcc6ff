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
from urllib.parse import unquote, urlparse

import numpy as np

from .common import ImageAnnotation, Issue, MaskError, is_arm, polygon_problem, rasterize_polygon

_UPLOAD_PREFIX = re.compile(r"^[0-9a-f]{8}-")


def brush_decode(rle: list[int] | bytes) -> np.ndarray:
    """rle-pack bytes -> 1-D uint8 values (label-studio-converter ``decode_rle``). ValueError if damaged."""
    data = bytes(bytearray(int(v) for v in rle)) if not isinstance(rle, bytes) else rle
    bits = np.unpackbits(np.frombuffer(data, np.uint8))
    s = (bits + 48).tobytes().decode("ascii")
    pos = 0

    def read(n: int) -> int:
        nonlocal pos
        if pos + n > len(s):
            raise ValueError("brush RLE bitstream ends early")
        v = int(s[pos:pos + n], 2)
        pos += n
        return v

    num = read(32)
    word = read(5) + 1
    sizes = [read(4) + 1 for _ in range(4)]
    if word > 8:
        raise ValueError(f"brush RLE word size {word} bits; Label Studio writes 8")
    out = np.zeros(num, np.uint8)
    i = 0
    while i < num:
        flag = read(1)
        j = i + 1 + read(sizes[read(2)])
        if j > num:
            raise ValueError(f"brush RLE run ends at value {j}, past the {num} values declared")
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


def task_image_name(task: dict) -> str | None:
    """The original file name of a task's image: URL basename, Label Studio's upload prefix removed."""
    data = task.get("data") or {}
    url = next((v for k, v in data.items() if k in ("image", "img", "url") and isinstance(v, str)), None)
    if url is None:
        url = next((v for v in data.values() if isinstance(v, str)), None)
    if url is None:
        return None
    parsed = urlparse(url)
    path = unquote(parsed.path or url)
    if parsed.query and "d=" in parsed.query:  # local-files/?d=folder/img.jpg
        path = unquote(parsed.query.split("d=", 1)[1])
    name = PurePosixPath(path).name
    if "/data/upload/" in path and _UPLOAD_PREFIX.match(name):
        name = name[9:]
    return name


def read_labelstudio(path: str | Path, *, labels: frozenset[str] | None = None) -> tuple[list[ImageAnnotation], list[Issue]]:
    """Decode a Label Studio JSON export (list of tasks)."""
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
        name = task_image_name(task) if isinstance(task, dict) else None
        if name is None:
            issues.append(Issue("bad-annotation", f, item, "task has no image URL in 'data'"))
            continue
        item = f"{item} {name!r}"
        anns = [a for a in task.get("annotations") or [] if isinstance(a, dict) and not a.get("was_cancelled")]
        if not anns:
            issues.append(Issue("not-annotated", f, item, "task has no annotation (not imported; an empty annotation would mean no arm)"))
            continue
        if len(anns) > 1:
            ids = ", ".join(str(a.get("id")) for a in anns)
            issues.append(Issue("duplicate", f, item, f"{len(anns)} annotations for one image (ids {ids}); none imported"))
            continue
        ann = anns[0]
        a = ImageAnnotation(name, f, f"{item} annotation id={ann.get('id')}", None)
        out.append(a)
        for j, r in enumerate(ann.get("result") or []):
            typ = str(r.get("type", "")).lower()
            if typ not in ("brushlabels", "polygonlabels"):
                continue
            val = r.get("value") or {}
            if not is_arm((val.get(typ) or [None])[0], labels):
                a.ignored += 1
                continue
            ritem = f"{a.item} result #{j} ({typ})"
            try:
                w, h = int(r["original_width"]), int(r["original_height"])
            except (KeyError, TypeError, ValueError):
                issues.append(Issue("bad-annotation", f, ritem, "result lacks original_width/original_height; image not imported"))
                a.failed = True
                continue
            if a.size is not None and a.size != (w, h):
                issues.append(Issue("size-mismatch", f, ritem, f"results disagree on the image size ({a.size} vs {(w, h)}); image not imported"))
                a.failed = True
                continue
            a.size = (w, h)
            try:
                if typ == "brushlabels":
                    rle = val.get("rle", r.get("rle"))
                    if rle is None:
                        raise ValueError("brush result has no RLE")
                    flat = brush_decode(rle)
                    if flat.size != w * h * 4:
                        raise ValueError(f"brush RLE holds {flat.size} values, not width*height*4 = {w * h * 4}")
                    a.instances.append(flat.reshape(h, w, 4)[:, :, 3] > 0)
                else:
                    pts = val.get("points") or []
                    xy = [float(v) for p in pts for v in (p[0] * w / 100.0, p[1] * h / 100.0)]
                    why = polygon_problem(xy, w, h)
                    if why:
                        raise ValueError(why)
                    a.instances.append(rasterize_polygon(xy, w, h))
            except (ValueError, TypeError, IndexError) as err:
                kind = "outside-image" if "outside" in str(err) else "bad-rle" if "RLE" in str(err) else "bad-annotation"
                issues.append(Issue(kind, f, ritem, f"{err}; image not imported"))
                a.failed = True
    return out, issues
