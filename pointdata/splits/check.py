"""The leakage audit: :func:`check_split` lists every way a split lets test information into training.

Checks, each a :class:`pointdata.dataset.Problem` (empty list: no leak found):

- ``file``: the split files are unreadable, have bad sides or duplicate ids, or the parquet no
  longer matches the hashes its JSON recorded (edited after it was written);
- ``missing``: samples the split names that are not in the dataset any more;
- ``uncovered``: samples of the dataset (matching the split's ``where``) on no side: added after
  the split was made (run ``pointdata split`` again with the same arguments to assign them);
- ``duplicate``: one recording (same content fingerprint in pointdata.json) ingested under two
  session names that sit on two sides;
- ``tags``: samples carrying one of the split's ``test_tags`` outside test;
- ``leak``: a participant, a session or (split ``--by participant,environment``) an environment on two sides,
  or, for cross-validation, in two folds; the offending groups are listed;
- ``near-duplicate``: frames of one session on two sides within ``near_frames`` frames;
- ``dhash`` (``images=True``, reads every stored image): image pairs on two sides whose 64-bit
  dHash differ in at most ``max_distance`` bits.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from ..dataset.reader import read_samples
from ..dataset.validate import Problem
from ..errors import PointdataError
from .config import SIDES, SplitError
from .hashing import assignment_sha256, ids_sha256
from .store import read_split, split_config, split_paths

MAX_LISTED = 8
NEAR_FRAMES = 30  # one second at 30 fps
MAX_HASH_DISTANCE = 4  # of 64 bits


def dhash(gray: np.ndarray) -> int:
    """64-bit difference hash of a grayscale image: 9x8 area-resized, bit = pixel brighter than its left neighbour."""
    small = cv2.resize(gray, (9, 8), interpolation=cv2.INTER_AREA).astype(np.int16)
    bits = (small[:, 1:] > small[:, :-1]).ravel()
    return int.from_bytes(np.packbits(bits).tobytes(), "big")


def image_hashes(paths: list[Path], *, workers: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """uint64 :func:`dhash` per image (0 and a ``False`` entry in ``ok`` for unreadable files) -> (hashes, ok)."""

    def one(p: Path) -> tuple[int, bool]:
        img = cv2.imread(str(p), cv2.IMREAD_REDUCED_GRAYSCALE_2)
        return (0, False) if img is None else (dhash(img), True)

    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        res = list(pool.map(one, paths))
    return np.array([h for h, _ in res], dtype=np.uint64), np.array([ok for _, ok in res], dtype=bool)


def hamming_pairs(a: np.ndarray, b: np.ndarray, max_distance: int, *, limit: int = 1000) -> list[tuple[int, int, int]]:
    """(i, j, distance) for hashes ``a[i]``, ``b[j]`` within ``max_distance`` bits (at most ``limit`` pairs)."""
    out: list[tuple[int, int, int]] = []
    if not len(a) or not len(b):
        return out
    step = max(1, (1 << 22) // len(b))
    for s in range(0, len(a), step):
        d = np.bitwise_count(a[s:s + step, None] ^ b[None, :])
        i, j = np.nonzero(d <= max_distance)
        out += [(int(x) + s, int(y), int(d[x, y])) for x, y in zip(i, j)]
        if len(out) >= limit:
            return out[:limit]
    return out


def _two_sides(df: pd.DataFrame, key: str, by: str, check: str, what: str) -> list[Problem]:
    counts = df.groupby([key, by], sort=True, observed=True).size()
    n = counts.groupby(level=0).size()
    bad = n[n > 1].index.tolist()
    if not bad:
        return []
    items = tuple(f"{g} ({', '.join(f'{s} {int(c)}' for s, c in counts[g].items())})" for g in bad[:MAX_LISTED])
    return [Problem(check, f"{key} {what}", len(bad), items)]


def _near_frames(df: pd.DataFrame, near: int) -> list[Problem]:
    bad_sessions, pairs = [], 0
    n_sides = df.groupby("session", sort=True)["side"].nunique()
    mixed = df[df["session"].isin(n_sides.index[n_sides > 1])]
    for sess, g in mixed.groupby("session", sort=True):
        f = g["frame_index"].to_numpy(np.int64)
        side = g["side"].to_numpy(object)
        n_here = 0
        for s in sorted(set(side.tolist())):
            mine, other = np.sort(f[side == s]), np.sort(f[side != s])
            lo = np.searchsorted(other, mine - near, side="left")
            hi = np.searchsorted(other, mine + near, side="right")
            n_here += int((hi - lo).sum())
        if n_here:
            pairs += n_here // 2
            bad_sessions.append(f"{sess} ({n_here // 2} pairs)")
    if not bad_sessions:
        return []
    return [Problem("near-duplicate", f"frame pairs of one session on two sides (or folds) within {near} frames ({pairs} pairs) in sessions",
                    len(bad_sessions), tuple(bad_sessions[:MAX_LISTED]))]


def check_split(dataset: str | Path, name: str, *, near_frames: int = NEAR_FRAMES, images: bool = False,
                max_distance: int = MAX_HASH_DISTANCE, workers: int = 4) -> list[Problem]:
    """Every leak and inconsistency of split ``name`` (empty list: none). Raises only if there is no such split."""
    root = Path(dataset)
    try:
        table, doc = read_split(root, name)
    except SplitError as err:
        if not split_paths(root, name)[1].is_file():
            raise
        return [Problem("file", str(err))]
    problems: list[Problem] = []
    try:
        cfg = split_config(doc)
    except SplitError as err:
        return [Problem("file", str(err))]
    bad_side = ~table["side"].isin(SIDES)
    if bad_side.any():
        problems.append(Problem("file", f"side not one of {', '.join(SIDES)}", int(bad_side.sum()),
                                tuple(table.loc[bad_side, "sample_id"].astype(str).head(MAX_LISTED))))
    dup = table["sample_id"].duplicated(keep=False)
    if dup.any():
        problems.append(Problem("file", "sample_id listed more than once", int(dup.sum()),
                                tuple(table.loc[dup, "sample_id"].astype(str).head(MAX_LISTED))))
    if doc.get("sample_ids_sha256") != ids_sha256(table["sample_id"]) or doc.get("assignment_sha256") != assignment_sha256(table):
        problems.append(Problem("file", f"splits/{name}.parquet does not match the hashes in splits/{name}.json "
                                        "(edited or replaced after it was written)"))
    samples = read_samples(root)
    sid = pd.Index(samples["sample_id"].astype(str).to_numpy(object))
    if not sid.is_unique:
        keep_first = ~sid.duplicated()
        samples, sid = samples[keep_first], sid[keep_first]
    tid = table["sample_id"].astype(str).to_numpy(object)
    pos = sid.get_indexer(tid)
    gone = pos < 0
    if gone.any():
        problems.append(Problem("missing", "samples in the split that are not in the dataset", int(gone.sum()),
                                tuple(tid[gone][:MAX_LISTED].tolist())))
    uncovered = uncovered_samples(samples, table, doc, cfg)
    if len(uncovered):
        sess = uncovered["session"].astype(str).value_counts().sort_index()
        problems.append(Problem("uncovered", f"samples on no side (added after the split was made; run `pointdata split "
                                             f"{root} --name {name}` with the same arguments to assign them), in sessions",
                                len(uncovered), tuple(f"{k} ({int(v)})" for k, v in sess.head(MAX_LISTED).items())))
    cols = ["sample_id", "participant", "environment", "session", "frame_index", "image"] + (["tags"] if "tags" in samples else [])
    df = samples[cols].iloc[pos[~gone]].reset_index(drop=True)
    for c in ("side", "fold"):
        if c in table:
            df[c] = table[c].to_numpy()[~gone]
    df = df[df["side"].isin(SIDES)]
    # participants and sessions are audited whatever the split was grouped by
    keys = ["participant"] + (["environment"] if "environment" in cfg.by else []) + ["session"]
    for key in keys:
        problems += _two_sides(df, key, "side", "leak", "on two sides")
    if "fold" in df and df["fold"].notna().any():
        tr = df[df["fold"].notna()]
        for key in keys:
            problems += _two_sides(tr, key, "fold", "leak", "in two folds")
    if cfg.test_tags and "tags" in df:
        tagged = df["tags"].apply(lambda v: v is not None and any(str(t) in cfg.test_tags for t in v)).to_numpy(bool)
        wrong = tagged & (df["side"] != "test").to_numpy(bool)
        if wrong.any():
            problems.append(Problem("tags", f"samples tagged {','.join(cfg.test_tags)} (test-only) outside test",
                                    int(wrong.sum()), tuple(df.loc[wrong, "sample_id"].astype(str).head(MAX_LISTED))))
    # near-duplicates across sides and, for cross-validation, across folds
    part = df["side"].astype(str).to_numpy(object)
    if "fold" in df:
        f = pd.to_numeric(df["fold"], errors="coerce").to_numpy(float, na_value=np.nan)
        ok = ~np.isnan(f)
        part[ok] = [f"{s}/fold {int(k)}" for s, k in zip(part[ok], f[ok])]
    df = df.assign(side=part)
    problems += _duplicate_recordings(root, df)
    if near_frames > 0:
        problems += _near_frames(df, near_frames)
    if images:
        problems += _dhash_pairs(root, df, max_distance, workers)
    return problems


def _dhash_pairs(root: Path, df: pd.DataFrame, max_distance: int, workers: int) -> list[Problem]:
    paths = [root / p for p in df["image"].astype(str)]
    hashes, ok = image_hashes(paths, workers=workers)
    out: list[Problem] = []
    if (~ok).any():
        out.append(Problem("dhash", "images missing or unreadable", int((~ok).sum()),
                           tuple(df.loc[~ok, "sample_id"].astype(str).head(MAX_LISTED))))
    side = df["side"].to_numpy(object)
    ids = df["sample_id"].astype(str).to_numpy(object)
    found: list[str] = []
    n = 0
    labels = sorted(set(side.tolist()))
    for i, a in enumerate(labels):
        for b in labels[i + 1:]:
            ia, ib = np.flatnonzero((side == a) & ok), np.flatnonzero((side == b) & ok)
            pairs = hamming_pairs(hashes[ia], hashes[ib], max_distance)
            n += len(pairs)
            found += [f"{ids[ia[x]]} ({a}) ~ {ids[ib[y]]} ({b}), {d} bits" for x, y, d in pairs[:MAX_LISTED]]
    if n:
        out.append(Problem("dhash", f"image pairs on two sides (or folds) look alike (dHash within {max_distance} of 64 bits)",
                           n, tuple(found[:MAX_LISTED])))
    return out


def uncovered_samples(samples: pd.DataFrame, table: pd.DataFrame, doc: dict, cfg) -> pd.DataFrame:
    """Samples the split should hold but does not: they match its ``where``, are in no side, and
    (for a ``--drop-crossing`` split, which leaves samples out on purpose) belong to a session it did not know."""
    from ..query import select

    try:
        sel = select(samples, cfg.where)
    except PointdataError:
        return samples.iloc[:0]
    out = sel[~sel["sample_id"].astype(str).isin(table["sample_id"].astype(str))]
    if doc.get("mode") == "drop-crossing":
        known = set(doc.get("sessions_seen", [])) | {s for g in doc.get("groups", []) for s in g.get("sessions", [])}
        out = out[~out["session"].astype(str).isin(known)]
    return out


def split_status(dataset: str | Path, name: str) -> tuple[int, int]:
    """(samples on no side, samples the split names that are gone): (0, 0) when the split is up to date."""
    table, doc = read_split(dataset, name)
    samples = read_samples(dataset)
    gone = int((~table["sample_id"].astype(str).isin(samples["sample_id"].astype(str))).sum())
    return len(uncovered_samples(samples, table, doc, split_config(doc))), gone


def side_warnings(doc: dict) -> list[str]:
    """Sides that lack a set (S, H, P) which the other sides have: not a leak, but a side you cannot
    evaluate that set on (e.g. val made of an add-images collection, with no P)."""
    sides = {k: v for k, v in doc.get("sides", {}).items() if v.get("samples")}
    out = []
    for what in ("S", "H", "P"):
        have = {k: int(v.get(what, 0)) for k, v in sides.items()}
        lacking = [k for k, n in have.items() if n == 0]
        if lacking and any(have.values()):
            others = ", ".join(f"{k} {n}" for k, n in have.items() if n)
            out.append(f"{', '.join(lacking)} {'has' if len(lacking) == 1 else 'have'} no {what} samples ({others})")
    return out


def _duplicate_recordings(root: Path, df: pd.DataFrame) -> list[Problem]:
    """Sessions on different sides whose recordings have the same content fingerprint."""
    from ..dataset.schema import DatasetInfo

    try:
        info = DatasetInfo.load(root)
    except PointdataError:
        return []
    fp = {name: s.source_fingerprint for name, s in info.sessions.items() if s.source_fingerprint}
    side_of = df.groupby("session", sort=True)["side"].agg(lambda v: ",".join(sorted(set(map(str, v)))))
    by_fp: dict[str, list[str]] = {}
    for sess in side_of.index:
        if sess in fp:
            by_fp.setdefault(fp[sess], []).append(sess)
    items = []
    for names in by_fp.values():
        sides = {side_of[n] for n in names}
        if len(names) > 1 and len(sides) > 1:
            items.append(" = ".join(f"{n} ({side_of[n]})" for n in names))
    if not items:
        return []
    return [Problem("duplicate", "one recording ingested under several session names, on two sides",
                    len(items), tuple(items[:MAX_LISTED]))]
