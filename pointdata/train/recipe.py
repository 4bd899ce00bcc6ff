"""Recipes: one TOML file per reported number (``recipes/*.toml``), typed and checked on load.

A recipe names the data (task, split sides, optional ``where``), the model (a registered name and its
parameters), the input size, augmentations, the optimizer (Adam + ReduceLROnPlateau, the paper's
"ADAM optimizer with adaptive learning rate"), the loss, and ``epochs`` / ``batch`` / ``seed``::

    name = "smoke-s-unet"
    epochs = 3
    batch = 8
    seed = 0

    [data]
    task = "segmentation"          # a registered task (pointdata.train.tasks): segmentation | recognition | ...
    train = "train"                # split sides
    val = "val"
    test = "test"

    [task]                         # options of the task (each task documents its own; unknown keys are errors)

    [model]
    name = "unet"                  # a registered model (pointdata.models)
    pretrained = ""                # "" (random init) | "hub" (torch hub cache) | a local weights file
    [model.params]                 # keyword arguments of the model's builder (checked against its signature)
    width = 16

    [input]
    height = 72
    width = 96

    [augment]
    hflip = 0.5

    [optim]
    lr = 1e-3

Every key is checked: an unknown key or a value of the wrong type is a :class:`RecipeError` naming the
file and the key (``recipes/x.toml [optim.lr]: expected float, got str``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from ..errors import PointdataError


class RecipeError(PointdataError):
    """A recipe cannot be used: unknown key, wrong type, a value out of range, a name not registered."""


@dataclass(frozen=True)
class DataConfig:
    task: str = "segmentation"  # registered task name (or its set letter: S, H, P)
    train: str = "train"  # split side names
    val: str = "val"
    test: str = "test"
    where: str = ""  # extra selection (pointdata query syntax), applied on every side


@dataclass(frozen=True)
class ModelConfig:
    name: str = ""
    pretrained: str = ""  # "" random init; "hub": torch hub cache; else a local state-dict file
    params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class InputConfig:
    height: int = 288
    width: int = 384
    channels: int = 3
    normalize: bool = True  # ImageNet mean/std (what the torchvision backbones were trained with)


@dataclass(frozen=True)
class AugmentConfig:
    """Applied to training samples only; each a probability or a strength (0 = off)."""

    hflip: float = 0.0  # probability of a horizontal flip (image and mask together)
    color_jitter: float = 0.0  # max relative change of brightness / contrast / saturation
    cutout: float = 0.0  # probability of one random black rectangle (the paper's "random Cutout")
    cutout_size: float = 0.25  # its side as a fraction of the image side
    blur: float = 0.0  # probability of a Gaussian blur (sigma 0.5..1.5 px)
    channel_shuffle: float = 0.0  # probability of a random permutation of R, G, B (colours of clothes can't be learnt)


@dataclass(frozen=True)
class OptimConfig:
    lr: float = 1e-3
    weight_decay: float = 0.0
    plateau_factor: float = 0.5  # ReduceLROnPlateau on the validation loss
    plateau_patience: int = 2
    min_lr: float = 1e-6
    grad_clip: float = 0.0  # max gradient norm (0 = off)


@dataclass(frozen=True)
class LossConfig:
    name: str = ""  # "" = the task's default (bce for S and H)
    params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Recipe:
    name: str = ""
    description: str = ""
    epochs: int = 1
    batch: int = 8
    seed: int = 0
    workers: int = 0  # loader threads building batches beside the training loop (0: built in the loop)
    threads: int = 0  # torch intra-op threads on CPU (0 = torch's default); 1 is fastest on a shared 2-core machine
    amp: bool = True  # mixed precision when on CUDA
    deterministic: bool = True  # torch deterministic algorithms (same seed, same machine -> same numbers)
    data: DataConfig = field(default_factory=DataConfig)
    task: dict[str, Any] = field(default_factory=dict)  # task options, checked by the task (Task.options)
    model: ModelConfig = field(default_factory=ModelConfig)
    input: InputConfig = field(default_factory=InputConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    loss: LossConfig = field(default_factory=LossConfig)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_toml(self) -> str:
        return dump_toml(self.to_dict())

    def sha256(self) -> str:
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True, default=str).encode()).hexdigest()

    def replace(self, **kw: Any) -> Recipe:
        return dataclasses.replace(self, **kw)


# ------------------------------------------------------------------------------------------ checking

def _type_name(tp: Any) -> str:
    if typing.get_origin(tp) is Literal:
        return " | ".join(repr(a) for a in typing.get_args(tp))
    return getattr(tp, "__name__", str(tp))


def check_value(value: Any, tp: Any, where: str, path: str | Path | None) -> Any:
    """``value`` converted to ``tp`` (int -> float allowed), or RecipeError naming ``where``."""
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        for a in args:
            if a is type(None):
                continue
            try:
                return check_value(value, a, where, path)
            except RecipeError:
                pass
        raise RecipeError(f"expected {' or '.join(_type_name(a) for a in args)}, got {type(value).__name__} {value!r}",
                          path=path, item=where)
    if origin is Literal:
        if value not in typing.get_args(tp):
            raise RecipeError(f"expected one of {_type_name(tp)}, got {value!r}", path=path, item=where)
        return value
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise RecipeError(f"expected a table, got {type(value).__name__}", path=path, item=where)
        return from_dict(tp, value, path=path, prefix=where)
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise RecipeError(f"expected a list, got {type(value).__name__} {value!r}", path=path, item=where)
        args = typing.get_args(tp)
        inner = args[0] if args else Any
        items = [check_value(v, inner, f"{where}[{i}]", path) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict or tp is dict:
        if not isinstance(value, dict):
            raise RecipeError(f"expected a table, got {type(value).__name__}", path=path, item=where)
        return dict(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise RecipeError(f"expected float, got {type(value).__name__} {value!r}", path=path, item=where)
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise RecipeError(f"expected int, got {type(value).__name__} {value!r}", path=path, item=where)
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise RecipeError(f"expected bool, got {type(value).__name__} {value!r}", path=path, item=where)
        return value
    if tp is str:
        if not isinstance(value, str):
            raise RecipeError(f"expected str, got {type(value).__name__} {value!r}", path=path, item=where)
        return value
    raise TypeError(f"recipe field type {tp!r} not supported")


def from_dict(cls: type, raw: dict[str, Any], *, path: str | Path | None = None, prefix: str = "") -> Any:
    """Build dataclass ``cls`` from a TOML table; unknown keys and wrong types are RecipeErrors."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for k in raw:
        if k not in names:
            where = f"{prefix}.{k}" if prefix else k
            raise RecipeError(f"unknown key (known: {', '.join(sorted(names))})", path=path, item=where)
    kw = {k: check_value(v, hints[k], f"{prefix}.{k}" if prefix else k, path) for k, v in raw.items()}
    return cls(**kw)


def _check_ranges(r: Recipe, path: str | Path | None) -> None:
    checks = [
        ("epochs", r.epochs >= 1, "must be >= 1"), ("batch", r.batch >= 1, "must be >= 1"),
        ("workers", r.workers >= 0, "must be >= 0"), ("threads", r.threads >= 0, "must be >= 0"),
        ("input.height", r.input.height >= 8, "must be >= 8"), ("input.width", r.input.width >= 8, "must be >= 8"),
        ("input.channels", r.input.channels >= 1, "must be >= 1"),
        ("optim.lr", r.optim.lr > 0, "must be > 0"),
        ("optim.plateau_factor", 0 < r.optim.plateau_factor < 1, "must be in (0, 1)"),
        ("model.name", bool(r.model.name), "is required (a registered model; `pointdata models` lists them)"),
    ]
    for k in ("hflip", "cutout", "blur", "channel_shuffle"):
        checks.append((f"augment.{k}", 0 <= getattr(r.augment, k) <= 1, "is a probability in [0, 1]"))
    checks.append(("augment.color_jitter", 0 <= r.augment.color_jitter <= 1, "must be in [0, 1]"))
    checks.append(("augment.cutout_size", 0 < r.augment.cutout_size <= 1, "must be in (0, 1]"))
    for where, ok, msg in checks:
        if not ok:
            raise RecipeError(msg, path=path, item=where)


def recipe_from_dict(raw: dict[str, Any], *, path: str | Path | None = None) -> Recipe:
    """A checked Recipe: keys, types, ranges, and the task / model / loss names and parameters."""
    r = from_dict(Recipe, raw, path=path)
    _check_ranges(r, path)
    from ..tasks import get_task

    task = get_task(r.data.task, path=path)
    r = dataclasses.replace(r, data=dataclasses.replace(r.data, task=task.name))
    task.parse_options(r.task, path=path)  # raises on unknown keys / types
    from ..models import check_model_params

    check_model_params(r.model.name, r.model.params, path=path)
    task.check_loss(r.loss, path=path)
    return r


def load_recipe(path: str | Path) -> Recipe:
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise RecipeError("no such recipe file", path=path) from err
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise RecipeError(f"not valid TOML: {err}", path=path) from err
    r = recipe_from_dict(raw, path=path)
    if not r.name:
        r = dataclasses.replace(r, name=path.stem)
    return r


# ------------------------------------------------------------------------------------------ TOML out

def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {_toml_value(x)}" for k, x in v.items()) + "}"
    if v is None:
        raise ValueError("TOML has no null")
    return json.dumps(str(v))


def dump_toml(d: dict[str, Any]) -> str:
    """A resolved recipe as TOML (scalars first, then one table per section; tomllib reads it back)."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in d.items() if not isinstance(v, dict)]
    for k, v in d.items():
        if isinstance(v, dict):
            lines.append(f"\n[{k}]")
            lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items() if not isinstance(vv, dict)]
            for kk, vv in v.items():
                if isinstance(vv, dict):
                    lines.append(f"\n[{k}.{kk}]")
                    lines += [f"{json.dumps(str(a))} = {_toml_value(b)}" for a, b in vv.items()]
    return "\n".join(lines) + "\n"
