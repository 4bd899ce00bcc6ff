"""The skeleton baseline of the paper's Table 5: pointing directions from MediaPipe landmarks.

MediaPipe 0.10.21 lives in its own environment (``./run.sh baselines`` -> ``.venv-baselines/``):
:func:`run_mediapipe` runs ``mediapipe_landmarks.py`` with that interpreter and reads its landmarks
back; everything else (which arm, the camera frame, yaw / pitch, predictions.parquet) happens here.

Two methods, one predictions.parquet each (the estimation schema that ``pointdata evaluate
--predictions`` scores: ``sample_id, x_m_pred, y_m_pred, z_m_pred, yaw_deg_pred, pitch_deg_pred,
reason``):

- ``mediapipe-forearm``: elbow -> wrist of the pose model's world landmarks (33-point BlazePose);
- ``mediapipe-index-finger``: index MCP (5) -> index tip (8) of the hand model's world landmarks.

Axes. MediaPipe's world landmarks are metres in a frame with the orientation of the image: x to
the right, y down, z away from the camera (its normalised landmarks' z, "smaller is closer", has the
same sign); the origin is the hips' centre (pose) or the hand's centre (hand), not the camera. That
is the orientation of the optical frame of docs/CONVENTIONS.md, so a landmark difference is an
optical-frame direction as seen along the line of sight to the person. The model sees a crop of the
person, so "z away" is along the ray through the crop, not the optical axis: the direction is turned
by the rotation that takes the optical axis onto the ray through the key point's pixel (the wrist for
the forearm, the index MCP for the finger), using the sample's intrinsics fx, fy, cx, cy (skipped
when a sample has none). Then camera = (z, -x, -y) of optical, yaw = atan2(d_y, d_x), pitch =
asin(-d_z), as for every label.

Depth. The third coordinate is MediaPipe's own monocular estimate (the landmark models regress a
relative depth per joint); there is no depth sensor and no metric distance to the camera. So the
baseline gives a direction only: positions are NaN (the paper's Table 5 has "-" there too).

Which arm: the pose side whose elbow and wrist are both visible (visibility >= 0.5) and whose wrist
is highest above its shoulder (the lifted arm); the hand nearest that wrist in the image, or the
most confident hand when no pose is found. Frames with no prediction keep a row with a reason.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from ..errors import PointdataError
from ..geometry import to_camera, yaw_pitch_from_direction

SCRIPT = Path(__file__).with_name("mediapipe_landmarks.py")
REPO_ROOT = Path(__file__).resolve().parents[2]
ENV_VAR = "POINTDATA_BASELINES_PYTHON"
SETUP_HINT = "run ./run.sh baselines (it creates .venv-baselines/ with MediaPipe 0.10.21)"
PRED_COLUMNS = ("sample_id", "x_m_pred", "y_m_pred", "z_m_pred", "yaw_deg_pred", "pitch_deg_pred", "reason")
METHODS = ("mediapipe-forearm", "mediapipe-index-finger")
VISIBILITY_MIN = 0.5
POSE = {"left": {"shoulder": 11, "elbow": 13, "wrist": 15}, "right": {"shoulder": 12, "elbow": 14, "wrist": 16}}
HAND_WRIST, INDEX_MCP, INDEX_TIP = 0, 5, 8


class BaselineError(PointdataError):
    """A baseline cannot run: its environment is absent, or the model process failed."""


def baselines_python() -> Path:
    """The interpreter of the baselines environment (``$POINTDATA_BASELINES_PYTHON`` or .venv-baselines/)."""
    env = os.environ.get(ENV_VAR)
    py = Path(env) if env else REPO_ROOT / ".venv-baselines" / "bin" / "python"
    if not py.is_file():
        raise BaselineError(f"MediaPipe's environment is not set up: {SETUP_HINT}", path=py)
    return py


def run_mediapipe(images: list[tuple[str, str | Path]], *, python: Path | None = None,
                  progress: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Landmarks of ``images`` ((id, path) pairs) from MediaPipe, run in the baselines environment."""
    py = python or baselines_python()
    with tempfile.TemporaryDirectory(prefix="pointdata-mediapipe-") as tmp:
        req, out = Path(tmp) / "request.json", Path(tmp) / "landmarks.json"
        req.write_text(json.dumps({"images": [{"id": i, "path": str(p)} for i, p in images],
                                   "progress": progress is not None}), encoding="utf-8")
        # -E -s: none of this environment's PYTHONPATH / user site may reach MediaPipe's interpreter
        proc = subprocess.Popen([str(py), "-E", "-s", str(SCRIPT), str(req), str(out)], stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True, env={**os.environ, "GLOG_minloglevel": "2"})
        tail: list[str] = []
        done = 0
        assert proc.stderr is not None
        for line in proc.stderr:
            if line.startswith("progress "):
                n = int(line.split()[1])
                if progress:
                    progress(n - done)
                done = n
            elif line.strip():
                tail = (tail + [line.strip()])[-5:]
        rc = proc.wait()
        if rc != 0 or not out.is_file():
            last = tail[-1] if tail else f"exit status {rc}"
            raise BaselineError(f"MediaPipe failed ({last}); if its environment is broken, {SETUP_HINT}", path=py)
        return json.loads(out.read_text(encoding="utf-8"))


# --------------------------------------------------------------------------- landmarks -> directions


def ray_rotation(u: float, v: float, fx: float, fy: float, cx: float, cy: float) -> Rotation:
    """The rotation taking the optical axis (0, 0, 1) onto the ray through pixel (u, v)."""
    r = np.array([(u - cx) / fx, (v - cy) / fy, 1.0])
    r /= np.linalg.norm(r)
    axis = np.cross([0.0, 0.0, 1.0], r)
    s = np.linalg.norm(axis)
    if s < 1e-12:
        return Rotation.identity()
    return Rotation.from_rotvec(axis / s * np.arctan2(s, r[2]))


@dataclass(frozen=True)
class Intrinsics:
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def known(self) -> bool:
        return all(np.isfinite([self.fx, self.fy, self.cx, self.cy])) and self.fx > 0 and self.fy > 0


def camera_direction(d_local: np.ndarray, pixel: tuple[float, float], k: Intrinsics | None) -> tuple[float, float]:
    """(yaw_deg, pitch_deg) in the camera frame of a landmark difference in MediaPipe's axes."""
    d = np.asarray(d_local, dtype=float)
    if k is not None and k.known:
        d = ray_rotation(pixel[0], pixel[1], k.fx, k.fy, k.cx, k.cy).apply(d)
    yaw, pitch = yaw_pitch_from_direction(to_camera(d))
    return float(yaw), float(pitch)


@dataclass
class Choice:
    """One method's result for one image: a direction, or the reason there is none."""

    yaw_deg: float = float("nan")
    pitch_deg: float = float("nan")
    reason: str | None = None
    detail: dict[str, Any] = field(default_factory=dict)


def pick_arm(pose: dict | None) -> tuple[str | None, str | None]:
    """(side, reason): the lifted, visible arm of a pose result."""
    if pose is None:
        return None, "no person found (pose)"
    if not pose.get("world"):
        return None, "pose has no world landmarks"
    lm, world = np.asarray(pose["landmarks"]), np.asarray(pose["world"])
    best, best_lift = None, -np.inf
    for side, j in POSE.items():
        if min(lm[j["elbow"], 3], lm[j["wrist"], 3]) < VISIBILITY_MIN:
            continue
        lift = world[j["shoulder"], 1] - world[j["wrist"], 1]  # y is down: a raised wrist has the smaller y
        if lift > best_lift:
            best, best_lift = side, lift
    if best is None:
        return None, f"no forearm visible (elbow and wrist visibility < {VISIBILITY_MIN})"
    return best, None


def forearm(result: dict, k: Intrinsics | None) -> Choice:
    side, why = pick_arm(result.get("pose"))
    if side is None:
        return Choice(reason=why)
    j = POSE[side]
    world = np.asarray(result["pose"]["world"])
    lm = np.asarray(result["pose"]["landmarks"])
    px = (lm[j["wrist"], 0] * result["width"], lm[j["wrist"], 1] * result["height"])
    yaw, pitch = camera_direction(world[j["wrist"]] - world[j["elbow"]], px, k)
    return Choice(yaw, pitch, None, {"side": side, "wrist_px": [float(px[0]), float(px[1])]})


def index_finger(result: dict, k: Intrinsics | None) -> Choice:
    hands = [h for h in result.get("hands", []) if h.get("world")]
    if not hands:
        return Choice(reason="no hand found")
    w, h = result["width"], result["height"]
    side, _ = pick_arm(result.get("pose"))
    if side is not None:
        lm = np.asarray(result["pose"]["landmarks"])
        wrist = np.array([lm[POSE[side]["wrist"], 0] * w, lm[POSE[side]["wrist"], 1] * h])
        hand = min(hands, key=lambda hd: float(np.hypot(hd["landmarks"][HAND_WRIST][0] * w - wrist[0],
                                                         hd["landmarks"][HAND_WRIST][1] * h - wrist[1])))
    else:
        hand = max(hands, key=lambda hd: hd.get("score") or 0.0)
    world = np.asarray(hand["world"])
    mcp = hand["landmarks"][INDEX_MCP]
    px = (mcp[0] * w, mcp[1] * h)
    yaw, pitch = camera_direction(world[INDEX_TIP] - world[INDEX_MCP], px, k)
    return Choice(yaw, pitch, None, {"hand": hand.get("label"), "mcp_px": [float(px[0]), float(px[1])]})


METHOD_FNS: dict[str, Callable[[dict, Intrinsics | None], Choice]] = {
    "mediapipe-forearm": forearm, "mediapipe-index-finger": index_finger}


def predictions_table(landmarks: dict[str, Any], intrinsics: dict[str, Intrinsics | None],
                      method: str) -> pd.DataFrame:
    """One method's predictions.parquet rows, one per image (no prediction: NaN and a reason)."""
    fn = METHOD_FNS[method]
    rows = []
    for r in landmarks["results"]:
        c = Choice(reason=f"image not read: {r['error']}") if r.get("error") else fn(r, intrinsics.get(r["id"]))
        rows.append({"sample_id": r["id"], "x_m_pred": np.nan, "y_m_pred": np.nan, "z_m_pred": np.nan,
                     "yaw_deg_pred": c.yaw_deg, "pitch_deg_pred": c.pitch_deg, "reason": c.reason})
    df = pd.DataFrame(rows, columns=list(PRED_COLUMNS))
    df["reason"] = df["reason"].astype("string")
    return df.astype({c: "float64" for c in PRED_COLUMNS[1:6]})


# --------------------------------------------------------------------------- the command


LABELS = {"mediapipe-forearm": "MediaPipe (forearm)", "mediapipe-index-finger": "MediaPipe (index finger)"}


def _evaluator():
    """``pointdata.evaluate.evaluate_predictions`` where this install has it, else None."""
    try:
        from ..evaluate import evaluate_predictions
    except ImportError:
        return None
    return evaluate_predictions


@dataclass
class SkeletonReport:
    out: Path
    samples: int
    predicted: dict[str, int]
    reasons: dict[str, dict[str, int]]
    mediapipe: str
    predictions: dict[str, Path]
    evaluations: dict[str, Any] = field(default_factory=dict)  # method -> EvalResult, when evaluate ran

    def text(self) -> str:
        lines = [f"MediaPipe {self.mediapipe} on {self.samples} samples"]
        for m in METHODS:
            why = ", ".join(f"{k}: {v}" for k, v in self.reasons[m].items()) or "none"
            lines.append(f"  {m}: {self.predicted[m]} predicted, {self.samples - self.predicted[m]} without "
                         f"a prediction ({why}) -> {self.predictions[m]}")
            if m in self.evaluations:
                lines.append(f"    {self.evaluations[m].summary()}")
        return "\n".join(lines)


def skeleton_baseline(dataset: str | Path, split: str, out: str | Path, *, side: str = "test",
                      python: Path | None = None, progress: Callable[[int], None] | None = None,
                      command: str | None = None, evaluate: bool = True) -> SkeletonReport:
    """Run MediaPipe on the P samples of one side of a split.

    Writes OUT/predictions/<method>.parquet, OUT/landmarks.json and OUT/baseline.json (the methods,
    counts and reasons); then, with ``evaluate`` and where this install has ``pointdata evaluate``,
    scores each file into the evaluation folder OUT/<method>/ (replaced if there), ready for
    ``pointdata report``.
    """
    from ..splits.store import load_split

    py = python or baselines_python()  # before any work: a missing environment is the first error
    if side not in ("train", "val", "test"):
        raise BaselineError(f"--side must be train, val or test, not {side!r}")
    frames = getattr(load_split(dataset, split, set="P"), side)
    if frames.empty:
        raise BaselineError(f"split {split!r} has no P samples on its {side} side", path=dataset)
    root = Path(dataset)
    images = [(str(r.sample_id), root / str(r.image)) for r in frames.itertuples()]
    intr = {str(r.sample_id): Intrinsics(*(float(getattr(r, c)) if pd.notna(getattr(r, c)) else np.nan
                                           for c in ("fx", "fy", "cx", "cy"))) for r in frames.itertuples()}
    landmarks = run_mediapipe(images, python=py, progress=progress)
    tables = {m: predictions_table(landmarks, intr, m) for m in METHODS}
    o = Path(out)
    (o / "predictions").mkdir(parents=True, exist_ok=True)
    paths = {m: o / "predictions" / f"{m}.parquet" for m in METHODS}
    for m, t in tables.items():
        t.to_parquet(paths[m], index=False)
    (o / "landmarks.json").write_text(json.dumps(landmarks), encoding="utf-8")
    reasons = {m: {str(k): int(v) for k, v in t["reason"].value_counts().items()} for m, t in tables.items()}
    predicted = {m: int(t["reason"].isna().sum()) for m, t in tables.items()}
    cmd = command or " ".join(sys.argv)
    doc = {"baseline": "skeleton", "mediapipe": landmarks.get("mediapipe"), "models": landmarks.get("models"),
           "dataset": str(dataset), "split": split, "side": side, "samples": len(frames), "command": cmd,
           "methods": {"mediapipe-forearm": "elbow -> wrist, pose world landmarks",
                       "mediapipe-index-finger": "index MCP -> tip, hand world landmarks"},
           "predictions": {m: str(p) for m, p in paths.items()},
           "predicted": predicted, "no_prediction": reasons}
    (o / "baseline.json").write_text(json.dumps(doc, indent=2), encoding="utf-8")
    rep = SkeletonReport(o, len(frames), predicted, reasons, str(landmarks.get("mediapipe")), paths)
    ev = _evaluator() if evaluate else None
    if ev is not None:
        for m in METHODS:
            rep.evaluations[m] = ev(paths[m], dataset, split, side=side, out=o / m, label=LABELS[m], command=cmd,
                                    overwrite=True)
    return rep
