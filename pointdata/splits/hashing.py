"""The split's fingerprints: sha256 of its sample ids and of its assignment, the same on any machine and in
any row order (written to the split's JSON by :mod:`.store`, verified by :mod:`.check`)."""

from __future__ import annotations

import hashlib

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc


def _as_sorted(ids: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """(ids sorted, the order used or None when already sorted). Python string order: code points."""
    if len(ids) < 2 or bool((ids[1:] >= ids[:-1]).all()):
        return ids, None
    order = pc.sort_indices(pa.array(ids, pa.string())).to_numpy()  # UTF-8 byte order = code-point order
    return ids[order], order


def ids_sha256(ids: pd.Series | list[str] | np.ndarray) -> str:
    """sha256 of the sorted sample ids, one per line (UTF-8)."""
    arr = np.asarray(pd.Series(ids).astype(str).to_numpy(object), dtype=object)
    return hashlib.sha256("\n".join(_as_sorted(arr)[0].tolist()).encode()).hexdigest()


def assignment_sha256(assignment: pd.DataFrame) -> str:
    """sha256 over ``sample_id<TAB>side<TAB>fold<TAB>subset`` lines, sorted by sample id (empty field: none)."""
    a = assignment
    ids = a["sample_id"].astype(str).to_numpy(object)
    ids, order = _as_sorted(ids)
    n = len(ids)

    def col(name: str) -> np.ndarray:
        out = np.full(n, "", dtype=object)
        if name not in a:
            return out
        if name == "fold":
            f = pd.to_numeric(a["fold"], errors="coerce").to_numpy(float, na_value=np.nan)
            ok = ~np.isnan(f)
            out[ok] = f[ok].astype(np.int64).astype(str).astype(object)
        else:
            v = a[name].astype(object).to_numpy(object)
            ok = pd.notna(v)
            out[ok] = v[ok].astype(str)
        return out if order is None else out[order]

    side = a["side"].astype(str).to_numpy(object)
    side = side if order is None else side[order]
    fold, subset = col("fold"), col("subset")
    text = "\n".join([f"{i}\t{s}\t{f}\t{u}" for i, s, f, u in zip(ids.tolist(), side.tolist(), fold.tolist(), subset.tolist())])
    return hashlib.sha256(text.encode()).hexdigest()
