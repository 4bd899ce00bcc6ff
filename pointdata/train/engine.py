"""The training engine behind ``pointdata train``: one loop for every task and model.

RUN layout (every file written whole: staged then renamed)::

    RUN/recipe.toml            the resolved recipe (every default filled in)
    RUN/run.json               dataset, split, per-side fingerprints, command, device, status, epochs done
    RUN/metrics.csv            per epoch: train_loss, val_loss, val_<metric>, lr, seconds
    RUN/checkpoints/last.pt    model + optimizer + scheduler state, epoch, history, recipe, fingerprints
    RUN/checkpoints/best.pt    the same at the epoch with the best validation selection metric (Task.select_metric)

Checkpoints hold only tensors and plain containers (``torch.load(weights_only=True)``) and the
sha256 of their own weights, checked on load (a modified file is refused). ``resume=True`` continues
from last.pt after a crash or ``kill -9``; the data order and augmentations of an epoch are functions
of (seed, epoch, index), so a resumed run gives the same numbers as an uninterrupted one.

Under ``torchrun --nproc-per-node N`` (env ``WORLD_SIZE`` > 1) the same call trains with
DistributedDataParallel (gloo on CPU, nccl on CUDA); rank 0 validates and writes.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..errors import DatasetError, PointdataError
from ..tasks import Task, get_task
from .recipe import Recipe, RecipeError, load_recipe, recipe_from_dict

CHECKPOINT_FORMAT = "pointdata-checkpoint"
CHECKPOINT_VERSION = 1
RUN_FORMAT = "pointdata-run"
FINGERPRINT_COLUMNS = ("sample_id", "image", "mask", "pointing", "label_ok", "x_m", "y_m", "z_m", "yaw_deg",
                       "pitch_deg", "width", "height")


class RunError(PointdataError):
    """A run folder or checkpoint that cannot be used as asked."""


# ------------------------------------------------------------------------------------------ data

def fingerprint(root: Path, frame: pd.DataFrame) -> str:
    """sha256 of what training reads from these samples: their label columns and mask file contents."""
    h = hashlib.sha256()
    cols = [c for c in FINGERPRINT_COLUMNS if c in frame]
    f = frame.sort_values("sample_id")
    h.update(f[cols].astype(str).to_csv(index=False).encode())
    if "mask" in f:
        for m in f["mask"]:
            if isinstance(m, str):
                p = root / m
                h.update(p.read_bytes() if p.is_file() else b"<missing>")
    return h.hexdigest()


@dataclass
class Sides:
    frames: dict[str, pd.DataFrame]  # role (train / val / test) -> samples
    names: dict[str, str]  # role -> split side name


def load_sides(recipe: Recipe, task: Task, dataset: Path, split: str, *, roles=("train", "val", "test"),
               recipe_path: str | Path | None = None) -> Sides:
    """The task's samples on each side the recipe names; errors for missing sides, empty sets, unusable samples."""
    from ..splits import SIDES, load_split

    frames_all = load_split(dataset, split)
    sets_frames = load_split(dataset, split, where=recipe.data.where or None)
    out, names = {}, {}
    for role in roles:
        side = getattr(recipe.data, role)
        if not side:
            continue
        if side not in SIDES:
            raise RecipeError(f"no side {side!r} in a split (sides: {', '.join(SIDES)})", path=recipe_path, item=f"data.{role}")
        all_side = getattr(frames_all, side)
        if all_side.empty:
            raise RecipeError(f"split {split!r} of {dataset} has no samples on side {side!r}", path=recipe_path,
                              item=f"data.{role}")
        f = task.select(getattr(sets_frames, side)).reset_index(drop=True)
        if f.empty:
            what = {"S": "no masks (pointdata masks import)", "H": "no pointing labels (pointdata labels import)",
                    "P": "no valid pointing labels (label_ok)"}.get(task.set, "no samples of the set")
            raise DatasetError(f"side {side!r} of split {split!r} holds no {task.set} samples: {what}"
                               + (f" matching where={recipe.data.where!r}" if recipe.data.where else ""),
                               path=dataset, item=f"data.{role}")
        out[role], names[role] = f, side
    return Sides(out, names)


def check_usable(task: Task, frame: pd.DataFrame, root: Path, recipe: Recipe, side: str) -> None:
    why = task.unusable(frame, root, recipe)
    bad = why.notna()
    if bad.any():
        first = frame.loc[bad[bad].index[0], "sample_id"]
        raise DatasetError(f"{int(bad.sum())} of {len(frame)} samples on side {side!r} cannot be used: "
                           f"{why[bad].iloc[0]} (first: {first})", path=root, item="data." + side)


# ------------------------------------------------------------------------------------------ files

def atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def state_sha256(state: dict[str, Any]) -> str:
    import torch

    h = hashlib.sha256()
    for k in sorted(state):
        v = state[k]
        h.update(k.encode())
        if isinstance(v, torch.Tensor):
            t = v.detach().cpu().contiguous()
            h.update(str(t.dtype).encode() + str(tuple(t.shape)).encode())
            h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    import torch

    payload = dict(payload, format=CHECKPOINT_FORMAT, version=CHECKPOINT_VERSION,
                   model_sha256=state_sha256(payload["model"]))
    buf = io.BytesIO()
    torch.save(payload, buf)
    atomic_write_bytes(path, buf.getvalue())


def load_checkpoint(path: str | Path, *, recipe: Recipe | None = None) -> dict[str, Any]:
    """A checkpoint, checked: readable with weights_only, our format, weights unmodified, same model as ``recipe``."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise RunError("no such checkpoint", path=path)
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - pickle / zip errors of many types
        raise RunError(f"not a readable checkpoint ({type(err).__name__}: {str(err).splitlines()[0][:120]})", path=path) from err
    if not isinstance(ck, dict) or ck.get("format") != CHECKPOINT_FORMAT:
        raise RunError("not a pointdata checkpoint", path=path)
    if ck.get("version") != CHECKPOINT_VERSION:
        raise RunError(f"checkpoint version {ck.get('version')!r}; this pointdata reads {CHECKPOINT_VERSION}", path=path)
    if state_sha256(ck["model"]) != ck.get("model_sha256"):
        raise RunError("checkpoint weights do not match their recorded sha256 (the file was modified)", path=path,
                       item="model_sha256")
    if recipe is not None:
        theirs = ck.get("recipe", {}).get("model", {})
        if theirs.get("name") != recipe.model.name or theirs.get("params") != recipe.model.params:
            raise RunError(f"checkpoint is of model {theirs.get('name')!r} {theirs.get('params')}, the recipe's is "
                           f"{recipe.model.name!r} {recipe.model.params}", path=path, item="recipe.model")
        if ck.get("recipe", {}).get("data", {}).get("task") != recipe.data.task:
            raise RunError(f"checkpoint is of task {ck.get('recipe', {}).get('data', {}).get('task')!r}", path=path,
                           item="recipe.data.task")
    return ck


def read_run(run: str | Path) -> tuple[Recipe, dict[str, Any]]:
    run = Path(run)
    js = run / "run.json"
    if not js.is_file():
        raise RunError("not a run folder (no run.json)", path=run)
    try:
        doc = json.loads(js.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise RunError(f"not valid JSON: {err}", path=js) from err
    if doc.get("format") != RUN_FORMAT:
        raise RunError("not a pointdata run", path=js)
    return load_recipe(run / "recipe.toml"), doc


# ------------------------------------------------------------------------------------------ device / DDP

@dataclass
class Dist:
    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0


def init_dist(device: str | None) -> tuple[Dist, Any]:
    import torch

    world = int(os.environ.get("WORLD_SIZE", "1"))
    if device is None:
        device = "cuda" if torch.cuda.is_available() else "cpu"
    if world <= 1:
        return Dist(), torch.device(device if device != "cuda" else "cuda:0")
    import torch.distributed as dist

    rank, local = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device == "cuda" else "gloo")
    dev = torch.device(f"cuda:{local}") if device == "cuda" else torch.device("cpu")
    if device == "cuda":
        torch.cuda.set_device(dev)
    return Dist(rank, world, local), dev


def set_determinism(recipe: Recipe, device) -> None:
    import torch

    if recipe.deterministic:
        if device.type == "cuda":
            os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
            torch.backends.cudnn.benchmark = False
        torch.use_deterministic_algorithms(True, warn_only=device.type == "cuda")


# ------------------------------------------------------------------------------------------ the loop

@dataclass
class TrainResult:
    run: Path
    epochs: int
    best_epoch: int
    best_metric: float | None
    metric: str
    history: list[dict[str, Any]] = field(default_factory=list)
    resumed_from: int = 0

    def summary(self) -> str:
        last = self.history[-1] if self.history else {}
        return (f"trained {self.epochs} epochs -> {self.run} (best epoch {self.best_epoch}: val {self.metric} "
                f"{_fmt(self.best_metric)}; last train loss {_fmt(last.get('train_loss'))}, val loss "
                f"{_fmt(last.get('val_loss'))})" + (f"; resumed after epoch {self.resumed_from}" if self.resumed_from else ""))


def _fmt(x) -> str:
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.4f}"


def _stage_run(out: Path, recipe: Recipe, run_doc: dict[str, Any]) -> None:
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise RunError("run folder exists and is not empty (use --resume RUN to continue it, or another --out)", path=out)
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.staging-", dir=out.parent))
    try:
        (stage / "recipe.toml").write_text(recipe.to_toml(), encoding="utf-8")
        (stage / "run.json").write_text(json.dumps(run_doc, indent=2) + "\n", encoding="utf-8")
        (stage / "checkpoints").mkdir()
        if out.exists():
            out.rmdir()
        os.rename(stage, out)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise


def _write_metrics_csv(path: Path, history: list[dict[str, Any]]) -> None:
    if not history:
        return
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(history[0]), lineterminator="\n")
    w.writeheader()
    for row in history:
        w.writerow({k: ("" if v is None else v) for k, v in row.items()})
    atomic_write_text(path, buf.getvalue())


def build_for(recipe: Recipe, task: Task, *, path: str | Path | None = None):
    from ..models import build_model

    return build_model(recipe.model.name, recipe.model.params, in_channels=recipe.input.channels, out_dim=task.out_dim,
                       pretrained=recipe.model.pretrained, path=path)


def make_loader(ds, recipe: Recipe, order: list[int] | None, *, batch: int | None = None):
    import torch
    from torch.utils.data import DataLoader

    from .data import BatchedView, ThreadedBatches, pass_batch

    sampler = order if order is not None else list(range(len(ds)))
    if recipe.workers > 0:  # loader threads (pointdata.train.data.ThreadedBatches): no worker processes, no IPC
        return ThreadedBatches(ds, list(sampler), batch or recipe.batch, recipe.workers)
    g = torch.Generator()
    g.manual_seed(recipe.seed)
    return DataLoader(BatchedView(ds), batch_size=batch or recipe.batch, sampler=sampler, num_workers=recipe.workers,
                      persistent_workers=False, generator=g, pin_memory=False, collate_fn=pass_batch)


def predict_frame(model, task: Task, ds, recipe: Recipe, device, *, progress: bool = False, desc: str = "predict"):
    """(prediction rows, mean loss) of ``model`` over every item of ``ds``."""
    import torch
    from tqdm import tqdm

    from .data import model_input

    model.eval()
    rows, losses, n = [], 0.0, 0
    loader = make_loader(ds, recipe, None)
    opts = ds.options
    amp = recipe.amp and device.type == "cuda"
    with torch.no_grad():
        for batch in tqdm(loader, desc=desc, disable=not progress, leave=False, unit="batch"):
            x = model_input(batch, recipe, device)
            batch = {k: (v.to(device) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}
            with torch.autocast(device_type=device.type, dtype=torch.bfloat16, enabled=amp):
                out = model(x)
            loss = task.loss(out.float(), batch, recipe)
            bs = x.shape[0]
            losses += float(loss) * bs
            n += bs
            rows += task.predict(out.float(), batch, ds.frame, opts)
    return rows, (losses / n if n else float("nan"))


def score_rows(task: Task, rows: list[dict[str, Any]], samples: pd.DataFrame, root: Path) -> dict[str, Any]:
    """Metrics of in-memory prediction rows (no files): arrays under ``_`` keys are passed to the task."""
    from ..tasks import predictions_frame

    arrays = {r["sample_id"]: r["_mask"] for r in rows if "_mask" in r}
    pf = predictions_frame(rows, task.prediction_columns)
    return task.metrics(pf, samples, root=root, pred_root=None, arrays=arrays or None)


def train(recipe: Recipe | str | Path | None, dataset: str | Path | None, split: str | None, out: str | Path, *,
          resume: bool = False, progress: bool = True, device: str | None = None, command: str = "",
          stop_after_epochs: int | None = None) -> TrainResult:
    """Train ``recipe`` on ``split`` of ``dataset`` into run folder ``out`` (or continue it with ``resume``).

    ``stop_after_epochs``: stop after that many epochs of this call (tests use it to simulate a crash).
    """
    import torch
    from tqdm import tqdm

    from .data import TaskDataset, epoch_order

    out = Path(out)
    recipe_path = None
    if resume:
        run_recipe, run_doc = read_run(out)
        recipe = run_recipe
        dataset = Path(dataset) if dataset else Path(run_doc["dataset"])
        split = split or run_doc["split"]
    else:
        if recipe is None or dataset is None or split is None:
            raise RunError("train needs a recipe, --dataset and --split (or --resume RUN)")
        if not isinstance(recipe, Recipe):
            recipe_path = Path(recipe)
            recipe = load_recipe(recipe_path)
        dataset = Path(dataset)
    task = get_task(recipe.data.task)
    dist, dev = init_dist(device)
    threads_before = torch.get_num_threads()
    if dev.type == "cpu" and recipe.threads:
        torch.set_num_threads(recipe.threads)
    try:
        return _train(recipe, recipe_path, task, dist, dev, Path(dataset), str(split), out, resume=resume,
                      progress=progress, command=command, stop_after_epochs=stop_after_epochs)
    finally:
        torch.set_num_threads(threads_before)


def _load_checked_sides(recipe: Recipe, recipe_path, task: Task, dataset: Path, split: str):
    """Load the split's sides, check the train/val ones are usable; return (sides, fingerprints, split doc)."""
    sides = load_sides(recipe, task, dataset, split, recipe_path=recipe_path)
    for role in ("train", "val"):
        if role in sides.frames:
            check_usable(task, sides.frames[role], dataset, recipe, sides.names[role])
    prints = {role: fingerprint(dataset, f) for role, f in sides.frames.items()}
    from ..splits import read_split

    split_doc = read_split(dataset, split)[1]
    return sides, prints, split_doc


def _build_training(recipe: Recipe, recipe_path, task: Task, sides: Sides, dev):
    """Build the seeded model on ``dev`` with its optimiser and plateau scheduler; return (model, opt, sched)."""
    import torch

    torch.manual_seed(recipe.seed)
    model = build_for(recipe, task, path=recipe_path)
    if "train" in sides.frames:
        task.prepare_model(model, sides.frames["train"], recipe)  # e.g. target statistics of the train side
    model = model.to(dev)
    if dev.type == "cuda":
        model = model.to(memory_format=torch.channels_last)
    opt = torch.optim.Adam(model.parameters(), lr=recipe.optim.lr, weight_decay=recipe.optim.weight_decay)
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(opt, mode="min", factor=recipe.optim.plateau_factor,
                                                       patience=recipe.optim.plateau_patience, min_lr=recipe.optim.min_lr)
    return model, opt, sched


def _resume_from(out: Path, recipe: Recipe, task: Task, dataset: Path, prints: dict[str, str], model, opt, sched):
    """Restore model, optimiser, scheduler from last.pt (same samples only); return (epoch, history, best, best_epoch)."""
    ck = load_checkpoint(out / "checkpoints" / "last.pt", recipe=recipe)
    for role in ("train", "val"):
        then = ck.get("fingerprints", {}).get(role)
        if then is not None and role in prints and then != prints[role]:
            raise DatasetError(f"the {role} samples changed since the run started (fingerprint {then[:12]} then, "
                               f"{prints[role][:12]} now); start a new run", path=dataset, item=f"data.{role}")
    model.load_state_dict(ck["model"])
    opt.load_state_dict(ck["optimizer"])
    sched.load_state_dict(ck["scheduler"])
    history = list(ck["history"])
    best, best_epoch = ck.get("best"), int(ck.get("best_epoch", 0))
    if ck.get("best_metric", select_metric(task)) != select_metric(task):
        best, best_epoch = _best_from_history(out, task, history, ck["best_metric"])
    return int(ck["epoch"]), history, best, best_epoch


def _best_from_history(out: Path, task: Task, history: list[dict], then: str) -> tuple[float | None, int]:
    """A run whose best.pt was picked on another metric (an older pointdata): its best on today's metric, from
    the logged ``val_<metric>`` column; a clear error when that column was not logged."""
    sel = select_metric(task)
    sign = 1.0 if task.metric_mode == "max" else -1.0
    vals = [(row.get(f"val_{sel}"), int(row["epoch"])) for row in history]
    if not vals or any(v is None for v, _ in vals):
        raise RunError(f"this run picked best.pt on val {then}, this version of pointdata on val {sel}, which the run "
                       "did not log for every epoch; start a new run", path=out / "checkpoints" / "last.pt",
                       item="best_metric")
    v, e = max(vals, key=lambda t: sign * float(t[0]))
    return float(v), e


def _start_run(out: Path, recipe: Recipe, task: Task, dist: Dist, dev, dataset: Path, split: str, split_doc: dict,
               sides: Sides, prints: dict[str, str], command: str) -> None:
    """Stage a new run folder with its run.json (status "running")."""
    import torch

    run_doc = {
        "format": RUN_FORMAT, "version": 1, "recipe": recipe.name, "recipe_sha256": recipe.sha256(),
        "task": task.name, "set": task.set, "dataset": str(dataset.resolve()), "split": split,
        "split_assignment_sha256": split_doc.get("assignment_sha256"), "sides": sides.names,
        "fingerprints": prints, "counts": {r: len(f) for r, f in sides.frames.items()},
        "command": command, "status": "running", "epochs_done": 0, "world_size": dist.world,
        "device": str(dev), "torch": torch.__version__, "python": platform.python_version(),
        "started_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    _stage_run(out, recipe, run_doc)


def _barrier(dist: Dist) -> None:
    """Wait for all processes when training on several."""
    if dist.world > 1:
        import torch.distributed as tdist

        tdist.barrier()


def _wrap_model(model, dist: Dist, dev):
    """Synchronise the processes and wrap the model in DistributedDataParallel when there are several."""
    if dist.world > 1:
        import torch

        _barrier(dist)
        return torch.nn.parallel.DistributedDataParallel(model, device_ids=[dev.index] if dev.type == "cuda" else None)
    return model


def _train_epoch(ddp, model, opt, train_ds, recipe: Recipe, task: Task, dist: Dist, dev, epoch: int, amp: bool,
                 progress: bool, t0: float) -> float:
    """Run one seeded training epoch (progress bar included); return the train loss over all processes."""
    import torch
    from tqdm import tqdm

    from .data import epoch_order, model_input

    torch.manual_seed(recipe.seed * 100_003 + epoch)  # dropout etc.: a function of (seed, epoch)
    train_ds.set_epoch(epoch)
    order = epoch_order(len(train_ds), recipe.seed, epoch, dist.rank, dist.world)
    loader = make_loader(train_ds, recipe, order)
    ddp.train()
    tot, n = 0.0, 0
    bar = tqdm(loader, desc=f"epoch {epoch + 1}/{recipe.epochs}", disable=not (progress and dist.main), unit="batch",
               leave=False)
    for batch in bar:
        x = model_input(batch, recipe, dev)
        batch = {k: (v.to(dev) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}
        with torch.autocast(device_type=dev.type, dtype=torch.bfloat16, enabled=amp):
            outp = ddp(x)
        loss = task.loss(outp.float(), batch, recipe)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if recipe.optim.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), recipe.optim.grad_clip)
        opt.step()
        bs = x.shape[0]
        tot += float(loss.detach()) * bs
        n += bs
        rate = n / max(time.perf_counter() - t0, 1e-9)
        bar.set_postfix(loss=f"{tot / n:.4f}", rate=f"{rate:.1f} img/s")
    train_loss = tot / max(n, 1)
    if dist.world > 1:
        import torch.distributed as tdist

        t = torch.tensor([tot, float(n)], dtype=torch.float64)
        tdist.all_reduce(t)
        train_loss = float(t[0] / t[1])
    return train_loss


def _validate_epoch(model, task: Task, val_ds, recipe: Recipe, dev, dist: Dist, sides: Sides, dataset: Path):
    """Score the val side on the main process and share its loss; return (val loss, {metric: value} for the task's
    metric and its selection metric, or None without a val side)."""
    import torch

    val_loss, val_metric = float("nan"), None
    if val_ds is not None and dist.main:
        rows, val_loss = predict_frame(model, task, val_ds, recipe, dev, progress=False)
        m = score_rows(task, rows, sides.frames["val"], dataset)
        val_metric = {k: m.get(k) for k in logged_metrics(task)}
    if dist.world > 1:
        import torch.distributed as tdist

        t = torch.tensor([val_loss], dtype=torch.float64)
        tdist.broadcast(t, 0)
        val_loss = float(t[0])
    return val_loss, val_metric


def select_metric(task: Task) -> str:
    """The validation metric that picks best.pt: the task's ``select_metric``, else its ``metric``."""
    return task.select_metric or task.metric


def logged_metrics(task: Task) -> tuple[str, ...]:
    """The validation metrics of every epoch (``val_<name>`` in metrics.csv): the task's metric and the one that
    picks best.pt, once each."""
    return tuple(dict.fromkeys((task.metric, select_metric(task))))


def _history_row(task: Task, epoch: int, train_loss: float, val_loss: float, val_metric, opt, t0: float) -> dict:
    """The metrics row of one finished epoch: ``val_<metric>`` (and ``val_<select_metric>`` when it differs)."""
    vals = {f"val_{k}": None if val_metric is None or val_metric.get(k) is None else round(float(val_metric[k]), 6)
            for k in logged_metrics(task)}
    return {"epoch": epoch + 1, "train_loss": round(train_loss, 6),
            "val_loss": None if not np.isfinite(val_loss) else round(val_loss, 6), **vals,
            "lr": opt.param_groups[0]["lr"], "seconds": round(time.perf_counter() - t0, 3)}


def _save_epoch(out: Path, recipe: Recipe, task: Task, dataset: Path, split: str, prints: dict[str, str], model, opt,
                sched, epoch: int, history: list, best, best_epoch: int, improved: bool) -> None:
    """Write last.pt (and best.pt when improved), metrics.csv and the updated run.json after an epoch."""
    payload = {"model": {k: v.detach().cpu() for k, v in model.state_dict().items()},
               "optimizer": opt.state_dict(), "scheduler": sched.state_dict(), "epoch": epoch + 1,
               "history": history, "best": best, "best_epoch": best_epoch, "best_metric": select_metric(task),
               "recipe": recipe.to_dict(),
               "recipe_sha256": recipe.sha256(), "fingerprints": prints, "split": split,
               "dataset": str(Path(dataset).resolve()), "task": task.name}
    save_checkpoint(out / "checkpoints" / "last.pt", payload)
    if improved:
        save_checkpoint(out / "checkpoints" / "best.pt", payload)
    _write_metrics_csv(out / "metrics.csv", history)
    doc = json.loads((out / "run.json").read_text(encoding="utf-8"))
    doc.update(epochs_done=epoch + 1, best_epoch=best_epoch, best=best, metric=select_metric(task),
               status="done" if epoch + 1 == recipe.epochs else "running")
    atomic_write_text(out / "run.json", json.dumps(doc, indent=2) + "\n")


def _train(recipe: Recipe, recipe_path, task: Task, dist: Dist, dev, dataset: Path, split: str, out: Path, *,
           resume: bool, progress: bool, command: str, stop_after_epochs: int | None) -> TrainResult:
    """Train one run: load and check the data, build (or resume) the model, then train, validate and save each epoch."""
    from .data import TaskDataset

    set_determinism(recipe, dev)
    sides, prints, split_doc = _load_checked_sides(recipe, recipe_path, task, dataset, split)
    start_epoch, history, best, best_epoch = 0, [], None, 0
    model, opt, sched = _build_training(recipe, recipe_path, task, sides, dev)
    if resume:
        start_epoch, history, best, best_epoch = _resume_from(out, recipe, task, dataset, prints, model, opt, sched)
    elif dist.main:
        _start_run(out, recipe, task, dist, dev, dataset, split, split_doc, sides, prints, command)
    ddp = _wrap_model(model, dist, dev)

    train_ds = TaskDataset(dataset, sides.frames["train"], recipe, task, train=True)
    val_ds = TaskDataset(dataset, sides.frames["val"], recipe, task, train=False) if "val" in sides.frames else None
    amp = recipe.amp and dev.type == "cuda"
    sign = 1.0 if task.metric_mode == "max" else -1.0
    done_here = 0
    for epoch in range(start_epoch, recipe.epochs):
        t0 = time.perf_counter()
        train_loss = _train_epoch(ddp, model, opt, train_ds, recipe, task, dist, dev, epoch, amp, progress, t0)
        val_loss, val_metric = _validate_epoch(model, task, val_ds, recipe, dev, dist, sides, dataset)
        sched.step(val_loss if np.isfinite(val_loss) else train_loss)
        history.append(_history_row(task, epoch, train_loss, val_loss, val_metric, opt, t0))
        sel = None if val_metric is None else val_metric.get(select_metric(task))
        score = sel if sel is not None else (-train_loss if task.metric_mode == "max" else train_loss)
        improved = best is None or sign * float(score) > sign * float(best)
        if improved:
            best, best_epoch = float(score), epoch + 1
        if dist.main:
            _save_epoch(out, recipe, task, dataset, split, prints, model, opt, sched, epoch, history, best, best_epoch,
                        improved)
        _barrier(dist)
        done_here += 1
        if stop_after_epochs is not None and done_here >= stop_after_epochs and epoch + 1 < recipe.epochs:
            break
    return TrainResult(out, len(history), best_epoch, best, select_metric(task), history,
                       resumed_from=start_epoch if resume else 0)


__all__ = ["RunError", "TrainResult", "fingerprint", "load_checkpoint", "load_sides", "read_run", "recipe_from_dict",
           "save_checkpoint", "train"]
