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

from .common import ImageAnnotation, Issue, MaskError, is_arm, polygon_problem, rasterize_polygon


def cvat_rle_decode(counts: list[int], width: int, height: int) -> np.ndarray:
    """CVAT box RLE (row-major, background first) -> ``(height, width)`` bool. ValueError if bad."""
    c = np.asarray(counts, dtype=np.int64)
    if (c < 0).any():
        raise ValueError("RLE counts must be non-negative")
    total = int(c.sum())
    if total != width * height:
        raise ValueError(f"RLE counts sum to {total}, not width*height = {width}*{height} = {width * height}")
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


def read_cvat_xml(path: str | Path, *, labels: frozenset[str] | None = None) -> tuple[list[ImageAnnotation], list[Issue]]:
    """Decode ``annotations.xml`` (CVAT for images 1.1): polygons and masks of arm labels per image."""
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
    for k, im in enumerate(root.iter("image")):
        try:
            name, w, h = im.attrib["name"], int(im.attrib["width"]), int(im.attrib["height"])
        except (KeyError, ValueError):
            issues.append(Issue("bad-annotation", f, f"image #{k}", "<image> needs name, width, height"))
            continue
        a = ImageAnnotation(name, f, f"image id={im.attrib.get('id', k)} {name!r}", (w, h))
        out.append(a)
        for j, el in enumerate(im):
            if el.tag not in ("polygon", "mask", "box", "polyline", "points", "ellipse", "cuboid", "skeleton", "tag"):
                continue
            if not is_arm(el.attrib.get("label"), labels):
                a.ignored += 1
                continue
            item = f"{a.item} <{el.tag}> #{j}"
            try:
                if el.tag == "polygon":
                    xy = _points(el.attrib["points"])
                    why = polygon_problem(xy, w, h)
                    if why:
                        issues.append(Issue("outside-image" if "outside" in why else "bad-annotation", f, item, f"{why}; image not imported"))
                        a.failed = True
                        continue
                    a.instances.append(rasterize_polygon(xy, w, h))
                elif el.tag == "mask":
                    left, top = int(el.attrib["left"]), int(el.attrib["top"])
                    bw, bh = int(el.attrib["width"]), int(el.attrib["height"])
                    counts = [int(v) for v in el.attrib["rle"].replace(" ", "").split(",") if v]
                    if left < 0 or top < 0 or left + bw > w or top + bh > h or bw <= 0 or bh <= 0:
                        issues.append(Issue("outside-image", f, item, f"mask box {bw}x{bh} at ({left}, {top}) is outside the {w}x{h} image; image not imported"))
                        a.failed = True
                        continue
                    box = cvat_rle_decode(counts, bw, bh)
                    m = np.zeros((h, w), bool)
                    m[top:top + bh, left:left + bw] = box
                    a.instances.append(m)
                elif el.tag == "tag":
                    a.ignored += 1
                else:
                    issues.append(Issue("bad-annotation", f, item, f"<{el.tag}> is not an area shape: draw arms as polygons or masks; image not imported"))
                    a.failed = True
            except (KeyError, ValueError) as err:
                kind = "bad-rle" if "RLE" in str(err) else "bad-annotation"
                issues.append(Issue(kind, f, item, f"{err}; image not imported"))
                a.failed = True
    return out, issues


def write_cvat_xml(path: str | Path, items: list[tuple[str, np.ndarray]], *, label: str = "arm") -> None:
    """Write CVAT for images 1.1 XML: per image one ``<mask>`` (tight box) when it has arm pixels."""
    lines = ['<?xml version="1.0" encoding="utf-8"?>', "<annotations>", "  <version>1.1</version>",
             "  <meta><task><labels><label><name>" + label + "</name><type>mask</type></label></labels></task></meta>"]
    for i, (name, m) in enumerate(items):
        h, w = m.shape
        lines.append(f"  <image id={quoteattr(str(i))} name={quoteattr(name)} width=\"{w}\" height=\"{h}\">")
        if m.any():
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
        m = np.isin(code, [(r << 16) | (g << 8) | b for r, g, b in arm.values()])
        if m.any():
            a.instances.append(m)
    return out, issues
