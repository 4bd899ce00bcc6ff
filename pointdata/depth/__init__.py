"""``pointdata depth``: a depth map per sample, computed once and stored in the dataset.

Storage (the dataset contract, docs/depth.md)::

    DATASET/depth/<session>/<frame_index:06d>.png   uint16, the stored image's size, 0 = no depth
    samples.parquet  column ``depth``: that path (relative), null until computed
    pointdata.json   ``depth``: {"provider", "kind", "encoding", "settings", "computed_at", "samples"}

Encodings: ``metric_mm`` (providers of kind "metric", e.g. ``truth``): millimetres, 1..65535;
``relative_inverse`` (MiDaS, Depth Anything): the model's relative inverse depth (larger = nearer)
min-max scaled per image onto 1..65535. Either way 0 means "no depth at this pixel".

The paper's D channel is an RGB rendering of the depth: :func:`render_depth_rgb` (inverse depth
min-max normalised per image, through the inferno colour map, as MiDaS's run.py writes its PNGs).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import cv2
import numpy as np
import pandas as pd

from ..dataset.lock import locks_dataset
from ..dataset.reader import read_samples
from ..dataset.schema import DatasetInfo
from ..dataset.writer import StagedWrite, now_iso
from ..query import select
from .providers import DepthError, DepthProvider, make_provider, provider_names, register_provider

__all__ = ["DepthError", "DepthProvider", "DepthReport", "compute_depth", "depth_path", "encode_depth", "read_depth",
           "render_depth_rgb", "depth_to_u8", "INFERNO_RGB", "provider_names", "register_provider", "DEPTH_DIR"]

DEPTH_DIR = "depth"
ENCODINGS = {"metric": "metric_mm", "relative": "relative_inverse"}
LISTED = 5


def depth_path(session: str, frame_index: int) -> str:
    """Relative path of a stored depth map: ``depth/<session>/<frame_index:06d>.png``."""
    return f"{DEPTH_DIR}/{session}/{int(frame_index):06d}.png"


def encode_depth(depth: np.ndarray, kind: str) -> np.ndarray:
    """float depth -> the stored uint16 (module docstring). Non-finite or <= 0 (metric) pixels -> 0."""
    d = np.asarray(depth, dtype=np.float64)
    out = np.zeros(d.shape, np.uint16)
    if kind == "metric":
        ok = np.isfinite(d) & (d > 0)
        out[ok] = np.clip(np.round(d[ok]), 1, 65535).astype(np.uint16)
        return out
    ok = np.isfinite(d)
    if not ok.any():
        return out
    lo, hi = float(d[ok].min()), float(d[ok].max())
    scale = 65534.0 / (hi - lo) if hi > lo else 0.0
    out[ok] = (1 + np.round((d[ok] - lo) * scale)).astype(np.uint16)
    return out


def read_depth(root: str | Path, rel: str, *, shape: tuple[int, int] | None = None, item: str | None = None) -> np.ndarray:
    """The stored uint16 depth map ``rel``; ``shape`` (h, w) checked when given."""
    path = Path(root) / rel
    d = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if d is None:
        raise DepthError("depth map missing or unreadable", path=path, item=item)
    if d.dtype != np.uint16 or d.ndim != 2:
        raise DepthError(f"depth map must be single-channel uint16, got {d.dtype} {d.shape}", path=path, item=item)
    if shape is not None and d.shape != tuple(shape):
        raise DepthError(f"depth map is {d.shape[1]}x{d.shape[0]}, its image is {shape[1]}x{shape[0]} (width x height)",
                         path=path, item=item)
    return d


def depth_to_u8(depth_u16: np.ndarray, encoding: str) -> np.ndarray:
    """Stored depth -> (H, W) uint8 inverse depth, min-max per image over valid pixels onto 1..255 (near =
    255), 0 where there is no depth. ``encoding``: pointdata.json ``depth.encoding``."""
    valid = depth_u16 > 0
    if not valid.any():
        return np.zeros(depth_u16.shape, np.uint8)
    lo, hi = cv2.minMaxLoc(depth_u16, mask=valid.view(np.uint8))[:2]
    lo, hi = int(lo), int(hi)
    vals = np.arange(lo, hi + 1, dtype=np.float64)
    inv = 1.0 / vals if encoding == "metric_mm" else vals  # relative encodings are inverse depth already
    span = inv.max() - inv.min()
    lut = np.zeros(65536, np.uint8)  # one lookup per pixel: cheaper than arithmetic on the image
    lut[lo:hi + 1] = np.clip(np.round(1 + 254 * (inv - inv.min()) / span), 1, 255) if span > 0 else 255
    return np.take(lut, depth_u16)


# RGB rows of the colour map (index 0 = no depth = black)
INFERNO_RGB = cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None], cv2.COLORMAP_INFERNO)[:, 0, ::-1].copy()
INFERNO_RGB[0] = 0


def render_depth_rgb(depth_u16: np.ndarray, encoding: str) -> np.ndarray:
    """The paper's D: (H, W) stored depth -> (H, W, 3) RGB uint8. Near = bright (inverse depth), per-image
    min-max over valid pixels, inferno colour map; pixels without depth are black."""
    return INFERNO_RGB[depth_to_u8(depth_u16, encoding)]


@dataclass
class DepthReport:
    dataset: Path
    provider: str
    computed: int = 0
    skipped: int = 0
    selected: int = 0
    settings: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> str:
        return (f"{self.dataset}: depth from {self.provider!r}: {self.computed} computed, {self.skipped} already done "
                f"(of {self.selected} selected) -> {DEPTH_DIR}/<session>/<frame>.png")


def _list(ids, n=LISTED) -> str:
    ids = list(ids)
    return ", ".join(map(str, ids[:n])) + (", ..." if len(ids) > n else "")


def _check_same_provider(prev: dict, prov: DepthProvider, settings: dict, force: bool, root: Path) -> None:
    """Refuse (without ``force``) to mix depth of another provider or other settings into the dataset."""
    if prev and not force and (prev.get("provider") != prov.name or prev.get("settings") != settings):
        raise DepthError(f"the dataset holds depth from {prev.get('provider')!r} with other settings "
                         f"({prev.get('settings')}); give --force to replace it with {prov.name!r}", path=root / "pointdata.json",
                         item="depth")


def _plan_todo(root: Path, samples: pd.DataFrame, col: pd.Series, where: str | None, force: bool):
    """Select the samples, and return (depth column, selected mask, already-done mask, samples to compute)."""
    chosen = select(samples, where) if where else samples
    sel = samples.index.isin(chosen.index)
    if force:
        col = pd.Series([None] * len(samples), index=samples.index, dtype=object)
    done = sel & col.notna().to_numpy() & np.array([isinstance(p, str) and (root / p).is_file() for p in col])
    todo = samples[sel & ~done]
    return col, sel, done, todo


def _check_provider_inputs(prov: DepthProvider, todo: pd.DataFrame) -> None:
    """Fail early when a file-reading provider lacks depth files for some of the samples to compute."""
    if hasattr(prov, "missing") and len(todo):
        missing = prov.missing(todo)
        if missing:
            raise DepthError(f"{len(missing)} depth file(s) of the {prov.name!r} provider are missing: "
                             f"{_list(missing, 3)}", path=missing[0])


def _read_chunk(root: Path, chunk: list) -> tuple[list, list]:
    """Read the colour images of one batch of sample rows; return (images, rows)."""
    imgs, recs = [], []
    for _, r in chunk:
        ip = root / str(r["image"])
        img = cv2.imread(str(ip), cv2.IMREAD_COLOR)
        if img is None:
            raise DepthError("image missing or unreadable", path=ip, item=str(r["sample_id"]))
        imgs.append(img)
        recs.append(r)
    return imgs, recs


def _predict_chunk(prov: DepthProvider, chunk: list, imgs: list, recs: list, stage: Path, new_paths: dict) -> None:
    """Predict the depth of one batch, write the maps under ``stage`` and record their paths in ``new_paths``."""
    # images of one batch must share a size for batched models
    sizes = {im.shape[:2] for im in imgs}
    groups = [list(range(len(imgs)))] if len(sizes) == 1 else [[k] for k in range(len(imgs))]
    for g in groups:
        out = prov.predict([imgs[k] for k in g], [recs[k] for k in g])
        for k, d in zip(g, out):
            r, img = recs[k], imgs[k]
            if d.shape != img.shape[:2]:
                raise DepthError(f"provider {prov.name!r} returned a {d.shape[1]}x{d.shape[0]} depth map for a "
                                 f"{img.shape[1]}x{img.shape[0]} image", item=str(r["sample_id"]))
            rel = depth_path(r["session"], r["frame_index"])
            dst = stage / rel
            dst.parent.mkdir(parents=True, exist_ok=True)
            if not cv2.imwrite(str(dst), encode_depth(d, prov.kind), [cv2.IMWRITE_PNG_COMPRESSION, 1]):
                raise DepthError("cannot write depth map", path=dst)
            new_paths[chunk[k][0]] = rel


def _compute_maps(root: Path, prov: DepthProvider, todo: pd.DataFrame, stage: Path,
                  progress: bool | Callable[[int], None]) -> dict[Any, str]:
    """Compute and stage the depth maps of ``todo`` batch by batch, reporting progress; return {index: path}."""
    bar = None
    if progress is True:
        from tqdm import tqdm
        import sys

        bar = tqdm(total=len(todo), desc=f"depth ({prov.name})", unit="img", disable=not sys.stderr.isatty())
    rows = list(todo.iterrows())
    bs = max(1, int(getattr(prov, "batch_size", 8)))
    new_paths: dict[Any, str] = {}
    for i in range(0, len(rows), bs):
        chunk = rows[i:i + bs]
        imgs, recs = _read_chunk(root, chunk)
        _predict_chunk(prov, chunk, imgs, recs, stage, new_paths)
        if bar is not None:
            bar.update(len(chunk))
        elif callable(progress):
            progress(len(chunk))
    if bar is not None:
        bar.close()
    return new_paths


def _publish_depth(staged: StagedWrite, samples: pd.DataFrame, info: DatasetInfo, col: pd.Series,
                   new_paths: dict[Any, str], prov: DepthProvider, settings: dict, force: bool) -> None:
    """Record the new paths and the provider in the table and pointdata.json, and publish the staged write."""
    col = col.copy()
    for idx, rel in new_paths.items():
        col.loc[idx] = rel
    samples = samples.assign(depth=col.astype(object))
    info.depth = {"provider": prov.name, "kind": prov.kind, "encoding": ENCODINGS[prov.kind], "settings": settings,
                  "computed_at": now_iso(), "samples": int(samples["depth"].notna().sum())}
    # publish (journalled, see dataset/writer.py): the new maps, then the table, then pointdata.json;
    # --force swaps the whole folder, so no old and new maps mix
    if force:
        (staged.stage / DEPTH_DIR).mkdir(exist_ok=True)
    staged.commit(samples, info, replace=[DEPTH_DIR] if force else list(new_paths.values()))


@locks_dataset("depth")
def compute_depth(dataset: str | Path, provider: str | DepthProvider, *, force: bool = False, where: str | None = None,
                  progress: bool | Callable[[int], None] = False, **options: Any) -> DepthReport:
    """Compute and store the depth of every selected sample (all by default) that has none yet.

    A dataset holds depth from one provider: asking another one, or other settings, without
    ``force`` is an error (``force`` recomputes everything selected and drops depth of the rest).
    New files are written to a staging folder and moved into place; samples.parquet and
    pointdata.json are replaced last, so an interruption leaves the dataset as it was.
    """
    root = Path(dataset)
    info = DatasetInfo.load(root)
    samples = read_samples(root)
    prov = provider if isinstance(provider, DepthProvider) else make_provider(provider, sessions=info.sessions, **options)
    settings = prov.settings()
    prev = dict(info.depth) if info.depth else {}
    col = samples["depth"] if "depth" in samples else pd.Series([None] * len(samples), index=samples.index, dtype=object)
    _check_same_provider(prev, prov, settings, force, root)
    col, sel, done, todo = _plan_todo(root, samples, col, where, force)
    _check_provider_inputs(prov, todo)
    report = DepthReport(root, prov.name, computed=len(todo), skipped=int(done.sum()), selected=int(sel.sum()),
                         settings=settings)
    if len(todo) == 0 and not force:
        return report
    with StagedWrite(root, command="depth") as staged:
        new_paths = _compute_maps(root, prov, todo, staged.stage, progress)
        _publish_depth(staged, samples, info, col, new_paths, prov, settings, force)
    return report
