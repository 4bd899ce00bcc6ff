"""CVAT exports: "CVAT for images 1.1" XML and "Segmentation mask 1.1" PNG folders.

CVAT for images 1.1 (docs.cvat.ai "CVAT for images"; cvat ``dataset_manager/formats/cvat.py``)::

    <annotations><version>1.1</version>
      <image id="0" name="img_001.jpg" width="1920" height="1080">
        <polygon label="arm" occluded="0" points="x1,y1;x2,y2;..." z_order="0"/>
        <mask label="arm" rle="4, 2, 3, ..." left="10" top="20" width="30" height="40"/>
      </image>
    </annotations>

``<mask>``: ``rle`` is run lengths over the ``width x height`` box at (``left``, ``top``), **row-major**,
starting with a background run (possibly 0); CVAT writes them ``", "``-separated
(``formats/transformations.py`` ``MaskConverter``). An ``<image>`` with no arm shape is a label: no arm.

Segmentation mask 1.1 (the Pascal VOC layout CVAT exports): ``labelmap.txt`` lines
``name:r,g,b:parts:actions`` and ``SegmentationClass/<image stem>.png`` colour masks (RGB), one colour
per label; ``ImageSets/Segmentation/default.txt`` lists the image stems.
"""

from __future__ import annotations

from pathlib import Path
from xml.etree import ElementTree as ET
from xml.sax.saxutils import quoteattr

import cv2
import numpy as np

from .common import (ImageAnnotation, Issue, MaskError, OutsideImageError, RLEError, Shape, ShapeError,
                     polygon_problem, rasterize_polygon)


def cvat_rle_decode(counts: list[int], width: int, height: int) -> np.ndarray:
    """CVAT box RLE (row-major, background first) -> ``(height, width)`` bool. ValueError if bad."""
    c = np.asarray(counts, dtype=np.int64)
    if (c < 0).any():
        raise RLEError("RLE counts must be non-negative")
    total = int(c.sum())
    if total != width * height:
        raise RLEError(f"RLE counts sum to {total}, not width*height = {width}*{height} = {width * height}")
    vals = (np.arange(len(c)) % 2).astype(bool)
    return np.repeat(vals, c).reshape(height, width)


def cvat_rle_encode(box: np.ndarray) -> list[int]:
    """``(height, width)`` bool box -> CVAT RLE (row-major, background run first)."""
    flat = np.asarray(box, bool).ravel()
    change = np.flatnonzero(flat[1:] != flat[:-1]) + 1
    counts = np.diff(np.concatenate([[0], change, [flat.size]])).tolist()
    if flat.size and flat[0]:
        counts.insert(0, 0)
    return [int(v) for v in counts]


def _points(text: str) -> list[float]:
    out: list[float] = []
    for pair in text.strip().split(";"):
        x, y = pair.split(",")
        out += [float(x), float(y)]
    return out


AREA_TAGS = ("polygon", "mask", "ellipse")
OTHER_TAGS = ("box", "polyline", "points", "cuboid", "skeleton", "tag")


def _polygon(xy: list[float], w: int, h: int) -> np.ndarray:
    why = polygon_problem(xy, w, h)
    if why:
        raise why
    return rasterize_polygon(xy, w, h)


def _mask(attrib: dict, w: int, h: int) -> np.ndarray:
    left, top = int(attrib["left"]), int(attrib["top"])
    bw, bh = int(attrib["width"]), int(attrib["height"])
    counts = [int(v) for v in attrib["rle"].replace(" ", "").split(",") if v]
    if left < 0 or top < 0 or left + bw > w or top + bh > h or bw <= 0 or bh <= 0:
        raise OutsideImageError(f"mask box {bw}x{bh} at ({left}, {top}) is outside the {w}x{h} image")
    m = np.zeros((h, w), bool)
    m[top:top + bh, left:left + bw] = cvat_rle_decode(counts, bw, bh)
    return m


def _unsupported(tag: str) -> np.ndarray:
    raise ShapeError(f"<{tag}> areas are not supported: convert them to polygons or masks in CVAT")


def read_cvat_xml(path: str | Path, *, labels: frozenset[str] | None = None) -> tuple[list[ImageAnnotation], list[Issue]]:
    """Decode ``annotations.xml`` (CVAT for images 1.1) into per-image shapes.

    Areas: ``<polygon>``, ``<mask>`` (``<ellipse>`` is an area too, refused when it is an arm).
    ``<box>``, ``<polyline>``, ``<points>``, ``<cuboid>``, ``<skeleton>``, ``<tag>`` are not areas.
    A *project* export names the image's subset (``<image subset="Train">``, images under
    ``images/<Subset>/``, one file name once per subset): the name matched is ``<Subset>/<name>``
    (or ``images/<Subset>/<name>``, then the file name alone as usual); when the file name is listed
    in several subsets, the sample must lie under a folder or session named as the subset.
    """
    path = Path(path)
    f = str(path)
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as err:
        raise MaskError(f"not a readable CVAT XML: {err}", path=path) from err
    if root.tag != "annotations":
        raise MaskError(f"not a CVAT for images XML (root <{root.tag}>)", path=path)
    if root.find("track") is not None:
        raise MaskError("CVAT for video XML (<track>) is not supported: export as 'CVAT for images 1.1'", path=path)
    out: list[ImageAnnotation] = []
    issues: list[Issue] = []
    subsets_of: dict[str, set[str]] = {}  # file name -> the subsets that list it
    for im in root.iter("image"):
        if im.attrib.get("subset"):
            subsets_of.setdefault(im.attrib.get("name", ""), set()).add(im.attrib["subset"])
    for k, im in enumerate(root.iter("image")):
        try:
            name, w, h = im.attrib["name"], int(im.attrib["width"]), int(im.attrib["height"])
        except (KeyError, ValueError):
            issues.append(Issue("bad-annotation", f, f"image #{k}", "<image> needs name, width, height"))
            continue
        subset = im.attrib.get("subset") or None
        shown = f"{subset}/{name}" if subset else name
        # the subset must be found in the sample's path only when the file name is in several subsets
        a = ImageAnnotation(shown, f, f"image id={im.attrib.get('id', k)} {shown!r}", (w, h),
                            subset=subset if len(subsets_of.get(name, ())) > 1 else None,
                            alt_names=(f"images/{subset}/{name}",) if subset else ())
        out.append(a)
        for j, el in enumerate(im):
            if el.tag not in AREA_TAGS + OTHER_TAGS:
                continue
            labs = (el.attrib["label"],) if el.attrib.get("label") is not None else ()
            item = f"{a.item} <{el.tag}> #{j}"
            if el.tag == "polygon":
                try:
                    xy = _points(el.attrib["points"])
                except (KeyError, ValueError):
                    xy = []  # decoded (and refused) below, with the reason
                a.shapes.append(Shape(labs, el.tag, item, lambda xy=xy, w=w, h=h: _polygon(xy, w, h)))
            elif el.tag == "mask":
                a.shapes.append(Shape(labs, el.tag, item, lambda at=dict(el.attrib), w=w, h=h: _mask(at, w, h)))
            elif el.tag == "ellipse":
                a.shapes.append(Shape(labs, el.tag, item, lambda: _unsupported("ellipse")))
            else:
                a.shapes.append(Shape(labs, el.tag, item))
    return out, issues


def write_cvat_xml(path: str | Path, items: list[tuple[str, np.ndarray | list[np.ndarray]]], *, label: str = "arm") -> None:
    """Write CVAT for images 1.1 XML: per image one ``<mask>`` (tight box) per instance with arm pixels."""
    from .coco import instance_list

    lines = ['<?xml version="1.0" encoding="utf-8"?>', "<annotations>", "  <version>1.1</version>",
             "  <meta><task><labels><label><name>" + label + "</name><type>mask</type></label></labels></task></meta>"]
    for i, (name, inst) in enumerate(items):
        inst = instance_list(inst)
        h, w = inst[0].shape
        lines.append(f"  <image id={quoteattr(str(i))} name={quoteattr(name)} width=\"{w}\" height=\"{h}\">")
        for m in inst:
            if not m.any():
                continue
            ys, xs = np.nonzero(m)
            top, left, bottom, right = int(ys.min()), int(xs.min()), int(ys.max()), int(xs.max())
            rle = ", ".join(str(v) for v in cvat_rle_encode(m[top:bottom + 1, left:right + 1]))
            lines.append(f"    <mask label={quoteattr(label)} source=\"manual\" occluded=\"0\" rle=\"{rle}\" left=\"{left}\" "
                         f"top=\"{top}\" width=\"{right - left + 1}\" height=\"{bottom - top + 1}\" z_order=\"0\"></mask>")
        lines.append("  </image>")
    lines.append("</annotations>")
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


def read_labelmap(path: Path) -> dict[str, tuple[int, int, int]]:
    """``labelmap.txt`` -> {label: (r, g, b)}."""
    out: dict[str, tuple[int, int, int]] = {}
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split(":")
        try:
            r, g, b = (int(v) for v in parts[1].split(","))
        except (IndexError, ValueError) as err:
            raise MaskError("labelmap line is not name:r,g,b:parts:actions", path=path, item=f"line {n}") from err
        out[parts[0]] = (r, g, b)
    return out


def read_cvat_png(folder: str | Path, *, labels: frozenset[str] | None = None) -> tuple[list[ImageAnnotation], list[Issue]]:
    """Decode a Segmentation mask 1.1 export folder: pixels of arm-label colours are arm.

    Arm labels: ``labels``, or every label but ``background``. A pixel whose colour is not in
    labelmap.txt makes the image fail (it is not a CVAT class mask, or was resized with smoothing).
    The instance count is unknown in this format (class masks merge instances): 1 when the image
    has arm pixels, 0 when not.
    """
    folder = Path(folder)
    lm_path = folder / "labelmap.txt"
    seg = folder / "SegmentationClass"
    if not lm_path.is_file() or not seg.is_dir():
        raise MaskError("not a CVAT Segmentation mask export (needs labelmap.txt and SegmentationClass/)", path=folder)
    lm = read_labelmap(lm_path)
    arm = {n: c for n, c in lm.items() if (n in labels if labels is not None else n != "background")}
    if not arm:
        raise MaskError(f"no arm label in labelmap.txt (labels: {', '.join(lm)})", path=lm_path)
    known = np.array(sorted(set(lm.values())), dtype=np.int64)
    out: list[ImageAnnotation] = []
    issues: list[Issue] = []
    for p in sorted(seg.rglob("*.png")):
        rel = p.relative_to(seg).as_posix()
        f = str(p)
        bgr = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if bgr is None:
            issues.append(Issue("unreadable", f, rel, "not a readable PNG"))
            continue
        rgb = bgr[:, :, ::-1].astype(np.int64)
        code = (rgb[:, :, 0] << 16) | (rgb[:, :, 1] << 8) | rgb[:, :, 2]
        kcode = (known[:, 0] << 16) | (known[:, 1] << 8) | known[:, 2]
        stray = ~np.isin(code, kcode)
        h, w = code.shape
        a = ImageAnnotation(rel[:-4], f, rel, (w, h))  # matched by stem: name without .png
        out.append(a)
        if stray.any():
            c = rgb[stray][0]
            issues.append(Issue("bad-values", f, rel, f"{int(stray.sum())} pixels have colours not in labelmap.txt "
                                                       f"(e.g. {tuple(int(v) for v in c)}); image not imported"))
            a.failed = True
            continue
        a.class_mask = True
        for lab, (r, g, b) in arm.items():
            m = code == ((r << 16) | (g << 8) | b)
            if m.any():
                a.shapes.append(Shape((lab,), "class-mask", f"{rel} label {lab!r}", lambda m=m: m))
    return out, issues
