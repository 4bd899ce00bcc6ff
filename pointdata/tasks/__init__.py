"""Tasks: what a model is trained and scored on. One class per set (S, H, P), in a registry.

A :class:`Task` says which samples it uses, how a training item is built from a sample, the loss,
how model outputs become prediction rows, and how prediction rows are scored. The engine
(``pointdata.train.engine``) and ``pointdata evaluate`` only talk to this interface, so a new task
(PointingNet-E's estimation on P, a skeleton baseline scored by ``evaluate --predictions``) is one
module that subclasses :class:`Task` and decorates it with :func:`register_task`. docs/models.md
("Adding a task / a model") is the contract in prose.

Prediction rows (``predictions.parquet``) always have ``sample_id`` and ``reason`` (null when the
sample was predicted, else why not: "no mask for the arm crop", "no hand found", ...), then the task's
columns (:attr:`Task.prediction_columns`). Metrics count rows with a reason as ``n_missing`` (by reason
in ``missing_reasons``) and exclude them from every mean.

This module imports no torch; the training hooks import it when they run.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import pandas as pd

from ..errors import PointdataError

if TYPE_CHECKING:  # pragma: no cover
    from ..train.recipe import LossConfig, Recipe

TASK_MODULES = ("pointdata.tasks.segmentation", "pointdata.tasks.recognition", "pointdata.tasks.estimation")
BASE_COLUMNS = ("sample_id", "reason")
DISTANCE_BINS_M = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0)  # the paper's range in 0.5 m bins


class TaskError(PointdataError):
    """A task that is not registered, options it does not know, or a set with no usable samples."""


@dataclass(frozen=True)
class Stored:
    """A stored file that :meth:`Task.load` names instead of decoding it, so that the engine's loader can decode
    it straight into the batch (``cv2.imread`` into the batch tensor: no copy) when no crop or resize is needed.

    ``size``: (width, height) as stored when the samples table says (the loader decodes in place only when it
    is the recipe's input size); ``shape_ndim`` / ``dtype``: what the decoded array must be; errors are
    ``error(..., path=path, item=item)``.
    """

    path: Path | str
    flag: int  # cv2.imread flag
    what: str  # "image", "mask", "depth map", ... (in error messages)
    item: str  # the sample_id
    size: tuple[int, int] | None = None
    ndim: int = 3
    dtype: str = "uint8"
    error: type = None  # a PointdataError subclass (default TaskError)

    def _err(self, msg: str) -> PointdataError:
        return (self.error or TaskError)(msg, path=self.path, item=self.item)

    def _check(self, a: np.ndarray) -> np.ndarray:
        if a.dtype != np.dtype(self.dtype) or a.ndim != self.ndim:
            raise self._err(f"{self.what} must be {self.ndim}-dimensional {self.dtype}, got {a.dtype} {a.shape}")
        return a

    def read(self) -> np.ndarray:
        import cv2

        a = cv2.imread(str(self.path), self.flag)
        if a is None:
            raise self._err(f"{self.what} missing or unreadable")
        return self._check(a)

    def read_into(self, dst: np.ndarray) -> bool:
        """Decode into ``dst`` (contiguous, the stored shape and dtype); False when that did not happen (another
        size or type, an unreadable file: then :meth:`read` says why)."""
        import cv2

        head = dst.reshape(-1).view(np.uint8)[:16]
        head[:] = _SENTINEL  # cv2.imread(path, dst) leaves dst as it was when it cannot read the file
        try:
            out = cv2.imread(str(self.path), dst, self.flag)
        except cv2.error:
            return False
        if out is not dst and (out is None or out.ctypes.data != dst.ctypes.data or out.shape != dst.shape):
            return False  # (``out is dst``: cv2 wrote into it; checked first, the ctypes look-ups cost microseconds)
        return head.tobytes() != _SENTINEL_BYTES


_SENTINEL = np.array([17, 231, 5, 199, 88, 3, 250, 64, 141, 9, 222, 37, 170, 101, 58, 244], np.uint8)
_SENTINEL_BYTES = _SENTINEL.tobytes()


def stored_image(root: Path, row: dict[str, Any]) -> Stored:
    """The sample's image as a :class:`Stored` file (BGR, its stored size from the samples table)."""
    import cv2

    w, h = row.get("width"), row.get("height")
    size = (int(w), int(h)) if w is not None and h is not None and w == w and h == h else None  # x == x: not NaN
    return Stored(f"{root}/{row['image']}", cv2.IMREAD_COLOR, "image", str(row["sample_id"]), size=size)


def read_stored(v: Any) -> Any:
    """``v`` decoded when it is a :class:`Stored`, else ``v``."""
    return v.read() if isinstance(v, Stored) else v


@dataclass(frozen=True)
class NoOptions:
    """A task without ``[task]`` options."""


class Task:
    """Base class. Subclasses set the class attributes and implement the hooks marked *required*.

    Class attributes:
        name: registry name (``segmentation``), used in recipes as ``[data] task``.
        set: the dataset set it trains on (``S``, ``H`` or ``P``; CONVENTIONS.md), also accepted as its name.
        out_dim: what the model must output per sample (passed to the model builder as ``out_dim``).
        prediction_columns: the columns its prediction rows add to ``sample_id``/``reason``; ``evaluate
            --predictions`` infers the task from them.
        metric / metric_mode: the task's headline metric (``"max"`` or ``"min"`` is better), logged per epoch as
            ``val_<metric>``; it picks ``best.pt`` unless ``select_metric`` names another of its metrics (same mode).
        default_loss / losses: loss names accepted in ``[loss] name``.
        options: dataclass of the recipe's ``[task]`` table.
        table: title of its table in ``pointdata report``.
    """

    name: ClassVar[str] = ""
    set: ClassVar[str] = ""
    out_dim: ClassVar[int] = 1
    prediction_columns: ClassVar[tuple[str, ...]] = ()
    metric: ClassVar[str] = ""
    metric_mode: ClassVar[str] = "max"
    select_metric: ClassVar[str] = ""  # "" = metric
    default_loss: ClassVar[str] = ""
    losses: ClassVar[tuple[str, ...]] = ()
    options: ClassVar[type] = NoOptions
    table: ClassVar[str] = ""

    # ---------------------------------------------------------------- recipe
    def parse_options(self, raw: dict[str, Any], *, path: str | Path | None = None) -> Any:
        from ..train.recipe import from_dict

        return from_dict(self.options, raw or {}, path=path, prefix="task")

    def check_loss(self, loss: LossConfig, *, path: str | Path | None = None) -> None:
        from ..train.recipe import RecipeError

        name = loss.name or self.default_loss
        if name not in self.losses:
            raise RecipeError(f"task {self.name!r} has no loss {name!r} (losses: {', '.join(self.losses)})", path=path,
                              item="loss.name")
        self.loss_params(loss, path=path)

    def loss_params(self, loss: LossConfig, *, path: str | Path | None = None) -> dict[str, Any]:
        """The checked ``[loss] params`` (default: none allowed)."""
        from ..train.recipe import RecipeError

        if loss.params:
            raise RecipeError(f"loss {loss.name or self.default_loss!r} takes no parameters", path=path,
                              item=f"loss.params.{next(iter(loss.params))}")
        return {}

    # ---------------------------------------------------------------- samples
    def select(self, samples: pd.DataFrame) -> pd.DataFrame:
        """The samples of this task's set (default: membership of :attr:`set`)."""
        from ..dataset.reader import sets

        return samples[sets(samples)[self.set]]

    def unusable(self, frame: pd.DataFrame, root: Path, recipe: Recipe) -> pd.Series:
        """Per sample of ``frame`` (of the set), why it cannot be fed to the model (None when it can).

        Training refuses a side with unusable samples (naming them and the command that fixes them);
        evaluation writes them as prediction rows with that reason.
        """
        return pd.Series([None] * len(frame), index=frame.index, dtype=object)

    def prepare_model(self, model: Any, train: pd.DataFrame, recipe: Recipe) -> None:
        """Called once on a freshly built model with the training side's samples, before training (and before a
        resumed run loads its checkpoint over it): fit what the model takes from the data's statistics, e.g. target
        normalisation held in its buffers (so it travels in the checkpoint). Default: nothing."""

    # ---------------------------------------------------------------- items (torch)
    def load(self, root: Path, row: pd.Series, recipe: Recipe, options: Any) -> dict[str, Any]:
        """*required*: arrays of one sample (``row``: a dict of its samples.parquet columns), at the stored size:
        ``image`` (H, W, 3) uint8 BGR as OpenCV decodes it, optional ``mask`` (H, W) uint8 target (resized
        nearest); each of these and of the planes may instead be a :class:`Stored` file (decoded by the
        loader, into the batch when it can), optional ``box`` (x0, y0, x1, y1) to crop all to, optional ``planes``: more model input as
        stored, ``{name: (H, W) array}`` (any integer dtype: a 16-bit depth map, a mask), cropped, resized
        (nearest for :attr:`nearest_planes`, else area / linear) and flipped with the image, turned into
        input channels on the device by :meth:`input_channels`; optional ``info``: ``{name: str | number}``
        about the planes (e.g. the depth encoding), passed to :meth:`input_channels` as lists."""
        raise NotImplementedError

    nearest_planes: ClassVar[tuple[str, ...]] = ()

    def extra_channels(self, options: Any) -> int:
        """How many input channels :meth:`input_channels` adds to the RGB image's 3 (default 0)."""
        return 0

    def input_channels(self, planes: dict[str, Any], info: dict[str, list], options: Any) -> Any:
        """The extra input channels of a batch, on the planes' device: ``planes`` ``{name: (B, H, W) tensor}`` as
        :meth:`load` gave them (resized, flipped, batched) -> float (B, k, H, W), normalised. *Required* for a
        task whose ``load`` gives ``planes``: this is where per-pixel work on them belongs (on the GPU when
        training on one), not in the loader's workers."""
        raise TaskError(f"task {self.name!r} gives input planes but defines no input_channels")

    def targets(self, row: pd.Series, arrays: dict[str, Any], *, flipped: bool, options: Any) -> dict[str, Any]:
        """*required*: the target tensors of one item (after resizing/augmenting ``arrays``); ``flipped``
        says whether the item was mirrored (a direction label must then be mirrored too)."""
        raise NotImplementedError

    def loss(self, outputs: Any, batch: dict[str, Any], recipe: Recipe) -> Any:
        """*required*: a scalar tensor."""
        raise NotImplementedError

    def predict(self, outputs: Any, batch: dict[str, Any], frame: pd.DataFrame, options: Any) -> list[dict[str, Any]]:
        """*required*: one row per item of ``batch`` (``batch["index"]`` are rows of ``frame``).

        Rows may hold numpy arrays under keys starting with ``_`` (a predicted mask); :meth:`write`
        turns them into files under the evaluation folder."""
        raise NotImplementedError

    def write(self, rows: list[dict[str, Any]], out: Path) -> pd.DataFrame:
        """Prediction rows -> the predictions table (files for ``_`` keys written under ``out``)."""
        return predictions_frame(rows, self.prediction_columns)

    # ---------------------------------------------------------------- scoring (no torch)
    def metrics(self, predictions: pd.DataFrame, samples: pd.DataFrame, *, root: Path, pred_root: Path | None,
                arrays: dict[str, Any] | None = None) -> dict[str, Any]:
        """*required*: metrics.json's content, from the predictions and the dataset's samples alone.

        ``root``: the dataset folder; ``pred_root``: the folder the predictions' relative paths start
        from; ``arrays``: in-memory predictions by sample_id (training's validation, before any file)."""
        raise NotImplementedError

    def report(self, metrics: dict[str, Any], predictions: pd.DataFrame, samples: pd.DataFrame, *, root: Path,
               out: Path) -> list[str]:
        """Markdown lines (and PNG figures written to ``out``) for EVAL/report.md."""
        return []

    def table_row(self, doc: dict[str, Any]) -> dict[str, Any]:
        """One row of this task's table in ``pointdata report`` from an evaluation's eval.json + metrics."""
        return {}

    def __repr__(self) -> str:
        return f"<task {self.name} ({self.set})>"


_TASKS: dict[str, Task] = {}
_loaded = False


def register_task(cls: type[Task]) -> type[Task]:
    inst = cls()
    if not inst.name or not inst.set:
        raise ValueError("a task needs a name and a set")
    _TASKS[inst.name] = inst
    return cls


def _load() -> None:
    global _loaded
    if _loaded:
        return
    _loaded = True
    for mod in TASK_MODULES:
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as err:
            if err.name != mod:
                raise


def tasks() -> dict[str, Task]:
    _load()
    return dict(_TASKS)


def get_task(name: str, *, path: str | Path | None = None) -> Task:
    reg = tasks()
    if name in reg:
        return reg[name]
    by_set = [t for t in reg.values() if t.set == name]
    if len(by_set) == 1:
        return by_set[0]
    from ..train.recipe import RecipeError

    raise RecipeError(f"unknown task {name!r} (tasks: {', '.join(f'{t.name} ({t.set})' for t in reg.values())})",
                      path=path, item="data.task")


def infer_task(columns: list[str], *, path: str | Path | None = None) -> Task:
    """The task whose prediction columns a predictions file has (for ``evaluate --predictions``)."""
    hits = [t for t in tasks().values() if t.prediction_columns and set(t.prediction_columns) <= set(columns)]
    if len(hits) == 1:
        return hits[0]
    known = "; ".join(f"{t.name}: {', '.join(t.prediction_columns)}" for t in tasks().values())
    what = "matches no task" if not hits else f"matches several tasks ({', '.join(t.name for t in hits)})"
    raise TaskError(f"the predictions' columns {what}; pass --task ({known})", path=path)


# ---------------------------------------------------------------------------- shared helpers

def predictions_frame(rows: list[dict[str, Any]], columns: tuple[str, ...]) -> pd.DataFrame:
    cols = [*BASE_COLUMNS, *columns]
    df = pd.DataFrame([{k: r.get(k) for k in cols} for r in rows], columns=cols)
    df["reason"] = df["reason"].astype(object).where(df["reason"].notna(), None)
    return df


def missing_rows(frame: pd.DataFrame, reasons: pd.Series) -> list[dict[str, Any]]:
    return [{"sample_id": sid, "reason": str(r)} for sid, r in zip(frame["sample_id"], reasons) if r is not None]


def finite(x: Any) -> Any:
    """JSON-safe number: NaN / inf -> None."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def coverage(predictions: pd.DataFrame) -> tuple[pd.DataFrame, dict[str, Any]]:
    """(predicted rows, the counts every metrics.json starts with)."""
    has = predictions["reason"].isna()
    reasons = predictions.loc[~has, "reason"].astype(str).value_counts().sort_index()
    return predictions[has], {"n": int(len(predictions)), "n_predicted": int(has.sum()), "n_missing": int((~has).sum()),
                              "missing_reasons": {k: int(v) for k, v in reasons.items()}}


def tag_groups(samples: pd.DataFrame, sample_ids: pd.Series) -> dict[str, list[str]]:
    """tag -> the sample_ids (of ``sample_ids``) that carry it, for the per-tag breakdown."""
    tags = samples.set_index("sample_id")["tags"].reindex(sample_ids.tolist())
    out: dict[str, list[str]] = {}
    for sid, t in zip(sample_ids, tags):
        if isinstance(t, (list, tuple, np.ndarray)):
            for name in t:
                out.setdefault(str(name), []).append(sid)
    return dict(sorted(out.items()))


def distance_bin(d: Any, bins: tuple[float, ...] = DISTANCE_BINS_M) -> str:
    """``"[1.0, 1.5)"``; ``"< 0.5"``, ``">= 5.0"`` outside the range; ``"unknown"`` without a distance."""
    if d is None or not np.isfinite(d):
        return "unknown"
    if d < bins[0]:
        return f"< {bins[0]}"
    if d >= bins[-1]:
        return f">= {bins[-1]}"
    k = int(np.searchsorted(bins, d, side="right")) - 1
    return f"[{bins[k]}, {bins[k + 1]})"


def bin_order(bins: tuple[float, ...] = DISTANCE_BINS_M) -> list[str]:
    return [f"< {bins[0]}"] + [f"[{a}, {b})" for a, b in zip(bins[:-1], bins[1:])] + [f">= {bins[-1]}", "unknown"]


__all__ = ["BASE_COLUMNS", "DISTANCE_BINS_M", "NoOptions", "Stored", "read_stored", "stored_image", "Task", "TaskError", "bin_order", "coverage",
           "distance_bin", "finite", "get_task", "infer_task", "missing_rows", "predictions_frame", "register_task",
           "tag_groups", "tasks"]
