"""Training: recipes (:mod:`.recipe`, no torch), the data loader (:mod:`.data`) and the engine (:mod:`.engine`).

From a notebook::

    from pointdata.train import load_recipe, train
    res = train("recipes/smoke-s-unet.toml", "my-dataset", "main", "runs/s-unet")
    print(res.summary())
"""

from __future__ import annotations

from typing import Any

from .recipe import Recipe, RecipeError, load_recipe, recipe_from_dict


def train(*args: Any, **kwargs: Any) -> Any:
    """:func:`pointdata.train.engine.train` (imports torch)."""
    from .engine import train as _train

    return _train(*args, **kwargs)


__all__ = ["Recipe", "RecipeError", "load_recipe", "recipe_from_dict", "train"]
