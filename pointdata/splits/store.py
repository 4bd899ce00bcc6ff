"""Split files in a dataset: writing, reading and :func:`load_split` (making one: :mod:`.api`).

A split NAME of a dataset is two small files::

    DATASET/splits/NAME.parquet   sample_id, side (train / val / test), [fold (Int32)], [subset (test tags)]
    DATASET/splits/NAME.json      format, version, name, config (the arguments and seed), mode, the groups
                                  on each side, counts per side (and fold), balance, sample_ids_sha256,
                                  assignment_sha256

Both are readable without pointdata (``pandas.read_parquet``, ``json.load``).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from .. import _fs
from .._version import __version__
from ..dataset.reader import read_samples, sets
from ..query import select
from .build import SplitResult
from .config import SIDES, SPLIT_FORMAT, SPLIT_VERSION, SPLITS_DIR, SplitConfig, SplitError, check_name
from .hashing import assignment_sha256


def split_paths(dataset: str | Path, name: str) -> tuple[Path, Path]:
    """(parquet, json) paths of split ``name``."""
    d = Path(dataset) / SPLITS_DIR
    check_name(name)
    return d / f"{name}.parquet", d / f"{name}.json"


def list_splits(dataset: str | Path) -> list[str]:
    d = Path(dataset) / SPLITS_DIR
    if not d.is_dir():
        return []
    names = {p.stem for p in d.glob("*.json")}
    for p in d.glob(".*.json.pending"):  # a new split whose write was killed after its table was in place
        name = p.name[1:-len(".json.pending")]
        if name not in names and _pending_doc(d / f"{name}.parquet", d / f"{name}.json") is not None:
            names.add(name)
    return sorted(names)


def _atomic_write(path: Path, write) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _fs.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def split_json(result: SplitResult) -> dict[str, Any]:
    sides = {}
    for side in SIDES:
        st = dict(result.stats["sides"][side])
        st["groups"] = [g.name for g in result.groups if g.side == side]
        sides[side] = st
    doc: dict[str, Any] = {
        "format": SPLIT_FORMAT, "version": SPLIT_VERSION, "name": result.name, "pointdata_version": __version__,
        "config": result.config.to_dict(), "seed": result.config.seed, "mode": result.mode,
        "sides": sides,
    }
    if result.config.cross_validation:
        folds = {}
        for k, st in result.stats["folds"].items():
            folds[k] = dict(st, groups=[g.name for g in result.groups if g.fold == int(k)])
        doc["folds"] = folds
    if result.environment_sides:
        doc["environment_sides"] = result.environment_sides
    doc.update({
        "groups": [g.to_dict() for g in result.groups],
        "subsets": result.subsets, "dropped": result.dropped, "balance": result.balance,
        "sessions_seen": result.sessions_seen,
        "n_samples": len(result.assignment), "sample_ids_sha256": result.sample_ids_sha256,
        "assignment_sha256": result.assignment_sha256,
    })
    return doc


def write_split(dataset: str | Path, result: SplitResult) -> tuple[Path, Path]:
    """Write ``splits/<name>.parquet`` and ``.json`` atomically (parquet first, then the JSON that vouches for it)."""
    pq_path, js_path = split_paths(dataset, result.name)
    a = result.assignment
    fields = [pa.field("sample_id", pa.string(), nullable=False), pa.field("side", pa.string(), nullable=False)]
    arrays = [pa.array(a["sample_id"].astype(str).to_numpy(object), pa.string()),
              pa.array(a["side"].astype(str).to_numpy(object), pa.string())]
    if "fold" in a:
        fields.append(pa.field("fold", pa.int32()))
        arrays.append(pa.array(pd.to_numeric(a["fold"], errors="coerce").astype("Int32"), pa.int32()))
    if "subset" in a:
        fields.append(pa.field("subset", pa.string()))
        v = a["subset"].astype(object).to_numpy(object)
        arrays.append(pa.array(np.where(pd.notna(v), v, None), pa.string()))
    table = pa.Table.from_arrays(arrays, schema=pa.schema(fields))
    text = json.dumps(split_json(result), indent=2) + "\n"
    # two files, one commit: the new JSON waits beside the old one until the table it vouches for is in
    # place; a writer killed in between leaves the pending JSON, which read_split and the next
    # make_split use if it matches the table (and drop otherwise)
    pending = _pending_path(js_path)
    _atomic_write(pending, lambda p: p.write_text(text, encoding="utf-8"))
    _atomic_write(pq_path, lambda p: pq.write_table(table, p))
    os.replace(pending, js_path)
    return pq_path, js_path


def _pending_path(js_path: Path) -> Path:
    return js_path.with_name(f".{js_path.name}.pending")


def _pending_doc(pq_path: Path, js_path: Path) -> dict[str, Any] | None:
    """The JSON of a split write that was killed after its table was in place, or None."""
    pending = _pending_path(js_path)
    if not pending.is_file() or not pq_path.is_file():
        return None
    try:
        doc = json.loads(pending.read_text(encoding="utf-8"))
        table = pd.read_parquet(pq_path)
        if "fold" in table:
            table["fold"] = pd.to_numeric(table["fold"], errors="coerce").astype("Int32")
        return doc if doc.get("assignment_sha256") == assignment_sha256(table) else None
    except Exception:  # unreadable: not a finished write
        return None


def recover_split(dataset: str | Path, name: str) -> None:
    """Finish (or drop) a split write that was killed between its two files. Writers only (locked)."""
    pq_path, js_path = split_paths(dataset, name)
    pending = _pending_path(js_path)
    if not pending.exists():
        return
    if _pending_doc(pq_path, js_path) is not None:
        os.replace(pending, js_path)
    else:
        pending.unlink(missing_ok=True)


def read_split(dataset: str | Path, name: str) -> tuple[pd.DataFrame, dict[str, Any]]:
    """(assignment table, JSON document) of split ``name``. Raises SplitError naming the file."""
    pq_path, js_path = split_paths(dataset, name)
    pending = _pending_doc(pq_path, js_path)
    if pending is not None:  # a write killed between its two files: its table is in place, use its JSON
        doc = pending
    elif not js_path.is_file():
        have = list_splits(dataset)
        raise SplitError(f"no split {name!r}" + (f" (splits: {', '.join(have)})" if have else " (no splits yet)"), path=js_path)
    else:
        try:
            doc = json.loads(js_path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise SplitError(f"not valid JSON: {err}", path=js_path) from err
    if not isinstance(doc, dict) or doc.get("format") != SPLIT_FORMAT:
        raise SplitError("not a pointdata split file", path=js_path)
    if doc.get("version") != SPLIT_VERSION:
        raise SplitError(f"split version {doc.get('version')!r}; this pointdata reads {SPLIT_VERSION}", path=js_path)
    if not pq_path.is_file():
        raise SplitError("split table is missing", path=pq_path)
    try:
        table = pd.read_parquet(pq_path)
    except Exception as err:  # pyarrow raises several types for damaged files
        raise SplitError(f"cannot read parquet ({type(err).__name__}: {err})", path=pq_path) from err
    for col in ("sample_id", "side"):
        if col not in table:
            raise SplitError(f"column {col!r} is missing", path=pq_path)
    if "fold" in table:
        table["fold"] = pd.to_numeric(table["fold"], errors="coerce").astype("Int32")
    return table, doc


def split_config(doc: dict[str, Any]) -> SplitConfig:
    try:
        return SplitConfig.from_dict(doc.get("config", {}))
    except (TypeError, SplitError) as err:
        raise SplitError(f"bad config in split file: {err}") from err


@dataclass
class SplitFrames:
    """The samples of a split, one pandas DataFrame per side (dataset columns + ``side``, [``fold``, ``subset``]).

    ``subsets``: the --test-tags subsets of ``test`` by tag. ``info``: the split's JSON.
    For cross-validation, :meth:`fold` gives (train, held-out) frames of fold k.
    """

    train: pd.DataFrame
    val: pd.DataFrame
    test: pd.DataFrame
    subsets: dict[str, pd.DataFrame] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def folds(self) -> list[int]:
        return sorted(int(k) for k in self.info.get("folds", {}))

    def fold(self, k: int) -> tuple[pd.DataFrame, pd.DataFrame]:
        if "fold" not in self.train:
            raise SplitError(f"split {self.info.get('name')!r} has no folds")
        hold = self.train["fold"] == k
        if not hold.any():
            raise SplitError(f"split {self.info.get('name')!r} has no fold {k} (folds: {self.folds})")
        return self.train[~hold], self.train[hold]

    def __iter__(self):
        return iter((self.train, self.val, self.test))


def load_split(dataset: str | Path, name: str, *, set: str | None = None, where: str | None = None) -> SplitFrames:
    """One call: the train / val / test samples of split ``name``, as pandas DataFrames.

    ``set``: keep only samples of set ``"S"``, ``"H"`` or ``"P"`` (docs/CONVENTIONS.md); ``where``: the
    shared query syntax. Samples the split names that no longer exist are skipped (``pointdata split
    check`` reports them).
    """
    table, doc = read_split(dataset, name)
    samples = read_samples(dataset)
    if set is not None:
        if set not in ("S", "H", "P"):
            raise SplitError(f"unknown set {set!r}: use S, H or P")
        samples = samples[sets(samples)[set]]
    samples = select(samples, where)
    cols = [c for c in ("side", "fold", "subset") if c in table]
    try:
        merged = samples.merge(table[["sample_id", *cols]], on="sample_id", how="inner", validate="one_to_one")
    except pd.errors.MergeError as err:
        raise SplitError(f"sample ids are not unique ({err}); run pointdata validate / split check",
                         path=split_paths(dataset, name)[0]) from err
    frames = {s: merged[merged["side"] == s].reset_index(drop=True) for s in SIDES}
    subsets = {}
    if "subset" in merged:
        test = frames["test"]
        for tag in doc.get("config", {}).get("test_tags", []):
            m = test["subset"].fillna("").str.split(",").apply(lambda v, t=tag: t in v)
            subsets[tag] = test[m].reset_index(drop=True)
    return SplitFrames(frames["train"], frames["val"], frames["test"], subsets, doc)




__all__ = ["SplitFrames", "list_splits", "load_split", "read_split", "recover_split", "split_config", "split_paths",
           "write_split"]
