"""Shared by the model tests: a tiny synthetic S/H/P dataset and smoke recipes shrunk further."""

from __future__ import annotations

import tomllib
from pathlib import Path

from pointdata.train.recipe import dump_toml

RECIPES = Path(__file__).resolve().parents[1] / "recipes"


def tiny_dataset(root: Path, participants: int = 4, seconds: float = 2.0, fps: float = 5.0) -> Path:
    from pointdata.synth.sets import small_camera, synth_dataset

    return synth_dataset(root, participants=participants, seconds=seconds, fps=fps, camera=small_camera(128, 96),
                         size_hw=(48, 64)).dataset


def shrunk_recipe(name: str, out: Path, **overrides) -> Path:
    """recipes/NAME.toml with epochs 2, input 48x64 (or ``overrides``: dotted keys), written to ``out``."""
    raw = tomllib.loads((RECIPES / f"{name}.toml").read_text())
    raw["epochs"] = 2
    raw.setdefault("input", {}).update(height=32 if "h-cnn-seg" in name else 48, width=32 if "h-cnn-seg" in name else 64)
    set_dotted(raw, overrides)
    out.write_text(dump_toml(raw))
    return out


def set_dotted(raw: dict, overrides: dict) -> dict:
    """``raw`` (a recipe's TOML tables) with each ``{"a.b.c": value}`` of ``overrides`` set in place."""
    for k, v in overrides.items():
        d = raw
        *tables, key = k.split(".")
        for t in tables:
            d = d.setdefault(t, {})
        d[key] = v
    return raw
