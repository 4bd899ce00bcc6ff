"""Fixture factories: synthetic sessions and datasets built by the tests themselves."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from pointdata.ingest import ingest
from pointdata.synth import SynthConfig, synthesize

FIXTURES = Path(__file__).resolve().parents[2] / "shared" / "fixtures"


def make_session(root: Path, name: str = "sess", **cfg) -> Path:
    """A small synthetic session folder (2 s at 30 fps by default)."""
    cfg.setdefault("seconds", 2.0)
    synthesize(root / name, SynthConfig(session=name, **cfg))
    return root / name


def make_dataset(root: Path, sessions: dict[str, dict] | None = None, name: str = "ds") -> Path:
    """A dataset ingested from synthetic sessions ``{session_name: SynthConfig kwargs}``."""
    sessions = sessions or {"sess-a": {"participant": "P01"}, "sess-b": {"participant": "P02", "seed": 1}}
    dirs = [make_session(root, n, **kw) for n, kw in sessions.items()]
    ingest(dirs, root / name, progress=False)
    return root / name


def synthetic_samples(n: int, *, participants: int = 12, sessions_per: int = 2, environments: int = 3,
                      seed: int = 0) -> pd.DataFrame:
    """A samples table with the contract's columns (no image files), for fast tests of table logic."""
    from pointdata.dataset.schema import COLUMNS

    rng = np.random.default_rng(seed)
    p = rng.integers(0, participants, n)
    s = rng.integers(0, sessions_per, n)
    df = pd.DataFrame({c: pd.Series([None] * n, dtype=object) for c in COLUMNS})
    df["participant"] = [f"P{i:02d}" for i in p]
    df["session"] = [f"P{i:02d}-s{j}" for i, j in zip(p, s)]
    df["environment"] = [f"env-{(i + j) % environments}" for i, j in zip(p, s)]
    df["frame_index"] = np.arange(n)
    df["sample_id"] = [f"{a}:{b:06d}" for a, b in zip(df["session"], df["frame_index"])]
    df["label_ok"] = rng.uniform(size=n) < 0.9
    df["yaw_deg"] = rng.uniform(-150, 150, n)
    df["distance_m"] = rng.uniform(0.4, 5.5, n)
    df["tags"] = [[] for _ in range(n)]
    return df
