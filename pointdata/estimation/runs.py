"""Loading a trained run's model for inference (predict-masks, predict): recipe + checked checkpoint."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import PointdataError


class RunUseError(PointdataError):
    """A run cannot be used for what it is asked (another task, weights that do not fit)."""


@dataclass
class LoadedRun:
    path: Path
    recipe: Any
    task: Any
    model: Any
    device: Any
    checkpoint: Path
    model_sha256: str
    epoch: int


def load_run(run: str | Path, *, task: str | None = None, checkpoint: str = "best", device: str | None = None) -> LoadedRun:
    """The run's model in eval mode on ``device`` (default cuda when present), from ``checkpoint``
    (best / last / a .pt path), checked by the engine (format, sha256, same model as the recipe)."""
    import torch

    from ..tasks import get_task
    from ..train.engine import build_for, load_checkpoint, read_run

    run = Path(run)
    recipe, _ = read_run(run)
    t = get_task(recipe.data.task)
    if task is not None and t.name != task:
        raise RunUseError(f"is a run of task {t.name!r}; a {task!r} run is needed here", path=run)
    ck_path = run / "checkpoints" / f"{checkpoint}.pt" if checkpoint in ("best", "last") else Path(checkpoint)
    ck = load_checkpoint(ck_path, recipe=recipe)
    dev = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
    model = build_for(recipe, t).to(dev)
    try:
        model.load_state_dict(ck["model"])
    except RuntimeError as err:
        raise RunUseError(f"checkpoint does not fit the model: {str(err).splitlines()[0]}", path=ck_path) from err
    model.eval()
    return LoadedRun(run, recipe, t, model, dev, ck_path, str(ck["model_sha256"]), int(ck["epoch"]))
