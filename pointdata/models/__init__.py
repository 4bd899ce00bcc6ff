"""Model registry: ``name -> builder(**params) -> torch.nn.Module``.

Every model family is one module (``segmentation``, ``recognition``; ``estimation`` in the next
issue) that registers its builders with :func:`register`. A builder is a plain function whose
keyword arguments are the recipe's ``[model.params]`` (checked against its signature, so an
unknown parameter is an error naming the recipe key) plus the keywords the engine passes:

    in_channels   the recipe's [input] channels
    out_dim       what the task needs (1 mask logit per pixel for S, 1 logit for H, ...)

Adding a model::

    from pointdata.models import register

    @register("my-net", task="segmentation", family="mine")
    def my_net(*, in_channels: int = 3, out_dim: int = 1, width: int = 32):
        import torch.nn as nn
        return nn.Sequential(nn.Conv2d(in_channels, width, 3, padding=1), nn.ReLU(), nn.Conv2d(width, out_dim, 1))

torch is imported only inside builders, so listing models needs no torch.
"""

from __future__ import annotations

import importlib
import inspect
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from ..errors import PointdataError

FAMILIES = ("pointdata.models.segmentation", "pointdata.models.recognition", "pointdata.models.estimation")
ENGINE_KEYWORDS = ("in_channels", "out_dim")


class ModelError(PointdataError):
    """A model name that is not registered, bad parameters, or weights that cannot be loaded."""


@dataclass(frozen=True)
class ModelSpec:
    name: str
    builder: Callable[..., Any]
    task: str  # the task it is meant for (informational; any task can use any model with the right output)
    family: str
    description: str = ""

    def params(self) -> dict[str, Any]:
        """The builder's recipe parameters and their defaults."""
        sig = inspect.signature(self.builder)
        return {k: (p.default if p.default is not inspect.Parameter.empty else None)
                for k, p in sig.parameters.items() if k not in ENGINE_KEYWORDS and k != "pretrained"}


_REGISTRY: dict[str, ModelSpec] = {}
_loaded = False


def register(name: str, *, task: str, family: str, description: str = "") -> Callable:
    def deco(fn: Callable) -> Callable:
        if name in _REGISTRY and _REGISTRY[name].builder is not fn:
            raise ValueError(f"model {name!r} registered twice")
        _REGISTRY[name] = ModelSpec(name, fn, task, family, description or (fn.__doc__ or "").strip().split("\n")[0])
        return fn
    return deco


def _load_families() -> None:
    global _loaded
    if _loaded:
        return
    _loaded = True
    for mod in FAMILIES:
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as err:
            if err.name != mod:  # a family module that exists but fails to import is a bug: say so
                raise


def models() -> dict[str, ModelSpec]:
    _load_families()
    return dict(sorted(_REGISTRY.items()))


def get_model(name: str, *, path: str | Path | None = None) -> ModelSpec:
    reg = models()
    if name not in reg:
        raise ModelError(f"unknown model {name!r} (registered: {', '.join(reg)})", path=path, item="model.name")
    return reg[name]


def check_model_params(name: str, params: dict[str, Any], *, path: str | Path | None = None) -> None:
    spec = get_model(name, path=path)
    sig = inspect.signature(spec.builder)
    takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in sig.parameters.values())
    for k, v in params.items():
        if k in ENGINE_KEYWORDS or k == "pretrained":
            raise ModelError(f"set by the engine from the recipe, not in [model.params]", path=path, item=f"model.params.{k}")
        if k not in sig.parameters and not takes_any:
            known = ", ".join(spec.params()) or "none"
            raise ModelError(f"unknown parameter of model {name!r} (known: {known})", path=path, item=f"model.params.{k}")
        default = sig.parameters[k].default if k in sig.parameters else inspect.Parameter.empty
        if default is not inspect.Parameter.empty and default is not None:
            ok = isinstance(v, type(default)) or (isinstance(default, float) and isinstance(v, int) and not isinstance(v, bool))
            if isinstance(default, bool) != isinstance(v, bool):
                ok = False
            if isinstance(default, tuple) and isinstance(v, list):
                ok = True
            if not ok:
                raise ModelError(f"expected {type(default).__name__}, got {type(v).__name__} {v!r}", path=path,
                                 item=f"model.params.{k}")


def build_model(name: str, params: dict[str, Any] | None = None, *, in_channels: int = 3, out_dim: int = 1,
                pretrained: str = "", path: str | Path | None = None) -> Any:
    """Build a registered model. ``pretrained``: "" (random init), "hub", or a local weights file."""
    spec = get_model(name, path=path)
    params = dict(params or {})
    check_model_params(name, params, path=path)
    sig = inspect.signature(spec.builder)
    kw: dict[str, Any] = dict(params)
    for k, v in (("in_channels", in_channels), ("out_dim", out_dim)):
        if k in sig.parameters:
            kw[k] = v
    if "pretrained" in sig.parameters:
        kw["pretrained"] = pretrained
    elif pretrained:
        raise ModelError(f"model {name!r} has no pretrained backbone", path=path, item="model.pretrained")
    for k, v in kw.items():
        if isinstance(v, list):
            kw[k] = tuple(v)
    return spec.builder(**kw)


def count_parameters(model: Any) -> int:
    return int(sum(p.numel() for p in model.parameters()))


__all__ = ["ModelError", "ModelSpec", "build_model", "check_model_params", "count_parameters", "get_model", "models",
           "register"]
