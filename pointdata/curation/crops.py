"""Arm crops for the pointing-recognition model, as a derived view (no image copies).

PointingNet's recognition branch sees the image cropped to the bounding box of the arm mask.
:func:`build_crops` computes that box for each H sample, from the ground-truth ``mask`` column
or from a folder of predicted masks, grows it by a margin and writes
``DATASET/views/<name>.parquet``:

============  ============================================================================
column        meaning
============  ============================================================================
sample_id     the sample (join with samples.parquet for participant, tags, ...)
image         the stored image, relative to the dataset folder
x0, y0        top-left corner of the crop, stored-image pixels (inclusive), int32
x1, y1        bottom-right corner, exclusive: ``img[y0:y1, x0:x1]``
has_arm       the mask holds arm pixels (False only with ``empty="full"``)
mask          the mask the box came from (relative path, or absolute for a predicted folder)
mask_mtime_ns when that mask file was last written (staleness check)
pointing      the H label at build time (nullable bool); readers take the current one
============  ============================================================================

Convention: boxes are in the stored image's pixel grid (docs/CONVENTIONS.md: masks have the stored
image's size); the parquet file's metadata (``pointdata.view``) holds the :class:`CropConfig`.

No arm: an all-zero mask is a label ("no arm here", docs/CONVENTIONS.md), not a missing value, and has
no box. With ``empty="skip"`` (default) such samples are left out of the view and counted in the
report (``no_arm``); with ``empty="full"`` they get the whole image as the crop and
``has_arm = False``, so a classifier can also learn "no arm -> not pointing". Samples with no
mask at all (or no predicted mask file) are never in the view and are listed (``no_mask``).

Reading: :class:`CropView` (``len``, indexing, iteration; usable as a map-style torch Dataset
without importing torch) and :func:`iter_crops` yield :class:`Crop` records with the cropped
array. The H label is read from samples.parquet when the view is opened (``labels set`` after
``crops`` is seen); a view whose boxes no longer match the dataset (a sample removed, its mask
replaced or rewritten) is refused with the command that rebuilds it.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal, NamedTuple

import cv2
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ..dataset.lock import locks_dataset
from ..dataset.reader import read_samples
from ..dataset.schema import DatasetInfo
from ..errors import PointdataError
from ..query import select

VIEWS_DIR = "views"
META_KEY = b"pointdata.view"


class CropError(PointdataError):
    """A crop view cannot be built or read."""


@dataclass(frozen=True)
class CropConfig:
    """How crop boxes are made.

    ``margin``: added on each side as a fraction of the mask box's width (left/right) and height
    (top/bottom); ``square``: grow the shorter side to a square around the same centre;
    ``min_size_px``: smallest crop side; ``threshold``: a mask pixel is arm when >= threshold
    (0/255 ground truth; predicted masks may be soft 0..255); ``empty``: what to do with masks
    that hold no arm (module docstring). Boxes are clipped to the image.
    """

    margin: float = 0.15
    square: bool = False
    min_size_px: int = 8
    threshold: int = 128
    empty: Literal["skip", "full"] = "skip"

    def __post_init__(self) -> None:
        if not (0 <= self.margin <= 10):
            raise CropError(f"margin {self.margin} outside [0, 10]")
        if self.empty not in ("skip", "full"):
            raise CropError(f"empty must be 'skip' or 'full', not {self.empty!r}")
        if not (1 <= self.threshold <= 255):
            raise CropError(f"threshold {self.threshold} outside [1, 255]")


Box = tuple[int, int, int, int]


def mask_box(mask: np.ndarray, threshold: int = 128) -> Box | None:
    """Tight box ``(x0, y0, x1, y1)`` (x1, y1 exclusive) of the pixels >= threshold; None if there are none.

    ``mask``: (H, W) uint8 (a 3-channel mask uses its first channel).
    """
    if mask.ndim == 3:
        mask = mask[..., 0]
    on = mask >= threshold
    rows, cols = np.flatnonzero(on.any(axis=1)), np.flatnonzero(on.any(axis=0))
    if rows.size == 0:
        return None
    return int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1


def expand_box(box: Box, width: int, height: int, config: CropConfig = CropConfig()) -> Box:
    """Grow ``box`` by the margin (and to a square, and to the minimum size), then clip to the image."""
    x0, y0, x1, y1 = box
    w, h = x1 - x0, y1 - y0
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    w, h = w * (1 + 2 * config.margin), h * (1 + 2 * config.margin)
    if config.square:
        w = h = max(w, h)
    sw, sh = int(np.ceil(max(w, config.min_size_px) - 1e-9)), int(np.ceil(max(h, config.min_size_px) - 1e-9))
    nx0, ny0 = int(np.floor(cx - sw / 2 + 0.5)), int(np.floor(cy - sh / 2 + 0.5))
    nx0, ny0 = min(nx0, x0), min(ny0, y0)  # never cut the mask box (rounding)
    nx1, ny1 = max(nx0 + sw, x1), max(ny0 + sh, y1)
    return max(nx0, 0), max(ny0, 0), min(nx1, width), min(ny1, height)


def predicted_mask_path(folder: Path, row: pd.Series) -> Path | None:
    """The predicted mask of a sample in ``folder``, tried in this order (first that exists):

    1. the stored image's relative path with ``.png`` (``images/<session>/<frame>.png``),
    2. the same without the leading ``images/`` (``<session>/<frame>.png``),
    3. ``<sample_id with ':' replaced by '_'>.png``,
    4. ``<original file name's stem>.png`` (column ``original_name``, if present).
    """
    rel = Path(str(row["image"])).with_suffix(".png")
    cands = [folder / rel]
    if rel.parts and rel.parts[0] == "images":
        cands.append(folder / Path(*rel.parts[1:]))
    cands.append(folder / (str(row["sample_id"]).replace(":", "_") + ".png"))
    orig = row.get("original_name")
    if isinstance(orig, str) and orig:
        cands.append(folder / (Path(orig).stem + ".png"))
    return next((c for c in cands if c.is_file()), None)


@dataclass
class CropReport:
    """What :func:`build_crops` did; the lists hold sample ids (and a reason for ``bad_mask``)."""

    view: str
    selected: int = 0
    cropped: int = 0
    no_arm: list[str] = field(default_factory=list)
    no_mask: list[str] = field(default_factory=list)
    bad_mask: list[str] = field(default_factory=list)
    empty: str = "skip"
    h_only: bool = True
    mean_box_fraction: float = float("nan")  # mean crop area / image area over the samples with an arm

    def to_dict(self) -> dict:
        return asdict(self)

    def summary(self, listed: int = 5) -> str:
        kept = "kept as full-image crops" if self.empty == "full" else "left out"
        lines = [f"{self.view}: {self.cropped} crops of {self.selected} selected samples"
                 f" (mean crop {self.mean_box_fraction:.0%} of the image)" if self.cropped else
                 f"{self.view}: 0 crops of {self.selected} selected samples"
                 + (" (no H samples: set pointing labels first, `pointdata labels`, or pass --all-samples)"
                    if not self.selected and self.h_only else "")]
        for name, items, what in (("no arm (all-zero mask)", self.no_arm, kept), ("no mask", self.no_mask, "left out"),
                                  ("unreadable / wrong-size mask", self.bad_mask, "left out")):
            if items:
                more = ", ..." if len(items) > listed else ""
                lines.append(f"  {name}: {len(items)} {what} ({', '.join(items[:listed])}{more})")
        return "\n".join(lines)


def view_path(dataset: str | Path, name: str) -> Path:
    if not name or "/" in name or "\\" in name or name.startswith("."):
        raise CropError(f"bad view name {name!r}: a plain file name such as 'arm-crops'")
    return Path(dataset) / VIEWS_DIR / f"{name}.parquet"


def _read_mask(path: Path, width: int, height: int, predicted: bool) -> np.ndarray | str:
    m = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if m is None:
        return "not a readable image"
    if m.shape != (height, width):
        if not predicted:
            return f"is {m.shape[1]}x{m.shape[0]}, the image {width}x{height}"
        m = cv2.resize(m, (width, height), interpolation=cv2.INTER_NEAREST)
    return m


@locks_dataset("crops")
def build_crops(dataset: str | Path, name: str = "arm-crops", *, masks: str | Path | None = None,
                where: str | None = None, config: CropConfig = CropConfig(), h_only: bool = True,
                overwrite: bool = False) -> CropReport:
    """Write the crop view ``DATASET/views/<name>.parquet`` (module docstring) and report what was left out.

    ``masks``: a folder of predicted masks (:func:`predicted_mask_path`; resized to the stored size,
    nearest, if needed); default the ground-truth ``mask`` column. ``h_only``: only H samples.
    """
    root = Path(dataset)
    DatasetInfo.load(root)
    out = view_path(root, name)
    if out.exists() and not overwrite:
        raise CropError("view exists; give --overwrite to replace it", path=out)
    pred = Path(masks) if masks is not None else None
    if pred is not None and not pred.is_dir():
        raise CropError("predicted mask folder not found", path=pred)
    df = read_samples(root)
    if h_only:
        df = df[df["pointing"].notna()]
    df = select(df, where, require=bool(where))
    rep = CropReport(view=str(out), selected=len(df), empty=config.empty, h_only=h_only)
    rows, fractions = [], []
    for _, r in df.iterrows():
        sid, w, h = str(r["sample_id"]), int(r["width"]), int(r["height"])
        if pred is not None:
            mp = predicted_mask_path(pred, r)
            mask_ref = str(mp.resolve()) if mp is not None else None
        else:
            mp = root / r["mask"] if isinstance(r["mask"], str) and r["mask"] else None
            mask_ref = r["mask"] if mp is not None else None
        if mp is None:
            rep.no_mask.append(sid)
            continue
        if not mp.is_file():
            rep.bad_mask.append(f"{sid} (missing {mask_ref})")
            continue
        m = _read_mask(mp, w, h, predicted=pred is not None)
        if isinstance(m, str):
            rep.bad_mask.append(f"{sid} ({mask_ref} {m})")
            continue
        box = mask_box(m, config.threshold)
        if box is None:
            rep.no_arm.append(sid)
            if config.empty == "skip":
                continue
            crop, has_arm = (0, 0, w, h), False
        else:
            crop, has_arm = expand_box(box, w, h, config), True
            fractions.append((crop[2] - crop[0]) * (crop[3] - crop[1]) / (w * h))
        p = r["pointing"]
        rows.append({"sample_id": sid, "image": r["image"], "x0": crop[0], "y0": crop[1], "x1": crop[2], "y1": crop[3],
                     "has_arm": has_arm, "mask": mask_ref, "mask_mtime_ns": mp.stat().st_mtime_ns,
                     "pointing": None if pd.isna(p) else bool(p)})
    rep.cropped = len(rows)
    rep.mean_box_fraction = float(np.mean(fractions)) if fractions else float("nan")
    schema = pa.schema([("sample_id", pa.string()), ("image", pa.string()), ("x0", pa.int32()), ("y0", pa.int32()),
                        ("x1", pa.int32()), ("y1", pa.int32()), ("has_arm", pa.bool_()), ("mask", pa.string()),
                        ("mask_mtime_ns", pa.int64()), ("pointing", pa.bool_())])
    meta = {"kind": "crops", "config": asdict(config), "masks": str(pred.resolve()) if pred else "mask column",
            "where": where, "h_only": h_only}
    table = pa.Table.from_pylist(rows, schema=schema).replace_schema_metadata({META_KEY: json.dumps(meta).encode()})
    out.parent.mkdir(exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, out)
    return rep


# ---------------------------------------------------------------------------------------------- reading


class Crop(NamedTuple):
    """One cropped sample. ``image``: (h, w, 3) uint8, BGR unless read with ``rgb=True``; ``box`` in stored px.

    A NamedTuple, so torch's default collate batches it field by field (with a fixed ``size``).
    """

    sample_id: str
    image: np.ndarray
    pointing: bool | None
    box: Box
    has_arm: bool


class CropView:
    """A crop view opened for reading: ``len(view)``, ``view[i]`` -> :class:`Crop`, ``for c in view``.

    ``size``: optional (height, width) every crop is resized to (bilinear); ``rgb``: channel order.
    Images are read from the dataset on access; nothing is copied. ``rows`` is the view table
    (a DataFrame), e.g. for joining with samples.parquet to split by participant.
    """

    def __init__(self, dataset: str | Path, name: str = "arm-crops", *, size: tuple[int, int] | None = None,
                 rgb: bool = False):
        self.root = Path(dataset)
        path = view_path(self.root, name)
        if not path.is_file():
            raise CropError("no such crop view (build it with `pointdata crops`)", path=path)
        table = pq.read_table(path)
        raw = (table.schema.metadata or {}).get(META_KEY)
        self.meta = json.loads(raw) if raw else {}
        self.name = name
        self.rows = self._current(table.to_pandas(), path)
        self.size, self.rgb = size, rgb

    def _current(self, rows: pd.DataFrame, path: Path) -> pd.DataFrame:
        """The view's rows with today's H labels; refuses a view whose boxes are out of date."""
        samples = read_samples(self.root)[["sample_id", "pointing", "mask"]].set_index("sample_id")
        rebuild = f"rebuild it: pointdata crops {self.root} --name {self.name} --overwrite"
        gone = ~rows["sample_id"].isin(samples.index)
        if gone.any():
            raise CropError(f"view is out of date: {int(gone.sum())} of its samples are no longer in the dataset "
                            f"(first {rows.loc[gone, 'sample_id'].iloc[0]}); {rebuild}", path=path)
        now = samples.loc[rows["sample_id"]]
        if self.meta.get("masks", "mask column") == "mask column":
            moved = now["mask"].astype(object).where(now["mask"].notna(), None).to_numpy(object) != \
                rows["mask"].astype(object).to_numpy(object)
            if "mask_mtime_ns" in rows:
                for i in np.flatnonzero(~moved):
                    f = self.root / str(rows["mask"].iloc[i])
                    moved[i] = not f.is_file() or f.stat().st_mtime_ns != int(rows["mask_mtime_ns"].iloc[i])
            if moved.any():
                first = rows["sample_id"].iloc[int(np.flatnonzero(moved)[0])]
                raise CropError(f"view is out of date: {int(moved.sum())} masks changed since it was built "
                                f"(first {first}); {rebuild}", path=path)
        rows = rows.copy()
        rows["pointing"] = pd.Series(now["pointing"].to_numpy(object), index=rows.index, dtype=object)
        return rows

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, i: int) -> Crop:
        r = self.rows.iloc[i]
        img = cv2.imread(str(self.root / r["image"]), cv2.IMREAD_COLOR)
        if img is None:
            raise CropError("image missing or unreadable", path=self.root / r["image"], item=str(r["sample_id"]))
        box = (int(r["x0"]), int(r["y0"]), int(r["x1"]), int(r["y1"]))
        crop = img[box[1]:box[3], box[0]:box[2]]
        if self.size is not None:
            crop = cv2.resize(crop, (self.size[1], self.size[0]), interpolation=cv2.INTER_LINEAR)
        if self.rgb:
            crop = crop[..., ::-1]
        p = r["pointing"]
        return Crop(str(r["sample_id"]), np.ascontiguousarray(crop), None if pd.isna(p) else bool(p), box, bool(r["has_arm"]))

    def __iter__(self) -> Iterator[Crop]:
        for i in range(len(self)):
            yield self[i]


def iter_crops(dataset: str | Path, name: str = "arm-crops", *, size: tuple[int, int] | None = None,
               rgb: bool = False) -> Iterator[Crop]:
    """Yield every crop of a view (see :class:`CropView`)."""
    yield from CropView(dataset, name, size=size, rgb=rgb)
