"""Edge-case tags: the ``tags`` column (list<string>) of samples.parquet.

Tags mark the conditions a model is known to find hard, so that they can be counted
(``pointdata stats --by tag``) and used as test subsets (``--where "has_tag('gloves')"``,
pointdata/query.py). Any tag made of lowercase letters, digits, ``-`` and ``_`` is allowed;
:data:`KNOWN_TAGS` lists the ones with an agreed meaning (docs/curation-labels.md).

Convention: a sample's tags are kept sorted and without duplicates; writes go through
:func:`pointdata.dataset.writer.write_samples` (atomic replace, extra columns kept).
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from ..dataset.reader import read_samples
from ..dataset.schema import SAMPLES_FILE, DatasetInfo
from ..dataset.lock import locks_dataset
from ..dataset.writer import write_info, write_samples
from ..errors import PointdataError
from ..query import select

#: Tags with an agreed meaning (docs/curation-labels.md); others are allowed.
KNOWN_TAGS: dict[str, str] = {
    "gloves": "the pointing hand wears a glove",
    "out-of-frame": "the fingertip or hand is (partly) outside the image",
    "occlusion": "the arm or hand is partly hidden (objects, the other arm, the body)",
    "multi-user": "more than one person in the image",
    "sitting": "the user sits",
    "dual-arm": "both arms are lifted",
    "outdoor": "recorded outdoors",
}

_TAG = re.compile(r"^[a-z0-9][a-z0-9_-]*$")


class TagError(PointdataError):
    """A tag name is not valid, or a tag edit cannot be done."""


def parse_tags(value: str | list[str] | tuple[str, ...]) -> list[str]:
    """``"gloves,sitting"`` or ``["gloves", "sitting"]`` -> validated, sorted, de-duplicated tag names."""
    items = value.split(",") if isinstance(value, str) else [t for v in value for t in str(v).split(",")]
    tags = sorted({t.strip() for t in items if t.strip()})
    for t in tags:
        if not _TAG.match(t):
            raise TagError(f"bad tag name {t!r}: use lowercase letters, digits, '-' and '_' (e.g. out-of-frame)", item=t)
    return tags


def as_list(value) -> list[str]:
    """A tags cell as read from parquet (numpy array, list, None) -> list of str."""
    if value is None or isinstance(value, float):
        return []
    return [str(v) for v in value]


def tag_counts(samples: pd.DataFrame, *, include_known: bool = True) -> dict[str, int]:
    """Samples per tag (a sample counts once for each of its tags); known tags listed even at 0."""
    c: Counter[str] = Counter()
    for t in samples["tags"]:
        c.update(set(as_list(t)))
    out = {t: 0 for t in KNOWN_TAGS} if include_known else {}
    out.update(c)
    return dict(sorted(out.items(), key=lambda kv: (-kv[1], kv[0])))


@dataclass(frozen=True)
class TagEdit:
    """What :func:`edit_tags` did: ``selected`` samples matched the query, ``changed`` got new tags."""

    action: str
    tags: tuple[str, ...]
    selected: int
    changed: int
    unknown_tags: tuple[str, ...]  # not in KNOWN_TAGS (allowed; listed so typos are noticed)

    def summary(self) -> str:
        verb = "added" if self.action == "add" else "removed"
        note = f" (not a known tag: {', '.join(self.unknown_tags)})" if self.unknown_tags else ""
        return f"{verb} {', '.join(self.tags)}: {self.changed} of {self.selected} selected samples changed{note}"


@locks_dataset("tags", unless="dry_run")
def edit_tags(dataset: str | Path, action: str, tags: str | list[str], *, where: str | None,
              dry_run: bool = False) -> TagEdit:
    """Add or remove ``tags`` on the samples matching ``where`` (pointdata/query.py; None = all samples).

    ``action`` is ``"add"`` or ``"remove"``. The dataset is rewritten only when something changed.
    """
    if action not in ("add", "remove"):
        raise TagError(f"unknown action {action!r}: use 'add' or 'remove'")
    names = parse_tags(tags)
    if not names:
        raise TagError("no tag given")
    root = Path(dataset)
    DatasetInfo.load(root)
    df = read_samples(root)
    picked = select(df, where, require=True).index
    changed = 0
    new_col = list(df["tags"])
    pos = {ix: i for i, ix in enumerate(df.index)}
    for ix in picked:
        old = as_list(new_col[pos[ix]])
        new = sorted(set(old) | set(names)) if action == "add" else sorted(set(old) - set(names))
        if new != sorted(set(old)):
            changed += 1
        new_col[pos[ix]] = new
    if changed and not dry_run:
        df["tags"] = pd.Series(new_col, index=df.index, dtype=object)
        save_samples(root, df)
    unknown = tuple(t for t in names if t not in KNOWN_TAGS)
    return TagEdit(action, tuple(names), len(picked), changed, unknown)


def save_samples(root: Path, df: pd.DataFrame) -> None:
    """Replace samples.parquet atomically and bump pointdata.json's updated_at."""
    write_samples(root / SAMPLES_FILE, df)
    write_info(root, DatasetInfo.load(root))
