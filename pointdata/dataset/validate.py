"""``pointdata validate``: check a dataset folder against the contract and list every problem."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from ..errors import DatasetError
from ..imageinfo import image_size
from .schema import COLUMNS, INFO_FILE, LABEL_COLUMNS, SAMPLES_FILE, DatasetInfo

MAX_LISTED = 5  # sample ids listed per problem


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a dataset. ``items``: a few offending sample ids or files."""

    check: str
    message: str
    count: int = 1
    items: tuple[str, ...] = ()

    def __str__(self) -> str:
        more = f" (e.g. {', '.join(self.items)}{', ...' if self.count > len(self.items) else ''})" if self.items else ""
        n = f"{self.count} × " if self.count > 1 else ""
        return f"[{self.check}] {n}{self.message}{more}"


def _rows(df: pd.DataFrame, mask: np.ndarray, check: str, message: str) -> list[Problem]:
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        return []
    ids = tuple(df.loc[mask, "sample_id"].astype(str).head(MAX_LISTED)) if "sample_id" in df else ()
    return [Problem(check, message, int(mask.sum()), ids)]


def validate(dataset: str | Path, *, check_images: bool = True, check_masks: bool = True) -> list[Problem]:
    """Every problem found in ``dataset`` (empty list: valid). Raises only if it is not a dataset at all."""
    root = Path(dataset)
    if not root.is_dir():
        raise DatasetError("no such dataset folder", path=root)
    problems: list[Problem] = []
    try:
        info = DatasetInfo.load(root)
    except DatasetError as err:
        if not (root / INFO_FILE).is_file():
            raise
        return [Problem("info", str(err))]

    path = root / SAMPLES_FILE
    if not path.is_file():
        return [Problem("samples", f"{SAMPLES_FILE} is missing")]
    try:
        schema = pq.read_schema(path)
        df = pd.read_parquet(path)
    except Exception as err:
        return [Problem("samples", f"{SAMPLES_FILE} cannot be read: {err}")]

    for col, (typ, nullable, _) in COLUMNS.items():
        if col not in schema.names:
            problems.append(Problem("schema", f"column {col!r} is missing"))
            continue
        got = schema.field(col).type
        if got != typ:
            problems.append(Problem("schema", f"column {col!r} has type {got}, expected {typ}"))
        elif not nullable and df[col].isna().any():
            problems += _rows(df, df[col].isna().to_numpy(), "schema", f"column {col!r} has nulls")
    if problems:
        return problems

    problems += _rows(df, df["sample_id"].duplicated(keep=False).to_numpy(), "ids", "duplicate sample_id")
    problems += _rows(df, df.duplicated(["session", "frame_index"], keep=False).to_numpy(), "ids",
                      "duplicate (session, frame_index)")
    unknown = sorted(set(df["session"]) - set(info.sessions))
    if unknown:
        problems.append(Problem("sessions", f"sessions not recorded in {INFO_FILE}", len(unknown), tuple(unknown[:MAX_LISTED])))
    empty = sorted(s for s, meta in info.sessions.items() if s not in set(df["session"]) and (1 if meta.frames is None else meta.frames))
    if empty:
        problems.append(Problem("sessions", f"sessions in {INFO_FILE} with no samples", len(empty), tuple(empty[:MAX_LISTED])))

    ok = df["label_ok"].to_numpy(bool)
    lab = df[list(LABEL_COLUMNS)].to_numpy(float)
    problems += _rows(df, ok & ~np.isfinite(lab).all(axis=1), "labels", "label_ok but label values missing")
    problems += _rows(df, ~ok & df["label_issue"].isna().to_numpy(), "labels", "label_ok false without a label_issue")
    problems += _rows(df, ok & df["label_issue"].notna().to_numpy(), "labels", "label_ok true with a label_issue")
    with np.errstate(invalid="ignore"):
        yaw, pitch = df["yaw_deg"].to_numpy(float), df["pitch_deg"].to_numpy(float)
        problems += _rows(df, ok & ~((yaw > -180) & (yaw <= 180)), "range", "yaw_deg outside (-180, 180]")
        problems += _rows(df, ok & ~((pitch >= -90) & (pitch <= 90)), "range", "pitch_deg outside [-90, 90]")
        dist = np.linalg.norm(lab[:, :3], axis=1)
        problems += _rows(df, ok & ~np.isclose(dist, lab[:, 5], atol=1e-6), "range", "distance_m is not |(x, y, z)|")
        problems += _rows(df, ok & (lab[:, 5] <= 0), "range", "distance_m <= 0")
    intr = df[["fx", "fy"]].to_numpy(float)
    known = np.isfinite(intr).all(axis=1)  # null for still images without intrinsics (add-images)
    problems += _rows(df, known & ~(intr > 0).all(axis=1), "range", "fx/fy not positive")
    problems += _rows(df, ok & ~(known & df["t_ns"].notna().to_numpy()), "labels", "label_ok without intrinsics or t_ns")
    problems += _rows(df, ~((df["width"] > 0) & (df["height"] > 0)).to_numpy(), "range", "non-positive image size")
    size_off = (df["width"] != info.image_width) | (df["height"] != info.image_height)
    problems += _rows(df, size_off.to_numpy(), "images",
                      f"width/height differ from the dataset's {info.image_width}x{info.image_height}")
    if check_images:
        problems += _check_files(root, df, "image", "images", gray=False, check_values=False)
    if check_masks and df["mask"].notna().any():
        problems += _check_files(root, df[df["mask"].notna()], "mask", "masks", gray=True, check_values=True)
        problems += _check_instances(root, df[df["mask"].notna()])
    return problems


def _check_instances(root: Path, df: pd.DataFrame) -> list[Problem]:
    """The per-instance files beside masks (``masks/<session>/<frame>.instances.npz``, written by
    ``masks import`` for two or more instances): readable, ``(N, height, width)``, ``N`` equal to
    ``mask_instances``, and merging (logical or) to the mask PNG."""
    from ..curation.masks.common import MaskError, instances_path, read_instances

    unreadable, wrong_shape, wrong_count, differs = [], [], [], []
    counts = df["mask_instances"] if "mask_instances" in df else pd.Series(pd.NA, index=df.index)
    for sid, rel, w, h, n in zip(df["sample_id"], df["mask"], df["width"], df["height"], counts):
        if not (root / instances_path(str(rel))).is_file():
            continue
        try:
            inst = read_instances(root, str(rel))
        except MaskError:
            unreadable.append(sid)
            continue
        if inst.shape[1:] != (h, w):
            wrong_shape.append(f"{sid} is {inst.shape[2]}x{inst.shape[1]}")
            continue
        if pd.isna(n) or int(n) != inst.shape[0]:
            wrong_count.append(f"{sid} has {inst.shape[0]}, mask_instances {'null' if pd.isna(n) else int(n)}")
        m = cv2.imread(str(root / rel), cv2.IMREAD_GRAYSCALE)
        if m is not None and m.shape == (h, w) and not np.array_equal(inst.any(axis=0), m > 0):
            differs.append(sid)
    out = []
    for items, msg in (
        (unreadable, "instance file (.instances.npz) is not a readable (N, height, width) array"),
        (wrong_shape, "instance file size differs from width/height"),
        (wrong_count, "instance file's instance count differs from mask_instances"),
        (differs, "instance file does not merge to the mask (mask edited after import? export then uses the "
                  "mask as one instance)"),
    ):
        if items:
            out.append(Problem("masks", msg, len(items), tuple(items[:MAX_LISTED])))
    return out


def _check_files(root: Path, df: pd.DataFrame, col: str, check: str, *, gray: bool, check_values: bool) -> list[Problem]:
    missing, unreadable, wrong_size, bad_values = [], [], [], []
    for sid, rel, w, h in zip(df["sample_id"], df[col], df["width"], df["height"]):
        p = root / rel
        if not p.is_file():
            missing.append(sid)
            continue
        size = image_size(p)
        if size is None:
            unreadable.append(sid)
        elif size != (w, h):
            wrong_size.append(f"{sid} is {size[0]}x{size[1]}")
        elif check_values:
            m = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
            if m is None:
                unreadable.append(sid)
            elif m.ndim != 2 or not np.isin(np.unique(m), (0, 255)).all():
                bad_values.append(sid)
    out = []
    for items, msg in (
        (missing, f"{col} file missing"),
        (unreadable, f"{col} file is not a readable JPEG/PNG"),
        (wrong_size, f"{col} size differs from width/height"),
        (bad_values, f"{col} is not single-channel 0/255"),
    ):
        if items:
            out.append(Problem(check, msg, len(items), tuple(items[:MAX_LISTED])))
    return out


def problems_json(problems: list[Problem]) -> str:
    return json.dumps([p.__dict__ for p in problems], indent=2, default=list)
