"""``pointdata predict RUN_S RUN_H RUN_E INPUT --out OUT``: the full PointingNet pipeline per frame.

Per frame: S (arm mask) -> the arm crop -> recognition (p_pointing) -> if pointing, E (position and
direction) -> the floor target (``geometry.floor_target``). INPUT is a video file (anything OpenCV
reads), a folder of images, a recording session (ingested into a temporary dataset first, so it keeps
its labels) or a dataset. Frames are brought to the dataset image size (288x384 by default) as ingest
does, then each model gets its recipe's input exactly as in training (pointdata.train.data).

OUT (parquet), one row per frame, none left out::

    frame, time_s, sample_id (dataset / session input), p_pointing, pointing,
    x_m, y_m, z_m, yaw_deg, pitch_deg (camera frame O_c), target_x_m, target_y_m, target_z_m,
    arm_pixels, reason (null when E ran; else "no arm found", "not pointing", ...)

On a labelled input (a dataset or a session), :func:`score_pipeline` gives the end-to-end numbers:
recognition accuracy on frames with a pointing label (H; else every P frame counts as pointing) and the
position / angle errors on the frames truly pointing (P) that the pipeline also predicted as pointing.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import cv2
import numpy as np
import pandas as pd

from ..errors import PointdataError
from ..geometry import floor_target
from .channels import build_arrays, parse_inputs
from .metrics import errors, summarize

VIDEO_EXT = {".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg"}
IMAGE_EXT = {".jpg", ".jpeg", ".png", ".bmp"}


class PipelineError(PointdataError):
    """The pipeline cannot run on this input as asked."""


@dataclass
class Frame:
    index: int
    time_s: float | None
    bgr: np.ndarray  # at the dataset image size
    sample_id: str | None = None
    depth_u16: np.ndarray | None = None  # stored depth (dataset input)


@dataclass
class PipelineResult:
    out: Path
    frames: int
    seconds: float
    table: pd.DataFrame
    score: dict[str, Any] | None = None
    reasons: dict[str, int] = field(default_factory=dict)

    @property
    def fps(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else float("nan")

    def summary(self) -> str:
        lines = [f"{self.frames} frames in {self.seconds:.1f} s ({self.fps:.1f} frames/s) -> {self.out}",
                 "  rows without an estimate: " + (", ".join(f"{k}: {v}" for k, v in self.reasons.items()) or "none")]
        if self.score:
            s = self.score
            lines.append(f"  end to end on the labels: recognition accuracy {_pct(s['recognition_accuracy'])} over "
                         f"{s['recognition_n']} frames; on {s['estimated_n']} truly pointing frames estimated: position "
                         f"RMSE {_f(s.get('position_rmse_mm'))} mm, yaw MAE {_f(s.get('yaw_mae_deg'))} deg, pitch MAE "
                         f"{_f(s.get('pitch_mae_deg'))} deg; truly pointing frames missed: {s['missed_n']}")
        return "\n".join(lines)


def _pct(x):
    return "-" if x is None else f"{100 * x:.1f}%"


def _f(x):
    return "-" if x is None else f"{x:.2f}"


# ------------------------------------------------------------------------------------------ inputs

def _to_size(bgr: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    h, w = hw
    if bgr.shape[:2] == (h, w):
        return bgr
    return cv2.resize(bgr, (w, h), interpolation=cv2.INTER_AREA)


def iter_video(path: Path, hw: tuple[int, int]) -> Iterator[Frame]:
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise PipelineError("OpenCV cannot read this video (unknown container or codec)", path=path)
    i = 0
    try:
        while True:
            ok, img = cap.read()
            if not ok:
                break
            yield Frame(i, float(cap.get(cv2.CAP_PROP_POS_MSEC)) / 1000.0, _to_size(img, hw))
            i += 1
    finally:
        cap.release()
    if i == 0:
        raise PipelineError("OpenCV opened the video but decoded no frame", path=path)


def iter_images(folder: Path, hw: tuple[int, int]) -> Iterator[Frame]:
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_EXT)
    if not files:
        raise PipelineError("folder holds no images (.jpg, .png, .bmp)", path=folder)
    for i, p in enumerate(files):
        img = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if img is None:
            raise PipelineError("image unreadable", path=p)
        yield Frame(i, None, _to_size(img, hw), sample_id=p.name)


def iter_dataset(root: Path, frame: pd.DataFrame, want_depth: bool) -> Iterator[Frame]:
    for k, (_, r) in enumerate(frame.iterrows()):
        img = cv2.imread(str(root / r["image"]), cv2.IMREAD_COLOR)
        if img is None:
            raise PipelineError("image missing or unreadable", path=root / r["image"], item=str(r["sample_id"]))
        d = None
        if want_depth and isinstance(r.get("depth"), str):
            d = cv2.imread(str(root / r["depth"]), cv2.IMREAD_UNCHANGED)
        t = r.get("t_ns")
        yield Frame(int(r["frame_index"]), None if pd.isna(t) else float(t) / 1e9, img, str(r["sample_id"]), d)


# ------------------------------------------------------------------------------------------ models

def _net_input(arrays: dict[str, np.ndarray], recipe) -> dict[str, np.ndarray]:
    """One item as pointdata.train.data.TaskDataset builds it (resized uint8 BGR (H, W, 3), planes as stored)."""
    from ..train.data import net_item

    return net_item(arrays, recipe)


def _run(loaded, items: list[dict[str, np.ndarray]]):
    """The model's output for items, through the engine's own model_input (normalisation on the device)."""
    import torch

    from ..train.data import collate, model_input

    if not items:
        return None
    batch = collate(items)
    with torch.no_grad():
        return loaded.model(model_input(batch, loaded.recipe, loaded.device)).float().cpu()


def predict_pipeline(run_s: str | Path, run_h: str | Path, run_e: str | Path, source: str | Path, *, out: str | Path,
                     camera_height_m: float | None = None, where: str | None = None, depth_provider: str | None = None,
                     depth_options: dict[str, Any] | None = None, device: str | None = None, batch: int = 8,
                     overwrite: bool = False, rrd: str | Path | None = None, progress: bool = False) -> PipelineResult:
    """Run S -> crop -> recognition -> E on every frame of ``source`` and write the table to ``out``."""
    from ..curation.crops import CropConfig
    from .runs import load_run

    out = Path(out)
    if out.exists() and not overwrite:
        raise PipelineError("exists; give another path or --overwrite", path=out)
    s = load_run(run_s, task="segmentation", device=device)
    h = load_run(run_h, task="recognition", device=device)
    e = load_run(run_e, task="estimation", device=device)
    s_opts, h_opts, e_opts = (r.task.parse_options(r.recipe.task) for r in (s, h, e))
    use_d, _ = parse_inputs(e_opts.inputs)
    src = Path(source)
    tmp = None
    try:
        if (src / "session.toml").is_file():  # a recording session: ingest it (labels and all) into a temporary dataset
            tmp = Path(tempfile.mkdtemp(prefix=".pointdata-predict-"))
            src = _ingest_session(src, tmp)
        samples, frames, hw, n_total, stored, encoding = _open_frames(src, where, use_d, depth_provider)
        provider, encoding = _depth_provider(src, source, samples, stored, encoding, use_d, e_opts.inputs,
                                             depth_provider, depth_options)
        crop_cfg = CropConfig(margin=h_opts.margin, square=h_opts.square)
        t0 = time.perf_counter()
        bar = _progress_bar(n_total) if progress else None
        rows = _predict_frames(frames, batch, bar, lambda buf: _predict_batch(
            buf, (s, h, e), (s_opts, h_opts, e_opts), hw, crop_cfg, use_d, provider, encoding, camera_height_m))
        seconds = time.perf_counter() - t0
        if bar is not None:
            bar.close()
        table = _result_table(rows)
        score = score_pipeline(table, samples) if samples is not None else None
        meta = {"run_s": str(Path(run_s).resolve()), "run_h": str(Path(run_h).resolve()), "run_e": str(Path(run_e).resolve()),
                "input": str(Path(source).resolve()), "frames": len(table), "seconds": seconds,
                "fps": len(table) / seconds if seconds else None, "camera_height_m": camera_height_m,
                "depth": provider.name if provider else ("stored" if use_d else None), "score": score}
        _write_result(table, meta, out)
        if rrd is not None:
            log_rerun(table, samples, src if samples is not None else None, rrd)
        reasons = table["reason"].dropna().value_counts().to_dict()
        return PipelineResult(out, len(table), seconds, table, score, {str(k): int(v) for k, v in reasons.items()})
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


def _ingest_session(src: Path, tmp: Path) -> Path:
    """Ingest the recording session ``src`` (labels and all) into a dataset under ``tmp``; its root."""
    from ..ingest import ingest

    ingest([src], tmp / "ds", progress=False)
    return tmp / "ds"


def _open_frames(src: Path, where: str | None, use_d: bool, depth_provider: str | None):
    """The input's frames: (samples or None, frame iterator, image size, frame count or None, depth stored?, encoding)."""
    from ..dataset.schema import DEFAULT_SIZE_HW, DatasetInfo

    samples = None
    stored = False
    encoding = "relative_inverse"
    if (src / "pointdata.json").is_file():
        from ..dataset.reader import read_samples
        from ..query import select

        info = DatasetInfo.load(src)
        samples = read_samples(src)
        frame = select(samples, where) if where else samples
        hw = (int(info.image_height), int(info.image_width))
        stored = bool(use_d and info.depth and frame["depth"].notna().all()) if "depth" in frame else False
        if stored and depth_provider is None:
            encoding = info.depth.get("encoding", encoding)
        frames = iter_dataset(src, frame, want_depth=stored and depth_provider is None)
        n_total = len(frame)
    elif src.is_dir():
        hw, n_total = DEFAULT_SIZE_HW, None
        frames = iter_images(src, hw)
    elif src.is_file() and src.suffix.lower() in VIDEO_EXT | {""} or src.is_file():
        hw, n_total = DEFAULT_SIZE_HW, None
        frames = iter_video(src, hw)
    else:
        raise PipelineError("no such input (a video, an image folder, a session or a dataset)", path=src)
    return samples, frames, hw, n_total, stored, encoding


def _depth_provider(src: Path, source: str | Path, samples: pd.DataFrame | None, stored: bool, encoding: str,
                    use_d: bool, inputs: str, depth_provider: str | None, depth_options: dict[str, Any] | None):
    """The depth provider E needs when the input has no depth stored (else None), and the depth encoding."""
    from ..dataset.schema import DatasetInfo
    from ..depth import make_provider

    provider = None
    if use_d and (depth_provider is not None or samples is None or not stored):
        if depth_provider is None:
            raise PipelineError(f"the E run reads depth (inputs = {inputs!r}) and this input has none stored; "
                                "give --depth-provider (midas / depth-anything with their files)", path=source)
        provider = make_provider(depth_provider, sessions=(DatasetInfo.load(src).sessions if samples is not None
                                                            else {}), **(depth_options or {}))
        encoding = {"metric": "metric_mm", "relative": "relative_inverse"}[provider.kind]
    return provider, encoding


def _progress_bar(n_total: int | None):
    """A tqdm bar over the frames (shown only on a terminal)."""
    import sys

    from tqdm import tqdm

    return tqdm(total=n_total, desc="predict", unit="frame", disable=not sys.stderr.isatty())


def _predict_frames(frames: Iterator[Frame], batch: int, bar, predict_batch) -> list[dict[str, Any]]:
    """Run ``predict_batch`` on ``frames`` in batches of ``batch``, ticking ``bar``; the rows in frame order."""
    rows: list[dict[str, Any]] = []
    buf: list[Frame] = []

    def flush():
        if not buf:
            return
        rows.extend(predict_batch(buf))
        if bar is not None:
            bar.update(len(buf))
        buf.clear()

    for f in frames:
        buf.append(f)
        if len(buf) >= batch:
            flush()
    flush()
    return rows


def _predict_batch(buf: list[Frame], runs, opts, hw: tuple[int, int], crop_cfg, use_d: bool, provider, encoding: str,
                   camera_height_m: float | None) -> list[dict[str, Any]]:
    """One batch through S -> crop -> recognition -> E: one row per frame."""
    s, h, e = runs
    s_opts, h_opts, e_opts = opts
    bgrs = [f.bgr for f in buf]  # BGR: the engine's model_input makes it RGB
    masks = _segment(s, s_opts, bgrs, hw)
    recs, e_idx = _recognise(h, h_opts, buf, bgrs, masks, hw, crop_cfg)
    depth = _batch_depth(buf, e_idx, use_d, provider)
    _estimate(e, e_opts, bgrs, masks, depth, e_idx, recs, encoding, camera_height_m)
    return recs


def _segment(s, s_opts, bgrs: list[np.ndarray], hw: tuple[int, int]) -> list[np.ndarray]:
    """S on the batch: the arm masks (0/255) at the image size."""
    import torch

    so = _run(s, [_net_input({"image": r}, s.recipe) for r in bgrs])
    masks = []
    for k in range(len(bgrs)):
        p = torch.sigmoid(so[k, 0]).numpy()
        m = (p >= s_opts.threshold).astype(np.uint8) * 255
        masks.append(cv2.resize(m, (hw[1], hw[0]), interpolation=cv2.INTER_NEAREST))
    return masks


def _recognise(h, h_opts, buf: list[Frame], bgrs: list[np.ndarray], masks: list[np.ndarray], hw: tuple[int, int],
               crop_cfg) -> tuple[list[dict[str, Any]], list[int]]:
    """Recognition on the frames with an arm (cropped as H was trained): the rows so far, and the pointing ones."""
    import torch

    from ..curation.crops import expand_box, mask_box

    h_in, h_idx, recs = [], [], []
    for k, f in enumerate(buf):
        rec = {"frame": f.index, "time_s": f.time_s, "sample_id": f.sample_id, "p_pointing": None,
               "pointing": None, "arm_pixels": int((masks[k] > 127).sum()), "reason": None}
        box = mask_box(masks[k])
        if box is None:
            rec["reason"] = "no arm found"
        else:
            img = bgrs[k]
            if h_opts.crop == "arm":
                x0, y0, x1, y1 = expand_box(box, hw[1], hw[0], crop_cfg)
                img = img[y0:y1, x0:x1]
            h_in.append(_net_input({"image": img}, h.recipe))
            h_idx.append(k)
        recs.append(rec)
    ho = _run(h, h_in)
    e_idx = []
    for j, k in enumerate(h_idx):
        p = float(torch.sigmoid(ho[j, 0]))
        recs[k]["p_pointing"], recs[k]["pointing"] = p, bool(p >= h_opts.threshold)
        if not recs[k]["pointing"]:
            recs[k]["reason"] = "not pointing"
            continue
        e_idx.append(k)
    return recs, e_idx


def _batch_depth(buf: list[Frame], e_idx: list[int], use_d: bool, provider) -> dict[int, np.ndarray]:
    """The depth (encoded uint16) of the frames E runs on: from the provider, else as stored; {} without depth."""
    from ..depth import encode_depth

    depth = {}
    if use_d and e_idx:
        if provider is not None:
            ds_ = provider.predict([buf[k].bgr for k in e_idx], [_row(buf[k]) for k in e_idx])
            depth = {k: encode_depth(d, provider.kind) for k, d in zip(e_idx, ds_)}
        else:
            depth = {k: buf[k].depth_u16 for k in e_idx}
    return depth


def _estimate(e, e_opts, bgrs: list[np.ndarray], masks: list[np.ndarray], depth: dict[int, np.ndarray],
              e_idx: list[int], recs: list[dict[str, Any]], encoding: str, camera_height_m: float | None) -> None:
    """E on the pointing frames: position and direction (and the floor target) into their rows."""
    e_in = []
    for k in e_idx:
        arrays = build_arrays(bgrs[k], depth.get(k), masks[k], e_opts.inputs, encoding)
        e_in.append(_net_input(arrays, e.recipe))
    eo = _run(e, e_in)
    for j, k in enumerate(e_idx):
        v = eo[j].numpy().astype(float)
        recs[k].update(x_m=v[0], y_m=v[1], z_m=v[2], yaw_deg=v[3], pitch_deg=v[4])
        if camera_height_m is not None:
            g = floor_target(v[None, :3], np.array([v[3]]), np.array([v[4]]), camera_height_m)[0]
            recs[k].update(target_x_m=g[0], target_y_m=g[1], target_z_m=g[2])


def _result_table(rows: list[dict[str, Any]]) -> pd.DataFrame:
    """The rows as the OUT table: its columns in order, numbers numeric, ``pointing`` a nullable bool."""
    cols = ["frame", "time_s", "sample_id", "p_pointing", "pointing", "x_m", "y_m", "z_m", "yaw_deg", "pitch_deg",
            "target_x_m", "target_y_m", "target_z_m", "arm_pixels", "reason"]
    table = pd.DataFrame([{c: r.get(c) for c in cols} for r in rows], columns=cols)
    for c in cols:
        if c not in ("sample_id", "reason", "pointing"):
            table[c] = pd.to_numeric(table[c], errors="coerce")
    table["pointing"] = table["pointing"].astype("boolean")
    return table


def _write_result(table: pd.DataFrame, meta: dict[str, Any], out: Path) -> None:
    """Write ``out`` (parquet, ``meta`` in its schema metadata; atomically) and its ``.json`` sidecar."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp_out = out.with_name(out.name + ".tmp")
    t = pa.Table.from_pandas(table, preserve_index=False)
    t = t.replace_schema_metadata({**(t.schema.metadata or {}), b"pointdata.predict": json.dumps(meta).encode()})
    pq.write_table(t, tmp_out)
    tmp_out.replace(out)
    out.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n")


def _row(f: Frame) -> dict[str, Any]:
    return {"sample_id": f.sample_id or str(f.index), "session": "", "frame_index": f.index}


def score_pipeline(table: pd.DataFrame, samples: pd.DataFrame) -> dict[str, Any]:
    """End-to-end numbers of a pipeline table against the dataset's labels (module docstring)."""
    s = samples.set_index("sample_id").loc[table["sample_id"]]
    truth_ok = s["label_ok"].astype(bool).to_numpy()
    has_h = s["pointing"].notna().to_numpy()
    truth_pointing = np.where(has_h, s["pointing"].fillna(False).astype(bool).to_numpy(), truth_ok)
    pred_pointing = table["pointing"].fillna(False).astype(bool).to_numpy()
    rec = {"recognition_n": int(len(table)), "recognition_accuracy": float((truth_pointing == pred_pointing).mean())
           if len(table) else None, "truth_from": "pointing labels (H)" if has_h.all() else
           ("H where known, else label_ok" if has_h.any() else "label_ok (P): every labelled frame counts as pointing")}
    est = truth_ok & truth_pointing & table["x_m"].notna().to_numpy()
    truth = s.loc[est, ["x_m", "y_m", "z_m", "yaw_deg", "pitch_deg"]].to_numpy(float)
    pred = table.loc[est, ["x_m", "y_m", "z_m", "yaw_deg", "pitch_deg"]].to_numpy(float)
    summ = summarize(errors(truth, pred)) if est.any() else {"n": 0}
    rec.update(estimated_n=int(est.sum()), missed_n=int((truth_ok & truth_pointing & ~est).sum()),
               **{k: summ.get(k) for k in ("position_rmse_mm", "yaw_mae_deg", "pitch_mae_deg", "direction_mae_deg")})
    return rec


def log_rerun(table: pd.DataFrame, samples: pd.DataFrame | None, root: Path | None, rrd: str | Path) -> None:
    """The predictions (and, with labels, the truth) over time in a Rerun recording: scalars per frame."""
    import rerun as rr

    rec = rr.RecordingStream("pointdata-predict")
    truth = samples.set_index("sample_id") if samples is not None else None
    for _, r in table.iterrows():
        rec.set_time("frame", sequence=int(r["frame"]))
        if pd.notna(r["p_pointing"]):
            rec.log("pred/p_pointing", rr.Scalars(float(r["p_pointing"])))
        for c in ("x_m", "y_m", "z_m", "yaw_deg", "pitch_deg"):
            if pd.notna(r[c]):
                rec.log(f"pred/{c}", rr.Scalars(float(r[c])))
            if truth is not None and isinstance(r["sample_id"], str) and bool(truth.at[r["sample_id"], "label_ok"]):
                rec.log(f"truth/{c}", rr.Scalars(float(truth.at[r["sample_id"], c])))
    rec.save(str(rrd))
