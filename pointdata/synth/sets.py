"""A synthetic dataset with S, H and P, made through the importers users use.

:func:`synth_dataset` synthesises scripted sessions (``SynthConfig(scenes=True)``) of several
participants, ingests them, imports each session's ``truth/masks.json`` with ``masks import --format
coco`` and ``truth/labels.csv`` with ``labels import --format csv``, and makes a participant-disjoint
split. The demo, the tests and the benchmarks use it; from the shell the same is::

    pointdata synth s1 --scenes --participant P01 --seed 1     # ... one per participant
    pointdata ingest s1 s2 s3 s4 --out ds
    pointdata masks import ds s1/truth/masks.json --format coco --label arm --empty-ok   # ... per session
    pointdata labels import ds s1/truth/labels.csv --format csv
    pointdata split ds --name main --test-fraction 0.25 --val-fraction 0.25
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from ..session import CameraIntrinsics
from .session import SynthConfig, synthesize

FULL_CAMERA = CameraIntrinsics(640, 480, 610.0, 612.0, 318.5, 242.25, (0.0, 0.0, 0.0, 0.0, 0.0))


def small_camera(width: int, height: int) -> CameraIntrinsics:
    """The synth camera scaled to ``width`` x ``height`` (same field of view)."""
    s = width / FULL_CAMERA.width
    return CameraIntrinsics(width, height, FULL_CAMERA.fx * s, FULL_CAMERA.fy * height / FULL_CAMERA.height,
                            (FULL_CAMERA.cx + 0.5) * s - 0.5, (FULL_CAMERA.cy + 0.5) * height / FULL_CAMERA.height - 0.5,
                            FULL_CAMERA.distortion)


@dataclass
class SynthSets:
    dataset: Path
    sessions: list[Path]
    split: str
    masks_imported: int
    labels_imported: int


def synth_dataset(out: str | Path, *, participants: int = 4, seconds: float = 4.0, fps: float = 10.0,
                  camera: CameraIntrinsics | None = None, size_hw: tuple[int, int] = (288, 384), seed: int = 0,
                  split: str = "main", base: SynthConfig | None = None, progress: bool = False) -> SynthSets:
    """Sessions under ``out/sessions/``, the dataset at ``out/dataset`` with masks, labels and split ``split``."""
    from ..curation.labels import import_labels
    from ..curation.masks import import_masks
    from ..ingest import ingest
    from ..splits import make_split

    out = Path(out)
    cfg0 = base or SynthConfig()
    dirs = []
    for k in range(participants):
        p = f"P{k + 1:02d}"
        cfg = replace(cfg0, seconds=seconds, fps=fps, seed=seed * 1000 + k + 1, participant=p, session=f"synth-{p}",
                      scenes=True, camera=camera or cfg0.camera, environment=f"synth-room-{k % 2}")
        dirs.append(synthesize(out / "sessions" / p, cfg).directory)
    ds = out / "dataset"
    ingest(dirs, ds, size_hw=size_hw, progress=progress)
    nm = nl = 0
    for d in dirs:
        rep = import_masks(ds, d / "truth" / "masks.json", fmt="coco", labels=["arm"], save_report=False, empty_ok=True)
        nm += rep.imported
        lr = import_labels(ds, d / "truth" / "labels.csv", "csv", save_report=False)
        nl += lr.imported
    n = participants
    make_split(ds, split, test_fraction=0.25 if n >= 4 else 1.0 / n, val_fraction=0.25 if n >= 4 else 0.0, seed=0)
    return SynthSets(ds, dirs, split, nm, nl)
