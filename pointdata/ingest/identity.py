"""Which recording is which: a session is told from another by content (size + sha256 of the recording's
first MiB), so re-ingesting replaces a session's rows only with the same recording, and what users added
to the old rows (masks, labels, tags) follows the new ones."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..dataset.annotations import ANNOTATION_COLUMNS, carry_annotations
from ..dataset.schema import COLUMNS, TOOL_COLUMNS, DatasetInfo
from ..errors import PointdataError
from ..session import Session


def source_fingerprint(path: Path) -> str | None:
    """Size + sha256 of the first MiB of a recording: tells a moved session from a different one."""
    import hashlib

    try:
        with open(path, "rb") as f:
            head = f.read(1 << 20)
        return f"{Path(path).stat().st_size}:{hashlib.sha256(head).hexdigest()[:16]}"
    except OSError:
        return None


def check_same_sessions(info: DatasetInfo, sessions: list[Session], out: Path) -> None:
    """Re-ingesting replaces a session's rows (annotations follow the frame index), so a *different*
    recording under a taken session name must not replace it: two folders both called ``take1``, or
    the same path now holding another take. Told apart by content (size + sha256 of the first MiB)."""
    for s in sessions:
        old = info.sessions.get(s.name)
        if not old:
            continue
        if old.kind == "images":
            raise PointdataError(f"the dataset already holds an image collection (add-images) named {s.name!r}, from "
                                 f"{old.source_path}; give this recording another name (`session = \"...\"` "
                                 f"in its session.toml)", path=out)
        fp, now = old.source_fingerprint, source_fingerprint(s.source_path)
        same_path = old.source_path in (None, str(s.source_path))
        if fp is not None and now is not None:
            if fp == now:
                continue  # the same recording (perhaps moved)
        elif same_path:
            continue  # nothing to compare by: trust the path
        where = "the same path now holds another recording" if same_path else f"{s.source_path} is a different recording"
        raise PointdataError(
            f"the dataset already holds a session {s.name!r} from {old.source_path} "
            f"(ingested {old.added_at or '?'}); {where} (content differs), so re-ingesting would hand its "
            f"samples' masks and labels to other frames: give this one another name (`session = \"...\"` in its "
            f"session.toml)", path=out)


def carried_over(new: pd.DataFrame, old: pd.DataFrame, info: DatasetInfo, session: str) -> dict:
    """What re-ingesting ``session`` kept from its previous rows: masks, pointing labels, samples with
    tags added after ingest; and the annotated samples whose ids the new recording no longer has."""
    n = new[new["session"] == session]
    o = old[old["session"] == session]
    toml_tags = set(info.sessions[session].tags if session in info.sessions else ())

    def extra_tags(tags) -> bool:
        return any(t not in toml_tags for t in (tags if isinstance(tags, (list, np.ndarray)) else ()))

    annotated = o["mask"].notna() | o["pointing"].notna() | o["tags"].map(extra_tags)
    lost = o.loc[annotated & ~o["sample_id"].isin(n["sample_id"]), "sample_id"].astype(str)
    kept = n["sample_id"].isin(o["sample_id"])
    return {"masks": int(n.loc[kept, "mask"].notna().sum()), "pointing": int(n.loc[kept, "pointing"].notna().sum()),
            "tagged": int(o.loc[o["sample_id"].isin(n["sample_id"]), "tags"].map(extra_tags).sum()),
            "dropped": len(lost), "dropped_ids": lost.head(5).tolist()}


def check_duplicate_recordings(info: DatasetInfo | None, sessions: list[Session], out: Path) -> None:
    """The same recording under two session names (a copied folder given a new ``session``) would put
    identical frames into the dataset twice, and possibly on two sides of a split: refused."""
    seen: dict[str, str] = {}
    if info is not None:
        names = {s.name for s in sessions}
        seen = {v.source_fingerprint: k for k, v in info.sessions.items() if v.source_fingerprint and k not in names}
    for s in sessions:
        fp = source_fingerprint(s.source_path)
        if fp is None:
            continue
        if fp in seen:
            where = "the dataset already holds as session" if seen[fp] in (info.sessions if info else {}) else \
                "this ingest is also given as session"
            raise PointdataError(
                f"{s.source_path} (session {s.name!r}) is the same recording that {where} {seen[fp]!r} (same size and "
                f"sha256 of the first MiB); pass --allow-duplicate to ingest it twice", path=out)
        seen[fp] = s.name


def carry_previous_annotations(new: pd.DataFrame, old: pd.DataFrame, info: DatasetInfo,
                               names: list[str]) -> pd.DataFrame:
    """Re-ingested samples keep what users added to them: masks, pointing labels, columns other tools
    added, and tags added after ingest (tags that came from the old session.toml follow the new one)."""
    carried = old[old["session"].isin(names)].set_index("sample_id")
    columns = [*ANNOTATION_COLUMNS, *TOOL_COLUMNS, *(c for c in old.columns if c not in COLUMNS)]
    return carry_annotations(new, carried, columns, {n: set(info.sessions[n].tags if n in info.sessions else ()) for n in names})
